"""``vbes library evaluate``: every behavior of a library on every configuration of an object
set, over several seeds, in parallel processes.

Writes ``success.csv`` (one row per configuration x seed, one 0/1 column per behavior),
``summary.json`` (per-behavior rates, the oracle, the best single behavior, the best
behavior per category; all with episode counts and 95% Wilson intervals) and
``heatmap.png`` (behavior x category success). Episode seeds are fixed by
(configuration index, seed index), so every behavior meets the same start and goal, and the
oracle counts an episode if any behavior succeeds on it.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from vbes.behaviors.base import LibrarySpec, build_library
from vbes.behaviors.runner import one_thread
from vbes.config import ConfigError
from vbes.files import atomic_write_bytes
from vbes.stats import Rate


@dataclass
class EvalResult:
    behaviors: list[str]
    rows: list[dict[str, Any]]
    """One per configuration x seed: configuration fields, seed, and behavior -> 0/1."""
    seconds: float
    subsets: dict[str, Any] = dataclasses.field(default_factory=dict)
    """Learned members -> their training config (its categories/poses/groups say the subset)."""

    def matrix(self) -> np.ndarray:
        return np.array([[r[b] for b in self.behaviors] for r in self.rows], dtype=np.int64)

    def summary(self) -> dict[str, Any]:
        m = self.matrix()
        n = len(self.rows)
        per = {b: Rate(int(m[:, j].sum()), n) for j, b in enumerate(self.behaviors)}
        best = max(per, key=lambda b: per[b].value)
        cats = sorted({r["category"] for r in self.rows})
        by_cat = {}
        for cat in cats:
            sel = np.array([r["category"] == cat for r in self.rows])
            rates = m[sel].mean(0)
            j = int(np.argmax(rates))
            by_cat[cat] = {
                "episodes": int(sel.sum()),
                "best": self.behaviors[j],
                "best_rate": float(rates[j]),
                "oracle": Rate(int(m[sel].max(1).sum()), int(sel.sum())).as_dict(),
            }
        return {
            "episodes": n,
            "behaviors": len(self.behaviors),
            "oracle": Rate(int(m.max(1).sum()), n).as_dict(),
            "best_single": {"name": best, **per[best].as_dict()},
            "distinct_best_per_category": len({v["best"] for v in by_cat.values()}),
            "per_category": by_cat,
            "per_behavior": {b: r.as_dict() for b, r in per.items()},
            "specialists": self.specialist_comparison(),
            "seconds": round(self.seconds, 1),
        }

    def specialist_comparison(self) -> dict[str, Any]:
        """Each learned specialist against the generalist(s) on the specialist's own subset
        (the same episodes), and the library's oracle there."""
        from vbes.workflows.push_training import in_subset

        def whole(c: Any) -> bool:
            return not (c.categories or c.poses or c.groups)

        generalists = [b for b, c in self.subsets.items() if whole(c)]
        out = {}
        for name, config in self.subsets.items():
            if whole(config):
                continue
            sel = [r for r in self.rows if in_subset(config, r["category"], r["pose"])]
            if not sel:
                continue
            entry = {"episodes": len(sel), "specialist": Rate(sum(r[name] for r in sel), len(sel)).as_dict()}
            for g in generalists:
                entry[g] = Rate(sum(r[g] for r in sel), len(sel)).as_dict()
            entry["oracle"] = Rate(sum(max(r[b] for b in self.behaviors) for r in sel), len(sel)).as_dict()
            out[name] = entry
        return out


def policy_configs(spec: LibrarySpec) -> dict[str, Any]:
    """Learned members whose training config sits beside their policy (runs and zoo entries)."""
    from vbes.behaviors.zoo import resolve
    from vbes.config import from_dict, read_json
    from vbes.workflows.push_training import PushTrainConfig

    out = {}
    for b in spec.behaviors:
        if b.kind != "sb3-policy":
            continue
        path = resolve(str(b.params.get("checkpoint", ""))).parent / "config.json"
        if path.is_file():
            out[b.name] = from_dict(PushTrainConfig, read_json(path), str(path))
    return out


def _task_env(task: str):
    import gymnasium as gym

    from vbes.sim import ENV_IDS

    if task not in ENV_IDS:
        raise ConfigError(f"library task: expected one of {sorted(ENV_IDS)}, got {task!r}")
    return gym.make(ENV_IDS[task])


def open_catalogue(task: str, name: str, workers: int = 1) -> Any:
    """The catalogue a library of ``task`` runs on: an object catalogue, or a transport one."""
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.objects.transport_items import build_transport_catalogue, transport_catalogue_config
    from vbes.sim.settle import SettleCheck

    if task == "transport":
        return build_transport_catalogue(transport_catalogue_config(name), SettleCheck())
    return build_catalogue(catalogue_config(name), validator=SettleCheck(), workers=workers)


def _evaluate_chunk(
    spec_dict: dict[str, Any], catalogue_name: str, split: str, jobs: list[tuple[int, int]]
) -> list[dict[str, Any]]:
    """Rows for (configuration index, seed index) jobs; runs in a worker process."""
    from vbes.behaviors.runner import run_episode
    from vbes.config import from_dict

    one_thread()
    spec = from_dict(LibrarySpec, spec_dict)
    library = build_library(spec)
    catalogue = open_catalogue(spec.task, catalogue_name)
    confs = catalogue.configurations[split]
    env = _task_env(spec.task)
    rows = []
    for ci, k in jobs:
        conf = confs[ci]
        if spec.task == "transport":
            item = catalogue.items[conf.object]
            seed = 100_000 * k + conf.seed % 100_000
            options = catalogue.reset_options(conf)
            fields = {"category": f"{item.kind}/{item.model.category}", "kind": item.kind, "yaw": conf.yaw}
        else:
            obj, tilt = catalogue.instantiate(conf)
            seed = 100_000 * k + ci
            options = {"object": obj, "object_tilt": tilt, "object_yaw": conf.yaw}
            fields = {"category": obj.category, "scale": conf.scale, "yaw": conf.yaw, "pose": conf.pose}
        row: dict[str, Any] = {"configuration": ci, "object": conf.object, **fields, "seed": seed}
        for behavior in library:
            row[behavior.name] = int(run_episode(env, behavior, seed, options).success)
        rows.append(row)
    env.close()
    return rows


def evaluate_library(
    spec: LibrarySpec,
    catalogue_name: str,
    split: str = "train",
    seeds: int = 1,
    workers: int = 2,
    max_configurations: int | None = None,
    progress: bool = True,
    subset: Any = None,
) -> EvalResult:
    """Every behavior of ``spec`` on the ``split`` configurations (only those in ``subset``,
    a :class:`~vbes.workflows.push_training.PushTrainConfig`, when given) x ``seeds``."""
    names = [b.name for b in build_library(spec)]  # validates the spec before any work starts
    if split not in ("train", "test"):
        raise ConfigError(f"split: expected train or test, got {split!r}")
    catalogue = open_catalogue(spec.task, catalogue_name, workers)
    confs = catalogue.configurations[split]
    indices = list(range(len(confs)))
    if subset is not None:
        from vbes.workflows.push_training import in_subset

        indices = [i for i in indices if in_subset(subset, catalogue.category_of[confs[i].object], confs[i].pose)]
    if max_configurations is not None:
        indices = indices[:max_configurations]
    jobs = [(ci, k) for k in range(seeds) for ci in indices]
    chunks = [jobs[i :: max(1, workers * 4)] for i in range(max(1, workers * 4))]
    chunks = [c for c in chunks if c]
    spec_dict = dataclasses.asdict(spec)
    start = time.perf_counter()
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(jobs), desc=f"evaluate {spec.name}", unit="episode-set", disable=not progress)
    if workers <= 1:
        for chunk in chunks:
            rows += _evaluate_chunk(spec_dict, catalogue_name, split, chunk)
            bar.update(len(chunk))
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:  # no fork
            futures = [pool.submit(_evaluate_chunk, spec_dict, catalogue_name, split, c) for c in chunks]
            for fut, chunk in zip(futures, chunks, strict=True):
                rows += fut.result()
                bar.update(len(chunk))
    bar.close()
    rows.sort(key=lambda r: (r["seed"] // 100_000, r["configuration"]))
    return EvalResult(names, rows, time.perf_counter() - start, policy_configs(spec))


def write_results(result: EvalResult, out: Path, title: str) -> dict[str, Path]:
    """success.csv, summary.json and heatmap.png under ``out`` (each written atomically)."""
    out = Path(out)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(result.rows[0]))
    writer.writeheader()
    writer.writerows(result.rows)
    paths = {"csv": out / "success.csv", "summary": out / "summary.json", "heatmap": out / "heatmap.png"}
    atomic_write_bytes(paths["csv"], buf.getvalue().encode())
    atomic_write_bytes(paths["summary"], json.dumps(result.summary(), indent=1).encode())
    atomic_write_bytes(paths["heatmap"], heatmap_png(result, title))
    return paths


def heatmap_png(result: EvalResult, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = result.matrix()
    cats = sorted({r["category"] for r in result.rows})
    grid = np.array([m[[r["category"] == c for r in result.rows]].mean(0) for c in cats]).T
    counts = [sum(r["category"] == c for r in result.rows) for c in cats]
    fig, ax = plt.subplots(figsize=(1.1 * len(cats) + 3.5, 0.28 * len(result.behaviors) + 1.8))
    im = ax.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(cats)), [f"{c}\n(n={n})" for c, n in zip(cats, counts, strict=True)], fontsize=8)
    ax.set_yticks(range(len(result.behaviors)), result.behaviors, fontsize=7)
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            ax.text(
                j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=6, color="w" if grid[i, j] < 0.6 else "k"
            )
    best = grid.argmax(0)
    for j, i in enumerate(best):
        ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=1.5))
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label="success rate")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def format_summary(summary: dict[str, Any]) -> str:
    o, b = summary["oracle"], summary["best_single"]
    lines = [
        f"{summary['behaviors']} behaviors x {summary['episodes']} episodes ({summary['seconds']} s)",
        f"oracle       {o['rate']:.3f} [{o['ci95_low']:.3f}, {o['ci95_high']:.3f}]",
        f"best single  {b['rate']:.3f} [{b['ci95_low']:.3f}, {b['ci95_high']:.3f}]  {b['name']}",
        f"distinct best behaviors over categories: {summary['distinct_best_per_category']}",
    ]
    for cat, v in summary["per_category"].items():
        lines.append(
            f"  {cat:<10} n={v['episodes']:<4} oracle {v['oracle']['rate']:.2f}  "
            f"best {v['best']} ({v['best_rate']:.2f})"
        )
    for name, v in summary.get("specialists", {}).items():
        others = "  ".join(f"{k} {r['rate']:.2f}" for k, r in v.items() if k not in ("episodes", "specialist"))
        lines.append(f"  {name} on its subset (n={v['episodes']}): {v['specialist']['rate']:.2f}  vs  {others}")
    return "\n".join(lines)
