"""The 2D-feature ablation of Table 1 ("V-BEs w/ 2D features"): instead of lifting the views
into a 3D grid, each view is cropped around the projected object centre and a 2D CNN turns
the crop into a feature vector; the views' vectors are pooled, and the behavior keys score
that vector. Same inputs, same keys and labels as the 3D selector: only the features differ.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor, nn

from vbes.config import require
from vbes.perception.geometry import image_crops


@dataclass
class Crops2DConfig:
    """Shapes of the 2D encoder (a checkpoint is only valid with its own)."""

    image: int = 32
    """Crop side in pixels."""
    channels: tuple[int, ...] = (16, 32, 64)
    """Widths of the stride-2 conv stages."""
    feature_dim: int = 128
    """Length of a view's feature vector (and of each behavior key)."""
    pool: Literal["mean", "max"] = "mean"
    """How the views' vectors become one (any number of views, in any order)."""

    def validate(self, field_name: str = "crops2d") -> None:
        f = field_name
        require(self.image >= 2 ** len(self.channels), f"{f}.image", "a side >= 2^stages", self.image)
        require(bool(self.channels) and min(self.channels) > 0, f"{f}.channels", "positive widths", self.channels)
        require(self.feature_dim > 0, f"{f}.feature_dim", "a positive length", self.feature_dim)
        require(self.pool in ("mean", "max"), f"{f}.pool", "mean or max", self.pool)


class CropEncoder2D(nn.Module):
    """Views ``B x S`` + object centres -> one feature vector per object ``[B, D]``.

    Each crop has 5 channels: RGB, the depth relative to the centre's depth in units of the
    crop size (so the object's shape, not its distance, is seen), and a valid-depth mask."""

    def __init__(self, config: Crops2DConfig, crop_size: float):
        super().__init__()
        self.config, self.crop_size = config, float(crop_size)
        layers: list[nn.Module] = []
        width = 5
        for c in config.channels:
            layers += [nn.Conv2d(width, c, 3, stride=2, padding=1), nn.GroupNorm(1, c), nn.ReLU(inplace=True)]
            width = c
        self.cnn = nn.Sequential(*layers)
        side = config.image // 2 ** len(config.channels)
        self.head = nn.Linear(width * side * side, config.feature_dim)

    def crops(self, rgb: Tensor, depth: Tensor, K: Tensor, world_T_cam: Tensor, centers: Tensor) -> Tensor:
        """The CNN's input ``[B, S, 5, image, image]``."""
        images = torch.cat([rgb, depth[:, :, None]], dim=2)
        crops, z = image_crops(images, K, world_T_cam, centers, self.crop_size, self.config.image)
        d = crops[:, :, 3:4]
        valid = (d > 0).to(d.dtype)
        relative = (d - z[:, :, None, None, None]) / self.crop_size * valid
        return torch.cat([crops[:, :, :3], relative, valid], dim=2)

    def forward(self, rgb: Tensor, depth: Tensor, K: Tensor, world_T_cam: Tensor, centers: Tensor) -> Tensor:
        x = self.crops(rgb, depth, K, world_T_cam, centers)
        b, s = x.shape[:2]
        f = self.head(self.cnn(x.flatten(0, 1)).flatten(1)).reshape(b, s, -1)
        f = f.mean(1) if self.config.pool == "mean" else f.amax(1)
        return nn.functional.normalize(f, dim=1)  # unit length: with scale 1, logits as the 3D crop's
