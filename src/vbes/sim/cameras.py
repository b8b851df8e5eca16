"""Camera rigs: the paper's 30 nominal views, user lists of views, per-episode jitter.

A rig is resolved against the table-top centre into :class:`Camera` objects (intrinsics
``K`` and ``world_T_cam`` in OpenCV convention, see :mod:`vbes.geometry`); the scene adds
each as a MuJoCo camera so renders and extrinsics agree by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from vbes import geometry
from vbes.config import ConfigError, require
from vbes.sim.sensors import SensorNoiseConfig

MAX_IMAGE_SIZE = 1024


@dataclass
class ViewSpec:
    """One camera: on an orbit around ``lookat`` or, if ``world_T_cam`` is given, exactly there."""

    azimuth_deg: float = 0.0
    """Direction from the look-at point to the camera in the world x-y plane (from +x)."""
    elevation_deg: float = 40.0
    """Angle of the camera above the horizontal plane through the look-at point."""
    distance: float = 0.5
    """Distance from the look-at point to the camera (metres)."""
    lookat: tuple[float, float, float] | None = None
    """Point the camera looks at; default: the table-top centre."""
    fovy_deg: float = 45.0
    """Vertical field of view (degrees)."""
    width: int = 128
    height: int = 128
    world_T_cam: tuple[tuple[float, float, float, float], ...] | None = None
    """Explicit 4 x 4 camera pose (OpenCV frame: x right, y down, z forward)."""


@dataclass
class CameraRigConfig:
    """Which cameras exist and how each episode draws from them.

    Without ``views`` the rig is the grid ``azimuths_deg x elevations_deg`` at ``distance``
    from the table-top centre (the paper's 30 nominal views by default).
    """

    azimuths_deg: tuple[float, ...] = tuple(float(a) for a in range(0, 360, 36))
    elevations_deg: tuple[float, ...] = (20.0, 40.0, 60.0)
    distance: float = 0.5
    fovy_deg: float = 45.0
    width: int = 128
    height: int = 128
    views: tuple[ViewSpec, ...] | None = None
    """Explicit list of cameras; replaces the grid when given (an empty list is an error)."""
    views_per_episode: int = 3
    """How many rig cameras each episode draws at random (without replacement)."""
    jitter_azimuth_deg: float = 0.0
    """Per-episode uniform jitter of orbit cameras (+/- this much), 0 = nominal views."""
    jitter_elevation_deg: float = 0.0
    jitter_distance: float = 0.0
    segmentation: bool = False
    """Also render a mask of the object's pixels for every view."""
    noise: SensorNoiseConfig | None = None
    """What a real RGB-D camera does to the views (depth noise and holes, colour jitter,
    calibration error: :mod:`vbes.sim.sensors`); None: the views as rendered."""

    def view_specs(self) -> list[ViewSpec]:
        if self.views is not None:
            return list(self.views)
        return [
            ViewSpec(az, el, self.distance, None, self.fovy_deg, self.width, self.height)
            for el in self.elevations_deg
            for az in self.azimuths_deg
        ]


@dataclass(frozen=True)
class Camera:
    """A resolved pinhole camera."""

    name: str
    K: np.ndarray = field(repr=False)
    world_T_cam: np.ndarray = field(repr=False)
    width: int
    height: int
    fovy_deg: float


def _validate_spec(spec: ViewSpec, where: str) -> None:
    for name in ("width", "height"):
        value = getattr(spec, name)
        require(
            isinstance(value, int) and 0 < value <= MAX_IMAGE_SIZE,
            f"{where}.{name}",
            f"an image size in 1..{MAX_IMAGE_SIZE}",
            value,
        )
    require(0.0 < spec.fovy_deg < 180.0, f"{where}.fovy_deg", "a field of view in (0, 180)", spec.fovy_deg)
    if spec.world_T_cam is None:
        require(spec.distance > 0, f"{where}.distance", "a positive distance", spec.distance)
    else:
        pose = np.asarray(spec.world_T_cam, dtype=np.float64)
        require(geometry.is_rigid(pose), f"{where}.world_T_cam", "a rigid 4 x 4 transform", spec.world_T_cam)


def resolve_view(
    spec: ViewSpec,
    name: str,
    table_center: np.ndarray,
    d_azimuth: float = 0.0,
    d_elevation: float = 0.0,
    d_distance: float = 0.0,
) -> Camera:
    """Camera of a view spec (with optional jitter of an orbit view)."""
    K = geometry.intrinsics_from_fovy(spec.fovy_deg, spec.width, spec.height)
    if spec.world_T_cam is not None:
        pose = np.asarray(spec.world_T_cam, dtype=np.float64)
    else:
        lookat = np.asarray(spec.lookat if spec.lookat is not None else table_center, dtype=np.float64)
        eye = geometry.orbit_eye(
            lookat, spec.azimuth_deg + d_azimuth, spec.elevation_deg + d_elevation, spec.distance + d_distance
        )
        pose = geometry.look_at(eye, lookat)
    return Camera(name, K, pose, spec.width, spec.height, spec.fovy_deg)


class CameraRig:
    """The resolved, validated cameras of a :class:`CameraRigConfig`."""

    def __init__(self, config: CameraRigConfig, table_center: np.ndarray, field_name: str = "cameras"):
        self.config = config
        self.table_center = np.asarray(table_center, dtype=np.float64)
        specs = config.view_specs()
        if not specs:
            raise ConfigError(f"{field_name}.views: expected at least one camera, got an empty list")
        self.specs = specs
        self.cameras = []
        for i, spec in enumerate(specs):
            _validate_spec(spec, f"{field_name}.views[{i}]")
            cam = resolve_view(spec, f"rig/{i}", self.table_center)
            if not sees_point(cam, self.table_center):
                raise ConfigError(
                    f"{field_name}.views[{i}]: camera looks away from the table "
                    f"(the table-top centre {self.table_center.round(3).tolist()} is not in its image)"
                )
            self.cameras.append(cam)
        n = config.views_per_episode
        require(
            isinstance(n, int) and 1 <= n <= len(specs),
            f"{field_name}.views_per_episode",
            f"an integer in 1..{len(specs)} (the rig's camera count)",
            n,
        )
        for name in ("jitter_azimuth_deg", "jitter_elevation_deg", "jitter_distance"):
            value = getattr(config, name)
            require(value >= 0, f"{field_name}.{name}", "a non-negative jitter", value)

    def __len__(self) -> int:
        return len(self.cameras)

    @property
    def max_size(self) -> tuple[int, int]:
        return max(c.width for c in self.cameras), max(c.height for c in self.cameras)

    def draw(self, rng: np.random.Generator, count: int | None = None) -> list[tuple[int, Camera]]:
        """Draw ``count`` distinct rig cameras (default: views_per_episode), jittered."""
        cfg = self.config
        count = cfg.views_per_episode if count is None else count
        ids = rng.choice(len(self.cameras), size=count, replace=False)
        out = []
        for i in sorted(int(i) for i in ids):
            spec = self.specs[i]
            jitter = rng.uniform(-1.0, 1.0, size=3) * [
                cfg.jitter_azimuth_deg,
                cfg.jitter_elevation_deg,
                cfg.jitter_distance,
            ]
            cam = self.cameras[i]
            if spec.world_T_cam is None and np.any(jitter != 0):
                cam = resolve_view(spec, cam.name, self.table_center, *jitter)
            out.append((i, cam))
        return out


def sees_point(camera: Camera, point: np.ndarray) -> bool:
    """True when ``point`` is in front of the camera and inside its image."""
    u, v, z = geometry.project(camera.K, camera.world_T_cam, np.asarray(point)[None])[0]
    return bool(z > 0 and 0 <= u <= camera.width and 0 <= v <= camera.height)
