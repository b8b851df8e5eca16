"""``vbes objects gallery``: a picture of a catalogue, one row per category.

Each object is dropped by the settle check and photographed where it came to rest, so the
picture shows the collision model's behaviour as well as the visual mesh; rejected objects
are not shown.
"""

from __future__ import annotations

import io
from pathlib import Path

import mujoco
import numpy as np

from vbes import geometry
from vbes.files import atomic_write_bytes
from vbes.objects.model import ObjectModel
from vbes.sim.cameras import CameraRig, CameraRigConfig, ViewSpec
from vbes.sim.render import MultiViewRenderer
from vbes.sim.settle import SettleCheck


def photograph(objects: list[ObjectModel], size: int = 160, check: SettleCheck | None = None) -> list[np.ndarray]:
    """One RGB image (size x size) per object, resting on the table after a drop."""
    check = check or SettleCheck()
    renderer: MultiViewRenderer | None = None
    images = []
    try:
        for obj in objects:
            scene, d, _ = check.simulate(obj)
            centre = d.xipos[scene.object_body].copy()
            extent = float(obj.extents.max())
            view = ViewSpec(
                azimuth_deg=325.0, elevation_deg=40.0, distance=2.0 * extent + 0.05, width=size, height=size
            )
            view.lookat = (float(centre[0]), float(centre[1]), float(centre[2]))
            cam = CameraRig(CameraRigConfig(views=(view,), views_per_episode=1), check.scene.table_top_center).cameras[
                0
            ]
            mid = int(scene.rig_cameras[0])
            scene.model.cam_pos[mid] = cam.world_T_cam[:3, 3]
            scene.model.cam_quat[mid] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
            mujoco.mj_camlight(scene.model, d)
            if renderer is None:
                renderer = MultiViewRenderer(scene.model)
            else:
                renderer.set_model(scene.model)
            images.append(renderer.render(d, [(mid, cam)])[0].rgb)
    finally:
        if renderer is not None:
            renderer.close()
    return images


def gallery(rows: dict[str, list[ObjectModel]], out: Path, columns: int = 8, size: int = 160, title: str = "") -> Path:
    """Write a PNG grid: a row per category (label on the left), up to ``columns`` objects each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = sorted(rows)
    ncols = max(1, min(columns, max((len(v) for v in rows.values()), default=1)))
    fig, axes = plt.subplots(len(cats), ncols, figsize=(1.6 * ncols + 0.8, 1.75 * len(cats) + 0.4), squeeze=False)
    for r, cat in enumerate(cats):
        objs = rows[cat][:ncols]
        images = photograph(objs, size)
        for c in range(ncols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(False)
            if c < len(images):
                ax.imshow(images[c])
                ax.set_title(f"{objs[c].name}\n{objs[c].extents.max() * 100:.0f} cm", fontsize=6)
        axes[r][0].set_ylabel(cat, fontsize=11, rotation=0, ha="right", va="center")
    if title:
        fig.suptitle(title, fontsize=12)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.5 / fig.get_figheight()) if title else None)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(Path(out), buf.getvalue())
    return Path(out)
