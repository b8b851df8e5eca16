"""The evaluation stage: rollouts on the test objects from the training rig and an unseen rig,
scored for every row of the table, into ``report/``."""

from __future__ import annotations

import json
import shutil
from typing import Any

from vbes.config import to_dict
from vbes.pipeline.baselines import Baselines
from vbes.pipeline.collection import Collection
from vbes.pipeline.imitation import Imitation
from vbes.pipeline.objects import Library
from vbes.pipeline.selector import Selector
from vbes.pipeline.stage import Context, Stage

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


class Evaluation(Stage):
    """Every policy of the table on the same episodes; the rollouts resume after an interruption."""

    name = "evaluation"

    def __init__(self, ctx: Context):
        from vbes.evaluation.online import EvalConfig

        super().__init__(ctx)
        scale = ctx.scale
        self.config = EvalConfig(
            catalogue=scale.catalogue,
            library=str(ctx.get(Library).path),
            split="test",
            episodes_per_configuration=scale.episodes_per_configuration,
            max_configurations=scale.max_test_configurations,
            views=ctx.get(Selector).config.input_views,
            baselines={**ctx.get(Imitation).rollout_baselines(), **ctx.get(Baselines).rollout_baselines()},
        )
        self.folder = ctx.report_dir
        self.inputs = {
            "evaluate": to_dict(self.config),
            "selector": ctx.digest(Selector),
            "baselines": ctx.digest(Baselines),
            "imitation": ctx.digest(Imitation),
        }
        self.outputs = [self.folder / "index.html", self.folder / "summary.json"]

    def drop_stale_rollouts(self) -> None:
        """Remove rollouts of another config or of baselines since retrained: they cannot resume."""
        from vbes.evaluation.online import baseline_digests

        head = self.folder / "rollouts" / "header.json"
        if not head.is_file():
            return
        old = json.loads(head.read_text())
        retrained = old.get("baseline_checkpoints") != baseline_digests(self.config, self.ctx.task)
        if old["config"] != to_dict(self.config) or retrained:
            why = "retrained baselines" if retrained else "an older config"
            print(f"[reproduce] evaluation: {head.parent} holds rollouts of {why}; running them again")
            shutil.rmtree(head.parent)

    def __call__(self) -> dict[str, Any]:
        from vbes.evaluation.run import evaluate

        self.drop_stale_rollouts()
        ctx, checkpoints = self.ctx, self.ctx.get(Baselines).checkpoints
        summary = evaluate(
            self.config,
            self.folder,
            selector=ctx.get(Selector).checkpoint,
            train_data=ctx.get(Collection).store,
            policies=[*TABLE_POLICIES, *checkpoints, "oracle"],
            workers=ctx.workers,
            backend=ctx.backend,
            ray_address=ctx.ray_address,
            progress=ctx.progress,
            checkpoints=checkpoints,
        )
        return {"targets": summary["targets"], "table": str(self.folder / "table.md")}
