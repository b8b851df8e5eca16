"""The baselines stage: Table 1's selector ablations on the selector's data and budget, and
for grasp the Abstract 3D policy (TD3 + HER from the grasp controllers' demonstrations)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vbes.config import to_dict
from vbes.pipeline.collection import Collection
from vbes.pipeline.selector import Selector
from vbes.pipeline.stage import Context, Stage


@dataclass
class AblationRun:
    """One selector training of the baselines stage."""

    config: Any
    out: Path
    init: Path | None = None
    policy: str | None = None
    """The evaluation policy this run's best.pt serves (None: an intermediate run)."""


def ablation_runs(config: Any, folder: Path) -> list[AblationRun]:
    """Table 1's selector ablations on the selector's data and budget: 2D features (a 2D CNN on
    per-view crops, trained on the labels), and no fine-tuning (the 3D network pretrained by
    occupancy and view prediction alone, then frozen while only the keys learn the labels)."""
    crops = dataclasses.replace(config, model=dataclasses.replace(config.model, features="crops2d"), mode="joint")
    pretrain = dataclasses.replace(config, mode="pretrain")
    keys = dataclasses.replace(config, mode="keys")
    return [
        AblationRun(crops, folder / "selector-2d", policy="vbes-2d"),
        AblationRun(pretrain, folder / "selector-pretrain"),
        AblationRun(
            keys, folder / "selector-keys", init=folder / "selector-pretrain" / "best.pt", policy="vbes-no-finetune"
        ),
    ]


class Baselines(Stage):
    """The ablation runs into ``baselines/selector-*`` and grasp's ``baselines/abstract-3d``."""

    name = "baselines"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        self.runs = ablation_runs(ctx.scale.ablations, ctx.baselines_dir)
        a3d = ctx.scale.abstract_3d
        self.abstract_3d = dataclasses.replace(a3d, out=str(ctx.baselines_dir)) if a3d is not None else None
        self.abstract_3d_policy = ctx.baselines_dir / "abstract-3d" / "policy.zip"
        # evaluation policy -> the checkpoint it runs
        self.checkpoints = {r.policy: r.out / "best.pt" for r in self.runs if r.policy}
        # the GRNN features learned without labels
        self.pretrained = ctx.baselines_dir / "selector-pretrain" / "best.pt"
        self.inputs = {
            "runs": [to_dict(r.config) for r in self.runs],
            "abstract_3d": to_dict(self.abstract_3d),  # None for push
            "data": ctx.digest(Collection),
        }
        self.outputs = [r.out / "best.pt" for r in self.runs] + ([self.abstract_3d_policy] if a3d is not None else [])

    def __call__(self) -> dict[str, Any]:
        from vbes.selector.train import train_selector

        data = self.ctx.get(Selector).data()
        result = {}
        for run in self.runs:
            summary = train_selector(run.config, data, run.out, init=run.init, progress=self.ctx.progress)
            best = (summary.get("best") or {}).get("metrics", {})
            result[run.out.name] = {
                "parameters": summary["parameters"],
                "trainable": summary["trainable"],
                "elapsed_s": summary["elapsed_s"],
                **{k: best.get(k) for k in ("selection", "auc", "loss/total")},
            }
        if self.abstract_3d is not None:
            from vbes.workflows.push_training import train_push

            summary = train_push(self.abstract_3d, progress=self.ctx.progress)
            keep = ("steps", "final_success", "wall_s_this_run", "env_steps_per_s")
            result["abstract-3d"] = {k: summary.get(k) for k in keep}
        return result

    def rollout_baselines(self) -> dict[str, dict[str, Any]]:
        """The evaluation's closed-loop baselines this stage trained (grasp's Abstract 3D)."""
        policy = {"kind": "sb3-policy", "params": {"checkpoint": str(self.abstract_3d_policy)}}
        return {"abstract-3d": policy} if self.abstract_3d is not None else {}
