"""The imitation stage: the BC + DAgger baselines Abstract 3D + Image and Contextual 3D, the
latter on the self-supervised GRNN features of the no-fine-tuning ablation."""

from __future__ import annotations

import dataclasses
from typing import Any

from vbes.config import to_dict
from vbes.pipeline.baselines import Baselines
from vbes.pipeline.collection import Collection
from vbes.pipeline.stage import Context, Stage

#: The imitation baselines: policy (and run folder) name -> their ImitationConfig inputs.
IMITATION_RUNS: dict[str, str] = {"abstract-3d-image": "image", "contextual-3d": "grnn"}


class Imitation(Stage):
    """Both imitation baselines, trained into ``baselines/<name>``."""

    name = "imitation"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        store, pretrained = ctx.get(Collection).store, ctx.get(Baselines).pretrained
        self.configs = {
            name: dataclasses.replace(
                ctx.scale.imitation,
                data=str(store),
                inputs=inputs,
                selector=str(pretrained) if inputs == "grnn" else None,
            )
            for name, inputs in IMITATION_RUNS.items()
        }
        self.policies = {name: ctx.baselines_dir / name / "policy.pt" for name in self.configs}
        self.inputs = {
            "runs": {k: to_dict(v) for k, v in self.configs.items()},
            "data": ctx.digest(Collection),
            "baselines": ctx.digest(Baselines),
        }
        self.outputs = list(self.policies.values())

    def __call__(self) -> dict[str, Any]:
        from vbes.baselines.imitation import train_imitation

        result = {}
        for name, config in self.configs.items():
            summary = train_imitation(config, self.ctx.baselines_dir / name, progress=self.ctx.progress)
            keep = ("label", "parameters", "experts", "kept_fit", "final_success", "elapsed_s")
            result[name] = {k: summary[k] for k in keep}
        return result

    def rollout_baselines(self) -> dict[str, dict[str, Any]]:
        """The evaluation's closed-loop baselines: each trained policy."""
        return {
            name: {"kind": "imitation-policy", "params": {"checkpoint": str(path)}}
            for name, path in self.policies.items()
        }
