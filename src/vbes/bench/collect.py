"""``vbes bench collect``: collection throughput of 1 local worker (the baseline) against 2
local workers and Ray on a local 2-CPU instance, on the same work plan in one run.

Each case collects the plan into a fresh temporary store. Throughput counts trials over the
collection loop only (workers started and warmed: catalogue, library and env built), which
is what a long collection sees; start-up times are printed beside it. The cases run
interleaved for several rounds (1, 2, Ray, 1, 2, Ray, ...) and each ratio is the median of
its per-round ratios, so a burst of load on a shared machine hits one round, not one case.
The stores of all cases must be identical to the first (the plan does not depend on the
backend or the worker count). Workers also report their CPU seconds per trial: equal CPU
per trial across cases shows that the parallel paths add no work of their own.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbes.config import require
from vbes.data.collect import CollectReport, collect
from vbes.data.inspect import info
from vbes.data.plan import CollectConfig
from vbes.data.store import SceneStore


@dataclass
class CollectBench:
    config: CollectConfig
    cases: list[tuple[str, list[CollectReport], bool]]
    """(name, its report in each round, every store identical to the baseline's first)."""
    bytes_per_scene: float
    image_bytes_per_scene: float
    views: int
    image_size: tuple[int, int]
    load_before: float
    load_after: float

    def ratio(self, case: int, to: int = 0) -> float:
        """Median over rounds of case's trials/s over case ``to``'s in the same round."""
        num, den = self.cases[case][1], self.cases[to][1]
        return statistics.median(a.trials_per_s / b.trials_per_s for a, b in zip(num, den, strict=True))


def same_results(a: Path, b: Path) -> bool:
    """True when two stores hold the same committed scenes with equal arrays."""
    sa, sb = SceneStore.open(a), SceneStore.open(b)
    if sa.committed != sb.committed:
        return False
    return all(np.array_equal(sa.array(name)[:], sb.array(name)[:]) for name in sa.specs)


def bench_collect(
    catalogue: str = "grasp-tiny",
    library: str = "grasp-30",
    configurations: int = 12,
    scenes_per_configuration: int = 2,
    behaviors_per_scene: int = 3,
    rounds: int = 3,
    ray: bool = True,
) -> CollectBench:
    require(rounds >= 1, "rounds", "an integer >= 1", rounds)
    config = CollectConfig(
        catalogue=catalogue,
        library=library,
        behaviors_per_scene=behaviors_per_scene,
        max_configurations=configurations,
        scenes_per_configuration=scenes_per_configuration,
    )
    cases = [("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2)]
    if ray:
        cases.append(("ray, 2 CPUs", "ray", 2))
    load_before = os.getloadavg()[0]
    reports: list[list[CollectReport]] = [[] for _ in cases]
    same = [True] * len(cases)
    with tempfile.TemporaryDirectory(prefix="vbes-bench-collect-") as tmp:
        base = Path(tmp) / "base"
        for r in range(rounds):
            for k, (_, backend, workers) in enumerate(cases):
                out = base if (r, k) == (0, 0) else Path(tmp) / f"{r}-{k}"
                reports[k].append(collect(config, out, workers=workers, backend=backend, progress=False))
                if out != base:
                    same[k] = same[k] and same_results(base, out)
                    shutil.rmtree(out)
        d = info(base)
    return CollectBench(
        config,
        [(name, reports[k], same[k]) for k, (name, _, _) in enumerate(cases)],
        d["bytes_per_scene"],
        d["image_bytes_per_scene"],
        d["views"],
        tuple(d["image_size"]),
        load_before,
        os.getloadavg()[0],
    )


def format_results(b: CollectBench) -> str:
    base = b.cases[0][1][0]
    local2 = next((k for k, (n, _, _) in enumerate(b.cases) if n.startswith("local, 2")), None)
    rounds = len(b.cases[0][1])
    lines = [
        f"collect {b.config.library} on {b.config.catalogue}: {base.scenes} scenes x "
        f"{b.config.behaviors_per_scene} behaviors = {base.trials} trials per case, {rounds} interleaved "
        f"rounds; {b.views} views of {b.image_size[0]}x{b.image_size[1]}",
        f"load average {b.load_before:.2f} before, {b.load_after:.2f} after, on {os.cpu_count()} cores",
        "trials/s and seconds: median over rounds; x 1 worker: median of the per-round ratios",
        f"{'case':<18} {'trials/s':>8} {'x 1 worker':>10} {'per round':>17} {'loop s':>7} {'start-up s':>10} "
        f"{'CPU s/trial':>11}  identical store",
    ]
    for k, (name, runs, same) in enumerate(b.cases):
        extra = ""
        if name.startswith("ray") and local2 is not None:
            extra = f"  ({b.ratio(k, local2):.2f} x local 2 workers)"
        per_round = "/".join(f"{a.trials_per_s / c.trials_per_s:.2f}" for a, c in zip(runs, b.cases[0][1], strict=True))
        med = statistics.median
        lines.append(
            f"{name:<18} {med(r.trials_per_s for r in runs):>8.2f} {b.ratio(k):>10.2f} {per_round:>17} "
            f"{med(r.seconds for r in runs):>7.1f} {med(r.startup_seconds for r in runs):>10.1f} "
            f"{med(r.worker_cpu_seconds / r.new_trials for r in runs):>11.3f}  {'yes' if same else 'NO'}{extra}"
        )
    lines.append(
        f"bytes on disk per scene: {b.bytes_per_scene / 1e3:.1f} kB (images {b.image_bytes_per_scene / 1e3:.1f} kB)"
    )
    return "\n".join(lines)
