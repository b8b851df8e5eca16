"""Containers that hold particles (the transport task's granular and liquid items) and their fill.

A container is an :class:`~vbes.objects.model.ObjectModel` whose collision pieces are
*particle-tight*: a base disc and a ring of overlapping convex wall segments following the wall's
(possibly flared) profile, each at least ``wall`` thick, so 3-5 mm spheres neither pass between
pieces nor tunnel through them. The scene gives a container two colliders: these pieces hold the
particles, and the convex hull of its visual mesh is what the fingers, table and plate touch (a
convex grip surface; the ring's edges snag fingertip pads).

:func:`fill_positions` lays particles on a lattice inside the container, from the base up, and
refuses a fill that would not fit below the rim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from vbes.config import ConfigError, require
from vbes.objects.model import ObjectModel

#: Lattice spacing of a fill, in particle diameters (a small gap: no initial overlaps).
FILL_SPACING = 1.05


@dataclass(frozen=True)
class ContainerShape:
    """An open-topped vessel of revolution (metres): a cup, a tumbler, a bowl, a jar."""

    kind: str = "cup"
    """A name for the family (cup, bowl, jar, ...); only recorded."""
    bottom_radius: float = 0.028
    """Outer radius at the base."""
    top_radius: float = 0.032
    """Outer radius at the rim (> bottom_radius: flared, as bowls and tumblers are)."""
    height: float = 0.09
    wall: float = 0.007
    """Wall and base thickness (>= the particles' radius keeps them in)."""
    segments: int = 20
    """Convex wall pieces around the ring."""

    def validate(self, field: str = "container") -> None:
        require(self.bottom_radius > 0.01, f"{field}.bottom_radius", "a radius > 0.01 m", self.bottom_radius)
        require(self.top_radius >= self.bottom_radius, f"{field}.top_radius", ">= bottom_radius", self.top_radius)
        require(0.02 <= self.height <= 0.3, f"{field}.height", "a height in 0.02..0.3 m", self.height)
        require(0.002 <= self.wall < self.bottom_radius / 2, f"{field}.wall", "a thickness 2 mm..radius/2", self.wall)
        require(self.segments >= 8, f"{field}.segments", "an integer >= 8", self.segments)

    def inner_radius(self, z: float) -> float:
        """Inner radius of the wall at height ``z`` above the base's underside."""
        t = min(max(z / self.height, 0.0), 1.0)
        return self.bottom_radius + t * (self.top_radius - self.bottom_radius) - self.wall


def container_model(
    shape: ContainerShape,
    name: str | None = None,
    mass: float = 0.15,
    rgba: tuple[float, float, float, float] = (0.25, 0.45, 0.75, 1.0),
) -> ObjectModel:
    """The container as an ObjectModel: a revolved shell as its visual mesh, the base and the
    wall ring as its collision pieces."""
    shape.validate()
    r0, r1, h, w = shape.bottom_radius, shape.top_radius, shape.height, shape.wall
    profile = [(0.0, 0.0), (r0, 0.0), (r1, h), (r1 - w, h), (r0 - w, w), (0.0, w)]
    visual = trimesh.creation.revolve(np.asarray(profile), sections=48)
    pieces: list[tuple[np.ndarray, np.ndarray]] = []
    base = trimesh.creation.cylinder(radius=r0, height=w, sections=32)
    base.apply_translation([0.0, 0.0, w / 2])
    pieces.append((np.asarray(base.vertices), np.asarray(base.faces)))
    n = shape.segments
    half = math.pi / n * 1.15  # each piece spans 15% more than its share: neighbours overlap
    for i in range(n):
        centre = 2 * math.pi * i / n
        points = []
        for a in (centre - half, centre + half):
            for z, r in ((0.0, r0), (h, r1)):
                for radius in (r, r - w):
                    points.append((radius * math.cos(a), radius * math.sin(a), z))
        piece = trimesh.Trimesh(np.asarray(points)).convex_hull
        pieces.append((np.asarray(piece.vertices), np.asarray(piece.faces)))
    return ObjectModel(
        name=name or f"{shape.kind}-{r0 * 100:.1f}-{r1 * 100:.1f}-{h * 100:.1f}",
        category=shape.kind,
        vertices=np.asarray(visual.vertices),
        faces=np.asarray(visual.faces),
        collision=tuple(pieces),
        mass=mass,
        rgba=rgba,
    )


@dataclass(frozen=True)
class Contents:
    """What a container holds: granular (rolling friction, like grains or beans) or liquid
    (frictionless small spheres: MuJoCo 4 has no fluid model) particles."""

    kind: Literal["granular", "liquid"] = "granular"
    count: int = 120
    radius: float = 0.004
    """Particle radius (metres)."""
    mass: float = 0.0005
    """Mass of one particle (kg)."""

    def validate(self, field: str = "contents") -> None:
        if self.kind not in ("granular", "liquid"):
            raise ConfigError(f"{field}.kind: expected 'granular' or 'liquid', got {self.kind!r}")
        require(isinstance(self.count, int) and self.count >= 1, f"{field}.count", "an integer >= 1", self.count)
        require(0.001 <= self.radius <= 0.02, f"{field}.radius", "a radius in 0.001..0.02 m", self.radius)
        require(self.mass > 0, f"{field}.mass", "a positive mass", self.mass)


def lattice(shape: ContainerShape, radius: float) -> np.ndarray:
    """Every particle centre of a full container (N x 3, its frame): a square lattice, layer by
    layer from the base up, each particle clear of the wall and below the rim."""
    step = 2 * radius * FILL_SPACING
    z = shape.wall + radius * FILL_SPACING
    points: list[tuple[float, float, float]] = []
    while z + radius <= shape.height:
        inner = shape.inner_radius(z - radius) - radius * FILL_SPACING
        ticks = np.arange(-math.floor(inner / step), math.floor(inner / step) + 1) * step
        points += [(float(x), float(y), z) for x in ticks for y in ticks if x * x + y * y <= inner * inner]
        z += step
    return np.asarray(points).reshape(-1, 3)


def capacity(shape: ContainerShape, radius: float) -> int:
    """How many particles of ``radius`` fit below the rim."""
    return len(lattice(shape, radius))


def fill_positions(shape: ContainerShape, contents: Contents, field: str = "contents") -> np.ndarray:
    """The first ``contents.count`` positions of :func:`lattice` (the bottom layers first); a
    ConfigError naming ``field`` if they do not fit below the rim."""
    contents.validate(field)
    points = lattice(shape, contents.radius)
    if contents.count > len(points):
        raise ConfigError(
            f"{field}.count: {contents.count} particles of radius {contents.radius} m do not fit in the "
            f"{shape.kind} (room for {len(points)} below its rim)"
        )
    return points[: contents.count]


@dataclass(frozen=True)
class TransportItem:
    """One thing to transport: a rigid object, or a container with its contents."""

    name: str
    kind: Literal["rigid", "granular", "liquid"]
    model: ObjectModel
    container: ContainerShape | None = None
    """The container's shape (granular and liquid items), which its fill is laid out in."""
    contents: Contents | None = None

    def validate(self, field: str | None = None) -> None:
        """A one-line ConfigError for an item that cannot be simulated as declared."""
        where = field or f"items[{self.name}]"
        if self.kind not in ("rigid", "granular", "liquid"):
            raise ConfigError(f"{where}.kind: expected rigid, granular or liquid, got {self.kind!r}")
        if self.kind == "rigid":
            if self.contents is not None:
                raise ConfigError(f"{where}.contents: a rigid item holds no particles (make it granular or liquid)")
            return
        if self.container is None or self.contents is None:
            raise ConfigError(f"{where}: a {self.kind} item needs a container and contents, got none")
        if self.contents.kind != self.kind:
            got = self.contents.kind
            raise ConfigError(f"{where}.contents.kind: expected {self.kind!r} (the item's kind), got {got!r}")
        self.container.validate(f"{where}.container")
        fill_positions(self.container, self.contents, f"{where}.contents")

    def key(self) -> str:
        """Identity of the compiled scene this item needs (geometry, physics and fill)."""
        return f"{self.name}/{self.model.content_hash()}/{self.contents!r}"
