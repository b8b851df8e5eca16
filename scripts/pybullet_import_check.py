"""Arrange the object meshes of pybullet's ``pybullet_data`` into category folders for
``vbes objects import`` (a check of the importer on third-party meshes).

pybullet is not a vbes dependency: ``.venv/bin/pip install pybullet`` first. Usage:
``python scripts/pybullet_import_check.py DEST`` then ``vbes objects import DEST --out ...``.
"""

import sys
from pathlib import Path

import pybullet_data

CATEGORIES = {
    "toy": ["bunny.obj", "duck.obj", "teddy2_VHACD_CHs.obj", "lego/lego.obj", "soccerball.obj", "stone.obj"],
    "ball": ["sphere_smooth.obj", "torus/torus_textured.obj"],
    "block": ["cube.obj", "domino/domino.obj", "jenga/jenga.obj", "toys/concave_box.obj", "toys/cube.obj"],
    "toy_shape": ["toys/cylinder.obj", "toys/prism.obj", "toys/triangle.obj", "racecar/meshes/cone.obj"],
    "mug": ["objects/mug.obj", "urdf/mug.obj"],
    "tray": ["tray/tray_textured.obj", "tray/tray_textured2.obj", "tray/tray_textured4.obj"],
    "furniture": ["table/table.obj", "table_square/table.obj"],
    "flat": ["cloth_z_up.obj", "plane.obj"],
}


def main(dest: Path) -> None:
    root = Path(pybullet_data.getDataPath())
    for category, files in CATEGORIES.items():
        (dest / category).mkdir(parents=True, exist_ok=True)
        for rel in files:
            src = root / rel
            if src.exists():
                link = dest / category / rel.replace("/", "_")
                if not link.exists():
                    link.symlink_to(src)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
