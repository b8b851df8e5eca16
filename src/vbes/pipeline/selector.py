"""The selector stage: GRNN features, detector and behavior keys, trained on the scene store.

It validates on a held-out share of the *training* objects, so the test objects stay unseen
until the evaluation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from vbes.config import to_dict
from vbes.pipeline.collection import Collection
from vbes.pipeline.stage import Context, Stage

if TYPE_CHECKING:
    from vbes.selector.items import DataSplits


class Selector(Stage):
    """The scale's selector, trained (resumably) into ``selector/``."""

    name = "selector"

    def __init__(self, ctx: Context):
        super().__init__(ctx)
        self.config = ctx.scale.selector
        self.folder = ctx.out / "selector"
        self.checkpoint = self.folder / "best.pt"
        self.inputs = {"train": to_dict(self.config), "data": ctx.digest(Collection)}
        self.outputs = [self.checkpoint]

    def data(self) -> DataSplits:
        """The scene store split as this selector trains on it (the ablations train on it too)."""
        from vbes.selector.batches import open_data

        config = self.config
        return open_data(str(self.ctx.get(Collection).store), config.views_per_scene, config.val_fraction, config.seed)

    def __call__(self) -> dict[str, Any]:
        from vbes.selector.train import train_selector

        summary = train_selector(self.config, self.data(), self.folder, progress=self.ctx.progress)
        best = (summary.get("best") or {}).get("metrics", {})
        return {k: best.get(k) for k in ("selection", "oracle", "best_single", "auc", "view_invariance")}
