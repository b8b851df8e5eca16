"""What a real RGB-D camera does to the views a simulator renders perfectly: a model of a
structured-light / active-stereo depth camera, colour jitter, and extrinsic calibration error.

Depth (Khoshelham & Elberink 2012 measured Kinect's axial noise growing with z squared; active
stereo cameras such as RealSense's behave alike, since both triangulate a disparity):

* **range**: no reading beyond ``max_range_m`` (or in front of ``min_range_m``);
* **quantisation**: disparity comes in sub-pixel steps, so depth comes in steps that grow as
  ``z^2``: ``step_at_1m_m * z^2``;
* **axial noise**: Gaussian with sigma ``sigma_at_1m_m * z^2``;
* **edges**: at a depth discontinuity (a 3 x 3 neighbourhood spanning more than
  ``edge_threshold_m``) the projector's pattern is shadowed or the matching window straddles two
  surfaces: a pixel reads nothing with ``edge_hole_prob``, else with ``flying_pixel_prob`` a
  depth between the two surfaces (a "flying pixel");
* **dark and specular surfaces** return too little or saturated pattern: pixels whose colour
  luminance is below ``dark_threshold`` or above ``specular_threshold`` read nothing with
  ``dark_hole_prob``;
* **dropout**: isolated missing pixels with ``dropout_prob``.

Colour: per view a brightness offset and contrast factor (uniform, +- the given amount) and
per-pixel Gaussian noise. Calibration: each view's ``world_T_cam`` (what the selector believes)
moves by exactly ``calib_translation_m`` in a random direction and turns by exactly
``calib_rotation_deg`` about a random axis; the images stay, as when a rig is mis-calibrated.

Everything is off by default; :data:`PRESETS` names the settings the benchmarks use.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from vbes import geometry
from vbes.config import ConfigError, from_dict, require


@dataclass(frozen=True)
class SensorNoiseConfig:
    """A real camera's imperfections (all off by default; see the module docstring)."""

    max_range_m: float = 0.0
    """No depth beyond this (0: no limit)."""
    min_range_m: float = 0.0
    step_at_1m_m: float = 0.0
    """Depth quantisation step at 1 m; it grows as z^2."""
    sigma_at_1m_m: float = 0.0
    """Axial depth noise (one sigma) at 1 m; it grows as z^2."""
    edge_threshold_m: float = 0.02
    edge_hole_prob: float = 0.0
    flying_pixel_prob: float = 0.0
    dark_threshold: float = 0.0
    """Luminance in [0, 1] below which a pixel may read no depth."""
    specular_threshold: float = 1.0
    """Luminance above which (saturated highlights) a pixel may read no depth."""
    dark_hole_prob: float = 0.0
    dropout_prob: float = 0.0
    brightness: float = 0.0
    """Per-view colour offset, uniform in +- this (colour in [0, 1])."""
    contrast: float = 0.0
    """Per-view contrast factor, uniform in 1 +- this."""
    rgb_sigma: float = 0.0
    """Per-pixel colour noise (one sigma, colour in [0, 1])."""
    calib_translation_m: float = 0.0
    """Each view's pose error: exactly this far, in a random direction."""
    calib_rotation_deg: float = 0.0
    """Each view's pose error: exactly this angle, about a random axis."""

    def validate(self, field: str = "sensor_noise") -> None:
        for name in ("max_range_m", "min_range_m", "step_at_1m_m", "sigma_at_1m_m", "edge_threshold_m"):
            require(getattr(self, name) >= 0, f"{field}.{name}", "a value >= 0", getattr(self, name))
        for name in ("edge_hole_prob", "flying_pixel_prob", "dark_hole_prob", "dropout_prob"):
            require(0 <= getattr(self, name) <= 1, f"{field}.{name}", "a probability in [0, 1]", getattr(self, name))
        for name in ("brightness", "contrast", "rgb_sigma", "calib_translation_m"):
            require(getattr(self, name) >= 0, f"{field}.{name}", "a value >= 0", getattr(self, name))
        rot = self.calib_rotation_deg
        require(0 <= rot <= 180, f"{field}.calib_rotation_deg", "degrees in [0, 180]", rot)
        require(
            0 <= self.dark_threshold <= self.specular_threshold <= 1,
            f"{field}.dark_threshold",
            "0 <= dark_threshold <= specular_threshold <= 1",
            (self.dark_threshold, self.specular_threshold),
        )

    @property
    def is_off(self) -> bool:
        return self == SensorNoiseConfig()


#: A structured-light camera at the table (numbers of the order Kinect v1 / RealSense D4xx specs
#: and measurements give: ~2 mm steps and ~1.5 mm sigma at 1 m, holes at edges and dark spots).
DEPTH = SensorNoiseConfig(
    max_range_m=3.0,
    min_range_m=0.2,
    step_at_1m_m=0.002,
    sigma_at_1m_m=0.0015,
    edge_hole_prob=0.5,
    flying_pixel_prob=0.5,
    dark_threshold=0.08,
    specular_threshold=0.97,
    dark_hole_prob=0.5,
    dropout_prob=0.01,
)
_COLOUR_FIELDS = {"brightness": 0.08, "contrast": 0.15, "rgb_sigma": 0.02}
COLOUR = SensorNoiseConfig(**_COLOUR_FIELDS)
PRESETS: dict[str, SensorNoiseConfig] = {
    "none": SensorNoiseConfig(),
    "depth": DEPTH,
    "colour": COLOUR,
    "calib1": SensorNoiseConfig(calib_translation_m=0.01, calib_rotation_deg=1.0),
    "calib2": SensorNoiseConfig(calib_translation_m=0.02, calib_rotation_deg=2.0),
    "all1": replace(DEPTH, **_COLOUR_FIELDS, calib_translation_m=0.01, calib_rotation_deg=1.0),
    "all2": replace(DEPTH, **_COLOUR_FIELDS, calib_translation_m=0.02, calib_rotation_deg=2.0),
}


def sensor_noise(spec: str | SensorNoiseConfig | None, field: str = "--sensor-noise") -> SensorNoiseConfig | None:
    """A noise model from a preset name, a JSON file or inline JSON of fields; None for none."""
    if spec is None or isinstance(spec, SensorNoiseConfig):
        return spec
    if spec in PRESETS:
        config = PRESETS[spec]
    else:
        text = spec
        if not spec.lstrip().startswith("{"):
            path = Path(spec)
            if not path.is_file():
                known = ", ".join(PRESETS)
                raise ConfigError(f"{field}: expected a preset ({known}), a JSON file or JSON, got {spec!r}")
            text = path.read_text()
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as err:
            raise ConfigError(f"{field}: not valid JSON ({err.msg} at line {err.lineno})") from None
        config = from_dict(SensorNoiseConfig, raw, field)
    config.validate(field)
    return None if config.is_off else config


def _edges(depth: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel of ``H x W`` depth: whether its 3 x 3 neighbourhood (valid pixels) spans more
    than ``threshold``, and that neighbourhood's nearest and farthest depth."""
    h, w = depth.shape
    padded = np.pad(np.where(depth > 0, depth, np.nan), 1, mode="edge")
    stack = np.stack([padded[i : i + h, j : j + w] for i in range(3) for j in range(3)])
    with warnings.catch_warnings():  # a neighbourhood with no reading: NaN, then 0
        warnings.simplefilter("ignore", RuntimeWarning)
        near, far = np.nanmin(stack, axis=0), np.nanmax(stack, axis=0)
    near, far = np.nan_to_num(near), np.nan_to_num(far)
    return (far - near > threshold) & (depth > 0), near, far


def corrupt_depth(
    depth: np.ndarray, rgb: np.ndarray, config: SensorNoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """One ``H x W`` z-depth image (metres, 0 = no reading) as the camera would read it;
    ``rgb`` (``H x W x 3`` in [0, 1]) decides the dark and specular holes."""
    z = np.asarray(depth, dtype=np.float64).copy()
    valid = np.isfinite(z) & (z > 0)
    if config.max_range_m > 0:
        valid &= z <= config.max_range_m
    valid &= z >= config.min_range_m
    z = np.where(valid, z, 0.0)
    holes = np.zeros_like(valid)
    if config.edge_hole_prob > 0 or config.flying_pixel_prob > 0:
        edge, near, far = _edges(z, config.edge_threshold_m)
        hole = edge & (rng.random(z.shape) < config.edge_hole_prob)
        flying = edge & ~hole & (rng.random(z.shape) < config.flying_pixel_prob)
        z = np.where(flying, near + rng.random(z.shape) * (far - near), z)
        holes |= hole
    if config.dark_hole_prob > 0:
        lum = np.asarray(rgb, dtype=np.float64) @ np.array([0.299, 0.587, 0.114])
        odd = (lum < config.dark_threshold) | (lum > config.specular_threshold)
        holes |= odd & (rng.random(z.shape) < config.dark_hole_prob)
    if config.dropout_prob > 0:
        holes |= rng.random(z.shape) < config.dropout_prob
    if config.sigma_at_1m_m > 0:
        z = z + rng.normal(0.0, 1.0, z.shape) * config.sigma_at_1m_m * z * z
    if config.step_at_1m_m > 0:  # disparity (inverse depth) in equal steps: depth steps of ~ step z^2
        inverse = np.round(np.divide(1.0, z, out=np.zeros_like(z), where=z > 0) / config.step_at_1m_m)
        z = np.divide(1.0, inverse * config.step_at_1m_m, out=np.zeros_like(z), where=inverse > 0)
    return np.where(valid & ~holes & (z > 0), z, 0.0).astype(np.float32)


def corrupt_colour(rgb: np.ndarray, config: SensorNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """One ``H x W x 3`` colour image in [0, 1] with the view's brightness, contrast and noise."""
    out = np.asarray(rgb, dtype=np.float64)
    if config.contrast > 0 or config.brightness > 0:
        gain = 1.0 + rng.uniform(-config.contrast, config.contrast)
        offset = rng.uniform(-config.brightness, config.brightness)
        out = (out - 0.5) * gain + 0.5 + offset
    if config.rgb_sigma > 0:
        out = out + rng.normal(0.0, config.rgb_sigma, out.shape)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def pose_error(config: SensorNoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """A 4 x 4 rigid error ``E`` (the believed pose is ``world_T_cam @ E``): a turn of exactly
    ``calib_rotation_deg`` about a random axis and a shift of exactly ``calib_translation_m``
    in a random direction (both in the camera's frame)."""
    axis, shift = rng.normal(size=3), rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    shift /= np.linalg.norm(shift)
    angle = math.radians(config.calib_rotation_deg)
    rotation = geometry.quat_to_matrix(np.r_[math.cos(angle / 2), math.sin(angle / 2) * axis])
    return geometry.make_transform(rotation, config.calib_translation_m * shift)


def corrupt_views(
    rgb: np.ndarray, depth: np.ndarray, world_T_cam: np.ndarray, config: SensorNoiseConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``S`` views as the camera (and its calibration) would give them: colour ``S x H x W x 3``
    (uint8, or float in [0, 1]: returned as given), depth ``S x H x W`` and poses ``S x 4 x 4``."""
    is_uint8 = np.asarray(rgb).dtype == np.uint8
    colour = np.asarray(rgb, dtype=np.float64) / (255.0 if is_uint8 else 1.0)
    out_rgb, out_depth, out_pose = [], [], []
    for c, d, pose in zip(colour, depth, world_T_cam, strict=True):
        out_depth.append(corrupt_depth(d, c, config, rng))
        out_rgb.append(corrupt_colour(c, config, rng))
        err = pose_error(config, rng) if config.calib_translation_m > 0 or config.calib_rotation_deg > 0 else np.eye(4)
        out_pose.append(np.asarray(pose, dtype=np.float64) @ err)
    new_rgb = np.stack(out_rgb)
    new_rgb = np.round(new_rgb * 255.0).astype(np.uint8) if is_uint8 else new_rgb.astype(np.asarray(rgb).dtype)
    return new_rgb, np.stack(out_depth), np.stack(out_pose).astype(np.asarray(world_T_cam).dtype)


def episode_rng(np_random: np.random.Generator) -> np.random.Generator:
    """A generator for one episode's sensor noise, spawned from the env's seed sequence, so that
    turning the noise on leaves every other draw of the env as it was."""
    return np.random.default_rng(np_random.bit_generator.seed_seq.spawn(1)[0])  # type: ignore[attr-defined]


def sense(views: list[Any], config: SensorNoiseConfig | None, rng: np.random.Generator | None) -> list[Any]:
    """Rendered :class:`vbes.sim.render.View` s as the rig's cameras would give them (unchanged
    without a noise model)."""
    if config is None or rng is None or not views:
        return views
    rgb, depth, poses = corrupt_views(
        np.stack([v.rgb for v in views]),
        np.stack([v.depth for v in views]),
        np.stack([v.world_T_cam for v in views]),
        config,
        rng,
    )
    return [replace(v, rgb=rgb[i], depth=depth[i], world_T_cam=poses[i]) for i, v in enumerate(views)]
