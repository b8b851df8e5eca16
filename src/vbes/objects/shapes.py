"""Mesh building blocks shared by the procedural families (metres, +z up, watertight).

Solids of revolution, boxes (sharp or with rounded edges), cylinders, superellipsoids,
lofts of elliptic sections and manifold booleans: every generator in
:mod:`vbes.objects.families` and :mod:`vbes.objects.household` is written with these, so
that each returns a closed mesh that CoACD can decompose and the settle check can drop.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import trimesh

Params = dict[str, float]
Generator = Callable[[np.random.Generator], tuple[trimesh.Trimesh, Params]]

SECTIONS = 40  # facets around revolved shapes: smooth enough at 128 px, cheap to decompose


def u(rng: np.random.Generator, lo: float, hi: float) -> float:
    """One uniform draw in [lo, hi) as a Python float (what the families' parameters are)."""
    return float(rng.uniform(lo, hi))


def revolve(profile: list[tuple[float, float]], sections: int = SECTIONS) -> trimesh.Trimesh:
    """Solid of revolution about +z from a closed (radius, z) profile that starts and ends on the axis."""
    return trimesh.creation.revolve(np.asarray(profile, dtype=np.float64), sections=sections)


def box(extents: tuple[float, float, float], center: tuple[float, float, float]) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(center))


def hull(points: np.ndarray | list) -> trimesh.Trimesh:
    """Convex hull of points (a closed convex mesh)."""
    return trimesh.Trimesh(np.asarray(points, dtype=np.float64)).convex_hull


def rounded_box(
    extents: tuple[float, float, float], radius: float, center: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> trimesh.Trimesh:
    """Box whose edges and corners are rounded with ``radius`` (a bevel of that size)."""
    r = max(0.0, min(radius, min(extents) / 2 - 1e-4))
    inner = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * (
        np.subtract(extents, 2 * r) / 2
    )
    ball = trimesh.creation.icosphere(subdivisions=1, radius=r).vertices if r > 0 else np.zeros((1, 3))
    return hull((inner[:, None, :] + ball[None, :, :]).reshape(-1, 3) + np.asarray(center))


def cylinder(radius: float, height: float, center: tuple[float, float, float], axis: str = "z") -> trimesh.Trimesh:
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=SECTIONS)
    if axis == "x":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
    elif axis == "y":
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    mesh.apply_translation(center)
    return mesh


def superellipsoid(
    semi_axes: tuple[float, float, float], vertical: float, horizontal: float, samples: int = 24
) -> trimesh.Trimesh:
    """Convex superellipsoid centred at 0: exponents < 1 square it off (0.1 ~ a box,
    1 = an ellipsoid), ``vertical`` along z and ``horizontal`` around it."""
    a, b, c = semi_axes
    eta = np.linspace(-math.pi / 2, math.pi / 2, samples + 1)[1:-1, None]  # rings, poles apart
    om = np.linspace(-math.pi, math.pi, 2 * samples, endpoint=False)[None, :]

    def f(w: np.ndarray, e: float) -> np.ndarray:
        return np.sign(w) * np.abs(w) ** e

    x = a * f(np.cos(eta), vertical) * f(np.cos(om), horizontal)
    y = b * f(np.cos(eta), vertical) * f(np.sin(om), horizontal)
    z = c * f(np.sin(eta), vertical) * np.ones_like(om)
    rings, per = x.shape
    verts = np.concatenate([np.stack([x, y, z], -1).reshape(-1, 3), [[0, 0, -c], [0, 0, c]]])
    idx = np.arange(rings * per).reshape(rings, per)
    nxt = np.roll(idx, -1, axis=1)
    quads = np.stack([idx[:-1], nxt[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 4)
    faces = [quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]
    bottom, top = rings * per, rings * per + 1
    faces.append(np.stack([np.full(per, bottom), nxt[0], idx[0]], -1))
    faces.append(np.stack([np.full(per, top), idx[-1], nxt[-1]], -1))
    mesh = trimesh.Trimesh(verts, np.concatenate(faces), process=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def loft_x(
    length: float, half_width: Callable[[float], float], half_height: Callable[[float], float]
) -> trimesh.Trimesh:
    """Convex hull of elliptic sections along x in [0, length] (half-axes given as functions of x)."""
    t = np.linspace(0, 2 * math.pi, SECTIONS, endpoint=False)
    pts = [
        np.stack([np.full_like(t, x), half_width(x) * np.cos(t), half_height(x) * np.sin(t)], -1)
        for x in np.linspace(0, length, 16)
    ]
    return hull(np.concatenate(pts))


def torus_arc(
    major: float, minor: float, keep: trimesh.Trimesh, rotate_x: float = 0.0, center=(0.0, 0.0, 0.0)
) -> trimesh.Trimesh:
    """The part of a torus (axis +z, optionally tilted about x) inside the solid ``keep``."""
    torus = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=48, minor_sections=12)
    if rotate_x:
        torus.apply_transform(trimesh.transformations.rotation_matrix(rotate_x, [1, 0, 0]))
    torus.apply_translation(center)
    return trimesh.boolean.intersection([torus, keep], engine="manifold")


def side_handle(
    span: float,
    reach: float,
    thickness: float,
    x_origin: float,
    z_center: float,
    inset: float,
    keep_height: float | None = None,
) -> trimesh.Trimesh:
    """A D-shaped handle in the x-z plane: an elliptic ring of half-height ``span`` centred at
    (``x_origin``, 0, ``z_center``), reaching ``reach + inset`` along +x, of which the part with
    x > ``x_origin`` is kept (``inset`` of it lies inside the wall it joins)."""
    ring = trimesh.creation.torus(major_radius=1.0, minor_radius=thickness / span, major_sections=48)
    ring.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    ring.apply_scale([reach + inset, span, span])
    ring.apply_translation([x_origin, 0, z_center])
    height = span * 4 if keep_height is None else keep_height
    keep = box((reach * 2 + 0.02, 0.05, height), (x_origin + reach + 0.01, 0, z_center))
    return trimesh.boolean.intersection([ring, keep], engine="manifold")


def union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.union(meshes, engine="manifold")


def difference(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.boolean.difference(meshes, engine="manifold")


def smooth_profile(points: list[tuple[float, float]], samples: int = 6) -> list[tuple[float, float]]:
    """Round a polyline's interior corners with quadratic Bezier arcs (keeps end points)."""
    out = [points[0]]
    for a, b, c in zip(points, points[1:], points[2:], strict=False):
        p0 = (np.add(a, b)) / 2
        p2 = (np.add(b, c)) / 2
        for t in np.linspace(0, 1, samples):
            p = (1 - t) ** 2 * p0 + 2 * (1 - t) * t * np.asarray(b) + t**2 * p2
            out.append((float(p[0]), float(p[1])))
    out.append(points[-1])
    return out
