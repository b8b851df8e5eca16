"""The object type every part of vbes exchanges: a visual mesh plus convex collision pieces.

Meshes are in the object's own frame, in metres, resting on z = 0 (the lowest vertex) and
centred in x-y; the simulator places that frame on the table. All objects get the same
mass and friction unless configured, as in the paper.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass, field

import numpy as np
import trimesh


@dataclass(frozen=True)
class ObjectModel:
    """One object instance: what it looks like and how it collides."""

    name: str
    category: str
    vertices: np.ndarray  # V x 3 float64, visual mesh
    faces: np.ndarray  # F x 3 int
    collision: tuple[tuple[np.ndarray, np.ndarray], ...]  # convex pieces (vertices, faces)
    mass: float = 0.2
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    rgba: tuple[float, float, float, float] = (0.8, 0.3, 0.2, 1.0)
    hull_vertices: np.ndarray = field(default=None, repr=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        verts = np.asarray(self.vertices, dtype=np.float64)
        if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) < 4:
            raise ValueError(f"object {self.name!r}: vertices must be N x 3 with N >= 4")
        if not np.all(np.isfinite(verts)):
            raise ValueError(f"object {self.name!r}: vertices contain NaN or inf")
        if not self.collision:
            raise ValueError(f"object {self.name!r}: needs at least one collision piece")
        object.__setattr__(self, "vertices", verts)
        object.__setattr__(self, "faces", np.asarray(self.faces, dtype=np.int64))
        if self.hull_vertices is None:
            hull = trimesh.Trimesh(verts, self.faces, process=False).convex_hull
            object.__setattr__(self, "hull_vertices", np.asarray(hull.vertices))

    @property
    def extents(self) -> np.ndarray:
        """Size of the axis-aligned box of the mesh in its own frame (metres)."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)

    def scaled(self, scale: float) -> ObjectModel:
        """The same object scaled uniformly about its frame origin (mass unchanged)."""
        return dataclasses.replace(
            self,
            name=f"{self.name}@{scale:.3f}",
            vertices=self.vertices * scale,
            collision=tuple((v * scale, f) for v, f in self.collision),
            hull_vertices=self.hull_vertices * scale,
        )

    def mirrored(self) -> ObjectModel:
        """The mirror image through the object frame's x-z plane (``y -> -y``, faces turned so
        normals still point out): another, equally valid object of the same category."""
        flip = np.array([1.0, -1.0, 1.0])
        return dataclasses.replace(
            self,
            name=f"{self.name}~mirror",
            vertices=self.vertices * flip,
            faces=self.faces[:, ::-1].copy(),
            collision=tuple((v * flip, np.asarray(f)[:, ::-1].copy()) for v, f in self.collision),
            hull_vertices=self.hull_vertices * flip,
        )

    def mass_properties(self) -> tuple[np.ndarray, np.ndarray]:
        """Centre of mass (3) and inertia tensor (3 x 3) about it, at this object's mass.

        Computed from the union of the convex collision pieces at uniform density, so
        hollow objects (bowls, mugs) get the inertia of their walls.
        """
        pieces = [trimesh.Trimesh(v, f, process=False) for v, f in self.collision]
        volumes = np.array([abs(p.volume) for p in pieces])
        total = float(volumes.sum())
        if total <= 0:
            raise ValueError(f"object {self.name!r}: collision pieces have zero volume")
        com = sum(p.center_mass * w for p, w in zip(pieces, volumes, strict=True)) / total
        inertia = np.zeros((3, 3))
        for p, w in zip(pieces, volumes, strict=True):
            p.density = self.mass * w / total / max(abs(p.volume), 1e-12)
            offset = p.center_mass - com
            m = p.mass
            inertia += p.moment_inertia + m * (np.dot(offset, offset) * np.eye(3) - np.outer(offset, offset))
        return np.asarray(com), inertia

    def content_hash(self) -> str:
        """Stable hash of geometry and physical parameters (for caches and compiled models)."""
        h = hashlib.sha256()
        for arr in (self.vertices, self.faces, *[a for piece in self.collision for a in piece]):
            h.update(np.ascontiguousarray(arr).tobytes())
        h.update(repr((self.mass, self.friction)).encode())
        return h.hexdigest()[:16]


def primitive_object(kind: str, size: tuple[float, ...], name: str | None = None, **kwargs: object) -> ObjectModel:
    """A convex primitive as an ObjectModel: ``box`` (x, y, z extents), ``cylinder``
    (radius, height) or ``sphere`` (radius). Used as the built-in default objects and in
    tests; the object zoo provides the real categories.
    """
    if kind == "box":
        mesh = trimesh.creation.box(extents=size)
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=size[0], height=size[1], sections=32)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    else:
        raise ValueError(f"primitive kind: expected box, cylinder or sphere, got {kind!r}")
    verts = np.asarray(mesh.vertices)
    verts = verts - [0.0, 0.0, verts[:, 2].min()]
    faces = np.asarray(mesh.faces)
    return ObjectModel(
        name=name or f"{kind}-{'x'.join(f'{s:.3f}' for s in size)}",
        category=kind,
        vertices=verts,
        faces=faces,
        collision=((verts, faces),),
        **kwargs,  # type: ignore[arg-type]
    )


def default_objects() -> list[ObjectModel]:
    """The embedded default set: a block, a can-like cylinder and a ball (no files needed)."""
    return [
        primitive_object("box", (0.05, 0.05, 0.05), name="block", rgba=(0.2, 0.4, 0.8, 1.0)),
        primitive_object("cylinder", (0.03, 0.10), name="can", rgba=(0.8, 0.3, 0.2, 1.0)),
        primitive_object("sphere", (0.03,), name="ball", rgba=(0.3, 0.7, 0.3, 1.0)),
    ]
