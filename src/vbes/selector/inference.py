"""Using a trained selector: posed RGB-D views (+ optional object box) -> the object's box and
every behavior ranked by predicted success probability.

    selector = Selector.load("runs/selector/best.pt", library="grasp-30")
    pred = selector.predict(env.unwrapped.render_views())
    pred.best, pred.ranking[:3], pred.box_center, pred.latency_ms

``pred.best`` is the chosen behavior: the most probable one, or (``choice_margin`` > 0) of those
within the margin of it, the one most successful on the training data.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from torch.profiler import record_function

from vbes import geometry
from vbes.config import ConfigError
from vbes.data.frames import Frames
from vbes.perception.detector import Boxes, box_from_depth, decode, refine_with_depth
from vbes.selector.batches import check_views, view_batch
from vbes.selector.checkpoint import load_net
from vbes.selector.config import TrainConfig
from vbes.selector.items import views_from_list
from vbes.selector.metrics import choose
from vbes.selector.model import SelectorNet
from vbes.sim.cameras import CameraRigConfig

BoxSource = Literal["detector", "detector+depth", "depth"]
#: The image size (width, height) the selectors are trained at: every env's default camera.
IMAGE_SIZE = (CameraRigConfig.width, CameraRigConfig.height)


@dataclass
class Prediction:
    ranking: list[tuple[str, float]]
    """Every behavior with its success probability, most likely first."""
    box_center: np.ndarray
    box_half_extents: np.ndarray
    box_source: str
    """given, detector or depth (the classical box)."""
    detections: Boxes | None
    """All boxes of the learned detector (when it ran), best first."""
    latency_ms: float
    choice: str
    """The behavior to run (:func:`vbes.selector.metrics.choose` on the probabilities)."""
    world_T_box: np.ndarray | None = None
    """From frames (:meth:`Selector.predict_frames`): the box's frame in the frames' world
    (origin ``box_center``, axes the table's; ``box_half_extents`` along them); None when the
    views were already in the selector's frame."""

    @property
    def best(self) -> str:
        return self.choice


def _library_names(library: Any) -> tuple[list[str] | None, str | None]:
    if library is None:
        return None, None
    if isinstance(library, str):
        from vbes.behaviors.library import library_spec

        library = library_spec(library)
    if hasattr(library, "behaviors"):
        return [b.name for b in library.behaviors], library.name
    return list(library), "given behaviors"


class Selector:
    """A loaded selector network with its config."""

    def __init__(self, net: SelectorNet, config: TrainConfig, library: str):
        self.net, self.config, self.library = net.eval(), config, library

    @classmethod
    def load(
        cls, path: Path | str, library: Any = None, device: str = "cpu", choice_margin: float | None = None
    ) -> Selector:
        """Load a checkpoint onto ``device``; with ``library`` (a name, a LibrarySpec or behavior
        names), refuse a checkpoint trained for another library. ``choice_margin`` overrides the
        checkpoint's (0: the argmax)."""
        names, name = _library_names(library)
        net, config, payload = load_net(Path(path), names, name, choice_margin=choice_margin)
        return cls(net.to(replace(config, device=device).torch_device()), config, payload["library"]["name"])

    @property
    def behaviors(self) -> list[str]:
        return self.net.behaviors

    @torch.no_grad()
    def predict(
        self,
        views: Sequence[Any] | Mapping[str, np.ndarray],
        box: tuple[np.ndarray, np.ndarray] | None = None,
        box_source: BoxSource = "detector+depth",
    ) -> Prediction:
        """Rank the behaviors for the object in ``views`` (a list of :class:`vbes.sim.View`, or a
        mapping with the item arrays rgb, depth, intrinsics, world_T_cam). Without ``box``
        (centre, half-extents) the object is found by the learned detector, its boxes then
        fitted to the depth cluster each lands on (``"detector+depth"``, the default: grasp test
        IoU 0.72 -> 0.97, push 0.38 -> 0.84, and the selection success of the true box,
        BENCHMARKS.md); ``"detector"``: its boxes
        as they are; ``"depth"``: the classical box from depth (the detector if that finds none).
        A 2D-feature network has no detector: it always takes the box from depth."""
        start = time.perf_counter()
        with record_function("vbes/data"):
            arrays = views_from_list(views) if not isinstance(views, Mapping) else views
            rgb, depth, K, pose = (np.asarray(arrays[k]) for k in ("rgb", "depth", "intrinsics", "world_T_cam"))
            check_views(rgb, depth, K, pose)
            device = next(self.net.parameters()).device
            batch = view_batch(*(torch.from_numpy(np.ascontiguousarray(a))[None] for a in (rgb, depth, K, pose)))
            batch = batch.to(device)
        scene = self.net.encode(batch)
        detections = None
        if box is not None:
            center, half = (np.asarray(b, dtype=np.float32).reshape(3) for b in box)
            if not (np.all(np.isfinite(center)) and np.all(np.isfinite(half))):
                raise ConfigError(f"box: expected a finite centre and half-extents, got {center}, {half}")
            source = "given"
        else:
            found = None
            if box_source == "depth" or not self.net.has_3d:  # the 2D ablation has no detector
                memory = self.net.memory
                found = box_from_depth(batch.depth[0], batch.K[0], batch.world_T_cam[0], memory, self._table_z)
                source = "depth"
            if found is None and self.net.has_3d:
                out = self.net.detector(scene.features)
                with record_function("vbes/boxes"):
                    detections = decode(out, scene.grid, self.net.config.detector)[0]
                    source = "detector"
                    if box_source == "detector+depth":
                        v = (batch.depth[0], batch.K[0], batch.world_T_cam[0])
                        memory, table_z = self.net.memory, self._table_z
                        detections, source = refine_with_depth(detections, *v, memory, table_z), box_source
                found = detections
            if found is None:  # nothing above the table: score the table centre
                center, half, source = np.asarray(self.net.config.table_top_center), np.zeros(3), "table"
            else:
                center, half = found.center[0], found.half_extents[0]
        at = torch.as_tensor(np.asarray(center), dtype=torch.float32, device=device)[None]
        probs = torch.sigmoid(self.net.score(scene, at))[0].cpu()
        order = torch.argsort(probs, descending=True).tolist()
        ranking = [(self.behaviors[i], float(probs[i])) for i in order]
        chosen = int(choose(probs.numpy()[None], self.net.behavior_prior, self.config.choice_margin)[0])
        latency = 1000.0 * (time.perf_counter() - start)
        box = (np.asarray(center), np.asarray(half))
        return Prediction(ranking, *box, source, detections, latency, self.behaviors[chosen])

    def predict_frames(self, frames: Frames, box_source: BoxSource = "detector+depth") -> Prediction:
        """:meth:`predict` for frames from files (:func:`vbes.data.frames.read_frames`, read at
        :data:`IMAGE_SIZE`): the views are moved into the table frame the selector was trained
        in, and the box comes back in the frames' world (``box_center``, ``world_T_box``)."""
        item, world_T_sel = frames.in_table_frame(np.asarray(self.net.config.table_top_center))
        pred = self.predict(item, box_source=box_source)
        center = geometry.transform_points(world_T_sel, np.asarray(pred.box_center, dtype=np.float64)[None])[0]
        return replace(pred, box_center=center, world_T_box=geometry.make_transform(world_T_sel[:3, :3], center))

    @property
    def _table_z(self) -> float:
        return float(self.net.config.table_top_center[2])
