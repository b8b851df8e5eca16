"""What a collection does: its config and the work plan, a pure function of both.

The plan lists every scene (which configuration, where the object is dropped, the scene
seed) and every trial of it (which behavior, which episode seed). It depends only on the
config, the catalogue and the library, never on the number of workers or the backend, so
any run of the same command produces the same store, and a resumed run knows exactly
which trials are still missing.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import zlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from vbes.behaviors.base import LibrarySpec, build_library, check_tasks
from vbes.config import ConfigError, from_dict, require, to_dict
from vbes.data.schema import SPLITS
from vbes.objects.catalogue import Catalogue, CatalogueConfig
from vbes.objects.transport_items import TransportCatalogue, TransportCatalogueConfig


@dataclass
class CollectConfig:
    """The arguments of ``vbes collect`` that decide what is collected (not how fast)."""

    catalogue: str = "grasp-small"
    """Catalogue preset or JSON file of CatalogueConfig fields."""
    library: str = "grasp-30"
    """Built-in library name or saved library spec (JSON)."""
    task: str | None = None
    """The task env, grasp, push or transport (None: the library's task)."""
    split: Literal["train", "test", "all"] = "train"
    """The configurations of this catalogue split (all: of both)."""
    behaviors_per_scene: int | None = 5
    """Distinct behaviors drawn at random for each scene (the paper's random trials);
    None (``--all-behaviors``): every behavior of the library."""
    scenes_per_configuration: int = 1
    """Scenes per catalogue configuration (each drops the object at another place)."""
    trials_per_behavior: int = 1
    """Episodes of each drawn behavior on a scene (different goals); labels are their mean."""
    max_configurations: int | None = None
    """Use only the first N configurations of each split (small runs, tests)."""
    seed: int = 0
    """Seed of the work plan: the scenes' drop places, the behaviors drawn and the episode seeds."""
    env: dict[str, Any] = field(default_factory=dict)
    """Overrides of the task env's EnvConfig (e.g. a smaller camera rig)."""

    def validate(self, where: str = "collect") -> None:
        k = self.behaviors_per_scene
        require(k is None or k >= 1, f"{where}.behaviors_per_scene", "an integer >= 1 (or all)", k)
        m, r = self.scenes_per_configuration, self.trials_per_behavior
        require(m >= 1, f"{where}.scenes_per_configuration", "an integer >= 1", m)
        require(r >= 1, f"{where}.trials_per_behavior", "an integer >= 1", r)
        n = self.max_configurations
        require(n is None or n >= 1, f"{where}.max_configurations", "an integer >= 1", n)
        require(self.seed >= 0, f"{where}.seed", "a seed >= 0", self.seed)

    def plan_fields(self) -> dict[str, Any]:
        """The fields that shape the plan (the catalogue and library are compared resolved)."""
        d = to_dict(self)
        del d["catalogue"], d["library"]
        return d


@dataclass(frozen=True)
class ScenePlan:
    """One scene and its trials (``behaviors[t]`` run with reset seed ``trial_seeds[t]``)."""

    index: int
    split: str
    configuration: int
    object: str
    category: str
    scale: float
    yaw: float
    pose: str
    xy: tuple[float, float]
    seed: int
    behaviors: tuple[int, ...]
    trial_seeds: tuple[int, ...]


@dataclass
class Resolved:
    """A collection config with everything it names loaded and checked."""

    config: CollectConfig
    catalogue_config: CatalogueConfig | TransportCatalogueConfig
    catalogue: Catalogue | TransportCatalogue
    library: LibrarySpec
    env: dict[str, Any]
    """The resolved EnvConfig as a plain dict."""
    cameras: list[str]
    image_size: tuple[int, int]
    """height, width of every camera."""
    plan: list[ScenePlan]

    @property
    def behaviors(self) -> list[str]:
        return [b.name for b in self.library.behaviors]

    @property
    def trials_per_scene(self) -> int:
        return len(self.plan[0].behaviors) if self.plan else 0

    def digest(self) -> str:
        return plan_digest(self.plan)


def splits_of(split: str) -> tuple[str, ...]:
    return SPLITS if split == "all" else (split,)


def make_plan(
    config: CollectConfig, catalogue: Catalogue, behaviors: int, table_xy: np.ndarray, object_area: np.ndarray
) -> list[ScenePlan]:
    """Every scene and trial of a collection; depends on its arguments only.

    Scene seeds come from (seed, split, configuration, scene repeat); each scene's generator
    then draws the drop position (uniform over ``object_area`` around ``table_xy``, as the
    env does), the behaviors (distinct, sorted) and one episode seed per trial repeat shared
    by all its behaviors (they meet the same goal, as in ``vbes library evaluate``).
    """
    k = behaviors if config.behaviors_per_scene is None else config.behaviors_per_scene
    require(
        k <= behaviors,
        "behaviors_per_scene",
        f"at most the library's {behaviors} behaviors",
        config.behaviors_per_scene,
    )
    plan: list[ScenePlan] = []
    for split in splits_of(config.split):
        confs = catalogue.configurations[split]  # type: ignore[index]
        if config.max_configurations is not None:
            confs = confs[: config.max_configurations]
        for ci, conf in enumerate(confs):
            for m in range(config.scenes_per_configuration):
                seq = np.random.SeedSequence([config.seed, zlib.crc32(split.encode()), ci, m])
                seed = int(seq.generate_state(1, dtype=np.uint32)[0])
                rng = np.random.default_rng(seed)
                xy = table_xy + rng.uniform(-0.5, 0.5, size=2) * object_area
                chosen = sorted(int(j) for j in rng.choice(behaviors, size=k, replace=False))
                seeds = [int(s) for s in rng.integers(0, 2**31 - 1, size=config.trials_per_behavior)]
                plan.append(
                    ScenePlan(
                        index=len(plan),
                        split=split,
                        configuration=ci,
                        object=conf.object,
                        category=catalogue.category_of[conf.object],
                        scale=float(conf.scale),
                        yaw=float(conf.yaw),
                        pose=conf.pose,
                        xy=(float(xy[0]), float(xy[1])),
                        seed=seed,
                        behaviors=tuple(j for _ in seeds for j in chosen),
                        trial_seeds=tuple(s for s in seeds for _ in chosen),
                    )
                )
    return plan


def plan_digest(plan: list[ScenePlan]) -> str:
    text = json.dumps([dataclasses.asdict(s) for s in plan], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def make_env(task: str, env: dict[str, Any]):
    """The task's env with EnvConfig overrides ``env`` (gymnasium.make, checker off)."""
    import gymnasium as gym

    from vbes.sim import ENV_IDS

    if task not in ENV_IDS:
        raise ConfigError(f"task: expected one of {sorted(ENV_IDS)}, got {task!r}")
    return gym.make(ENV_IDS[task], config=env, disable_env_checker=True)


def resolve(config: CollectConfig, workers: int | None = 1) -> Resolved:
    """Load the catalogue, library and env of ``config``, check them and build the plan."""
    from vbes.behaviors.library import library_spec
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim.settle import SettleCheck

    config = from_dict(CollectConfig, to_dict(config), "collect")
    config.validate()
    spec = library_spec(config.library)
    check_tasks(spec, f"library {config.library!r}")
    for behavior in build_library(spec):  # a missing or foreign model file fails now, before any store
        behavior.load_models()
    task = config.task or spec.task
    require(spec.task in (task, "any"), "task", f"the library's task {spec.task!r}", task)
    config.task = task
    if task == "transport":
        from vbes.objects.transport_items import build_transport_catalogue, transport_catalogue_config

        cat_config: Any = transport_catalogue_config(config.catalogue)
        catalogue: Any = build_transport_catalogue(cat_config, SettleCheck())
    else:
        cat_config = catalogue_config(config.catalogue)
        catalogue = build_catalogue(cat_config, validator=SettleCheck(), workers=workers)
    env = make_env(task, config.env)
    try:
        raw = env.unwrapped
        env_dict = to_dict(raw.config)
        cameras = raw.rig.cameras
        sizes = {(c.height, c.width) for c in cameras}
        require(len(sizes) == 1, "env.cameras", "cameras of one image size", sorted(sizes))
        if task == "transport":  # items start in the region (the env moves them off the plate)
            table = raw.config.scene.region_center[:2]
            area = np.asarray(raw.config.scene.region_size, dtype=np.float64)
        else:
            table = raw.config.scene.table_top_center[:2]
            area = np.asarray(raw.config.task.object_area, dtype=np.float64)
    finally:
        env.close()
    plan = make_plan(config, catalogue, len(spec.behaviors), table, area)
    if not plan:
        raise ConfigError(f"catalogue {config.catalogue!r}: no configurations in split {config.split!r}")
    return Resolved(config, cat_config, catalogue, spec, env_dict, [c.name for c in cameras], next(iter(sizes)), plan)
