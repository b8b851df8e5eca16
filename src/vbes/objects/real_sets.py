"""Real meshes as test-only object sets: pybullet's bundled meshes, and the way to add others.

pybullet's ``pybullet_data`` folder (3.2.7) ships the 25 object meshes listed here (toys,
blocks, mugs, trays, tables, a cloth and a plane), made by other people for other purposes:
a check of a selector on shapes that none of vbes's families drew. :func:`arrange_pybullet` lays them out
as ``DIR/<category>/<file>`` for :func:`vbes.objects.importer.import_meshes`; the flat cloth
and plane are rejected there (23 import). The catalogue preset ``real-pybullet`` reads the
imported set from :func:`real_set_path` as ``imported_test``: every object is a test object.
"""

from __future__ import annotations

from pathlib import Path

from vbes.config import ConfigError
from vbes.files import cache_dir

#: Category -> files under pybullet_data (grouped by what they are, not by vbes families).
PYBULLET_MESHES: dict[str, tuple[str, ...]] = {
    "toy": ("bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "lego/lego.obj", "soccerball.obj", "stone.obj"),
    "ball": ("sphere_smooth.obj", "torus/torus_textured.obj"),
    "block": ("cube.obj", "domino/domino.obj", "jenga/jenga.obj", "toys/concave_box.obj", "toys/cube.obj"),
    "toy_shape": ("toys/cylinder.obj", "toys/prism.obj", "racecar/meshes/cone.obj"),
    "mug": ("objects/mug.obj", "urdf/mug.obj"),
    "tray": ("tray/tray_textured.obj", "tray/tray_textured2.obj", "tray/tray_textured4.obj"),
    "furniture": ("table/table.obj", "table_square/table.obj"),
    "flat": ("cloth_z_up.obj", "plane.obj"),
}
PYBULLET_PIN = "pybullet>=3.2.6,<3.3"


def real_set_path(name: str) -> Path:
    """Where ``vbes objects import-<name>`` writes a real set by default."""
    return cache_dir() / "real-sets" / name


def pybullet_data_dir() -> Path:
    """pybullet's data folder (a one-line ConfigError when pybullet is not installed)."""
    try:
        import pybullet_data
    except ImportError:
        raise ConfigError(
            f"pybullet is not installed: pip install '{PYBULLET_PIN}' (its pybullet_data folder holds the meshes)"
        ) from None
    return Path(pybullet_data.getDataPath())


def arrange_pybullet(dest: Path, data_dir: Path) -> list[str]:
    """Link pybullet's meshes into ``dest/<category>/`` (names flattened); returns the files
    of PYBULLET_MESHES missing from ``data_dir`` (another pybullet release)."""
    missing = []
    for category, files in PYBULLET_MESHES.items():
        (dest / category).mkdir(parents=True, exist_ok=True)
        for rel in files:
            src = data_dir / rel
            if not src.is_file():
                missing.append(rel)
                continue
            link = dest / category / rel.replace("/", "_")
            if not link.exists():
                link.symlink_to(src)
    return missing
