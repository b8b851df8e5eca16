"""Turning a mesh into an :class:`ObjectModel`: checks, pose and size normalisation, decomposition.

Shared by the procedural families and the importer so both get the same guarantees: finite
vertices, a closed surface with volume, a sane size, the object frame of
:mod:`vbes.objects.model` (resting on z = 0, centred in x-y) and convex collision pieces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from vbes.objects.collision import DecompositionConfig, decompose, solidity
from vbes.objects.model import ObjectModel

MIN_SIZE = 0.005  # metres: smaller than this (after unit normalisation) is absurd for tabletop objects
MAX_SIZE = 5.0


class MeshError(ValueError):
    """A mesh that cannot become an object; the message names the source and the reason."""


def check_mesh(mesh: trimesh.Trimesh, source: str) -> trimesh.Trimesh:
    """Repair what is repairable (duplicate vertices, degenerate faces, small holes, flipped
    normals) and raise :class:`MeshError` for what is not."""
    with np.errstate(invalid="ignore", divide="ignore"):  # degenerate meshes are reported below
        return _check_mesh(mesh, source)


def _check_mesh(mesh: trimesh.Trimesh, source: str) -> trimesh.Trimesh:
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f"{source}: empty mesh (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{source}: vertices contain NaN or inf")
    mesh = mesh.copy()
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise MeshError(f"{source}: fewer than 4 faces after removing degenerate ones")
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    if not mesh.is_watertight:
        raise MeshError(
            f"{source}: open surface ({len(mesh.faces)} faces, holes remain after repair); "
            "a closed mesh is needed for volume and collision"
        )
    trimesh.repair.fix_normals(mesh)
    if mesh.volume < 0:
        mesh.invert()
    extents = mesh.extents
    if extents.max() <= 0 or mesh.volume <= 1e-6 * extents.max() ** 3:
        raise MeshError(f"{source}: zero volume (flat or degenerate mesh)")
    if extents.min() < 1e-3 * extents.max():
        raise MeshError(f"{source}: zero volume (thickness {extents.min():.3g} vs size {extents.max():.3g})")
    if not mesh.is_volume:
        raise MeshError(f"{source}: self-intersecting or inconsistently wound beyond repair")
    return mesh


def rest_on_table(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Translate so the lowest vertex is at z = 0 and the x-y bounding box is centred on 0."""
    lo, hi = mesh.bounds
    mesh = mesh.copy()
    mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    return mesh


def to_object(
    mesh: trimesh.Trimesh,
    name: str,
    category: str,
    rgba: tuple[float, float, float, float],
    source: str,
    decomposition: DecompositionConfig | None = None,
    mass: float = 0.2,
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001),
) -> ObjectModel:
    """Check, rest on the table and decompose ``mesh`` into an ObjectModel."""
    mesh = rest_on_table(check_mesh(mesh, source))
    try:
        pieces = decompose(np.asarray(mesh.vertices), np.asarray(mesh.faces), decomposition)
    except ValueError as err:
        raise MeshError(f"{source}: {err}") from None
    return ObjectModel(
        name=name,
        category=category,
        vertices=np.asarray(mesh.vertices),
        faces=np.asarray(mesh.faces),
        collision=pieces,
        mass=mass,
        friction=friction,
        rgba=rgba,
    )


def load_mesh_file(path: Path) -> trimesh.Trimesh:
    """One mesh from an OBJ/STL/GLB/GLTF/PLY/OFF file (scenes are flattened into one mesh)."""
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for unreadable files
        raise MeshError(f"{path}: unreadable mesh file ({type(err).__name__}: {err})") from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"{path}: no triangle mesh in the file")
    return loaded


def object_stats(obj: ObjectModel) -> dict[str, float]:
    """Numbers the catalogue reports per object."""
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    return {
        "size": float(obj.extents.max()),
        "solidity": solidity(mesh),
        "pieces": float(len(obj.collision)),
        "faces": float(len(obj.faces)),
    }
