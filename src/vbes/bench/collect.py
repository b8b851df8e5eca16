"""``vbes bench collect``: collection throughput of 1 local worker (the baseline) against 2
local workers and Ray on a local 2-CPU instance, on the same work plan in one run.

Each case collects the plan into a fresh temporary store. Throughput counts trials over the
collection loop only (workers started and warmed: catalogue, library and env built), which
is what a long collection sees; start-up times are printed beside it. The stores of all
cases must be identical (the plan does not depend on the backend or the worker count).
Workers also report their CPU seconds per trial: on a machine busy with other work, wall
throughput follows the CPU share the scheduler gives each case, while equal CPU per trial
across cases shows that the parallel paths add no work of their own.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbes.data.collect import CollectReport, collect
from vbes.data.inspect import info
from vbes.data.plan import CollectConfig
from vbes.data.store import SceneStore


@dataclass
class CollectBench:
    config: CollectConfig
    cases: list[tuple[str, CollectReport, bool]]
    """(name, report, store identical to the baseline's)."""
    bytes_per_scene: float
    image_bytes_per_scene: float
    views: int
    image_size: tuple[int, int]
    load_before: float
    load_after: float


def same_results(a: Path, b: Path) -> bool:
    """True when two stores hold the same committed scenes with equal arrays."""
    sa, sb = SceneStore.open(a), SceneStore.open(b)
    if sa.committed != sb.committed:
        return False
    return all(np.array_equal(sa.array(name)[:], sb.array(name)[:]) for name in sa.specs)


def bench_collect(
    catalogue: str = "grasp-tiny",
    library: str = "grasp-30",
    scenes: int = 8,
    behaviors_per_scene: int = 3,
    ray: bool = True,
) -> CollectBench:
    config = CollectConfig(
        catalogue=catalogue, library=library, behaviors_per_scene=behaviors_per_scene, max_configurations=scenes
    )
    cases = [("local, 1 worker", "local", 1), ("local, 2 workers", "local", 2)]
    if ray:
        cases.append(("ray, 2 CPUs", "ray", 2))
    load_before = os.getloadavg()[0]
    results = []
    with tempfile.TemporaryDirectory(prefix="vbes-bench-collect-") as tmp:
        base = Path(tmp) / "0"
        for k, (name, backend, workers) in enumerate(cases):
            out = Path(tmp) / str(k)
            report = collect(config, out, workers=workers, backend=backend, progress=False)
            results.append((name, report, k == 0 or same_results(base, out)))
        d = info(base)
    return CollectBench(
        config,
        results,
        d["bytes_per_scene"],
        d["image_bytes_per_scene"],
        d["views"],
        tuple(d["image_size"]),
        load_before,
        os.getloadavg()[0],
    )


def format_results(b: CollectBench) -> str:
    base = b.cases[0][1]
    local2 = next((r for n, r, _ in b.cases if n.startswith("local, 2")), None)
    lines = [
        f"collect {b.config.library} on {b.config.catalogue}: {base.scenes} scenes x "
        f"{b.config.behaviors_per_scene} behaviors = {base.trials} trials per case; "
        f"{b.views} views of {b.image_size[0]}x{b.image_size[1]}",
        f"load average {b.load_before:.2f} before, {b.load_after:.2f} after, on {os.cpu_count()} cores",
        f"{'case':<18} {'trials/s':>8} {'x 1 worker':>10} {'loop s':>7} {'start-up s':>10} {'CPU s/trial':>11}"
        "  identical store",
    ]
    for name, r, same in b.cases:
        extra = ""
        if name.startswith("ray") and local2 is not None:
            extra = f"  ({r.trials_per_s / local2.trials_per_s:.2f} x local 2 workers)"
        lines.append(
            f"{name:<18} {r.trials_per_s:>8.2f} {r.trials_per_s / base.trials_per_s:>10.2f} {r.seconds:>7.1f} "
            f"{r.startup_seconds:>10.1f} {r.worker_cpu_seconds / r.new_trials:>11.3f}  {'yes' if same else 'NO'}{extra}"
        )
    lines.append(
        f"bytes on disk per scene: {b.bytes_per_scene / 1e3:.1f} kB (images {b.image_bytes_per_scene / 1e3:.1f} kB)"
    )
    return "\n".join(lines)
