"""Object catalogues: named, seeded object sets, instance-level train/test splits, configurations.

A catalogue is fully determined by its :class:`CatalogueConfig`: instance ``i`` of category
``c`` is generated from the seed ``(seed, crc32(c), i)`` whatever else the set contains, so
presets that share categories share meshes (and cache entries). Held-out objects are chosen
per category by instance, so no mesh is on both sides. A *configuration* is an instance x a
scale in ``scale_range`` x a rotation about z, plus a side-lying pose for the categories the
authors tilted (bus, bottle).

Every object is validated by a ``Validator`` (the simulator's settle check, passed in by the
caller so this package stays free of the simulator); failures are repaired once with a
finer decomposition and otherwise rejected with their reason, never silently kept.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import os
import zlib
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
from tqdm import tqdm

from vbes import geometry
from vbes.config import ConfigError, deep_merge, from_dict, read_json, require, to_dict
from vbes.files import atomic_write_bytes, cache_dir
from vbes.objects.collision import DecompositionConfig
from vbes.objects.families import FAMILIES
from vbes.objects.meshes import MeshError, object_stats, to_object
from vbes.objects.model import ObjectModel
from vbes.objects.real_sets import real_set_path
from vbes.objects.variety import VarietyConfig, vary

GRASP_CATEGORIES = ("bottle", "bowl", "bus", "can", "car", "plate")
PUSH_CATEGORIES = (
    "basket",
    "bowl",
    "bottle",
    "bus",
    "camera",
    "can",
    "cap",
    "car",
    "earphone",
    "keyboard",
    "knife",
    "mug",
)
Split = Literal["train", "test"]
Pose = Literal["upright", "side"]


class Validator(Protocol):
    """Checks one object in one rest pose; returns ``None`` if it is fine, else the reason."""

    key: str
    """Identifies the validator's settings (validation results are cached under it)."""

    def __call__(self, obj: ObjectModel, pose: Pose) -> str | None: ...


@dataclass
class CatalogueConfig:
    """A named object set with its split and configurations (see the module docstring)."""

    name: str = "grasp-small"
    categories: tuple[str, ...] = GRASP_CATEGORIES
    """Procedural families to draw instances from (``vbes objects list --families``)."""
    objects: int = 24
    """Procedural instances the test objects are drawn from, spread evenly over ``categories``."""
    test_objects: int = 6
    """Instances held out for testing, spread evenly over categories (each keeps >= 1 train)."""
    extra_train_objects: int = 0
    """Further instances, spread evenly over ``categories``, that all join the training split:
    the held-out choice is made among the first ``objects`` alone, so adding training objects
    keeps the test objects and their configurations."""
    train_configurations: int = 60
    test_configurations: int = 20
    scale_range: tuple[float, float] = (0.8, 1.5)
    side_fraction: float = 0.3
    """Share of configurations of tilt-able categories (bus, bottle) placed lying on the side."""
    extra_categories: tuple[str, ...] = ()
    """Further families whose instances all join the training split (never held out):
    broader training shapes that leave the test objects and configurations as they were."""
    extra_category_objects: int = 0
    """Instances of ``extra_categories``, spread evenly over them."""
    seed: int = 0
    imported: tuple[str, ...] = ()
    """Folders written by ``vbes objects import``; their objects join the pool by category."""
    imported_test: tuple[str, ...] = ()
    """Imported folders whose objects all go to the test split: a test-only set (real meshes
    that no selector trains or is tuned on)."""
    variety: VarietyConfig = field(default_factory=VarietyConfig)
    """In-family variety (vbes.objects.variety) of the procedural training instances."""
    vary_test: bool = False
    """Deform the held-out procedural instances too (off: they stay the family's shapes, so a
    preset with variety keeps its base preset's test objects)."""
    mass: float = 0.2
    """Every object's mass (kg): equal for all objects, as in the authors' code."""
    friction: tuple[float, float, float] = (1.0, 0.005, 0.0001)
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)

    def validate(self, field_name: str = "catalogue") -> None:
        f = field_name
        unknown = [c for c in self.categories if c not in FAMILIES]
        require(not unknown, f"{f}.categories", f"names of families {sorted(FAMILIES)}", unknown)
        unknown = [c for c in self.extra_categories if c not in FAMILIES]
        require(not unknown, f"{f}.extra_categories", f"names of families {sorted(FAMILIES)}", unknown)
        both = sorted(set(self.categories) & set(self.extra_categories))
        require(not both, f"{f}.extra_categories", "families not already in categories", both)
        n_extra = self.extra_category_objects
        require(n_extra >= 0, f"{f}.extra_category_objects", ">= 0", n_extra)
        require(
            bool(self.extra_categories) or not n_extra,
            f"{f}.extra_categories",
            "a family when extra_category_objects > 0",
            (),
        )
        self.variety.validate(f"{f}.variety")
        require(self.objects >= 0, f"{f}.objects", ">= 0", self.objects)
        require(bool(self.categories) or not self.objects, f"{f}.categories", "a category when objects > 0", ())
        require(0 <= self.test_objects <= self.objects, f"{f}.test_objects", "0..objects", self.test_objects)
        extra = self.extra_train_objects
        require(extra >= 0, f"{f}.extra_train_objects", ">= 0", extra)
        require(bool(self.categories) or not extra, f"{f}.categories", "a category when extra_train_objects > 0", ())
        lo, hi = self.scale_range
        require(0 < lo <= hi, f"{f}.scale_range", "0 < low <= high", self.scale_range)
        require(0 <= self.side_fraction <= 1, f"{f}.side_fraction", "a fraction 0..1", self.side_fraction)
        require(self.mass > 0, f"{f}.mass", "a mass > 0 kg", self.mass)
        require(self.train_configurations >= 0, f"{f}.train_configurations", ">= 0", self.train_configurations)
        require(self.test_configurations >= 0, f"{f}.test_configurations", ">= 0", self.test_configurations)


#: Grasp sets weigh 1 kg: at 0.2 kg, top grasps at any wrist yaw lifted long buses and cars
#: that the closing fingers had tipped onto one fingertip, so one behavior grasped most of
#: the set (grasp-small train, best single 0.633, n = 120) and selection mattered less; such
#: hanging grasps drop a 1 kg object while grasps across the object hold it (BENCHMARKS.md).
GRASP_MASS = 1.0


#: Families grasp-broad trains on beside the grasp categories: the other paper families and
#: the household ones, less BROAD_VAL_FAMILIES.
BROAD_TRAIN_FAMILIES = (
    "basket",
    "cap",
    "earphone",
    "keyboard",
    "knife",
    "mug",
    "carton",
    "cup",
    "flask",
    "fruit",
    "jar",
    "loaf",
    "spray",
    "square_bottle",
    "tub",
)
#: Families no grasp-broad selector trains on: grasp-broad-val's stand-in for shapes from
#: outside the training families.
BROAD_VAL_FAMILIES = ("bun", "camera", "jug", "tube")
#: grasp-broad's in-family variety.
BROAD_VARIETY = VarietyConfig(scale=0.2, taper=0.2, warp=0.02)


def _real(name: str, configurations: int) -> CatalogueConfig:
    return CatalogueConfig(
        f"real-{name}",
        (),
        objects=0,
        test_objects=0,
        train_configurations=0,
        test_configurations=configurations,
        imported_test=(str(real_set_path(name)),),
        mass=GRASP_MASS,
    )


def _preset(
    name: str, categories: tuple[str, ...], objects: int, test: int, train_c: int, test_c: int, mass: float = 0.2
):
    return lambda: CatalogueConfig(
        name, categories, objects, test, train_configurations=train_c, test_configurations=test_c, mass=mass
    )


#: The paper's sets and CPU-scale versions of them.
PRESETS: dict[str, Callable[[], CatalogueConfig]] = {
    "grasp-tiny": _preset("grasp-tiny", GRASP_CATEGORIES, 12, 6, 12, 6, GRASP_MASS),
    "grasp-small": _preset("grasp-small", GRASP_CATEGORIES, 24, 6, 60, 20, GRASP_MASS),
    "grasp-paper": _preset("grasp-paper", GRASP_CATEGORIES, 274, 67, 600, 200, GRASP_MASS),
    # grasp-small's recipe with 24 other instances: more training objects for the small
    # selector, none an instance of grasp-small's (its test objects stay unseen)
    "grasp-small-s1": lambda: dataclasses.replace(PRESETS["grasp-small"](), name="grasp-small-s1", seed=1),
    # grasp-small with 72 more training instances (90 in all) and 5x the training
    # configurations: the same 6 test objects and test configurations, so the small selector
    # learns from more objects and is scored on the same unseen ones (`vbes reproduce --task
    # grasp --scale small` collects this set; what more objects bring: BENCHMARKS.md).
    "grasp-small-plus": lambda: dataclasses.replace(
        PRESETS["grasp-small"](), name="grasp-small-plus", extra_train_objects=72, train_configurations=300
    ),
    # grasp-small-plus's scale with broader training shapes (the real-mesh issue): the same 6
    # test objects and test configurations, 36 extra grasp-category instances, 45 instances of
    # 15 other families (TRAIN_EXTRA_FAMILIES), all training instances deformed (variety)
    "grasp-broad": lambda: dataclasses.replace(
        PRESETS["grasp-small"](),
        name="grasp-broad",
        extra_train_objects=36,
        extra_categories=BROAD_TRAIN_FAMILIES,
        extra_category_objects=45,
        train_configurations=300,
        variety=BROAD_VARIETY,
    ),
    # validation for choosing a training mixture: unseen instances (another seed) of every
    # grasp-broad family and of 4 families grasp-broad never trains on (BROAD_VAL_FAMILIES);
    # its test split (one object per family) is what `vbes collect --split test` collects
    "grasp-broad-val": lambda: CatalogueConfig(
        "grasp-broad-val",
        GRASP_CATEGORIES + BROAD_TRAIN_FAMILIES + BROAD_VAL_FAMILIES,
        objects=50,
        test_objects=25,
        train_configurations=0,
        test_configurations=75,
        seed=11,
        mass=GRASP_MASS,
    ),
    # real meshes as test-only sets (`vbes objects import-real pybullet|robosuite` writes them):
    # pybullet's 23 importable meshes x 3 configurations, robosuite's 6 household objects x 5
    "real-pybullet": lambda: _real("pybullet", 69),
    "real-robosuite": lambda: _real("robosuite", 30),
    "push-tiny": _preset("push-tiny", ("bowl", "can", "mug", "knife"), 8, 4, 8, 4),
    "push-small": _preset("push-small", PUSH_CATEGORIES, 36, 12, 60, 20),
    "push-paper": _preset("push-paper", PUSH_CATEGORIES, 100, 25, 615, 200),
}


def catalogue_config(name_or_path: str) -> CatalogueConfig:
    """A preset by name, or a JSON file of :class:`CatalogueConfig` fields. The file may name a
    ``"preset"`` to start from: ``{"preset": "grasp-small", "seed": 1}`` is grasp-small's
    recipe with other instances (its ``name`` defaults to the file's stem)."""
    if name_or_path in PRESETS:
        config = PRESETS[name_or_path]()
    else:
        path = Path(name_or_path)
        if not path.is_file():
            raise ConfigError(f"catalogue {name_or_path!r}: not a preset ({', '.join(PRESETS)}) nor a JSON file")
        data = read_json(path)
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a JSON object of catalogue fields, got {type(data).__name__}")
        if "preset" in data:
            base = data.pop("preset")
            require(isinstance(base, str) and base in PRESETS, f"{path}.preset", f"one of {', '.join(PRESETS)}", base)
            data = deep_merge(to_dict(PRESETS[base]()), {"name": path.stem}, data)
        config = from_dict(CatalogueConfig, data, f"{path}")
    config.validate()
    return config


@dataclass(frozen=True)
class Configuration:
    """One placement of one object: which instance, how big, turned how, resting how."""

    object: str
    scale: float
    yaw: float
    pose: Pose = "upright"

    @property
    def tilt(self) -> np.ndarray:
        """Rotation applied in the object frame before the yaw (identity when upright)."""
        return pose_tilt(self.pose)


@dataclass(frozen=True)
class ObjectSpec:
    """How to make one object: a procedural instance or an imported one."""

    name: str
    category: str
    index: int = 0
    imported: str | None = None  # npz path for imported objects
    test_only: bool = False
    """Always in the test split (objects of ``imported_test``)."""


@dataclass
class Catalogue:
    config: CatalogueConfig
    objects: dict[str, ObjectModel]
    """Accepted objects by name."""
    split: dict[str, Split]
    """Train or test, for every object (accepted or not)."""
    rejected: dict[str, str]
    """Rejected object name -> reason."""
    configurations: dict[Split, list[Configuration]]
    category_of: dict[str, str]
    """Category of every object (accepted or not)."""
    repaired: tuple[str, ...] = ()
    """Objects that failed validation once and passed after a finer decomposition."""

    def split_objects(self, split: Split) -> list[ObjectModel]:
        return [o for n, o in self.objects.items() if self.split[n] == split]

    def instantiate(self, conf: Configuration) -> tuple[ObjectModel, np.ndarray]:
        """The scaled object of a configuration and its tilt (for the env's reset options)."""
        return self.objects[conf.object].scaled(conf.scale), conf.tilt

    def stats(self) -> list[dict[str, object]]:
        """Per-category statistics: counts, size range, concavity, collision pieces."""
        rows = []
        for cat in sorted({o.category for o in self.objects.values()} | {self.category_of[n] for n in self.rejected}):
            objs = [o for o in self.objects.values() if o.category == cat]
            st = [object_stats(o) for o in objs]
            lo, hi = self.config.scale_range
            sizes = [s["size"] for s in st] or [math.nan]
            pieces = [int(s["pieces"]) for s in st] or [0]
            rows.append(
                {
                    "category": cat,
                    "train": sum(self.split[o.name] == "train" for o in objs),
                    "test": sum(self.split[o.name] == "test" for o in objs),
                    "rejected": sum(self.category_of[n] == cat for n in self.rejected),
                    "size_cm": (min(sizes) * 100, max(sizes) * 100),
                    "scaled_size_cm": (min(sizes) * lo * 100, max(sizes) * hi * 100),
                    "solidity": float(np.mean([s["solidity"] for s in st])) if st else math.nan,
                    "concave": bool(st) and any(s["pieces"] > 1 for s in st),
                    "pieces": (min(pieces), float(np.mean(pieces)), max(pieces)),
                }
            )
        return rows


# ------------------------------------------------------------------------------ build
def _instance_rng(seed: int, category: str, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(category.encode()), index])


def _spread(total: int, bins: int) -> list[int]:
    return [total // bins + (1 if i < total % bins else 0) for i in range(bins)] if bins else []


def procedural_object(
    category: str,
    index: int,
    seed: int = 0,
    decomposition: DecompositionConfig | None = None,
    variety: VarietyConfig | None = None,
    **physics: object,
) -> ObjectModel:
    """Instance ``index`` of a procedural family (deterministic in ``seed``), deformed by
    ``variety`` from its own random stream (so the shape parameters and colour are those of
    the undeformed instance)."""
    family = FAMILIES[category]
    rng = _instance_rng(seed, category, index)
    mesh, _ = family.generate(rng)
    shade = rng.uniform(0.8, 1.1)
    rgb = np.clip(np.asarray(family.rgba) * shade + rng.uniform(-0.1, 0.1, 3), 0.02, 1.0)
    if variety is not None and variety.active:
        mesh = vary(mesh, np.random.default_rng([seed, zlib.crc32(category.encode()), index, 4]), variety)
    return to_object(
        mesh,
        name=f"{category}-s{seed}-{index:03d}",
        category=category,
        rgba=(*(float(c) for c in rgb), 1.0),
        source=f"family {category} instance {index}" + (" (varied)" if variety is not None and variety.active else ""),
        decomposition=decomposition,
        **physics,  # type: ignore[arg-type]
    )


def object_specs(config: CatalogueConfig, extra: bool = True) -> list[ObjectSpec]:
    """Every object of the set: the procedural instances (with the extra training ones unless
    ``extra`` is False), then the imported ones."""
    specs = []
    bins = len(config.categories)
    counts = _spread(config.objects, bins)
    extras = _spread(config.extra_train_objects, bins) if extra else [0] * bins
    for cat, n, k in zip(config.categories, counts, extras, strict=True):
        specs += [ObjectSpec(f"{cat}-s{config.seed}-{i:03d}", cat, i) for i in range(n + k)]
    if extra:
        for cat, n in zip(
            config.extra_categories, _spread(config.extra_category_objects, len(config.extra_categories)), strict=True
        ):
            specs += [ObjectSpec(f"{cat}-s{config.seed}-{i:03d}", cat, i) for i in range(n)]
    from vbes.objects.importer import read_manifest

    for folders, test_only in ((config.imported, False), (config.imported_test, True)):
        for name in folders:
            folder = Path(name).expanduser()  # "~/sets/mine" in a catalogue JSON means the home folder
            for entry in read_manifest(folder):
                path = str(folder / entry["file"])
                specs.append(ObjectSpec(entry["name"], entry["category"], imported=path, test_only=test_only))
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ConfigError(f"catalogue {config.name}: object name {dup!r} appears twice (imported sets overlap?)")
    return specs


def choose_split(config: CatalogueConfig, specs: list[ObjectSpec]) -> dict[str, Split]:
    """Held-out instances: ``test_objects`` spread over categories, drawn per category by seed
    among the specs of ``object_specs(config, extra=False)``; every other spec is training."""
    base = {s.name for s in object_specs(config, extra=False)}
    by_cat: dict[str, list[ObjectSpec]] = {}
    for s in specs:
        if s.name in base and not s.test_only:
            by_cat.setdefault(s.category, []).append(s)
    cats = sorted(by_cat)
    split: dict[str, Split] = {s.name: "test" if s.test_only else "train" for s in specs}
    wanted = _spread(config.test_objects, len(cats))
    # categories with too few instances pass their share on, so the total is kept when possible
    order = np.random.default_rng([config.seed, 1]).permutation(len(cats))
    carry = 0
    for k in order:
        members = by_cat[cats[k]]
        n = min(wanted[k] + carry, len(members) - 1)
        carry = wanted[k] + carry - max(n, 0)
        rng = np.random.default_rng([config.seed, zlib.crc32(cats[k].encode()), 2])
        for j in rng.permutation(len(members))[: max(n, 0)]:
            split[members[j].name] = "test"
    return split


def draw_configurations(
    config: CatalogueConfig, objects: list[ObjectModel], count: int, split: Split
) -> list[Configuration]:
    """``count`` configurations cycling through ``objects`` (each epoch in a fresh seeded order)."""
    if not objects or not count:
        return []
    rng = np.random.default_rng([config.seed, zlib.crc32(split.encode()), 3])
    out: list[Configuration] = []
    while len(out) < count:
        for j in rng.permutation(len(objects)):
            if len(out) == count:
                break
            obj = objects[j]
            side = len(rest_poses(obj)) > 1 and rng.random() < config.side_fraction
            scale = float(rng.uniform(*config.scale_range))
            out.append(
                Configuration(
                    obj.name,
                    round(scale, 4),
                    round(float(rng.uniform(0, 2 * math.pi)), 4),
                    "side" if side else "upright",
                )
            )
    return out


def rest_poses(obj: ObjectModel) -> list[Pose]:
    """The poses an object is placed in: upright, and lying on its side for tilt-able families."""
    tilted = obj.category in FAMILIES and FAMILIES[obj.category].tilted
    return ["upright", "side"] if tilted else ["upright"]


def pose_tilt(pose: str) -> np.ndarray:
    """Rotation of a rest pose in the object frame (applied before the yaw)."""
    if pose not in ("upright", "side"):
        raise ValueError(f"pose: expected upright or side, got {pose!r}")
    return np.eye(3) if pose == "upright" else geometry.rot_x(math.pi / 2)


def _validation_path(obj: ObjectModel, validator: Validator) -> Path:
    return cache_dir() / "validation" / f"{obj.content_hash()}-{validator.key}.json"


def _validate(obj: ObjectModel, validator: Validator) -> str | None:
    path = _validation_path(obj, validator)
    if path.exists():
        try:
            return json.loads(path.read_text())["reason"]
        except (ValueError, KeyError):
            path.unlink(missing_ok=True)
    reason = None
    for pose in rest_poses(obj):
        reason = validator(obj, pose)
        if reason is not None:
            reason = f"{pose}: {reason}"
            break
    atomic_write_bytes(path, json.dumps({"object": obj.name, "reason": reason}).encode())
    return reason


def _build_one(
    spec: ObjectSpec, config: CatalogueConfig, validator: Validator | None, held_out: bool = False
) -> tuple[str, ObjectModel | None, str | None, bool]:
    """(name, object or None, rejection reason, repaired) for one spec; runs in a worker.
    ``held_out``: the spec is a test object (varied only with ``config.vary_test``)."""
    physics = {"mass": config.mass, "friction": tuple(config.friction)}
    variety = config.variety if config.vary_test or not held_out else None
    try:
        if spec.imported is not None:
            from vbes.objects.importer import load_imported_object

            obj = dataclasses.replace(load_imported_object(Path(spec.imported)), **physics)
        else:
            obj = procedural_object(spec.category, spec.index, config.seed, config.decomposition, variety, **physics)
    except MeshError as err:
        return spec.name, None, str(err), False
    if validator is None:
        return spec.name, obj, None, False
    reason = _validate(obj, validator)
    if reason is None:
        return spec.name, obj, None, False
    if spec.imported is None:
        # repair: a finer decomposition (more, tighter pieces) fixes most contact trouble
        finer = dataclasses.replace(
            config.decomposition,
            threshold=config.decomposition.threshold / 2,
            max_pieces=config.decomposition.max_pieces + 16,
            convex_solidity=1.01,
        )
        obj = procedural_object(spec.category, spec.index, config.seed, finer, variety, **physics)
        second = _validate(obj, validator)
        if second is None:
            return spec.name, obj, None, True
        reason = f"{reason}; after repair with a finer decomposition: {second}"
    return spec.name, None, reason, False


def build_catalogue(
    config: CatalogueConfig,
    validator: Validator | None = None,
    workers: int | None = None,
    progress: bool = False,
) -> Catalogue:
    """Generate, decompose (cached) and validate (cached) every object, then split and
    draw configurations from the accepted ones."""
    config.validate()
    specs = object_specs(config)
    split = choose_split(config, specs)
    workers = max(1, min(workers or os.cpu_count() or 1, len(specs) or 1))
    results: dict[str, tuple[ObjectModel | None, str | None, bool]] = {}
    bar = tqdm(total=len(specs), desc=f"objects {config.name}", disable=not progress, unit="obj")
    if workers == 1:
        for s in specs:
            name, obj, reason, repaired = _build_one(s, config, validator, split[s.name] == "test")
            results[name] = (obj, reason, repaired)
            bar.update()
    else:
        # spawn, not fork: a forked child of a process that already holds GL contexts or torch
        # threads (vbes demo runs one task after another) can hang
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_build_one, s, config, validator, split[s.name] == "test") for s in specs]
            for fut in futures:
                name, obj, reason, repaired = fut.result()
                results[name] = (obj, reason, repaired)
                bar.update()
    bar.close()
    objects = {s.name: results[s.name][0] for s in specs if results[s.name][0] is not None}
    rejected = {s.name: results[s.name][1] or "" for s in specs if results[s.name][0] is None}
    catalogue = Catalogue(
        config=config,
        objects=objects,  # type: ignore[arg-type]
        split=split,
        rejected=rejected,
        configurations={},
        category_of={s.name: s.category for s in specs},
        repaired=tuple(n for n in objects if results[n][2]),
    )
    for name, count in (("train", config.train_configurations), ("test", config.test_configurations)):
        catalogue.configurations[name] = draw_configurations(  # type: ignore[index]
            config,
            catalogue.split_objects(name),
            count,
            name,  # type: ignore[arg-type]
        )
    return catalogue
