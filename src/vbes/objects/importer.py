"""``vbes objects import``: bring a folder of user meshes (ShapeNet, YCB, scans) into vbes.

Layout: ``DIR/<category>/<mesh files>`` (OBJ, STL, GLB/GLTF, PLY, OFF); files directly in
``DIR`` get ``ImportConfig.root_category``. Each mesh is read, repaired where possible,
brought to metres, turned upright (``up_axis``) and onto a resting face, rescaled into
``size_range``, decomposed and validated. The result is an *imported set*: a folder with
``manifest.json`` and one ``objects/<name>.npz`` per accepted object, which any catalogue
lists in ``CatalogueConfig.imported``. Rejected files are listed in the manifest with the
reason. The folder is written beside ``out`` and renamed into place only when complete and
holding at least one object, so a failed import never costs the previous set.
"""

from __future__ import annotations

import io
import json
import os
import re
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import trimesh

from vbes.config import ConfigError, read_json, require
from vbes.files import (
    MARKER,
    atomic_write_bytes,
    claim_folder,
    refuse_inside_store,
    refuse_overlap,
    staging_folder,
    write_path,
)
from vbes.objects.collision import DecompositionConfig, pack_pieces, unpack_pieces
from vbes.objects.meshes import MAX_SIZE, MIN_SIZE, CheckedMesh, MeshError, check_mesh, load_mesh_file, to_object
from vbes.objects.model import ObjectModel

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".ply", ".off")
MANIFEST_VERSION = 1
KIND = "imported object set"
_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_AXES = {
    "+z": np.eye(3),
    "-z": trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0])[:3, :3],
    "+y": trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])[:3, :3],
    "-y": trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])[:3, :3],
    "+x": trimesh.transformations.rotation_matrix(-np.pi / 2, [0, 1, 0])[:3, :3],
    "-x": trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])[:3, :3],
}


@dataclass
class ImportConfig:
    """How meshes are normalised on import."""

    name: str | None = None
    """Name of the imported set (default: the source folder's name)."""
    units: Literal["auto", "m", "cm", "mm"] = "auto"
    """Units of the files; ``auto`` takes millimetres if the largest extent exceeds 5, centimetres
    above 1.5 (ShapeNet-style unit-box meshes stay in metres and are rescaled anyway)."""
    up_axis: Literal["+z", "-z", "+y", "-y", "+x", "-x"] = "+z"
    """Which mesh axis points up (ShapeNet: +y, most scans and YCB: +z)."""
    rest: Literal["as-is", "nearest-stable", "most-stable"] = "nearest-stable"
    """``nearest-stable`` puts the upright mesh onto the stable resting face closest to upright;
    ``most-stable`` onto the most probable one; ``as-is`` keeps the orientation."""
    size_range: tuple[float, float] = (0.08, 0.25)
    """Largest extent (metres) after import: smaller meshes are scaled up to the low end, larger
    down to the high end."""
    root_category: str = "misc"
    remesh_open: bool = True
    """Close open or self-intersecting meshes (most ShapeNet and scan meshes) by voxel remeshing
    for collision; the original surface is kept for drawing. Off: such meshes are rejected."""
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)

    def validate(self) -> None:
        lo, hi = self.size_range
        require(
            MIN_SIZE <= lo <= hi <= MAX_SIZE,
            "import.size_range",
            f"{MIN_SIZE} <= low <= high <= {MAX_SIZE}",
            self.size_range,
        )
        require(self.units in (*_UNITS, "auto"), "import.units", "auto, m, cm or mm", self.units)
        require(self.up_axis in _AXES, "import.up_axis", f"one of {list(_AXES)}", self.up_axis)
        require(
            self.rest in ("as-is", "nearest-stable", "most-stable"),
            "import.rest",
            "as-is, nearest-stable or most-stable",
            self.rest,
        )


@dataclass
class ImportReport:
    out: Path
    accepted: list[dict[str, Any]]
    rejected: list[dict[str, str]]
    written: bool = True
    """False when no mesh was accepted: ``out`` was left as it was."""


def _unit_scale(extent: float, units: str) -> float:
    if units != "auto":
        return _UNITS[units]
    if extent > 5.0:
        return 0.001
    if extent > 1.5:
        return 0.01
    return 1.0


def _unit_name(scale: float) -> str:
    return next(k for k, v in _UNITS.items() if v == scale)


def units_note(entry: dict[str, Any]) -> str | None:
    """What ``--units auto`` took a manifest entry's file units to be, or None if they were given."""
    if not entry.get("units_auto"):
        return None
    extent = float(entry["file_extent"])
    metres = extent * _UNITS[entry["units"]]
    shown = f"{extent:.1f}" if extent >= 1 else f"{extent:.3g}"
    return f"units auto: took it as {entry['units']} (largest extent {shown} -> {metres:.3f} m); pass --units if not"


def _rest_pose(mesh: trimesh.Trimesh, rest: str) -> np.ndarray:
    """4 x 4 rotation onto the chosen resting face (identity for ``as-is``)."""
    if rest == "as-is":
        return np.eye(4)
    transforms, probs = trimesh.poses.compute_stable_poses(mesh.convex_hull, n_samples=1, threshold=0.0)
    if len(transforms) == 0:
        return np.eye(4)
    # nearest-stable: the pose that keeps the mesh's +z closest to up
    scores = probs if rest == "most-stable" else [t[2, 2] for t in transforms]
    pose = np.array(transforms[int(np.argmax(scores))], dtype=np.float64)
    pose[:3, 3] = 0.0  # rotation only; the object is placed on the table afterwards
    return pose


def normalise_mesh(
    mesh: trimesh.Trimesh, source: str, config: ImportConfig
) -> tuple[CheckedMesh, float, dict[str, Any]]:
    """Checked mesh in metres, upright on a resting face, sized into ``size_range``; the overall
    scale applied to the file's coordinates; and the units taken (for the manifest, so a guess
    by ``auto`` is visible)."""
    checked = check_mesh(mesh, source, remesh=config.remesh_open)
    extent = float(checked.visual.extents.max())
    unit = _unit_scale(extent, config.units)
    units = {"units": _unit_name(unit), "units_auto": config.units == "auto", "file_extent": extent}
    size = extent * unit
    if not MIN_SIZE <= size <= MAX_SIZE:
        raise MeshError(f"{source}: absurd size {size:.3g} m after unit conversion (x{unit:g}); set --units")
    up = np.eye(4)
    up[:3, :3] = _AXES[config.up_axis]
    checked.apply_transform(up)
    checked.apply_transform(_rest_pose(checked.solid, config.rest))
    lo, hi = config.size_range
    fit = float(np.clip(size, lo, hi)) / size
    checked.apply_transform(np.diag([unit * fit] * 3 + [1.0]))
    return checked, unit * fit, units


def _object_name(category: str, stem: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{category}-{stem}").strip("_")
    name, k = base, 1
    while name in taken:
        k += 1
        name = f"{base}_{k}"
    taken.add(name)
    return name


def _category_rgba(category: str) -> tuple[float, float, float, float]:
    rng = np.random.default_rng(zlib.crc32(category.encode()))
    return (*(float(c) for c in rng.uniform(0.2, 0.9, 3)), 1.0)


def find_mesh_files(src: Path, root_category: str) -> list[tuple[str, Path]]:
    """(category, file) for every mesh file one level deep, in a stable order."""
    if not src.is_dir():
        raise ConfigError(f"{src}: not a folder of meshes")
    found = []
    for path in sorted(src.iterdir()):
        if path.is_file() and path.suffix.lower() in MESH_SUFFIXES:
            found.append((root_category, path))
        elif path.is_dir():
            found += [(path.name, f) for f in sorted(path.iterdir()) if f.suffix.lower() in MESH_SUFFIXES]
    if not found:
        raise ConfigError(f"{src}: no mesh files ({', '.join(MESH_SUFFIXES)}) in it or its sub-folders")
    return found


def foreign_entry(folder: Path) -> str | None:
    """The first entry (relative path) of a previous imported set that an import does not write
    (anything but manifest.json, the marker and ``objects/*.npz`` files), or None."""
    for path in sorted(Path(folder).iterdir()):
        if path.name in ("manifest.json", MARKER) and path.is_file() and not path.is_symlink():
            continue
        if path.name != "objects" or path.is_symlink() or not path.is_dir():
            return path.name
        for obj in sorted(path.iterdir()):
            if obj.suffix != ".npz" or obj.is_symlink() or not obj.is_file():
                return f"objects/{obj.name}"
    return None


class _NothingAcceptedError(Exception):
    """Every mesh was rejected: the staged set is dropped and ``out`` keeps what it held."""


def import_meshes(
    src: Path, out: Path, config: ImportConfig | None = None, validator: Any = None, overwrite: bool = False
) -> ImportReport:
    """Import every mesh under ``src`` into the imported set ``out``. A previous imported set
    there is replaced when it holds nothing but what an import writes, anything else only with
    ``overwrite`` (ConfigError otherwise); an ``out`` that is, holds or lies inside ``src``, that
    holds the working folder or lies inside a data store is always refused. When no mesh is
    accepted nothing is written and ``out`` is left as it was (see ``rejected``)."""
    config = config or ImportConfig()
    config.validate()
    src, out = Path(src), Path(out)
    refuse_overlap(out, [src])
    refuse_inside_store(out)
    dest = write_path(out)  # what the set replaces: checked as such (``a/../b`` is ``b``)
    claim_folder(dest, KIND, overwrite=overwrite, recognise=lambda p: (p / "manifest.json").is_file())
    foreign = None if overwrite or not dest.is_dir() or dest.is_symlink() else foreign_entry(dest)
    if foreign is not None:
        raise ConfigError(
            f"--out {out}: holds {foreign}, which an import does not write (it replaces the whole folder); "
            "choose another --out or pass --overwrite to replace it"
        )
    files = find_mesh_files(src, config.root_category)
    accepted: list[dict[str, Any]] = []
    rejected: list[dict[str, str]] = []
    try:
        with staging_folder(dest, KIND) as tmp:
            (tmp / "objects").mkdir()
            os.chmod(tmp / "objects", 0o755)  # world-readable whatever the umask, like the set itself
            accepted, rejected = _import_files(files, tmp, config, validator)
            if not accepted:
                raise _NothingAcceptedError
            manifest = {
                "version": MANIFEST_VERSION,
                "name": config.name or src.name,
                "objects": accepted,
                "rejected": rejected,
            }
            atomic_write_bytes(tmp / "manifest.json", json.dumps(manifest, indent=2).encode())
    except _NothingAcceptedError:
        return ImportReport(out, accepted, rejected, written=False)
    return ImportReport(out, accepted, rejected)


def _import_files(
    files: list[tuple[str, Path]], tmp: Path, config: ImportConfig, validator: Any
) -> tuple[list[dict[str, Any]], list[dict[str, str]]]:
    """Normalise, check and save each file into ``tmp``: the manifest entries of the accepted
    objects and the rejected files with their reasons."""
    accepted: list[dict[str, Any]] = []
    rejected: list[dict[str, str]] = []
    taken: set[str] = set()
    for category, path in files:
        try:
            mesh, scale, units = normalise_mesh(load_mesh_file(path), str(path), config)
            name = _object_name(category, path.stem, taken)
            obj = to_object(mesh, name, category, _category_rgba(category), str(path), config.decomposition)
            if validator is not None:
                reason = validator(obj, "upright")
                if reason is not None:
                    raise MeshError(f"{path}: fails the settle check: {reason}")
        except MeshError as err:
            rejected.append({"source": str(path), "reason": str(err)})
            continue
        rel = f"objects/{name}.npz"
        save_object(obj, tmp / rel)
        accepted.append(
            {
                "name": name,
                "category": category,
                "file": rel,
                "source": str(path),
                "scale": scale,
                **units,
                "size_m": float(obj.extents.max()),
                "pieces": len(obj.collision),
                "remeshed": mesh.remeshed,
            }
        )
    return accepted, rejected


def save_object(obj: ObjectModel, path: Path) -> None:
    buf = io.BytesIO()
    np.savez(
        buf,
        name=np.array(obj.name),
        category=np.array(obj.category),
        vertices=obj.vertices,
        faces=obj.faces.astype(np.int32),
        rgba=np.asarray(obj.rgba),
        **pack_pieces(obj.collision),
    )
    atomic_write_bytes(path, buf.getvalue())


def load_imported_object(path: Path) -> ObjectModel:
    try:
        with np.load(path) as z:
            return ObjectModel(
                name=str(z["name"]),
                category=str(z["category"]),
                vertices=z["vertices"],
                faces=z["faces"].astype(np.int64),
                collision=unpack_pieces(z),
                rgba=tuple(float(c) for c in z["rgba"]),  # type: ignore[arg-type]
            )
    except (OSError, KeyError, ValueError) as err:
        raise MeshError(f"{path}: not a vbes object file ({err})") from None


def read_manifest(folder: Path) -> list[dict[str, Any]]:
    """The accepted objects of an imported set, with one-line errors for a broken manifest."""
    path = Path(folder) / "manifest.json"
    data = read_json(path, missing=f"missing; is {folder} a folder written by `vbes objects import`?")
    if not isinstance(data, dict) or data.get("version") != MANIFEST_VERSION:
        raise ConfigError(f"{path}: version: expected {MANIFEST_VERSION}, got {data.get('version')!r}")
    entries = data.get("objects")
    if not isinstance(entries, list):
        raise ConfigError(f"{path}: objects: expected a list")
    for i, e in enumerate(entries):
        for key in ("name", "category", "file"):
            if not isinstance(e, dict) or not isinstance(e.get(key), str):
                raise ConfigError(f"{path}: objects[{i}].{key}: expected a string")
    return entries


def load_imported(folder: Path) -> list[ObjectModel]:
    """All objects of an imported set."""
    return [load_imported_object(Path(folder) / e["file"]) for e in read_manifest(folder)]
