"""Independent geometric references shared by the tests."""

import numpy as np
import trimesh

from vbes.objects.model import ObjectModel


def inside_pieces(obj: ObjectModel, points: np.ndarray) -> np.ndarray:
    """Points inside any convex collision piece (independent of MuJoCo: hull half-spaces)."""
    inside = np.zeros(len(points), dtype=bool)
    for v, f in obj.collision:
        hull = trimesh.Trimesh(v, f).convex_hull
        normals, offsets = hull.face_normals, np.einsum("ij,ij->i", hull.face_normals, hull.triangles[:, 0])
        inside |= np.all(points @ normals.T - offsets <= 1e-6, axis=1)
    return inside
