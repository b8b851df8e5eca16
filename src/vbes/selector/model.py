"""The selector network: GRNN features, the object crop, one key per behavior (paper eq. 1),
and the self-supervised and detector heads that share the features."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import Tensor, nn
from torch.profiler import record_function

from vbes.config import ConfigError
from vbes.distributed import global_sum, mean_share
from vbes.perception.detector import DetectorHead, detector_loss
from vbes.perception.encoder2d import CropEncoder2D
from vbes.perception.geometry import crop, occupancy_target
from vbes.perception.grnn import GRNN, SceneFeatures
from vbes.perception.heads import OccupancyHead, ViewPredictionHead, balanced_bce, view_target
from vbes.selector.batches import SceneBatch, ViewBatch
from vbes.selector.config import LossConfig, Mode, ModelConfig


class BehaviorKeys(nn.Module):
    """``G_i = sigmoid(<F, kappa_i> / scale)``: one learnable key of the crop's shape per behavior."""

    def __init__(self, names: list[str], shape: tuple[int, ...], scale: float, init_std: float = 0.1):
        super().__init__()
        _check_names(names, [])
        self.names = list(names)
        self.shape = tuple(shape)
        self.scale = float(scale)
        self.init_std = init_std
        self.keys = nn.Parameter(torch.randn(len(names), *shape) * init_std)

    def forward(self, features: Tensor) -> Tensor:
        """Logits ``[B, K]`` of object features ``[B, *shape]``."""
        with record_function("vbes/heads/keys"):
            return features.flatten(1) @ self.keys.flatten(1).T / self.scale

    def add(self, names: list[str], generator: torch.Generator | None = None) -> None:
        """Append keys for new behaviors, keeping every existing key as it is (an optimizer
        holding the old parameter must be rebuilt)."""
        _check_names(names, self.names)
        new = torch.randn(len(names), *self.shape, generator=generator) * self.init_std
        self.keys = nn.Parameter(torch.cat([self.keys.data, new.to(self.keys.device)]))
        self.names += list(names)

    def reorder(self, names: list[str]) -> None:
        """Put the keys in the order of ``names`` (the same set of behaviors)."""
        if sorted(names) != sorted(self.names):
            raise ConfigError(f"behaviors: expected a reordering of {self.names}, got {names}")
        index = torch.tensor([self.names.index(n) for n in names])
        self.keys = nn.Parameter(self.keys.data[index].clone())
        self.names = list(names)


def _check_names(names: list[str], existing: list[str]) -> None:
    seen = set(existing)
    for n in names:
        if n in seen:
            raise ConfigError(f"behaviors: {n!r} appears twice")
        seen.add(n)


@dataclass
class Outputs:
    """What one forward pass of a batch produced (fields not computed are None)."""

    scene: SceneFeatures | ViewBatch
    """The 3D features, or (2D features) the views themselves: crops are cut per object."""
    logits: Tensor | None = None
    logits_other: Tensor | None = None
    """Logits of the same objects from the batch's second input set (view consistency)."""
    occupancy: Tensor | None = None
    occupied: Tensor | None = None
    free: Tensor | None = None
    view: Tensor | None = None
    view_target: Tensor | None = None
    detector: Tensor | None = None


class SelectorNet(nn.Module):
    """Views -> 3D features -> behavior logits, occupancy, a predicted view and box maps."""

    def __init__(self, config: ModelConfig, behaviors: list[str]):
        super().__init__()
        self.config = config
        self.behavior_prior: list[float] | None = None
        """Success rate of each behavior on the training data (set by training, kept in the
        checkpoint beside the weights): the preference among near-equal choices."""
        self.memory = config.grid.voxel_grid(config.table_top_center)
        """The scene box (also where the classical box from depth is searched)."""
        if config.features == "crops2d":
            self.encoder2d = CropEncoder2D(config.crops2d, config.crop_size)
            self.keys = BehaviorKeys(behaviors, (config.crops2d.feature_dim,), config.logit_scale or 1.0)
            return
        self.grnn = GRNN(self.memory, config.grnn)
        fd = config.grnn.feature_dim
        self.occupancy = OccupancyHead(fd)
        self.view = ViewPredictionHead(fd, config.view)
        self.detector = DetectorHead(fd, config.detector)
        n = config.crop_cells
        scale = config.logit_scale or math.sqrt(n**3)
        self.keys = BehaviorKeys(behaviors, (fd, n, n, n), scale)

    @property
    def has_3d(self) -> bool:
        """Whether the network lifts views into a 3D grid (with its occupancy, view and
        detector heads); False for the 2D-feature ablation."""
        return self.config.features == "grid3d"

    @property
    def behaviors(self) -> list[str]:
        return self.keys.names

    @property
    def crop_box(self) -> tuple[tuple[float, float, float], tuple[int, int, int]]:
        n, size = self.config.crop_cells, self.config.crop_size
        return (size, size, size), (n, n, n)

    def encode(self, views: ViewBatch) -> SceneFeatures | ViewBatch:
        """The 3D feature grid of the views (2D features: the views, cropped per object later)."""
        if not self.has_3d:
            return views
        return self.grnn(views.rgb, views.depth, views.K, views.world_T_cam)

    def object_features(self, scene: SceneFeatures | ViewBatch, centers: Tensor) -> Tensor:
        """``F(I_v, o)``: the feature grid cropped around box centres ``[B, 3]`` (2D: the pooled
        CNN features of each view's crop around the projected centre)."""
        if isinstance(scene, ViewBatch):
            return self.encoder2d(scene.rgb, scene.depth, scene.K, scene.world_T_cam, centers)
        size, cells = self.crop_box
        return crop(scene.features, scene.grid, centers, size, cells)

    def score(self, scene: SceneFeatures | ViewBatch, centers: Tensor) -> Tensor:
        """Behavior logits ``[B, K]`` of the objects at ``centers``."""
        return self.keys(self.object_features(scene, centers))

    def predict_view(self, scene: SceneFeatures, query: ViewBatch) -> Tensor:
        return self.view(scene.features, scene.grid, query.K[:, 0], query.world_T_cam[:, 0], query.image_size)

    def _scores_of(self, views: ViewBatch, centers: Tensor, mode: Mode) -> tuple[SceneFeatures | ViewBatch, Tensor]:
        """The features of ``views`` (frozen in keys mode) and the logits at ``centers``."""
        with torch.set_grad_enabled(torch.is_grad_enabled() and mode != "keys"):
            scene = self.encode(views)
        return scene, self.score(scene, centers)

    def forward_batch(self, batch: SceneBatch, mode: Mode = "joint", crop_center: Tensor | None = None) -> Outputs:
        """Everything the losses of ``mode`` (and the validation figures) need; the logits of
        the second input set too where the batch has one. ``crop_center [B, 3]``: where the
        objects are cropped for the logits (default: the true box centres)."""
        at = batch.box_center if crop_center is None else crop_center
        other = None
        if batch.others is not None and mode != "pretrain":
            other = self._scores_of(batch.others, at, mode)[1]
        if not self.has_3d or mode == "keys":
            scene, logits = self._scores_of(batch.inputs, at, mode)
            return Outputs(scene, logits=logits, logits_other=other)
        scene = self.encode(batch.inputs)
        t = batch.targets
        occupied, free = occupancy_target(t.depth, t.K, t.world_T_cam, scene.grid)
        out = Outputs(scene, occupancy=self.occupancy(scene.features), occupied=occupied, free=free)
        if batch.query is not None:
            out.view = self.predict_view(scene, batch.query)
            out.view_target = view_target(batch.query.rgb[:, 0], self.config.view.size)
        if mode == "joint":
            out.logits, out.logits_other = self.score(scene, at), other
            out.detector = self.detector(scene.features)
        return out

    def trainable(self, mode: Mode) -> list[nn.Parameter]:
        """Parameters trained in ``mode`` (keys mode: the keys alone)."""
        return [self.keys.keys] if mode == "keys" else list(self.parameters())


def afford_loss(logits: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Eq. 2: BCE of the success labels, averaged over the behaviors actually tried (in every
    process of a data-parallel run: :func:`vbes.distributed.mean_share`)."""
    bce = nnf.binary_cross_entropy_with_logits(logits, labels, reduction="none")
    return mean_share((bce * mask).sum(), global_sum(mask.sum()))


def choice_loss(logits: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """``-log sum_{tried, succeeded} softmax(logits)`` over the tried behaviors (successes
    weighted by their success rate), averaged over the scenes where any tried one succeeded
    (of every process of a data-parallel run)."""
    tried = mask > 0.5
    masked = logits.masked_fill(~tried, float("-inf"))
    wins = (labels * mask).clamp(0.0, 1.0)
    scenes = wins.sum(1) > 0
    count = global_sum(scenes.sum().to(logits.dtype))
    if not bool(count > 0):
        return logits.sum() * 0.0
    log_p = torch.log_softmax(masked[scenes], dim=1)
    w = wins[scenes]
    picked = torch.logsumexp(log_p.masked_fill(w <= 0, float("-inf")) + torch.log(w.clamp(min=1e-12)), dim=1)
    return -mean_share(picked.sum(), count)


def _over_view_sets(loss: Callable[[Tensor, Tensor, Tensor], Tensor], out: Outputs, batch: SceneBatch) -> Tensor:
    """A label loss of the logits, averaged with that of the second view set's where there is one."""
    assert out.logits is not None and batch.labels is not None and batch.label_mask is not None
    value = loss(out.logits, batch.labels, batch.label_mask)
    if out.logits_other is not None:
        value = 0.5 * (value + loss(out.logits_other, batch.labels, batch.label_mask))
    return value


def losses(net: SelectorNet, out: Outputs, batch: SceneBatch, weights: LossConfig) -> dict[str, Tensor]:
    """The loss terms present in ``out`` and their weighted sum ``total`` (eq. 4); the afford
    term only where the batch has labels."""
    with record_function("vbes/losses"):
        terms: dict[str, Tensor] = {}
        total = batch.box_center.new_zeros(())
        if out.occupancy is not None:
            terms["occupancy"] = balanced_bce(out.occupancy, out.occupied, out.free)
            total = total + weights.occupancy * terms["occupancy"]
        if out.view is not None:
            terms["view"] = nnf.mse_loss(out.view, out.view_target)
            total = total + weights.view * terms["view"]
        if out.logits is not None and batch.labels is not None and batch.label_mask is not None:
            terms["afford"] = _over_view_sets(afford_loss, out, batch)
            total = total + weights.lambda_afford * terms["afford"]
            if weights.choice > 0:
                terms["choice"] = _over_view_sets(choice_loss, out, batch)
                total = total + weights.choice * terms["choice"]
        if out.logits is not None and out.logits_other is not None:
            terms["consistency"] = nnf.mse_loss(out.logits, out.logits_other)
            total = total + weights.consistency * terms["consistency"]
        if out.detector is not None and isinstance(out.scene, SceneFeatures):
            grid = out.scene.grid
            terms["detector"] = detector_loss(
                out.detector, grid, batch.box_center, batch.box_half_extents, net.config.detector
            )
            total = total + weights.detector * terms["detector"]
        terms["total"] = total
        return terms
