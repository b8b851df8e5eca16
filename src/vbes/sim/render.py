"""Fast multi-view RGB-D rendering on MuJoCo's official bindings.

Unlike calling ``mujoco.Renderer`` once per camera and per modality, one scene update
serves every camera of an observation, and each camera is drawn once with colour and
depth read back from the same frame. ``MUJOCO_GL=egl`` renders headless.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from dataclasses import dataclass, field

import mujoco
import numpy as np

from vbes.sim.cameras import Camera
from vbes.sim.scene import HIDDEN_GROUP


@dataclass
class View:
    """One rendered camera view with everything needed to lift it into 3D."""

    name: str
    rgb: np.ndarray  # H x W x 3 uint8
    depth: np.ndarray  # H x W float32, z-depth in metres
    K: np.ndarray = field(repr=False)  # 3 x 3 intrinsics
    world_T_cam: np.ndarray = field(repr=False)  # 4 x 4, OpenCV camera frame
    segmentation: np.ndarray | None = field(default=None, repr=False)  # H x W bool, object pixels


def depth_from_buffer(buffer: np.ndarray, znear: float, zfar: float) -> np.ndarray:
    """Metric z-depth from MuJoCo's reversed-Z depth buffer (values in [0, 1], 0 = far)."""
    zfar32, znear32 = np.float32(zfar), np.float32(znear)
    c_coef = -(zfar32 + znear32) / (zfar32 - znear32)
    d_coef = -(np.float32(2) * zfar32 * znear32) / (zfar32 - znear32)
    c_coef = np.float32(-0.5) * c_coef - np.float32(0.5)
    d_coef = np.float32(-0.5) * d_coef
    return (d_coef / (buffer.astype(np.float64) + c_coef)).astype(np.float32)


def gl_context(width: int, height: int) -> mujoco.GLContext:
    """A GL context of the backend named by ``MUJOCO_GL`` (default ``egl``), chosen here
    rather than at ``import mujoco`` so the import order of user code does not matter."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend not in ("egl", "osmesa", "glfw"):
        raise RuntimeError(f"MUJOCO_GL: expected egl, osmesa or glfw, got {backend!r}")
    module = importlib.import_module(f"mujoco.{backend}")
    return module.GLContext(width, height)


def _free_camera(camera: Camera, distance: float = 0.5) -> mujoco.MjvCamera:
    """A MuJoCo free camera at ``camera``'s position looking along its optical axis."""
    position, forward = camera.world_T_cam[:3, 3], camera.world_T_cam[:3, 2]
    free = mujoco.MjvCamera()
    free.type = mujoco.mjtCamera.mjCAMERA_FREE
    free.lookat[:] = position + distance * forward
    free.distance = distance
    free.azimuth = float(np.degrees(np.arctan2(forward[1], forward[0])))
    free.elevation = float(np.degrees(np.arcsin(np.clip(forward[2], -1.0, 1.0))))
    return free


class MultiViewRenderer:
    """Renders several model cameras of one model from one scene update."""

    def __init__(self, model: mujoco.MjModel, max_geom: int = 2000):
        self._gl = gl_context(model.vis.global_.offwidth, model.vis.global_.offheight)
        self._gl.make_current()
        self._ctx: mujoco.MjrContext | None = None
        self._model: mujoco.MjModel | None = None
        self.option = mujoco.MjvOption()  # default: geom/site groups 0-2 visible, 3+ hidden
        self.overview_option = mujoco.MjvOption()
        self.overview_option.sitegroup[HIDDEN_GROUP] = 1
        self._max_geom = max_geom
        self.set_model(model)

    def set_model(self, model: mujoco.MjModel) -> None:
        """Point the renderer at another compiled model (reusing the GL context)."""
        self._gl.make_current()
        if self._ctx is not None:
            self._ctx.free()
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=self._max_geom)
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        extent = model.stat.extent
        self._znear = model.vis.map.znear * extent
        self._zfar = model.vis.map.zfar * extent
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED

    def render(
        self,
        data: mujoco.MjData,
        cameras: list[tuple[int, Camera]],
        segment_geom: int | None = None,
        lamp: Camera | None = None,
    ) -> list[View]:
        """Render ``(model camera id, Camera)`` pairs; a mask of ``segment_geom`` if given.

        MuJoCo places its headlight at the camera of the scene update. With ``lamp`` that is
        this fixed pose for every view, so a view's pixels do not depend on which other views
        are rendered with it; without, the first camera of the list lights them all."""
        model, scene, ctx = self._model, self._scene, self._ctx
        assert model is not None and ctx is not None
        self._gl.make_current()
        if lamp is not None:
            mujoco.mjv_updateScene(
                model, data, self.option, None, _free_camera(lamp), mujoco.mjtCatBit.mjCAT_ALL, scene
            )
        views = []
        for k, (cam_id, cam) in enumerate(cameras):
            self._cam.fixedcamid = cam_id
            if k == 0 and lamp is None:
                mujoco.mjv_updateScene(model, data, self.option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, scene)
            else:
                mujoco.mjv_updateCamera(model, data, self._cam, scene)
            rect = mujoco.MjrRect(0, 0, cam.width, cam.height)
            rgb = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
            zbuf = np.empty((cam.height, cam.width), dtype=np.float32)
            mujoco.mjr_render(rect, scene, ctx)
            mujoco.mjr_readPixels(rgb, zbuf, rect, ctx)
            seg = None
            if segment_geom is not None:
                seg = self._segment(rect, cam, segment_geom)
            views.append(
                View(
                    name=cam.name,
                    rgb=np.ascontiguousarray(rgb[::-1]),
                    depth=depth_from_buffer(zbuf[::-1], self._znear, self._zfar),
                    K=cam.K,
                    world_T_cam=cam.world_T_cam,
                    segmentation=seg,
                )
            )
        return views

    def _segment(self, rect: mujoco.MjrRect, cam: Camera, geom: int) -> np.ndarray:
        scene = self._scene
        flags = scene.flags.copy()
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            ids = np.empty((cam.height, cam.width, 3), dtype=np.uint8)
            mujoco.mjr_render(rect, scene, self._ctx)
            mujoco.mjr_readPixels(ids, None, rect, self._ctx)
        finally:
            np.copyto(scene.flags, flags)
        segid = ids[::-1].astype(np.int32)
        segid = segid[..., 0] + segid[..., 1] * 256 + segid[..., 2] * 65536
        wanted = [
            scene.geoms[i].segid + 1
            for i in range(scene.ngeom)
            if scene.geoms[i].objtype == mujoco.mjtObj.mjOBJ_GEOM and scene.geoms[i].objid == geom
        ]
        return np.isin(segid, wanted)

    def render_overview(self, data: mujoco.MjData, cam_id: int, width: int, height: int) -> np.ndarray:
        """An RGB frame from the overview camera, goal marker shown (for videos)."""
        assert self._model is not None
        self._gl.make_current()
        self._cam.fixedcamid = cam_id
        mujoco.mjv_updateScene(
            self._model, data, self.overview_option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        rect = mujoco.MjrRect(0, 0, width, height)
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        mujoco.mjr_render(rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(rgb, None, rect, self._ctx)
        return np.ascontiguousarray(rgb[::-1])

    def close(self) -> None:
        if self._ctx is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None  # type: ignore[assignment]

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()
