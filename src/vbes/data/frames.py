"""Posed RGB-D frames on disk, camera-agnostic: the format a real rig's recordings (and any
simulated scene, ``vbes scenes export``) reach the selector in. docs/frames.md is the
user-facing description of the format; this module reads and writes it.

A frames folder holds ``frames.json`` and the images it names::

    {"format": "vbes-frames", "version": 1,
     "workspace": {"table_center": [x, y, z], "table_normal": [0, 0, 1], "x_axis": [1, 0, 0]},
     "views": [{"name": "cam0", "color": "cam0-color.png", "depth": "cam0-depth.png",
                "depth_scale": 0.001,
                "intrinsics": {"fx": ..., "fy": ..., "cx": ..., "cy": ..., "width": 640, "height": 480,
                               "distortion": [k1, k2, p1, p2, k3]},
                "world_T_cam": [[...], [...], [...], [0, 0, 0, 1]]}]}

Colour is PNG or JPEG; depth is a 16-bit PNG (``depth_scale`` metres per unit) or a float
``.npy`` in metres; 0 means no reading. ``world_T_cam`` is the camera pose in any world frame
(OpenCV camera axes, :mod:`vbes.geometry`), ``table_center`` a point on the table top under the
objects, in the same frame. Without ``table_normal`` the table plane is fitted to the depth
points (RANSAC, :func:`vbes.geometry.fit_plane_ransac`) and the centre moved onto it. The
selector works in the table's frame (:meth:`Frames.in_table_frame`): the behaviors' angles are
measured from ``x_axis`` projected onto the table (default the world's x).
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from vbes import geometry
from vbes.config import ConfigError

FORMAT, VERSION, MANIFEST = "vbes-frames", 1, "frames.json"
COLOR_SUFFIXES, DEPTH_SUFFIXES = (".png", ".jpg", ".jpeg"), (".png", ".npy")
#: The depth unit ``write_frames`` uses for 16-bit PNGs: 0.1 mm, so up to 6.55 m.
EXPORT_DEPTH_SCALE = 1e-4
DepthFormat = Literal["png16", "npy"]


@dataclass
class Workspace:
    """The table the objects stand on, in the frames' world frame (metres)."""

    table_center: np.ndarray
    table_normal: np.ndarray
    x_axis: np.ndarray | None = None
    plane_source: str = "given"
    """given, or ransac (fitted to the depth points)."""

    def world_T_table(self) -> np.ndarray:
        return geometry.table_frame(self.table_center, self.table_normal, self.x_axis)


@dataclass
class Frames:
    """Every view of one scene, all at one image size, with their workspace."""

    names: list[str]
    rgb: np.ndarray  # S x H x W x 3 uint8
    depth: np.ndarray  # S x H x W float32 metres, 0 = no reading
    intrinsics: np.ndarray  # S x 3 x 3
    world_T_cam: np.ndarray  # S x 4 x 4
    workspace: Workspace
    truth: dict[str, Any] = field(default_factory=dict)
    """What a simulated export knows (object, box), kept for checks; real frames have none."""

    def item(self) -> dict[str, np.ndarray]:
        """The views as the selector's item arrays, in the frames' own world frame."""
        return {
            "rgb": self.rgb,
            "depth": self.depth,
            "intrinsics": self.intrinsics.astype(np.float32),
            "world_T_cam": self.world_T_cam.astype(np.float32),
        }

    def world_T_sel(self, table_top_center: np.ndarray) -> np.ndarray:
        """The frame a selector was trained in, in the frames' world: the table centre at
        ``table_top_center``, its normal up, ``x_axis`` along x."""
        sel_T_table = geometry.make_transform(np.eye(3), np.asarray(table_top_center, dtype=np.float64))
        return self.workspace.world_T_table() @ geometry.invert_transform(sel_T_table)

    def in_table_frame(self, table_top_center: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The item arrays with poses moved into the frame a selector was trained in
        (:meth:`world_T_sel`), and ``world_T_sel`` (maps that frame's points back)."""
        world_T_sel = self.world_T_sel(table_top_center)
        sel_T_world = geometry.invert_transform(world_T_sel)
        item = self.item()
        item["world_T_cam"] = (sel_T_world @ self.world_T_cam.astype(np.float64)).astype(np.float32)
        return item, world_T_sel


def _vector(value: Any, n: int, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64) if isinstance(value, list | tuple) else None
    if arr is None or arr.shape != (n,) or not np.isfinite(arr).all():
        raise ConfigError(f"{where}: expected {n} finite numbers, got {value!r}")
    return arr


def _read_color(path: Path, where: str) -> np.ndarray:
    from PIL import Image

    if path.suffix.lower() not in COLOR_SUFFIXES:
        raise ConfigError(f"{where}: expected a .png or .jpg colour image, got {path.name!r}")
    if not path.is_file():
        raise ConfigError(f"{path} ({where}): no such file")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except OSError as err:
        raise ConfigError(f"{path}: not a readable image ({err})") from None


def _read_depth(path: Path, scale: float, where: str) -> np.ndarray:
    from PIL import Image

    if path.suffix.lower() not in DEPTH_SUFFIXES:
        raise ConfigError(f"{where}: expected a 16-bit .png or a float .npy depth image, got {path.name!r}")
    if not path.is_file():
        raise ConfigError(f"{path} ({where}): no such file")
    if path.suffix.lower() == ".npy":
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise ConfigError(f"{path}: not a readable .npy array ({err})") from None
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise ConfigError(f"{path}: expected an H x W float array of metres, got {depth.dtype} {depth.shape}")
        depth = depth.astype(np.float32)
    else:
        try:
            with Image.open(path) as im:
                raw = np.asarray(im)
        except OSError as err:
            raise ConfigError(f"{path}: not a readable image ({err})") from None
        if raw.ndim != 2 or raw.dtype not in (np.uint16, np.int32, np.uint32):
            raise ConfigError(f"{path}: expected a single-channel 16-bit PNG, got {raw.dtype} {raw.shape}")
        depth = raw.astype(np.float32) * np.float32(scale)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if not (depth > 0).any():
        raise ConfigError(f"{path}: depth has no readings (every pixel is 0)")
    return depth


def _intrinsics(raw: Any, where: str) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected an object with fx, fy, cx, cy, width, height")
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in raw]
    if missing:
        raise ConfigError(f"{where}: missing {', '.join(missing)}")
    fx, fy, cx, cy = (raw[k] for k in ("fx", "fy", "cx", "cy"))
    for key, value in (("fx", fx), ("fy", fy)):
        if not isinstance(value, int | float) or not np.isfinite(value) or value <= 0:
            raise ConfigError(f"{where}.{key}: expected a focal length > 0 in pixels, got {value!r}")
    w, h = raw["width"], raw["height"]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (w, h)):
        raise ConfigError(f"{where}: width and height: expected positive integers, got {w!r} x {h!r}")
    if not all(isinstance(v, int | float) and np.isfinite(v) for v in (cx, cy)):
        raise ConfigError(f"{where}: cx, cy: expected finite numbers, got {cx!r}, {cy!r}")
    dist = raw.get("distortion", [])
    if not isinstance(dist, list) or len(dist) not in (0, 4, 5) or not np.isfinite(np.asarray(dist, float)).all():
        raise ConfigError(f"{where}.distortion: expected [k1, k2, p1, p2] or [k1, k2, p1, p2, k3], got {dist!r}")
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
    return K, (w, h), np.asarray(dist, dtype=np.float64)


def _pose(raw: Any, where: str) -> np.ndarray:
    pose = np.asarray(raw, dtype=np.float64) if isinstance(raw, list) else None
    if pose is None or pose.shape != (4, 4) or not geometry.is_rigid(pose, tol=1e-4):
        shown = np.round(pose, 4).tolist() if pose is not None and pose.shape == (4, 4) else raw
        raise ConfigError(
            f"{where}: expected a rigid 4 x 4 transform (rotation with det +1, last row 0 0 0 1), got {shown}"
        )
    return pose


def _resize(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> tuple:
    """Colour bilinear, depth nearest (a depth edge is never averaged), intrinsics scaled."""
    from PIL import Image

    h, w = depth.shape
    if (w, h) == tuple(size):
        return rgb, depth, K
    new_w, new_h = size
    rgb = np.asarray(Image.fromarray(rgb).resize((new_w, new_h), Image.Resampling.BILINEAR))
    rows = np.minimum(((np.arange(new_h) + 0.5) * h / new_h).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(new_w) + 0.5) * w / new_w).astype(np.int64), w - 1)
    return rgb, depth[rows][:, cols], geometry.resize_intrinsics(K, (w, h), (new_w, new_h))


def _read_view(folder: Path, manifest: Path, i: int, raw: Any, size: tuple[int, int] | None) -> tuple:
    where = f"{manifest}: views[{i}]"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected an object with color, depth, intrinsics, world_T_cam")
    missing = [k for k in ("color", "depth", "intrinsics", "world_T_cam") if k not in raw]
    if missing:
        raise ConfigError(f"{where}: missing {', '.join(missing)}")
    K, (w, h), dist = _intrinsics(raw["intrinsics"], f"{where}.intrinsics")
    pose = _pose(raw["world_T_cam"], f"{where}.world_T_cam")
    scale = raw.get("depth_scale")
    if str(raw["depth"]).lower().endswith(".png") and (
        not isinstance(scale, int | float) or isinstance(scale, bool) or not 0 < scale < 1
    ):
        raise ConfigError(
            f"{where}.depth_scale: expected metres per unit of the 16-bit PNG in (0, 1) (0.001 for millimetres), "
            f"got {scale!r}"
        )
    rgb = _read_color(folder / str(raw["color"]), f"views[{i}].color")
    depth = _read_depth(folder / str(raw["depth"]), float(scale or 0.0), f"views[{i}].depth")
    for key, shape in (("color", rgb.shape[:2]), ("depth", depth.shape)):
        if shape != (h, w):
            raise ConfigError(
                f"{folder / str(raw[key])}: the image is {shape[1]} x {shape[0]} but views[{i}].intrinsics "
                f"says width x height {w} x {h}"
            )
    if dist.size and np.any(dist != 0):
        rows, cols = geometry.undistort_map(K, dist, h, w)
        rgb, depth = rgb[rows, cols], depth[rows, cols]
    rgb, depth, K = _resize(rgb, depth, K, size or (w, h))
    return str(raw.get("name", f"view{i}")), rgb, depth, K, pose


def _fit_table(points: np.ndarray, cams: np.ndarray, center: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The table plane from the depth points: normal towards the cameras, centre on it."""
    if len(points) < 100:
        raise ConfigError(f"{where}: too few depth points ({len(points)}) to fit the table plane; give table_normal")
    sample = points[np.random.default_rng(0).permutation(len(points))[:20000]]
    normal, offset, inliers = geometry.fit_plane_ransac(sample)
    if float(np.mean(cams @ normal - offset)) < 0:
        normal, offset = -normal, -offset
    if inliers.mean() < 0.2:
        raise ConfigError(
            f"{where}: no dominant plane in the depth ({inliers.mean():.0%} of points on the best one); "
            "give table_normal"
        )
    return normal, center - (center @ normal - offset) * normal


def _workspace(raw: Any, where: str) -> Workspace:
    if not isinstance(raw, dict) or "table_center" not in raw:
        raise ConfigError(f"{where}: expected an object with table_center (and optional table_normal, x_axis)")
    center = _vector(raw["table_center"], 3, f"{where}.table_center")
    normal = _vector(raw["table_normal"], 3, f"{where}.table_normal") if raw.get("table_normal") is not None else None
    x_axis = _vector(raw["x_axis"], 3, f"{where}.x_axis") if raw.get("x_axis") is not None else None
    ws = Workspace(
        center, normal if normal is not None else np.zeros(3), x_axis, "given" if normal is not None else "ransac"
    )
    if normal is not None:
        try:
            ws.world_T_table()
        except ValueError as err:
            raise ConfigError(f"{where}: {err}") from None
    return ws


def _check_seen(frames: Frames, where: str) -> None:
    """ConfigError unless the table centre lies in front of, and inside, at least one view."""
    for K, pose, depth in zip(frames.intrinsics, frames.world_T_cam, frames.depth, strict=True):
        u, v, z = geometry.project(K, pose, frames.workspace.table_center[None])[0]
        h, w = depth.shape
        if z > 0 and 0 <= u < w and 0 <= v < h:
            return
    raise ConfigError(
        f"{where}.table_center: {np.round(frames.workspace.table_center, 3).tolist()} is in no camera's view "
        "(behind or outside every image): check the workspace and world_T_cam are in one world frame"
    )


def read_frames(folder: Path | str, size: tuple[int, int] | None = None) -> Frames:
    """Read a frames folder; ``size`` ``(width, height)`` resizes every view (with its
    intrinsics), else all views must share one size. Every problem is a one-line
    ConfigError naming the file and field."""
    folder = Path(folder)
    manifest = folder / MANIFEST
    if not manifest.is_file():
        raise ConfigError(f"{manifest}: no such file (a frames folder holds frames.json: docs/frames.md)")
    try:
        raw = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"{manifest}: not readable JSON ({err})") from None
    if not isinstance(raw, dict) or raw.get("format") != FORMAT:
        raise ConfigError(
            f"{manifest}: format: expected {FORMAT!r}, got {raw.get('format') if isinstance(raw, dict) else raw!r}"
        )
    if raw.get("version") != VERSION:
        raise ConfigError(
            f"{manifest}: version: expected {VERSION} (this vbes reads {VERSION}), got {raw.get('version')!r}"
        )
    views = raw.get("views")
    if not isinstance(views, list) or not views:
        raise ConfigError(f"{manifest}: views: expected a non-empty list of views")
    workspace = _workspace(raw.get("workspace"), f"{manifest}: workspace")
    read = [_read_view(folder, manifest, i, v, size) for i, v in enumerate(views)]
    shapes = {r[2].shape for r in read}
    if len(shapes) > 1:
        raise ConfigError(f"{manifest}: views have different sizes {sorted(shapes)}: give a size to resize them to")
    names, rgb, depth, K, pose = (list(x) for x in zip(*read, strict=True))
    frames = Frames(names, np.stack(rgb), np.stack(depth), np.stack(K), np.stack(pose), workspace, raw.get("truth", {}))
    if workspace.plane_source == "ransac":
        points = np.concatenate([geometry.unproject_depth(d, k, p) for d, k, p in zip(depth, K, pose, strict=True)])
        cams = np.stack([p[:3, 3] for p in pose])
        workspace.table_normal, workspace.table_center = _fit_table(
            points, cams, workspace.table_center, f"{manifest}: workspace"
        )
    _check_seen(frames, f"{manifest}: workspace")
    return frames


def _png_bytes(array: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format="PNG")
    return buf.getvalue()


def write_frames(
    folder: Path | str, frames: Frames, depth_format: DepthFormat = "png16", overwrite: bool = False
) -> Path:
    """Write ``frames`` as a frames folder, atomically: the files go to a temporary folder
    beside it that is renamed into place, so a reader never sees half a folder. An existing
    folder is refused unless ``overwrite``."""
    folder = Path(folder)
    if folder.exists() and not overwrite:
        raise ConfigError(f"{folder}: already exists (choose another --out, or --overwrite)")
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}.", suffix=".partial"))
    try:
        views = []
        for i, (name, rgb, depth, K, pose) in enumerate(
            zip(frames.names, frames.rgb, frames.depth, frames.intrinsics, frames.world_T_cam, strict=True)
        ):
            stem = f"view{i}-" + re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.")
            entry: dict[str, Any] = {"name": name, "color": f"{stem}-color.png"}
            (tmp / entry["color"]).write_bytes(_png_bytes(np.asarray(rgb, dtype=np.uint8)))
            if depth_format == "npy":
                entry["depth"] = f"{stem}-depth.npy"
                np.save(tmp / entry["depth"], np.asarray(depth, dtype=np.float32))
            else:
                units = np.round(np.asarray(depth, dtype=np.float64) / EXPORT_DEPTH_SCALE)
                units = np.where((units > 0) & (units < 65536), units, 0).astype(np.uint16)
                entry["depth"], entry["depth_scale"] = f"{stem}-depth.png", EXPORT_DEPTH_SCALE
                (tmp / entry["depth"]).write_bytes(_png_bytes(units))
            h, w = np.shape(depth)
            fx, fy, cx, cy = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
            entry["intrinsics"] = {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "width": int(w), "height": int(h)}
            entry["world_T_cam"] = np.asarray(pose, dtype=np.float64).tolist()
            views.append(entry)
        ws = frames.workspace
        workspace: dict[str, Any] = {"table_center": ws.table_center.tolist(), "table_normal": ws.table_normal.tolist()}
        if ws.x_axis is not None:
            workspace["x_axis"] = np.asarray(ws.x_axis).tolist()
        manifest = {"format": FORMAT, "version": VERSION, "workspace": workspace, "views": views}
        if frames.truth:
            manifest["truth"] = frames.truth
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        if folder.exists():
            old = folder.with_name(f".{folder.name}.old-{os.getpid()}")
            folder.rename(old)
            tmp.rename(folder)
            shutil.rmtree(old)
        else:
            tmp.rename(folder)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return folder
