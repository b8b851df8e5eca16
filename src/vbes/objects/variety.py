"""In-family variety: seeded, shape-preserving deformations applied on top of a family's
parameters, so that a selector cannot key on the exact outlines a generator can draw.

Three deformations, each off at 0: a non-uniform scale of the three axes, a taper (the x-y
section grows or shrinks with height) and a smooth warp (a sum of a few long sine waves).
The warp's slope is kept below 1 in total, so it is a diffeomorphism: a closed mesh stays
closed and thin walls stay walls (their thickness changes by at most that factor). Meshes
are first subdivided, so flat faces bend too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from vbes.config import require


@dataclass(frozen=True)
class VarietyConfig:
    """How far each instance is deformed away from its family's shapes (all 0: not at all)."""

    scale: float = 0.0
    """Largest log-scale per axis: each of x, y, z is scaled by exp(U(-scale, scale))."""
    taper: float = 0.0
    """Largest relative change of the x-y section from the bottom to the top, U(-taper, taper)."""
    warp: float = 0.0
    """Amplitude of the smooth warp as a fraction of the object's size (its slope stays < 1)."""
    edge: float = 0.01
    """Faces are subdivided to this edge length (metres) before the taper and warp."""

    @property
    def active(self) -> bool:
        return bool(self.scale or self.taper or self.warp)

    def validate(self, field: str = "variety") -> None:
        require(0 <= self.scale <= 0.7, f"{field}.scale", "a log-scale in [0, 0.7]", self.scale)
        require(0 <= self.taper <= 0.6, f"{field}.taper", "a fraction in [0, 0.6]", self.taper)
        require(0 <= self.warp <= 0.05, f"{field}.warp", "a fraction of the size in [0, 0.05]", self.warp)
        require(self.edge > 0, f"{field}.edge", "an edge length > 0 m", self.edge)


#: Sine modes of the warp; their wavelengths are 1-2 object sizes.
WARP_MODES = 3


def vary(mesh: trimesh.Trimesh, rng: np.random.Generator, config: VarietyConfig) -> trimesh.Trimesh:
    """A deformed copy of ``mesh`` (the input is unchanged); identity when nothing is active."""
    if not config.active:
        return mesh
    verts, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=config.edge, max_iter=8)
    v = np.asarray(verts, dtype=np.float64)
    v = v * np.exp(rng.uniform(-config.scale, config.scale, 3))
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = float((hi - lo).max())
    height = max(float(hi[2] - lo[2]), 1e-9)
    taper = rng.uniform(-config.taper, config.taper)
    centre = (lo + hi) / 2
    xy_scale = 1.0 + taper * ((v[:, 2] - lo[2]) / height - 0.5)
    v[:, :2] = centre[:2] + (v[:, :2] - centre[:2]) * xy_scale[:, None]
    if config.warp:
        # each mode: displacement d * A * sin(k . x + phase) with |A| |k| <= 0.9 / WARP_MODES
        for _ in range(WARP_MODES):
            wavelength = size * rng.uniform(1.0, 2.0)
            k = rng.normal(size=3)
            k *= 2 * math.pi / wavelength / np.linalg.norm(k)
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            amp = min(config.warp * size * rng.uniform(0.5, 1.0), 0.9 / WARP_MODES / np.linalg.norm(k))
            v = v + amp * np.sin(v @ k + rng.uniform(0, 2 * math.pi))[:, None] * d
    return trimesh.Trimesh(v, faces, process=False)
