"""Transport catalogues: rigid food items and filled containers, split by item, with configurations.

The paper's set (4.4) has 20 rigid, 20 granular and 12 liquid items, 38 for training and 14 for
testing. Rigid items are procedural food-like family instances (fruit, loaves, buns, cartons,
cans, jars), scaled so that their narrower side fits the Panda's 8 cm grip. Granular and liquid
items are containers (cups, tumblers, jars, small bowls: :mod:`vbes.objects.containers`) whose
shape, colour and fill count are drawn per item. Items are held out per type, evenly over the
families and container kinds; a *configuration* is an item with a start yaw and the seed the
env draws its start position from (the start region belongs to the scene, not the catalogue);
configurations take the split's items in turn, round-robin over the three types.

Like :mod:`vbes.objects.catalogue`, a catalogue is fully determined by its config: item ``i`` of a
type is drawn from the seed ``(seed, crc32(type), i)``, and every item is checked by the
``Validator`` passed in (the simulator's settle check), rejected items named with their reason.
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from vbes.config import ConfigError, require
from vbes.objects.catalogue import Validator, procedural_object
from vbes.objects.collision import DecompositionConfig
from vbes.objects.containers import ContainerShape, Contents, TransportItem, capacity, container_model
from vbes.objects.families import FAMILIES

Kind = Literal["rigid", "granular", "liquid"]
KINDS: tuple[Kind, ...] = ("rigid", "granular", "liquid")
#: Per container kind: (bottom radius, top radius, height) ranges in metres (outer sizes). All fit
#: the Panda's 8 cm grip across the body; a small bowl only just.
CONTAINER_KINDS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "cup": ((0.025, 0.029), (0.029, 0.033), (0.07, 0.10)),
    "tumbler": ((0.022, 0.026), (0.030, 0.034), (0.09, 0.12)),
    "jar": ((0.028, 0.032), (0.0, 0.0), (0.08, 0.11)),
    "bowl": ((0.024, 0.028), (0.034, 0.037), (0.045, 0.06)),
}
RIGID_FAMILIES = ("fruit", "loaf", "bun", "carton", "can", "jar")
COLOURS = {"granular": (0.85, 0.65, 0.25), "liquid": (0.35, 0.55, 0.95)}


@dataclass
class TransportCatalogueConfig:
    """A named transport item set with its split and configurations (see the module docstring)."""

    name: str = "transport-small"
    kind: Literal["transport"] = "transport"
    """Tells a transport catalogue's config from an object catalogue's where both are read."""
    rigid: int = 20
    granular: int = 20
    liquid: int = 12
    test_rigid: int = 5
    test_granular: int = 5
    test_liquid: int = 4
    rigid_families: tuple[str, ...] = RIGID_FAMILIES
    container_kinds: tuple[str, ...] = tuple(CONTAINER_KINDS)
    fill: tuple[float, float] = (0.35, 0.7)
    """Fill level range of a granular or liquid item: the share of its capacity filled."""
    particle_radius: float = 0.0045
    max_particles: int = 60
    """At most this many particles per item (they cost the time: a cap keeps trials cheap)."""
    scale_range: tuple[float, float] = (0.8, 1.1)
    """Rigid items' scale range (then shrunk where the narrower side exceeds ``max_grip_width``)."""
    max_grip_width: float = 0.07
    train_configurations: int = 76
    test_configurations: int = 28
    seed: int = 0
    mass: float = 0.15
    """Mass of a rigid item or an empty container (kg)."""
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)

    def validate(self, field_name: str = "catalogue") -> None:
        for kind in KINDS:
            total, test = getattr(self, kind), getattr(self, f"test_{kind}")
            require(total >= 0, f"{field_name}.{kind}", "a count >= 0", total)
            require(
                0 <= test <= max(total - 1, 0) or total == test == 0,
                f"{field_name}.test_{kind}",
                f"a count in 0..{max(total - 1, 0)} (every type keeps a training item)",
                test,
            )
        unknown = [f for f in self.rigid_families if f not in FAMILIES]
        if unknown:
            raise ConfigError(f"{field_name}.rigid_families: unknown family {unknown[0]!r}")
        unknown = [k for k in self.container_kinds if k not in CONTAINER_KINDS]
        if unknown:
            raise ConfigError(
                f"{field_name}.container_kinds: unknown kind {unknown[0]!r} (known: {list(CONTAINER_KINDS)})"
            )
        lo, hi = self.fill
        require(0 < lo <= hi <= 1, f"{field_name}.fill", "a range 0 < lo <= hi <= 1", self.fill)
        require(self.max_particles >= 1, f"{field_name}.max_particles", "an integer >= 1", self.max_particles)
        require(self.train_configurations >= 1, f"{field_name}.train_configurations", ">= 1", self.train_configurations)
        require(self.test_configurations >= 0, f"{field_name}.test_configurations", ">= 0", self.test_configurations)


@dataclass(frozen=True)
class TransportConfiguration:
    """An item (``object``: the name collection and evaluation read), its start yaw (radians)
    and the seed of its start position; items are neither scaled nor tilted per configuration."""

    object: str
    yaw: float
    seed: int
    scale: float = 1.0
    pose: str = "upright"


@dataclass
class TransportCatalogue:
    config: TransportCatalogueConfig
    items: dict[str, TransportItem]
    split: dict[str, Literal["train", "test"]]
    rejected: dict[str, str]
    configurations: dict[str, list[TransportConfiguration]]

    def split_items(self, split: str) -> list[TransportItem]:
        return [item for name, item in self.items.items() if self.split[name] == split]

    @property
    def category_of(self) -> dict[str, str]:
        """Each item's category: its type and family or container kind (``granular/cup``)."""
        return {name: f"{item.kind}/{item.model.category}" for name, item in self.items.items()}

    def reset_options(self, conf: TransportConfiguration, xy: np.ndarray | None = None) -> dict[str, object]:
        """The transport env's reset options for a configuration (start position ``xy``, or
        drawn by the env from the episode seed)."""
        options: dict[str, object] = {"item": self.items[conf.object], "yaw": conf.yaw}
        if xy is not None:
            options["xy"] = np.asarray(xy, dtype=np.float64)
        return options


def _rng(seed: int, kind: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(kind.encode()), index])


def rigid_item(config: TransportCatalogueConfig, index: int) -> TransportItem:
    """Rigid item ``index``: its family in turn, scaled to fit the grip."""
    family = config.rigid_families[index % len(config.rigid_families)]
    obj = procedural_object(family, index // len(config.rigid_families), config.seed, config.decomposition)
    scale = float(_rng(config.seed, "rigid", index).uniform(*config.scale_range))
    narrow = float(min(obj.extents[:2]))
    scale = min(scale, config.max_grip_width / narrow)
    obj = dataclasses.replace(obj.scaled(scale), mass=config.mass)
    return TransportItem(obj.name, "rigid", obj)


def filled_item(config: TransportCatalogueConfig, kind: Kind, index: int) -> TransportItem:
    """Granular or liquid item ``index``: a container of the next kind, its shape, colour and fill drawn."""
    vessel = config.container_kinds[index % len(config.container_kinds)]
    rng = _rng(config.seed, kind, index)
    (b0, b1), (t0, t1), (h0, h1) = CONTAINER_KINDS[vessel]
    bottom = float(rng.uniform(b0, b1))
    top = bottom if t1 == 0.0 else float(rng.uniform(t0, t1))
    shape = ContainerShape(vessel, bottom, top, float(rng.uniform(h0, h1)))
    rgb = np.clip(rng.uniform(0.15, 0.9, 3), 0.0, 1.0)
    name = f"{vessel}-{kind}-s{config.seed}-{index:03d}"
    model = container_model(shape, name=name, mass=config.mass, rgba=(*(float(c) for c in rgb), 1.0))
    room = capacity(shape, config.particle_radius)
    count = max(1, min(config.max_particles, round(float(rng.uniform(*config.fill)) * room)))
    return TransportItem(name, kind, model, shape, Contents(kind, count, config.particle_radius))


def held_out(test: int) -> set[int]:
    """Which items of a type are test items: the first ``test``, so that (families and container
    kinds being assigned in turn) the test items are of as many families or kinds as can be."""
    return set(range(test))


def build_transport_catalogue(
    config: TransportCatalogueConfig, validator: Validator | None = None
) -> TransportCatalogue:
    """Make, check and split every item, then draw the configurations of each split."""
    config.validate()
    items: dict[str, TransportItem] = {}
    split: dict[str, Literal["train", "test"]] = {}
    rejected: dict[str, str] = {}
    for kind in KINDS:
        test = held_out(getattr(config, f"test_{kind}"))
        for i in range(getattr(config, kind)):
            item = rigid_item(config, i) if kind == "rigid" else filled_item(config, kind, i)
            try:
                item.validate()
            except ConfigError as err:
                rejected[item.name] = str(err)
                continue
            reason = None if validator is None else validator(item.model, "upright")
            if reason is not None:
                rejected[item.name] = reason
                continue
            items[item.name] = item
            split[item.name] = "test" if i in test else "train"
    catalogue = TransportCatalogue(config, items, split, rejected, {})
    for name, count in (("train", config.train_configurations), ("test", config.test_configurations)):
        by_kind = [[i.name for i in catalogue.split_items(name) if i.kind == kind] for kind in KINDS]
        # round-robin over the types, so that any first N configurations mix them evenly
        pool = [names[j] for j in range(max(map(len, by_kind), default=0)) for names in by_kind if j < len(names)]
        rng = np.random.default_rng([config.seed, zlib.crc32(name.encode())])
        catalogue.configurations[name] = [
            TransportConfiguration(pool[i % len(pool)], float(rng.uniform(-math.pi, math.pi)), int(rng.integers(2**31)))
            for i in range(count if pool else 0)
        ]
    return catalogue


PRESETS: dict[str, dict[str, object]] = {
    "transport-tiny": {
        "rigid": 2,
        "granular": 2,
        "liquid": 2,
        "test_rigid": 1,
        "test_granular": 1,
        "test_liquid": 1,
        "particle_radius": 0.005,
        "max_particles": 30,
        "train_configurations": 6,
        "test_configurations": 3,
    },
    "transport-small": {},
    "transport-paper": {
        "particles": (150, 250),
        "particle_radius": 0.004,
        "train_configurations": 114,
        "test_configurations": 42,
    },
}


def transport_catalogue_config(name: str) -> TransportCatalogueConfig:
    """A preset by name (``transport-tiny``, ``transport-small``, ``transport-paper``)."""
    if name not in PRESETS:
        raise ConfigError(f"catalogue {name!r}: not a transport preset ({', '.join(PRESETS)})")
    return dataclasses.replace(TransportCatalogueConfig(name=name), **PRESETS[name])  # type: ignore[arg-type]


def is_transport_config(config: dict[str, object]) -> bool:
    """Whether a catalogue config read from a file or store header is a transport one."""
    return config.get("kind") == "transport"
