"""Appearance randomisation: per-episode object colours and patterns, light and table jitter.

Rendering only: nothing here touches physics, and when every option is off no random number
is drawn, so episodes are those of an env without it. Each episode's draws come after every
other draw of ``reset`` (object, goal, views), so turning appearance on changes how a scene
looks and nothing else about it. Patterns are grey cube textures (stripes, checks, dots,
noise) multiplied by the drawn colour: cube textures need no texture coordinates, so they
work on every mesh, procedural or imported.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from vbes.config import require

#: Pattern textures compiled into a scene when patterns are enabled (texture side in pixels).
PATTERN_SIZE = 64
PATTERNS = ("stripes", "fine_stripes", "checks", "fine_checks", "diagonal", "dots", "noise", "bands")


@dataclass
class AppearanceConfig:
    """How much the rendered look of a scene varies between episodes (defaults: not at all)."""

    object_colour: str = "catalogue"
    """catalogue: the object's own colour; random: a colour drawn per episode (any hue, so a
    selector cannot tell families apart by colour)."""
    pattern_probability: float = 0.0
    """Share of episodes whose object wears one of the PATTERNS (tinted by its colour)."""
    light_jitter: float = 0.0
    """The sun's and the headlight's intensities are scaled by U(1 - j, 1 + j)."""
    light_direction_jitter: float = 0.0
    """The sun's direction is tilted by up to this many degrees."""
    table_jitter: float = 0.0
    """The table's grey level moves by U(-j, j) (it stays lighter than most objects)."""

    @property
    def active(self) -> bool:
        return (
            self.object_colour != "catalogue"
            or self.pattern_probability > 0
            or self.light_jitter > 0
            or self.light_direction_jitter > 0
            or self.table_jitter > 0
        )

    def validate(self, field: str = "appearance") -> None:
        f = field
        colours = ("catalogue", "random")
        require(self.object_colour in colours, f"{f}.object_colour", " or ".join(colours), self.object_colour)
        p = self.pattern_probability
        require(0 <= p <= 1, f"{f}.pattern_probability", "a probability 0..1", p)
        require(0 <= self.light_jitter < 1, f"{f}.light_jitter", "a fraction in [0, 1)", self.light_jitter)
        deg = self.light_direction_jitter
        require(0 <= deg <= 60, f"{f}.light_direction_jitter", "degrees in [0, 60]", deg)
        require(
            0 <= self.table_jitter <= 0.3, f"{f}.table_jitter", "a grey-level change in [0, 0.3]", self.table_jitter
        )


def pattern_image(name: str, size: int = PATTERN_SIZE) -> np.ndarray:
    """A grey ``size x size x 3`` uint8 pattern (light 255, dark ~90) by name."""
    y, x = np.mgrid[0:size, 0:size]
    if name == "stripes":
        dark = (x // 8) % 2
    elif name == "fine_stripes":
        dark = (x // 3) % 2
    elif name == "checks":
        dark = ((x // 8) + (y // 8)) % 2
    elif name == "fine_checks":
        dark = ((x // 4) + (y // 4)) % 2
    elif name == "diagonal":
        dark = ((x + y) // 6) % 2
    elif name == "dots":
        dark = (((x % 10) - 5) ** 2 + ((y % 10) - 5) ** 2 < 7).astype(int)
    elif name == "noise":
        dark = (np.random.default_rng(0).random((size // 4, size // 4)) < 0.4).repeat(4, 0).repeat(4, 1)
    elif name == "bands":
        dark = (y // 16) % 2
    else:
        raise ValueError(f"pattern: expected one of {', '.join(PATTERNS)}, got {name!r}")
    grey = np.where(dark, 90, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=-1)


def add_patterns(spec: mujoco.MjSpec) -> None:
    """Compile the pattern textures and their materials (``pattern_<name>``) into a scene."""
    for name in PATTERNS:
        tex = spec.add_texture(
            name=f"pattern_{name}",
            type=mujoco.mjtTexture.mjTEXTURE_CUBE,
            width=PATTERN_SIZE,
            height=PATTERN_SIZE,
            nchannel=3,
        )
        tex.data = pattern_image(name).tobytes()
        mat = spec.add_material(name=f"pattern_{name}")
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"pattern_{name}"


@dataclass(frozen=True)
class Look:
    """The base look of a scene that the jitter is applied to (what the scene was built with)."""

    object_rgba: tuple[float, float, float, float]
    sun_diffuse: tuple[float, float, float]
    sun_dir: tuple[float, float, float]
    headlight_diffuse: tuple[float, float, float]
    headlight_ambient: tuple[float, float, float]
    table_rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Targets:
    """Model ids the appearance is written to."""

    object_geom: int
    table_geom: int
    sun: int
    patterns: tuple[int, ...]
    """Material ids of the patterns (empty: the scene was built without them)."""


def _tilt(direction: np.ndarray, degrees: float, rng: np.random.Generator) -> np.ndarray:
    """``direction`` turned by an angle up to ``degrees`` about a random perpendicular axis."""
    d = direction / np.linalg.norm(direction)
    axis = np.cross(d, rng.normal(size=3))
    axis /= max(float(np.linalg.norm(axis)), 1e-12)
    a = math.radians(rng.uniform(0.0, degrees))
    return d * math.cos(a) + np.cross(axis, d) * math.sin(a) + axis * float(axis @ d) * (1 - math.cos(a))


def apply(
    model: mujoco.MjModel, targets: Targets, look: Look, config: AppearanceConfig, rng: np.random.Generator
) -> dict[str, object]:
    """Write one episode's look into ``model`` (from ``look``, never cumulatively); returns what
    was drawn (for the episode's info). Draws nothing when the config is inactive."""
    if not config.active:
        return {}
    drawn: dict[str, object] = {}
    rgba = np.array(look.object_rgba)
    if config.object_colour == "random":
        h, s, v = rng.uniform(0, 1), rng.uniform(0.15, 0.9), rng.uniform(0.2, 0.95)
        rgba[:3] = colorsys.hsv_to_rgb(h, s, v)
    model.geom_rgba[targets.object_geom] = rgba
    drawn["object_rgb"] = [round(float(c), 4) for c in rgba[:3]]
    matid = -1
    if config.pattern_probability > 0:
        if not targets.patterns:
            raise RuntimeError("appearance: patterns asked for, but the scene was built without them")
        if rng.random() < config.pattern_probability:
            k = int(rng.integers(len(targets.patterns)))
            matid = targets.patterns[k]
            drawn["pattern"] = PATTERNS[k]
    model.geom_matid[targets.object_geom] = matid
    gain = rng.uniform(1 - config.light_jitter, 1 + config.light_jitter) if config.light_jitter else 1.0
    model.light_diffuse[targets.sun] = np.asarray(look.sun_diffuse) * gain
    model.vis.headlight.diffuse = np.asarray(look.headlight_diffuse) * gain
    model.vis.headlight.ambient = np.asarray(look.headlight_ambient) * gain
    drawn["light_gain"] = round(float(gain), 4)
    sun = np.asarray(look.sun_dir, dtype=np.float64)
    if config.light_direction_jitter:
        sun = _tilt(sun, config.light_direction_jitter, rng)
        sun = sun * np.linalg.norm(look.sun_dir)
    model.light_dir[targets.sun] = sun
    table = np.array(look.table_rgba)
    if config.table_jitter:
        table[:3] = np.clip(table[:3] + rng.uniform(-config.table_jitter, config.table_jitter), 0, 1)
    model.geom_rgba[targets.table_geom] = table
    return drawn
