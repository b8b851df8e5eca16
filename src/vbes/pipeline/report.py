"""The report stage: the evaluation's summary, and ``report/training.md``, what each learned
row of the table cost (parameters, budget, wall time, how it did on its training data)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vbes.config import ConfigError, read_json
from vbes.files import atomic_write_bytes
from vbes.pipeline.imitation import IMITATION_RUNS
from vbes.pipeline.stage import Stage


class Report(Stage):
    """Writes ``training.md`` next to the evaluation's report; always runs (it only reads)."""

    name = "report"
    recorded = False

    def __call__(self) -> dict[str, Any]:
        folder = self.ctx.report_dir
        summary = read_json(folder / "summary.json")
        atomic_write_bytes(folder / "training.md", training_table(self.ctx.out, self.ctx.task).encode())
        return summary


def _read(path: Path) -> dict[str, Any] | None:
    """A training summary, None if that row was not trained in this run."""
    return read_json(path) if path.is_file() else None


def _sb3_parameters(folder: Path) -> tuple[int, int] | None:
    """Parameters of a trained push/grasp policy (``policy.zip``): its actor, and everything
    trained (critics and target networks too); None where it will not load."""
    from vbes.behaviors.push import load_policy

    config = _read(folder / "config.json") or {}
    try:
        policy = load_policy(str(folder / "policy.zip"), config.get("algo", "td3"))
    except ConfigError:
        return None
    actor = sum(p.numel() for p in policy.actor.parameters())
    return actor, sum(p.numel() for p in policy.parameters())


def training_table(out: Path, task: str) -> str:
    """Markdown: every learned row of the table with its parameters, training budget, wall time
    and how it did on its training data (the paper matched parameter counts; a reader needs
    to see what each row cost), read from the run folder's training summaries."""
    from vbes.behaviors.zoo import resolve
    from vbes.evaluation.report import cell

    rows = []

    def selector_row(label: str, folder: Path) -> None:
        run = _read(folder / "summary.json")
        if run is None:
            return
        best = (run.get("best") or {}).get("metrics", {})
        trained = f"{run['trainable']:,} trainable" if run["trainable"] != run["parameters"] else "all trainable"
        auc = best.get("auc")
        metric = f"validation AUC {auc:.3f}" if auc is not None else f"validation loss {best.get('loss/total', 0):.3f}"
        rows.append(
            f"| {label} | {run['parameters']:,} ({trained}) | {run['steps']:,} steps ({run['stopped_by']}) "
            f"| {run['elapsed_s']:.0f} s | {metric} |"
        )

    selector_row("V-BEs (ours)", out / "selector")
    selector_row("V-BEs w/ 2D features", out / "baselines" / "selector-2d")
    selector_row("V-BEs w/o fine-tuning: self-supervised 3D encoder", out / "baselines" / "selector-pretrain")
    selector_row("V-BEs w/o fine-tuning: keys on the frozen encoder", out / "baselines" / "selector-keys")
    grasp = task == "grasp"
    policy = out / "baselines" / "abstract-3d" if grasp else resolve("zoo:push/generalist")
    label = "Abstract 3D (TD3 + HER + demonstrations)" if grasp else "Abstract 3D (the push generalist, zoo)"
    a3d = _read(policy / "summary.json") if task in ("grasp", "push") else None  # transport has none
    if a3d is not None:
        n = _sb3_parameters(policy)
        seconds = a3d.get("wall_s_this_run") or 0
        wall = f"{seconds:.0f} s (last run)" if seconds else "- (resumed finished: BENCHMARKS.md)"
        rows.append(
            f"| {label} | {f'{n[0]:,} actor ({n[1]:,} with critics and targets)' if n else '-'} "
            f"| {a3d['steps']:,} env steps "
            f"| {wall} | training success {a3d['final_success']:.3f} "
            f"(n={a3d['eval_episodes']}) |"
        )
    for name in IMITATION_RUNS:
        run = _read(out / "baselines" / name / "summary.json")
        if run is None:
            continue
        iterations = len(run["curve"]) - 1
        rows.append(
            f"| {run['label']} | {run['parameters']:,} | BC + {iterations} DAgger iterations, "
            f"{run['experts']} expert scenes | {run['elapsed_s']:.0f} s "
            f"| training success {cell(run['final_success'])}, "
            f"the fit after iteration {run.get('kept_fit', iterations)} |"
        )
    head = [
        f"# {task}: what each learned row cost",
        "",
        "| Row | parameters | budget | wall time | on its training data |",
        "|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n"
