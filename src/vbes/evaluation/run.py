"""``vbes evaluate``: rollouts on unseen objects, every policy's choices, the report."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from vbes.config import ConfigError, to_dict
from vbes.evaluation.online import EvalConfig, run_rollouts
from vbes.evaluation.policies import DEFAULT_POLICIES, PolicyContext, make_policy, score
from vbes.evaluation.report import write_report
from vbes.selector.checkpoint import checkpoint_path


def training_success(store: str | os.PathLike, behaviors: list[str]) -> dict[str, float]:
    """Success per behavior on a training store (what best-single and the oracle's tie-break use)."""
    from vbes.data.inspect import info

    per = info(store)["per_behavior"]
    if not set(per) & set(behaviors):
        raise ConfigError(f"train data {store}: its behaviors {list(per)[:3]}... are not the library's")
    return {b: float(per[b]["success"]["rate"]) if per.get(b, {}).get("trials") else 0.0 for b in behaviors}


def evaluate(
    config: EvalConfig,
    out: str | os.PathLike,
    selector: str | os.PathLike | None = None,
    train_data: str | os.PathLike | None = None,
    policies: list[str] | None = None,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    samples: int = 4,
    progress: bool = True,
    checkpoints: dict[str, str | os.PathLike] | None = None,
) -> dict[str, Any]:
    """Rollouts (resumed if present), then the policies, then the report under ``out``;
    ``checkpoints`` names further models by policy (the selector ablations)."""
    start = time.perf_counter()
    out = Path(out)
    if selector is not None:  # a path or a zoo name (zoo:selector/grasp)
        selector = checkpoint_path(selector)
        if not selector.is_file():
            raise ConfigError(f"selector: no checkpoint at {selector}")
    checkpoints = {k: checkpoint_path(v) for k, v in (checkpoints or {}).items()}
    for name, path in checkpoints.items():
        if not path.is_file():
            raise ConfigError(f"checkpoint {name}: no checkpoint at {path}")
    rollouts = run_rollouts(config, out, workers, backend, ray_address, progress)
    rollout_s = time.perf_counter() - start
    behaviors = rollouts.behaviors
    success = training_success(train_data, behaviors) if train_data is not None else None
    context = PolicyContext(
        behaviors=behaviors,
        task=rollouts.task,
        library=rollouts.header["library"]["name"],
        seed=config.seed,
        selector=Path(selector) if selector is not None else None,
        training_success=success,
        checkpoints=checkpoints,
        baselines=rollouts.baselines,
    )
    if policies is None:
        policies = [
            p
            for p in DEFAULT_POLICIES
            if not (p.startswith("vbes") and selector is None) and not (p == "best-single" and success is None)
        ]
    chosen = {name: make_policy(name, context) for name in policies}
    scores = score(rollouts, chosen, progress)
    prior = np.asarray([(success or {}).get(b, 0.0) for b in behaviors])
    run_info = {
        "config": to_dict(config),
        "selector": str(selector) if selector else None,
        "checkpoints": {k: str(v) for k, v in checkpoints.items()},
        "train_data": str(train_data) if train_data else None,
        "policies": policies,
        "backend": backend,
        "workers": workers,
        "rollout_seconds": round(rollout_s, 1),
        "data_use": data_use(config, selector, train_data),
    }
    summary = write_report(out, rollouts, scores, prior, samples, run_info=run_info)
    return summary


def data_use(
    config: EvalConfig, selector: str | os.PathLike | None, train_data: str | os.PathLike | None
) -> dict[str, Any]:
    """Which data did what in this report (docs/evaluation.md, the sealed test split): the
    scored split, the store the deployed best single was chosen on, and the selector run's own
    record of its training and validation stores (its summary.json, where it sits beside it)."""
    summary = Path(selector).parent / "summary.json" if selector is not None else None
    trained = json.loads(summary.read_text()).get("data_use") if summary is not None and summary.is_file() else None
    return {
        "scored": f"catalogue {config.catalogue}, split {config.split}: scored once, chooses nothing",
        "best_single_chosen_on": str(train_data) if train_data else None,
        "selector": trained,
    }
