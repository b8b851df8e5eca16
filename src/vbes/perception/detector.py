"""3D object boxes: a learned detector on the GRNN features, and the classical box from depth.

The learned head predicts per feature cell an objectness logit, the offset of the object's box
centre from the cell centre (in cells) and the log of the box half-extents (relative to
``size_ref``); trained on ground-truth boxes with balanced BCE + smooth-L1, decoded by peak
picking and non-maximum suppression (the authors' head; the paper calls it a 3D Mask-RCNN).
The classical box removes the table and takes the bounds of the largest cluster of the
remaining depth points: the fallback, and the reference the learned detector is compared with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nnf
from torch import Tensor, nn
from torch.profiler import record_function

from vbes.config import require
from vbes.distributed import global_sum, mean_share
from vbes.perception import kernels
from vbes.perception.geometry import VoxelGrid, unproject_depth
from vbes.perception.grnn import Conv3d
from vbes.perception.heads import balanced_bce


@dataclass
class DetectorConfig:
    hidden: int = 32
    """Channels of the head's hidden 3D convolution."""
    positive_radius: float = 1.0
    """Cells whose centre is within this many cells (per axis) of a box centre are positives."""
    size_ref: float = 0.05
    """Half-extent (metres) that a log-size of 0 stands for."""
    score_threshold: float = 0.3
    """Keep peaks with at least this objectness (the best one is always kept)."""
    nms_iou: float = 0.25
    """Drop a box overlapping a better one by more than this 3D IoU."""
    max_boxes: int = 5

    def validate(self, field: str = "detector") -> None:
        require(self.hidden > 0, f"{field}.hidden", "a positive count", self.hidden)
        require(self.positive_radius > 0, f"{field}.positive_radius", "a positive radius", self.positive_radius)
        require(self.size_ref > 0, f"{field}.size_ref", "a positive size", self.size_ref)
        require(0 <= self.nms_iou <= 1, f"{field}.nms_iou", "an IoU in [0, 1]", self.nms_iou)
        require(self.max_boxes >= 1, f"{field}.max_boxes", "an integer >= 1", self.max_boxes)


@dataclass
class Boxes:
    """Axis-aligned 3D boxes of one scene, best first."""

    center: np.ndarray  # k x 3
    half_extents: np.ndarray  # k x 3
    score: np.ndarray  # k


class DetectorHead(nn.Module):
    """Per-cell objectness (1), centre offset (3) and log half-extents (3)."""

    def __init__(self, feature_dim: int, config: DetectorConfig):
        super().__init__()
        self.config = config
        self.net = nn.Sequential(
            Conv3d(feature_dim, config.hidden, 3, padding=1), nn.LeakyReLU(0.1), Conv3d(config.hidden, 7, 1)
        )

    def forward(self, features: Tensor) -> Tensor:
        with record_function("vbes/heads/detector"):
            return self.net(features)


def _cell_units(grid: VoxelGrid, ref: Tensor) -> tuple[Tensor, Tensor]:
    """Cell centres ``[Z, Y, X, 3]`` and the cell size ``[3]``."""
    size = torch.tensor(grid.voxel_size, dtype=ref.dtype, device=ref.device)
    return grid.centers(ref.device).to(ref.dtype), size


def detector_targets(grid: VoxelGrid, center: Tensor, half: Tensor, radius: float) -> tuple[Tensor, Tensor]:
    """Positive cells ``[B, 1, Z, Y, X]`` and the centre offsets (in cells) ``[B, 3, Z, Y, X]``
    of boxes ``center, half [B, 3]`` (one object per scene)."""
    cells, size = _cell_units(grid, center)
    offset = (center[:, None, None, None, :] - cells) / size  # B x Z x Y x X x 3
    positive = (offset.abs() <= radius).all(-1, keepdim=True)
    return positive.movedim(-1, 1).to(center.dtype), offset.movedim(-1, 1)


def detector_loss(out: Tensor, grid: VoxelGrid, center: Tensor, half: Tensor, config: DetectorConfig) -> Tensor:
    """Balanced BCE on objectness + smooth-L1 on centre offset and log-size at the positives
    (the positives of every process of a data-parallel run: :mod:`vbes.distributed`)."""
    positive, offset = detector_targets(grid, center, half, config.positive_radius)
    objectness = balanced_bce(out[:, :1], positive, 1.0 - positive)
    log_size = torch.log(half.clamp(min=1e-4) / config.size_ref)[:, :, None, None, None].expand_as(offset)
    target = torch.cat([offset, log_size], dim=1)
    reg = nnf.smooth_l1_loss(out[:, 1:], target, reduction="none", beta=0.5).sum(1, keepdim=True)
    return objectness + mean_share((reg * positive).sum(), global_sum(positive.sum()))


def box_iou(c1: Tensor, h1: Tensor, c2: Tensor, h2: Tensor) -> Tensor:
    """Pairwise 3D IoU of axis-aligned boxes ``[N, 3]`` x ``[M, 3]`` (centres, half-extents): ``[N, M]``."""
    lo = torch.maximum((c1 - h1)[:, None], (c2 - h2)[None])
    hi = torch.minimum((c1 + h1)[:, None], (c2 + h2)[None])
    inter = (hi - lo).clamp(min=0).prod(-1)
    vol1, vol2 = (2 * h1).prod(-1), (2 * h2).prod(-1)
    return inter / (vol1[:, None] + vol2[None] - inter).clamp(min=1e-12)


def nms(center: Tensor, half: Tensor, score: Tensor, iou: float) -> Tensor:
    """Indices of the boxes kept by greedy non-maximum suppression, best first."""
    order = torch.argsort(score, descending=True)
    overlaps = box_iou(center[order], half[order], center[order], half[order])
    kept: list[int] = []
    if kernels.current().array_boxes:  # the same greedy pass on one host array, not per element
        host = overlaps.detach().cpu().numpy()
        for i in range(len(order)):
            if not kept or bool((host[i, kept] <= iou).all()):
                kept.append(i)
        return order[torch.tensor(kept, dtype=torch.long)]
    for i in range(len(order)):
        if all(overlaps[i, j] <= iou for j in kept):
            kept.append(i)
    return order[torch.tensor(kept, dtype=torch.long)]


def decode(out: Tensor, grid: VoxelGrid, config: DetectorConfig) -> list[Boxes]:
    """Boxes of every scene of a batch of head outputs ``[B, 7, Z, Y, X]``: local maxima of the
    objectness above the threshold (always at least the best one), then NMS."""
    cells, size = _cell_units(grid, out)
    prob = torch.sigmoid(out[:, 0])
    peak = prob == nnf.max_pool3d(prob[:, None], 3, stride=1, padding=1)[:, 0]
    results = []
    for b in range(out.shape[0]):
        flat = prob[b].flatten()
        keep = (peak[b].flatten() & (flat >= config.score_threshold)).nonzero()[:, 0]
        if len(keep) == 0:
            keep = flat.argmax()[None]
        keep = keep[torch.argsort(flat[keep], descending=True)[: 4 * config.max_boxes]]
        center = cells.reshape(-1, 3)[keep] + out[b, 1:4].flatten(1).T[keep] * size
        half = config.size_ref * torch.exp(out[b, 4:7].flatten(1).T[keep].clamp(max=6.0))
        kept = nms(center, half, flat[keep], config.nms_iou)[: config.max_boxes]
        numpy = (t.detach().cpu().numpy() for t in (center[kept], half[kept], flat[keep][kept]))
        results.append(Boxes(*numpy))
    return results


def box_from_depth(
    depth: Tensor,
    K: Tensor,
    world_T_cam: Tensor,
    region: VoxelGrid,
    table_z: float,
    margin: float = 0.01,
    cell: float = 0.01,
) -> Boxes | None:
    """The classical box: the views' depth points inside ``region`` and ``margin`` above the table
    top at ``table_z``, clustered on a ``cell``-sized grid (26-connected); the bounds of the
    cluster with most points. ``depth [S, H, W]``, ``K [S, 3, 3]``, ``world_T_cam [S, 4, 4]``;
    None when no point is left."""
    points, valid = unproject_depth(depth.cpu(), K.cpu(), world_T_cam.cpu())
    found = _clusters(points.reshape(-1, 3), valid.reshape(-1), region, table_z, margin, cell)
    if found is None:
        return None
    pts, labels = found
    center, half = _bounds(pts[labels == np.bincount(labels)[1:].argmax() + 1], table_z)
    return Boxes(center[None], half[None], np.ones(1))


def _clusters(
    points: Tensor, valid: Tensor, region: VoxelGrid, table_z: float, margin: float, cell: float
) -> tuple[np.ndarray, np.ndarray] | None:
    """The points ``[N, 3]`` (``valid [N]``) inside ``region`` and ``margin`` above the table,
    and the label of each one's cluster on a ``cell``-sized grid (26-connected, labels from 1);
    None when no point is left."""
    from scipy import ndimage

    lo = (region.lo[0], region.lo[1], max(region.lo[2], table_z + margin))
    counts = tuple(max(1, round((h - l0) / cell)) for l0, h in zip(lo, region.hi, strict=True))
    fine = VoxelGrid(lo, region.hi, (counts[2], counts[1], counts[0]))
    index, inside = fine.linear_index(points)
    keep = (inside & valid).numpy()
    if not keep.any():
        return None
    index = index.numpy()[keep]
    occupied = np.zeros(fine.num_voxels, dtype=bool)
    occupied[index] = True
    labels, _ = ndimage.label(occupied.reshape(fine.shape), structure=np.ones((3, 3, 3)))
    return points.numpy()[keep], labels.reshape(-1)[index]


def _bounds(pts: np.ndarray, table_z: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half extents of the box of ``pts`` down to the table (the object rests on it;
    its points below the margin went with the table's)."""
    bmin, bmax = pts.min(0), pts.max(0)
    bmin[2] = table_z
    return (bmin + bmax) / 2, (bmax - bmin) / 2


def refine_with_depth(
    boxes: Boxes,
    depth: Tensor,
    K: Tensor,
    world_T_cam: Tensor,
    region: VoxelGrid,
    table_z: float,
    grow: float = 0.03,
) -> Boxes:
    """The detector's boxes fitted to the depth points: the views' points in ``region`` above
    the table are clustered once as :func:`box_from_depth` does, and each box is replaced by the
    bounds of the cluster with most points inside it grown by ``grow`` metres per side, so the
    learned detector says which object and the points say its whole extent (a box that covers
    one end of a knife gets all of the knife); a box with no point inside stays as it was.
    Scores are kept."""
    points, valid = unproject_depth(depth.cpu(), K.cpu(), world_T_cam.cpu())
    centers, halves = boxes.center.copy(), boxes.half_extents.copy()
    found = _clusters(points.reshape(-1, 3), valid.reshape(-1), region, table_z, 0.01, 0.01)
    if found is None:
        return Boxes(centers, halves, boxes.score.copy())
    pts, labels = found
    array = kernels.current().array_boxes
    if array:  # every box's point test in one array op
        inside = (np.abs(pts[None] - boxes.center[:, None]) <= (boxes.half_extents + grow)[:, None]).all(-1)
    else:
        pairs = zip(boxes.center, boxes.half_extents, strict=True)
        inside = [np.all(np.abs(pts - c) <= h + grow, axis=1) for c, h in pairs]
    fits: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per cluster (array_boxes: fitted once)
    for i, near in enumerate(inside):
        if near.any():
            label = int(np.bincount(labels[near]).argmax())
            if label not in fits or not array:
                fits[label] = _bounds(pts[labels == label], table_z)
            centers[i], halves[i] = fits[label]
    return Boxes(centers, halves, boxes.score.copy())
