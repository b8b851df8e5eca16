"""The evaluation stage: rollouts on the test objects from the training rig and an unseen rig,
scored for every row of the table, into ``report/``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vbes.config import to_dict
from vbes.pipeline.baselines import Baselines
from vbes.pipeline.collection import Collection
from vbes.pipeline.imitation import Imitation
from vbes.pipeline.objects import Library
from vbes.pipeline.selector import Selector
from vbes.pipeline.stage import Context, Stage

if TYPE_CHECKING:
    from vbes.evaluation.online import EvalConfig

#: The table's rows before the ablations (then the oracle), for either task.
TABLE_POLICIES: tuple[str, ...] = (
    "random",
    "best-single",
    "abstract-3d",
    "abstract-3d-image",
    "contextual-3d",
    "vbes",
    "vbes-depth-box",
    "vbes-gt-box",
)
#: Rows a task's table has not: the transport task has no Abstract 3D policy (paper 4.4 compares
#: Image BC, V-BEs with 2D features and V-BEs).
NOT_IN_TABLE: dict[str, tuple[str, ...]] = {"transport": ("abstract-3d",)}


def table_policies(task: str) -> list[str]:
    """The table's rows before the ablations for ``task``."""
    return [p for p in TABLE_POLICIES if p not in NOT_IN_TABLE.get(task, ())]


def eval_config(ctx: Context, catalogue: str, episodes: int, max_configurations: int | None) -> EvalConfig:
    """The run's evaluation of ``catalogue``'s test split: the selector's views, every baseline."""
    from vbes.evaluation.online import EvalConfig

    return EvalConfig(
        catalogue=catalogue,
        library=str(ctx.get(Library).path),
        split="test",
        episodes_per_configuration=episodes,
        max_configurations=max_configurations,
        views=ctx.get(Selector).config.input_views,
        baselines={**ctx.get(Imitation).rollout_baselines(), **ctx.get(Baselines).rollout_baselines()},
    )


def eval_inputs(ctx: Context, config: EvalConfig) -> dict[str, Any]:
    """What an evaluation's record covers: its config and the digests of what it scores."""
    return {
        "evaluate": to_dict(config),
        "selector": ctx.digest(Selector),
        "baselines": ctx.digest(Baselines),
        "imitation": ctx.digest(Imitation),
    }


def drop_stale_rollouts(ctx: Context, config: EvalConfig, folder: Path) -> None:
    """Remove rollouts of another config or of baselines since retrained: they cannot resume."""
    from vbes.evaluation.online import baseline_digests

    head = folder / "rollouts" / "header.json"
    if not head.is_file():
        return
    old = json.loads(head.read_text())
    retrained = old.get("baseline_checkpoints") != baseline_digests(config, ctx.task)
    if old["config"] != to_dict(config) or retrained:
        why = "retrained baselines" if retrained else "an older config"
        print(f"[reproduce] evaluation: {head.parent} holds rollouts of {why}; running them again")
        shutil.rmtree(head.parent)


def run_evaluation(ctx: Context, config: EvalConfig, folder: Path) -> dict[str, Any]:
    """Every row of the table on ``config``'s episodes (rollouts resume), reported in ``folder``."""
    from vbes.evaluation.run import evaluate

    drop_stale_rollouts(ctx, config, folder)
    checkpoints = ctx.get(Baselines).checkpoints
    return evaluate(
        config,
        folder,
        selector=ctx.get(Selector).checkpoint,
        train_data=ctx.get(Collection).store,
        policies=[*table_policies(ctx.task), *checkpoints, "oracle"],
        workers=ctx.workers,
        backend=ctx.backend,
        ray_address=ctx.ray_address,
        progress=ctx.progress,
        checkpoints=checkpoints,
    )


class Evaluation(Stage):
    """Every policy of the table on the same episodes; the rollouts resume after an interruption."""

    name = "evaluation"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        scale = ctx.scale
        self.config = eval_config(ctx, scale.catalogue, scale.episodes_per_configuration, scale.max_test_configurations)
        self.folder = ctx.report_dir
        self.inputs = eval_inputs(ctx, self.config)
        self.outputs = [self.folder / "index.html", self.folder / "summary.json"]

    def __call__(self) -> dict[str, Any]:
        summary = run_evaluation(self.ctx, self.config, self.folder)
        return {"targets": summary["targets"], "table": str(self.folder / "table.md")}
