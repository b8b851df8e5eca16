"""Turning a mesh into an :class:`ObjectModel`: checks, pose and size normalisation, decomposition.

Shared by the procedural families and the importer so both get the same guarantees: finite
vertices, a closed surface with volume, a sane size, the object frame of
:mod:`vbes.objects.model` (resting on z = 0, centred in x-y) and convex collision pieces.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from vbes.objects.collision import DecompositionConfig, decompose, solidity
from vbes.objects.model import ObjectModel

MIN_SIZE = 0.005  # metres: smaller than this (after unit normalisation) is absurd for tabletop objects
MAX_SIZE = 5.0
REMESH_DIVISIONS = 48  # voxels along the largest extent when closing an open mesh


class MeshError(ValueError):
    """A mesh that cannot become an object; the message names the source and the reason."""


@dataclass
class CheckedMesh:
    """A mesh that passed :func:`check_mesh`: what is drawn, and the closed solid that
    collides (the same mesh unless an open or self-intersecting one had to be remeshed)."""

    visual: trimesh.Trimesh
    solid: trimesh.Trimesh
    remeshed: bool = False

    def apply_transform(self, matrix: np.ndarray) -> None:
        self.visual.apply_transform(matrix)
        if self.solid is not self.visual:
            self.solid.apply_transform(matrix)

    def rest_on_table(self) -> None:
        """Translate so the lowest point is at z = 0 and the x-y bounding box is centred on 0."""
        lo, hi = self.visual.bounds
        floor = min(lo[2], self.solid.bounds[0][2])  # the collision solid is what touches the table
        self.apply_transform(
            trimesh.transformations.translation_matrix([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -floor])
        )


def check_mesh(mesh: trimesh.Trimesh, source: str, remesh: bool = False) -> CheckedMesh:
    """Repair what is repairable (duplicate vertices, degenerate faces, small holes, flipped
    normals; with ``remesh``, open or self-intersecting surfaces through :func:`voxel_remesh`)
    and raise :class:`MeshError` for what is not."""
    with np.errstate(invalid="ignore", divide="ignore"):  # degenerate meshes are reported below
        return _check_mesh(mesh, source, remesh)


def voxel_remesh(mesh: trimesh.Trimesh, divisions: int = REMESH_DIVISIONS) -> trimesh.Trimesh:
    """A closed proxy of a surface: voxelise it, fill the enclosed interior, run marching cubes.
    Cavities open to the outside (a mug's inside) stay empty; walls get at least one voxel."""
    grid = mesh.voxelized(float(mesh.extents.max()) / divisions).fill()
    solid = grid.marching_cubes
    solid.apply_transform(grid.transform)
    return solid


def _flatness(mesh: trimesh.Trimesh) -> str | None:
    """Why a mesh whose faces all lie in one plane (or on one line) can never be an object."""
    used = np.unique(mesh.faces)
    points = np.asarray(mesh.vertices)[used[used < len(mesh.vertices)]]
    sv = np.zeros(3)
    if len(points) >= 3:
        sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    n = len(mesh.faces)
    if sv[1] <= 1e-9 * sv[0] or sv[0] == 0:
        return f"degenerate mesh: all {n} faces have zero area (their points lie on one line)"
    if sv[2] <= 1e-6 * sv[0]:
        what = "its only face is a single triangle" if n == 1 else f"all {n} faces lie in one plane"
        return f"flat mesh: {what} (zero volume); an object needs thickness"
    return None


def _check_mesh(mesh: trimesh.Trimesh, source: str, remesh: bool) -> CheckedMesh:
    if len(mesh.faces) == 0:
        raise MeshError(f"{source}: empty mesh (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{source}: vertices contain NaN or inf")
    flat = _flatness(mesh)
    if flat is not None:
        raise MeshError(f"{source}: {flat}")
    mesh = mesh.copy()
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) < 4:
        raise MeshError(f"{source}: fewer than 4 faces after removing degenerate ones")
    extents = mesh.extents
    if extents.max() <= 0 or extents.min() < 1e-3 * extents.max():
        raise MeshError(f"{source}: zero volume (flat: thickness {extents.min():.3g} vs size {extents.max():.3g})")
    if not mesh.is_watertight:
        trimesh.repair.fill_holes(mesh)
    problem = None
    if not mesh.is_watertight:
        problem = f"open surface ({len(mesh.faces)} faces, holes remain after repair)"
    else:
        trimesh.repair.fix_normals(mesh)
        if mesh.volume < 0:
            mesh.invert()
        if not mesh.is_volume:
            problem = "self-intersecting or inconsistently wound"
    if problem is None:
        solid, remeshed = mesh, False
    elif not remesh:
        raise MeshError(f"{source}: {problem}; a closed mesh is needed for volume and collision (try remeshing)")
    else:
        solid, remeshed = voxel_remesh(mesh), True
        if not (solid.is_watertight and solid.is_volume):
            raise MeshError(f"{source}: {problem}, and remeshing did not close it")
    if solid.volume <= 1e-6 * float(solid.extents.max()) ** 3:
        raise MeshError(f"{source}: zero volume (flat or degenerate mesh)")
    return CheckedMesh(mesh, solid, remeshed)


def to_object(
    mesh: trimesh.Trimesh | CheckedMesh,
    name: str,
    category: str,
    rgba: tuple[float, float, float, float],
    source: str,
    decomposition: DecompositionConfig | None = None,
    mass: float = 0.2,
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001),
) -> ObjectModel:
    """Check (unless already checked), rest on the table and decompose into an ObjectModel."""
    checked = mesh if isinstance(mesh, CheckedMesh) else check_mesh(mesh, source)
    checked.rest_on_table()
    try:
        pieces = decompose(np.asarray(checked.solid.vertices), np.asarray(checked.solid.faces), decomposition)
    except ValueError as err:
        raise MeshError(f"{source}: {err}") from None
    return ObjectModel(
        name=name,
        category=category,
        vertices=np.asarray(checked.visual.vertices),
        faces=np.asarray(checked.visual.faces),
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
