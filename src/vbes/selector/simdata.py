"""Scenes rendered straight from the simulator, as items of the scene-store contract.

For development and tests before (or without) a collected store: each scene is one catalogue
configuration settled on the table and rendered from a set of rig cameras. Labels are either
*synthetic* (a seeded rule per behavior on the object's true box: a visual property the
selector can learn, and no behavior needs to run) or *library*: every behavior of the library
is run from the scene (slow: one episode per behavior and scene).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from vbes.config import ConfigError
from vbes.selector.items import DataSplits, views_from_list


@dataclass
class SimSceneConfig:
    catalogue: str = "grasp-tiny"
    library: str = "grasp-30"
    train_scenes: int = 12
    """Scenes from the catalogue's training configurations (cycled with new seeds if fewer)."""
    val_scenes: int = 6
    """Scenes from its test configurations (held-out objects)."""
    camera_ids: tuple[int, ...] | None = None
    """Rig cameras rendered per scene (default: all 30 nominal views)."""
    labels: Literal["synthetic", "library"] = "synthetic"
    tried_fraction: float = 1.0
    """Share of behaviors marked as tried per scene (1: all; the paper samples a few)."""
    seed: int = 0


class SimScenes:
    """A list of rendered scene items (all views kept; training draws from them)."""

    def __init__(self, items: list[dict[str, Any]]):
        self.items = items

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.items[index]

    @property
    def objects(self) -> list[str]:
        return [it["object"] for it in self.items]


def render_scenes(config: SimSceneConfig, split: str, count: int, progress: bool = False) -> list[dict[str, Any]]:
    """``count`` scene items from the configurations of a catalogue split (labels not set)."""
    import gymnasium as gym
    from tqdm import tqdm

    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim import ENV_IDS
    from vbes.sim.settle import SettleCheck

    catalogue = build_catalogue(catalogue_config(config.catalogue), validator=SettleCheck(), workers=1, progress=False)
    confs = catalogue.configurations[split]  # type: ignore[index]
    if not confs:
        raise ConfigError(f"catalogue {config.catalogue}: no {split} configurations to render scenes from")
    task = _library(config.library).task
    env = gym.make(ENV_IDS[task])
    cameras = list(config.camera_ids) if config.camera_ids is not None else list(range(len(env.unwrapped.rig)))
    items = []
    for k in tqdm(range(count), desc=f"render {split} scenes", disable=not progress):
        conf = confs[k % len(confs)]
        obj, tilt = catalogue.instantiate(conf)
        seed = config.seed * 1_000_003 + k + (0 if split == "train" else 500_000)
        options = {"object": obj, "object_tilt": tilt, "object_yaw": conf.yaw}
        env.reset(seed=seed, options=options)
        state = env.unwrapped.abstract_state()
        item = views_from_list(env.unwrapped.render_views(camera_ids=cameras))
        item.update(
            box_center=state.box_center.astype(np.float32),
            box_half_extents=state.box_half_extents.astype(np.float32),
            category=obj.category,
            object=conf.object,
            scene=k if split == "train" else 500_000 + k,
            seed=seed,
            options=options,
        )
        items.append(item)
    env.close()
    return items


def _library(name: str):
    from vbes.behaviors.library import library_spec

    return library_spec(name)


def synthetic_labels(items: list[dict[str, Any]], behaviors: list[str], seed: int) -> np.ndarray:
    """Per scene and behavior a success from a seeded linear rule on the true box (half-extents,
    footprint and aspect), thresholded at a per-behavior quantile so rates spread over 0.2-0.8."""
    feats = np.array(
        [
            [*it["box_half_extents"], it["box_half_extents"][2] / max(it["box_half_extents"][:2].max(), 1e-3)]
            for it in items
        ]
    )
    feats = (feats - feats.mean(0)) / (feats.std(0) + 1e-6)
    rng = np.random.default_rng(seed)
    weights = rng.normal(size=(len(behaviors), feats.shape[1]))
    quantiles = rng.uniform(0.2, 0.8, size=len(behaviors))
    proj = feats @ weights.T  # scenes x behaviors
    thresholds = np.array([np.quantile(proj[:, i], q) for i, q in enumerate(quantiles)])
    return (proj > thresholds).astype(np.float32)


def library_labels(items: list[dict[str, Any]], library: str, progress: bool = False) -> np.ndarray:
    """Run every behavior of the library from every scene (the same seed and options)."""
    import gymnasium as gym
    from tqdm import tqdm

    from vbes.behaviors.base import build_library
    from vbes.behaviors.runner import run_episode
    from vbes.sim import ENV_IDS

    spec = _library(library)
    behaviors = build_library(spec)
    env = gym.make(ENV_IDS[spec.task])
    out = np.zeros((len(items), len(behaviors)), dtype=np.float32)
    with tqdm(total=out.size, desc="run behaviors", disable=not progress) as bar:
        for i, it in enumerate(items):
            for j, behavior in enumerate(behaviors):
                out[i, j] = float(run_episode(env, behavior, it["seed"], it["options"]).success)
                bar.update()
    env.close()
    return out


def sim_splits(config: SimSceneConfig, progress: bool = False) -> DataSplits:
    """Training scenes from the catalogue's train configurations, held-out scenes from its test ones."""
    spec = _library(config.library)
    names = [b.name for b in spec.behaviors]
    train = render_scenes(config, "train", config.train_scenes, progress)
    val = render_scenes(config, "test", config.val_scenes, progress)
    items = train + val
    if config.labels == "synthetic":
        labels = synthetic_labels(items, names, config.seed)
    else:
        labels = library_labels(items, config.library, progress)
    rng = np.random.default_rng(config.seed + 1)
    for it, row in zip(items, labels, strict=True):
        it["labels"] = row
        mask = (rng.random(len(names)) < config.tried_fraction).astype(np.float32)
        mask[rng.integers(len(names))] = 1.0
        it["label_mask"] = mask
        del it["options"], it["seed"]
    return DataSplits(SimScenes(train), SimScenes(val), names, spec.name, spec)
