"""The GRNN 3D feature network: lifted views -> one world-aligned, L2-normalised feature grid.

Each view is lifted into the memory grid (:func:`vbes.perception.geometry.lift_views`: the
channels ``[occupancy, occupancy * rgb, free]``), run through a 3D encoder-decoder with skip
connections (3 stride-2 3D convolutions, transposed convolutions back up) and
fused over views by a valid-mask weighted mean; or, with ``fusion="input"``, the lifted inputs
are fused first and the network runs once (S times cheaper, for the CPU presets). Everything is
differentiable, so the selector's loss trains the 3D network.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as nnf
from torch import Tensor, nn
from torch.profiler import record_function

from vbes.config import require
from vbes.perception import kernels
from vbes.perception.geometry import VoxelGrid, fuse_views, lift_views

#: Input channels of a lifted view: occupancy, occupancy * rgb, free.
LIFT_CHANNELS = 5


@dataclass
class GridConfig:
    """The world-aligned memory grid, placed relative to the table-top centre."""

    extent: tuple[float, float, float] = (0.64, 0.64, 0.32)
    """Size of the grid box along world x, y, z (metres)."""
    offset: tuple[float, float, float] = (0.0, 0.0, 0.12)
    """Box centre minus the table-top centre (metres)."""
    shape: tuple[int, int, int] = (16, 32, 32)
    """Cells along z, y, x (the tensor layout); each divisible by 8 (3 stride-2 levels)."""

    def validate(self, field: str = "grid") -> None:
        require(all(e > 0 for e in self.extent), f"{field}.extent", "positive sizes", self.extent)
        require(all(s > 0 and s % 8 == 0 for s in self.shape), f"{field}.shape", "multiples of 8", self.shape)

    def voxel_grid(self, table_top_center: tuple[float, float, float]) -> VoxelGrid:
        center = tuple(c + o for c, o in zip(table_top_center, self.offset, strict=True))
        return VoxelGrid.around(center, self.extent, self.shape)


@dataclass
class GRNNConfig:
    """The 3D encoder-decoder."""

    channels: tuple[int, int, int] = (16, 32, 64)
    """Channels after each of the 3 stride-2 3D convolutions."""
    feature_dim: int = 16
    """Channels of the output feature grid (L2-normalised per cell)."""
    up_levels: Literal[2, 3] = 3
    """Transposed convolutions back up: 3 = output at the memory resolution, 2 = at half of it
    (the authors' 64^3 memory with a 32^3 feature grid)."""
    fusion: Literal["features", "input"] = "features"
    """Fuse views after the network (each view encoded; GRNN) or fuse the lifted inputs first."""

    def validate(self, field: str = "grnn") -> None:
        require(all(c > 0 for c in self.channels), f"{field}.channels", "positive channel counts", self.channels)
        require(self.feature_dim > 0, f"{field}.feature_dim", "a positive size", self.feature_dim)
        require(self.up_levels in (2, 3), f"{field}.up_levels", "2 or 3", self.up_levels)

    @property
    def downsample(self) -> int:
        """Memory cells per feature cell along each axis."""
        return 2 ** (3 - self.up_levels)


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` that runs oneDNN's kernel on the CPU at any batch size.

    PyTorch picks its kernel by a heuristic written for 2D inputs (``N * C * D * H > 20480``
    or ``N > 1``), which sends single-scene 3D convolutions (inference, 3 x 3 x 3 heads) to a
    native kernel 5-10x slower; the oneDNN op it would call otherwise is called directly.
    ``Conv3d.direct = False`` (see :func:`standard_convolutions`) restores PyTorch's choice.
    """

    direct = True

    def forward(self, x: Tensor) -> Tensor:
        cpu = x.device.type == "cpu" and x.dtype == torch.float32 and torch.backends.mkldnn.is_available()
        if Conv3d.direct and cpu and self.padding_mode == "zeros" and not isinstance(self.padding, str):
            args = (self.padding, self.stride, self.dilation, self.groups)
            return torch.mkldnn_convolution(x, self.weight, self.bias, *args)
        return super().forward(x)


@contextlib.contextmanager
def standard_convolutions() -> Iterator[None]:
    """Run :class:`Conv3d` through ``torch.nn.functional.conv3d`` (same values; for tools that
    only know PyTorch's public ops, such as ``torch.utils.flop_counter``)."""
    Conv3d.direct = False
    try:
        yield
    finally:
        Conv3d.direct = True


def _down(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(Conv3d(cin, cout, 4, stride=2, padding=1), nn.LeakyReLU(0.1))


def _up(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose3d(cin, cout, 4, stride=2, padding=1), nn.LeakyReLU(0.1))


class Encoder3D(nn.Module):
    """3D U-Net: 3 stride-2 convolutions, ``up_levels`` transposed convolutions with skips."""

    def __init__(self, in_channels: int, config: GRNNConfig):
        super().__init__()
        c1, c2, c3 = config.channels
        self.fusion = config.fusion
        self.up_levels = config.up_levels
        self.down = nn.ModuleList([_down(in_channels, c1), _down(c1, c2), _down(c2, c3)])
        self.up = nn.ModuleList([_up(c3, c2), _up(2 * c2, c1)])
        last = 2 * c1
        if config.up_levels == 3:
            self.up.append(_up(2 * c1, c1))
            last = c1 + in_channels
        self.out = Conv3d(last, config.feature_dim, 1)

    def forward(self, x: Tensor) -> Tensor:
        channels_last = kernels.current().channels_last
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last_3d)
        skips = [x]
        for layer in self.down:
            skips.append(layer(skips[-1]))
        y = skips.pop()
        for layer in self.up:
            y = torch.cat([layer(y), skips.pop()], dim=1)
        y = self.out(y)
        if channels_last and self.fusion == "features":  # the per-view features' fusion
            y = y.contiguous()  # and normalisation run faster on the usual layout (not so one grid)
        return nnf.normalize(y, dim=1)


@dataclass
class SceneFeatures:
    """The fused feature grid of a batch of scenes and what the views observed."""

    features: Tensor
    """``[B, F, Z', Y', X']`` L2-normalised features (0 where no view says anything nearby)."""
    grid: VoxelGrid
    """The feature grid (the memory box at the feature resolution)."""
    observed: Tensor
    """``[B, 1, Z', Y', X']`` summed view weights."""


class GRNN(nn.Module):
    """RGB-D views -> :class:`SceneFeatures` on a fixed world grid."""

    def __init__(self, memory: VoxelGrid, config: GRNNConfig):
        super().__init__()
        self.memory = memory
        self.config = config
        self.feature_grid = memory.coarsen(config.downsample)
        self.encoder = Encoder3D(LIFT_CHANNELS, config)

    def lift(self, rgb: Tensor, depth: Tensor, K: Tensor, world_T_cam: Tensor) -> tuple[Tensor, Tensor]:
        """Lifted input ``[B, S, 5, Z, Y, X]`` and its observed mask ``[B, S, 1, Z, Y, X]``."""
        lifted = lift_views(depth, K, world_T_cam, self.memory, features=rgb)
        return lifted.stacked(), lifted.observed

    def forward(
        self, rgb: Tensor, depth: Tensor, K: Tensor, world_T_cam: Tensor, view_mask: Tensor | None = None
    ) -> SceneFeatures:
        """``rgb [B, S, 3, H, W]`` in [0, 1], ``depth [B, S, H, W]``, ``K [B, S, 3, 3]``,
        ``world_T_cam [B, S, 4, 4]``, optional ``view_mask [B, S]``."""
        with record_function("vbes/encoder3d"):
            x, observed = self.lift(rgb, depth, K, world_T_cam)
            b, s = x.shape[:2]
            factor = self.config.downsample
            if self.config.fusion == "input":
                fused, weight = fuse_views(x, observed, view_mask)
                seen = (weight > 0).to(x.dtype)
                feats = self.encoder(fused)
                if factor > 1:
                    seen = nnf.max_pool3d(seen, factor)
                return SceneFeatures(feats * _near(seen), self.feature_grid, seen)
            feats = self.encoder(x.flatten(0, 1))
            weights = observed.flatten(0, 1)
            if factor > 1:
                weights = nnf.avg_pool3d(weights, factor)
            weights = _near(weights)
            fused, total = fuse_views(feats.unflatten(0, (b, s)), weights.unflatten(0, (b, s)), view_mask)
            return SceneFeatures(nnf.normalize(fused, dim=1), self.feature_grid, total)


def _near(weights: Tensor) -> Tensor:
    """Weights spread to the cells next to observed ones (the encoder's features there are
    informed by the observation too)."""
    return nnf.max_pool3d(weights, 3, stride=1, padding=1)
