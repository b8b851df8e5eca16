"""The first stages: the object catalogue (validated in simulation) and the behavior library."""

from __future__ import annotations

import dataclasses
from typing import Any

from vbes.config import to_dict
from vbes.pipeline.stage import Context, Stage


class Objects(Stage):
    """The scale's catalogue, built and each object settled in simulation."""

    name = "objects"

    def __init__(self, ctx: Context):
        from vbes.objects.catalogue import catalogue_config
        from vbes.objects.transport_items import transport_catalogue_config

        super().__init__(ctx)
        transport = ctx.task == "transport"
        self.config: Any = (transport_catalogue_config if transport else catalogue_config)(ctx.scale.catalogue)
        self.inputs = to_dict(self.config)

    def __call__(self) -> dict[str, Any]:
        from vbes.objects.catalogue import build_catalogue
        from vbes.objects.transport_items import build_transport_catalogue
        from vbes.sim.settle import SettleCheck

        if self.ctx.task == "transport":
            cat: Any = build_transport_catalogue(self.config, SettleCheck())
        else:
            cat = build_catalogue(self.config, validator=SettleCheck(), workers=self.ctx.workers or 2)
        return {split: len(cat.configurations[split]) for split in ("train", "test")}


class Library(Stage):
    """The behavior spec, saved in the run folder (push: the model zoo's trained policies)."""

    name = "library"

    def __init__(self, ctx: Context):
        from vbes.behaviors.library import library_spec

        super().__init__(ctx)
        self.spec = library_spec(ctx.scale.library)
        self.path = ctx.out / "library.json"
        self.inputs, self.outputs = dataclasses.asdict(self.spec), [self.path]

    def __call__(self) -> dict[str, Any]:
        self.spec.save(self.path)
        return {"name": self.spec.name, "behaviors": len(self.spec.behaviors)}
