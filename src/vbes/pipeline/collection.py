"""The collection stage: the training scene store, every scene with its behaviors' outcomes."""

from __future__ import annotations

from typing import Any

from vbes.config import to_dict
from vbes.pipeline.objects import Library
from vbes.pipeline.stage import Context, Stage


class Collection(Stage):
    """Scenes of the training objects, each with the scale's share of the library tried."""

    name = "collection"

    def __init__(self, ctx: Context):
        from vbes.data.plan import CollectConfig

        super().__init__(ctx)
        self.config = CollectConfig(
            catalogue=ctx.scale.catalogue,
            library=str(ctx.get(Library).path),
            split="train",
            behaviors_per_scene=ctx.scale.behaviors_per_scene,
            scenes_per_configuration=ctx.scale.scenes_per_configuration,
        )
        self.store = ctx.out / "data" / "train"
        self.inputs = {"collect": to_dict(self.config), "library": ctx.digest(Library)}
        self.outputs = [self.store]

    def __call__(self) -> dict[str, Any]:
        from vbes.data.collect import collect

        ctx = self.ctx
        report = collect(self.config, self.store, ctx.workers, ctx.backend, ctx.ray_address, ctx.progress)
        return {"scenes": report.scenes, "trials": report.trials, "seconds": round(report.seconds, 1)}
