"""Real meshes as test-only object sets: meshes that ship with robot-learning packages.

Made by other people for other purposes, they check a selector on shapes that none of vbes's
families drew. Two are known:

* ``pybullet``: the 25 object meshes of pybullet's ``pybullet_data`` (3.2.7): toys, blocks,
  mugs, trays, tables, a cloth and a plane; the flat cloth and plane are rejected on import
  (23 import).
* ``robosuite``: robosuite's six household objects (1.5): bottle, can, cereal box, milk
  carton, bread, lemon. robosuite is installed without its dependencies (only its files are
  read, it is never imported).

:func:`arrange` lays a set out as ``DIR/<category>/<file>`` for
:func:`vbes.objects.importer.import_meshes`; the catalogue presets ``real-pybullet`` and
``real-robosuite`` read the imported sets from :func:`real_set_path` as ``imported_test``:
every object is a test object.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vbes.config import ConfigError
from vbes.files import cache_dir


@dataclass(frozen=True)
class RealSet:
    """Where a package keeps its meshes, and which of them make the set."""

    package: str
    """Import name of the package that holds the files (found, never imported)."""
    folder: str
    """Folder of the meshes inside the package."""
    meshes: dict[str, tuple[str, ...]]
    """Category -> files under ``folder`` (grouped by what they are, not by vbes families)."""
    install: str
    """How to install the package (the one-line error says it)."""


REAL_SETS: dict[str, RealSet] = {
    "pybullet": RealSet(
        "pybullet_data",
        ".",
        {
            "toy": ("bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "lego/lego.obj", "soccerball.obj", "stone.obj"),
            "ball": ("sphere_smooth.obj", "torus/torus_textured.obj"),
            "block": ("cube.obj", "domino/domino.obj", "jenga/jenga.obj", "toys/concave_box.obj", "toys/cube.obj"),
            "toy_shape": ("toys/cylinder.obj", "toys/prism.obj", "racecar/meshes/cone.obj"),
            "mug": ("objects/mug.obj", "urdf/mug.obj"),
            "tray": ("tray/tray_textured.obj", "tray/tray_textured2.obj", "tray/tray_textured4.obj"),
            "furniture": ("table/table.obj", "table_square/table.obj"),
            "flat": ("cloth_z_up.obj", "plane.obj"),
        },
        "pip install 'pybullet>=3.2.6,<3.3'",
    ),
    "robosuite": RealSet(
        "robosuite",
        "models/assets/objects/meshes",
        {
            "bottle": ("bottle.stl",),
            "can": ("can.stl",),
            "cereal": ("cereal.stl",),
            "milk": ("milk.stl",),
            "bread": ("bread.stl",),
            "lemon": ("lemon.stl",),
        },
        "pip install --no-deps 'robosuite>=1.5,<1.6'",
    ),
}


def real_set(name: str) -> RealSet:
    if name not in REAL_SETS:
        raise ConfigError(f"real set {name!r}: expected one of {', '.join(REAL_SETS)}")
    return REAL_SETS[name]


def real_set_path(name: str) -> Path:
    """Where ``vbes objects import-real NAME`` writes a real set by default."""
    return cache_dir() / "real-sets" / name


def package_folder(name: str) -> Path:
    """The mesh folder of a real set's installed package (a one-line ConfigError when the
    package is missing). The package is located, not imported."""
    s = real_set(name)
    spec = importlib.util.find_spec(s.package)
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(f"real set {name}: {s.package} is not installed: {s.install}")
    return Path(next(iter(spec.submodule_search_locations))) / s.folder


def arrange(name: str, dest: Path, data_dir: Path) -> list[str]:
    """Link a real set's meshes from ``data_dir`` into ``dest/<category>/`` (names
    flattened); returns the files missing from ``data_dir`` (another release)."""
    missing = []
    for category, files in real_set(name).meshes.items():
        (dest / category).mkdir(parents=True, exist_ok=True)
        for rel in files:
            src = data_dir / rel
            if not src.is_file():
                missing.append(rel)
                continue
            link = dest / category / rel.replace("/", "_")
            if not link.exists():
                link.symlink_to(src.resolve())
    return missing


def import_real_set(
    name: str, validator: Any, out: Path | None = None, data_dir: Path | None = None, overwrite: bool = False
) -> tuple[Any, list[str]]:
    """Import real set ``name`` (``vbes objects import-real``): its package's meshes arranged by
    category, imported and checked by ``validator`` (the simulator's settle check, which lives
    above this layer) into ``out`` (default: where the catalogue preset real-NAME reads it).
    Returns the import report and the meshes the package lacked."""
    import tempfile

    from vbes.objects.importer import ImportConfig, import_meshes

    data = Path(data_dir) if data_dir else package_folder(name)
    out = Path(out) if out else real_set_path(name)
    with tempfile.TemporaryDirectory(prefix=f"vbes-{name}-") as tmp:
        missing = [f"{rel} (not in {data})" for rel in arrange(name, Path(tmp), data)]
        report = import_meshes(Path(tmp), out, ImportConfig(name=name), validator, overwrite=overwrite)
    return report, missing
