"""``vbes bench active``: label-efficiency curves of the acquisitions of
:mod:`vbes.selector.active` on a pool of stored labels, against the paper's random-k, measured
in one run.

The pool is the training objects' scenes of an all-behaviors store; validation is held-out
objects (the store's held-out share, or ``--val-data``); the sealed test split is never read.
Features come from a frozen encoder trained without labels, once per scene (cached in
``$VBES_CACHE_DIR/active``). Each (acquisition, seed) is one run through the fractions; the
table gives validation selection and AUC per fraction, as the mean over seeds with the
spread. The target line compares each acquisition at 1/3 of the labels with random-k at all of
them: the difference, and a paired 95% interval from resampling validation objects, seeds pooled.
"""

from __future__ import annotations

import hashlib
import io
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from vbes.config import ConfigError
from vbes.files import atomic_write_bytes, cache_dir
from vbes.selector.active import ACQUISITIONS, ActiveConfig, Pool, RoundResult, pool_features, run_active, whiten
from vbes.selector.checkpoint import checkpoint_path, load_net
from vbes.stats import paired_object_bootstrap


def _cached_pool(net: Any, config: Any, source: Any, key: str, progress: bool) -> tuple[Pool, float]:
    """``pool_features`` of ``source``, from the cache when this encoder met these scenes (the
    key names the encoder's bytes, the store, the split and its scene count)."""
    key = f"{key}|{len(source)}"
    path = cache_dir() / "active" / f"{hashlib.sha256(key.encode()).hexdigest()[:20]}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as f:
            pool = Pool(f["features"], f["labels"], f["tried"], list(f["objects"]), list(f["behaviors"]))
        return pool, 0.0
    start = time.perf_counter()
    pool = pool_features(net, config, source)
    seconds = time.perf_counter() - start
    buf = io.BytesIO()
    arrays = asdict(pool)
    arrays["objects"], arrays["behaviors"] = np.array(pool.objects), np.array(pool.behaviors)
    np.savez(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())
    if progress:
        print(f"features of {len(pool)} scenes: {seconds:.0f} s (cached: {path})")
    return pool, seconds


def open_pools(encoder: str, data: str, val_data: str | None, progress: bool = True) -> tuple[Pool, Pool, float]:
    """The training objects' scenes of ``data`` and the validation objects' (``val_data``'s,
    or ``data``'s held-out share), as frozen features of ``encoder``; and the feature seconds."""
    from vbes.selector.batches import open_data

    path = checkpoint_path(encoder)
    net, config, payload = load_net(path)
    if payload["config"].get("mode") != "pretrain":
        print(f"note: {encoder} was not trained with --mode pretrain: its features may carry the labels it saw")
    splits = open_data(data, config.views_per_scene, config.val_fraction, config.seed, False, val_data)
    if set(splits.behaviors) != set(net.behaviors):
        raise ConfigError(f"{encoder}: an encoder of library {payload['library']['name']!r}, not of {splits.library!r}")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    pool, s1 = _cached_pool(net, config, splits.train, f"{digest}|{data}|train|{config.seed}", progress)
    val, s2 = _cached_pool(net, config, splits.val, f"{digest}|{data}|{val_data}|val|{config.seed}", progress)
    return pool, val, s1 + s2


def curves(
    pool: Pool, val: Pool, config: ActiveConfig, acquisitions: list[str], seeds: int
) -> dict[str, list[list[RoundResult]]]:
    """acquisition -> one list of rounds per seed."""
    for a in acquisitions:
        if a not in ACQUISITIONS:
            raise ConfigError(f"--acquisitions: expected names from {', '.join(ACQUISITIONS)}, got {a!r}")
    x, (xv,) = whiten(pool, [val], config.dims)
    return {
        a: [run_active(pool, x, val, xv, replace(config, acquisition=a, seed=s)) for s in range(seeds)]
        for a in acquisitions
    }


def _pooled(runs: list[list[RoundResult]], fraction: float, val: Pool) -> tuple[list[int], list[int]] | None:
    """Per validation object: wins summed over seeds at the round of ``fraction``, and the
    scenes x seeds."""
    rounds = [next((r for r in run if abs(r.fraction - fraction) < 0.01), None) for run in runs]
    if any(r is None for r in rounds):
        return None
    full = val.tried.all(1)
    scenes: dict[str, int] = {}
    for obj, f in zip(val.objects, full, strict=True):
        scenes[obj] = scenes.get(obj, 0) + int(f)
    objects = sorted(o for o in scenes if scenes[o])
    wins = [sum(r.wins_by_object.get(o, 0) for r in rounds) for o in objects]  # type: ignore[union-attr]
    return wins, [scenes[o] * len(rounds) for o in objects]


def report(results: dict[str, list[list[RoundResult]]], val: Pool, fractions: tuple[float, ...]) -> str:
    """The curves as a markdown table, and each acquisition at 1/3 against random-k at all."""
    lines = [
        "| acquisition | "
        + " | ".join(f"{f:.2f} of the labels" for f in fractions)
        + " | train s / round | acquire s / round |"
    ]
    lines.append("|" + "---|" * (len(fractions) + 3))
    for name, runs in results.items():
        cells = []
        for i, _ in enumerate(fractions):
            sel = np.array([run[i].selection for run in runs])
            auc = np.array([run[i].auc for run in runs])
            cells.append(f"{sel.mean():.3f} ({sel.min():.3f}-{sel.max():.3f}), AUC {auc.mean():.3f}")
        train = np.mean([r.train_s for run in runs for r in run])
        acq = np.mean([r.acquire_s for run in runs for r in run])
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {train:.2f} | {acq:.3f} |")
    base = _pooled(results["random-k"], 1.0, val) if "random-k" in results and 1.0 in fractions else None
    third = next((f for f in fractions if abs(f - 1 / 3) < 0.01), None)
    if base is not None and third is not None:
        lines.append("")
        for name, runs in results.items():
            got = _pooled(runs, third, val)
            if got is None:
                continue
            d, lo, hi = paired_object_bootstrap(got[0], base[0], base[1])
            verdict = "reaches it" if hi >= 0 else "falls short"
            lines.append(
                f"- {name} at 1/3 of the labels vs random-k at all: {d:+.3f} [{lo:+.3f}, {hi:+.3f}] ({verdict})"
            )
    return "\n".join(lines)


def plot(results: dict[str, list[list[RoundResult]]], out: Path, title: str) -> Path:
    """Selection against labels used, one line per acquisition (mean over seeds, spread shaded)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for name, runs in results.items():
        f = np.array([r.fraction for r in runs[0]])
        sel = np.array([[r.selection for r in run] for run in runs])
        ax.plot(f, sel.mean(0), marker="o", label=name)
        ax.fill_between(f, sel.min(0), sel.max(0), alpha=0.15)
    ax.set_xlabel("share of the pool's interaction labels queried")
    ax.set_ylabel("validation selection success")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(out, buf.getvalue())
    return out
