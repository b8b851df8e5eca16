"""Self-supervised heads on the GRNN features (paper eq. 3): occupancy and view prediction.

Both need only posed RGB-D views, no interaction labels, so they pre-train the 3D network on
unlabelled multi-view scenes and regularise it when it is trained with the selector.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import Tensor, nn
from torch.profiler import record_function

from vbes.config import require
from vbes.distributed import global_sum, mean_share
from vbes.perception.geometry import VoxelGrid, project_grid
from vbes.perception.grnn import Conv3d


def balanced_bce(logits: Tensor, positive: Tensor, negative: Tensor) -> Tensor:
    """BCE averaged separately over the positive and the negative cells, then summed, so the
    few occupied cells weigh as much as the many free ones; cells in neither are ignored. The
    cells are counted over every process of a data-parallel run (:mod:`vbes.distributed`)."""
    pos = nnf.binary_cross_entropy_with_logits(logits, torch.ones_like(logits), reduction="none")
    neg = nnf.binary_cross_entropy_with_logits(logits, torch.zeros_like(logits), reduction="none")
    pos_term = mean_share((pos * positive).sum(), global_sum(positive.sum()))
    neg_term = mean_share((neg * negative).sum(), global_sum(negative.sum()))
    return pos_term + neg_term


class OccupancyHead(nn.Module):
    """One 3D convolution from the features to an occupancy logit per cell."""

    def __init__(self, feature_dim: int):
        super().__init__()
        self.conv = Conv3d(feature_dim, 1, 3, padding=1)

    def forward(self, features: Tensor) -> Tensor:
        with record_function("vbes/heads/occupancy"):
            return self.conv(features)


def occupancy_iou(logits: Tensor, occupied: Tensor, free: Tensor, region: Tensor | None = None) -> Tensor:
    """Per item IoU of predicted (p > 0.5) and true occupied cells, over the known cells (of
    ``region [Z, Y, X]`` if given: e.g. above the table, whose plane dominates otherwise)."""
    known = torch.clamp(occupied + free, max=1.0)
    if region is not None:
        known = known * region.to(known.dtype)
        occupied = occupied * known
    pred = (logits > 0).to(occupied.dtype) * known
    inter = (pred * occupied).flatten(1).sum(1)
    union = torch.clamp(pred + occupied, max=1.0).flatten(1).sum(1)
    return inter / union.clamp(min=1.0)


@dataclass
class ViewConfig:
    """View prediction: render the features from a held-out camera and decode to RGB."""

    size: tuple[int, int] = (32, 32)
    """Predicted image (height, width); the real image is area-downsampled to it."""
    planes: int = 16
    """Depth planes sampled along each ray (authors: 32)."""
    hidden: int = 32
    """Channels of the 2D decoder."""

    def validate(self, field: str = "view") -> None:
        require(min(self.size) > 0, f"{field}.size", "a positive image size", self.size)
        require(self.planes > 0, f"{field}.planes", "a positive count", self.planes)
        require(self.hidden > 0, f"{field}.hidden", "a positive count", self.hidden)


class ViewPredictionHead(nn.Module):
    """Features sampled along the query rays, depth collapsed into channels, a 2D decoder to RGB."""

    def __init__(self, feature_dim: int, config: ViewConfig):
        super().__init__()
        self.config = config
        hidden = config.hidden
        self.decoder = nn.Sequential(
            nn.Conv2d(feature_dim * config.planes, hidden, 1),
            nn.LeakyReLU(0.1),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.LeakyReLU(0.1),
            nn.Conv2d(hidden, hidden, 3, padding=1),
            nn.LeakyReLU(0.1),
            nn.Conv2d(hidden, 3, 1),
        )

    def forward(
        self, features: Tensor, grid: VoxelGrid, K: Tensor, world_T_cam: Tensor, image_size: tuple[int, int]
    ) -> Tensor:
        """RGB in [0, 1], ``[B, 3, h, w]``, of query cameras ``K [B, 3, 3]``, ``world_T_cam [B, 4, 4]``
        whose native images are ``image_size`` (H, W)."""
        with record_function("vbes/heads/view"):
            cfg = self.config
            rays = project_grid(features, grid, K, world_T_cam, image_size, cfg.size, cfg.planes)
            return torch.sigmoid(self.decoder(rays.flatten(1, 2)))


def view_target(rgb: Tensor, size: tuple[int, int]) -> Tensor:
    """A real image ``[B, 3, H, W]`` in [0, 1] area-downsampled to the predicted size."""
    return nnf.interpolate(rgb, size=size, mode="area")
