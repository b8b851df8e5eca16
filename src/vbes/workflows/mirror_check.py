"""Does a library really act mirror-symmetrically in the simulator? The check behind the
selector's mirror augmentation, which labels a mirrored scene with the outcomes of each
behavior's mirror image (:func:`vbes.behaviors.base.mirror_permutation`); with ``turn`` the
same check of its quarter-turn augmentation (the object turned about the vertical, each
behavior against its turned image, :func:`vbes.behaviors.base.turn_sources`).

Per configuration: every behavior on the object as drawn (``original``), every behavior on the
mirrored object at the mirrored pose and position (``mirrored``), and every behavior on the
original again with another seed (``rerun``: another goal, the noise floor of the labels
themselves). The mirror labels are as good as the data's own where ``original`` agrees with
``mirrored[:, perm]`` about as often as with ``rerun``; agreement with the unpermuted
``mirrored`` shows how much the permutation matters. The goal is drawn from the seed, so it is
not mirrored: a difference the rerun measures too.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from vbes.behaviors.base import LibrarySpec, build_library, mirror_permutation, turn_sources
from vbes.config import ConfigError
from vbes.stats import Rate

FLIP_Y = np.diag([1.0, -1.0, 1.0])


def mirrored_rotation(rotation: np.ndarray) -> np.ndarray:
    """World rotation of the mirrored object (frame mirrored too): ``M R M`` with ``M`` = y -> -y;
    a proper rotation again. ``rot_z(yaw)`` becomes ``rot_z(-yaw)``."""
    return FLIP_Y @ np.asarray(rotation, dtype=np.float64) @ FLIP_Y


@dataclass
class MirrorCheck:
    behaviors: list[str]
    perm: list[int]
    """Index of each behavior's image (mirror or turned), -1 where the library has none."""
    original: np.ndarray
    """configurations x behaviors, 1 = success."""
    mirrored: np.ndarray
    rerun: np.ndarray
    seconds: float
    turn: int = 0
    """0: the mirror image; 1-3: the object turned by that many quarter turns."""

    def summary(self) -> dict[str, Any]:
        a, m, r = self.original, self.mirrored, self.rerun
        known = np.array([j >= 0 for j in self.perm])
        moved = np.array([j != i for i, j in enumerate(self.perm)]) & known
        image = m[:, np.maximum(np.asarray(self.perm), 0)]

        def agree(x: np.ndarray, y: np.ndarray, cols: np.ndarray) -> dict[str, float | int]:
            same = x[:, cols] == y[:, cols]
            return Rate(int(same.sum()), int(same.size)).as_dict()

        name = "mirror_image" if self.turn == 0 else "turned_image"
        return {
            "transform": "mirror" if self.turn == 0 else f"turn {self.turn} x 90 deg",
            "configurations": int(a.shape[0]),
            "behaviors": len(self.behaviors),
            "episodes": int(3 * a.size),
            "success": {
                k: Rate(int(v.sum()), int(v.size)).as_dict()
                for k, v in (("original", a), ("mirrored" if self.turn == 0 else "turned", m))
            },
            "agreement": {
                name: agree(a, image, known),
                "rerun": agree(a, r, known),
                f"{name}_moved": agree(a, image, moved),
                "unpermuted_moved": agree(a, m, moved),
                "rerun_moved": agree(a, r, moved),
            },
            "seconds": round(self.seconds, 1),
        }


def _check_chunk(
    spec_dict: dict[str, Any], catalogue_name: str, split: str, indices: list[int], turn: int = 0
) -> list[tuple]:
    """(configuration, original, mirrored or turned, rerun) rows; runs in a worker process."""
    import gymnasium as gym

    from vbes.behaviors.runner import one_thread, run_episode
    from vbes.config import from_dict
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim import ENV_IDS
    from vbes.sim.settle import SettleCheck

    one_thread()
    spec = from_dict(LibrarySpec, spec_dict)
    library = build_library(spec)
    catalogue = build_catalogue(catalogue_config(catalogue_name), validator=SettleCheck(), workers=1)
    confs = catalogue.configurations[split]  # type: ignore[index]
    env = gym.make(ENV_IDS[spec.task])
    raw = env.unwrapped
    table, area = np.asarray(raw.config.scene.table_top_center), np.asarray(raw.config.task.object_area)
    rows = []
    for ci in indices:
        if ci >= len(confs):
            continue
        obj, tilt = catalogue.instantiate(confs[ci])
        xy = table[:2] + np.random.default_rng([17, ci]).uniform(-0.5, 0.5, size=2) * area
        original = {"object": obj, "object_tilt": tilt, "object_yaw": confs[ci].yaw, "object_xy": xy}
        if turn:  # the same object turned about its vertical axis where it stands
            image = {**original, "object_yaw": confs[ci].yaw + turn * math.pi / 2}
        else:
            image = {
                "object": obj.mirrored(),
                "object_tilt": mirrored_rotation(tilt),
                "object_yaw": -confs[ci].yaw,
                "object_xy": np.array([xy[0], 2.0 * table[1] - xy[1]]),
            }
        runs = [(original, ci), (image, ci), (original, 100_000 + ci)]
        rows.append((ci, *([int(run_episode(env, b, seed, opts).success) for b in library] for opts, seed in runs)))
    env.close()
    return rows


def check_mirror(
    spec: LibrarySpec,
    catalogue_name: str,
    split: str = "train",
    configurations: int = 20,
    workers: int = 2,
    turn: int = 0,
) -> MirrorCheck:
    """Run the check on the first ``configurations`` of a catalogue split (3 x behaviors episodes
    each): of the mirror image (``turn`` 0) or of the object turned by ``turn`` quarter turns."""
    from tqdm import tqdm

    if turn not in (0, 1, 2, 3):
        raise ConfigError(f"turn: expected 0 (mirror) or 1-3 quarter turns, got {turn}")
    if turn:
        perm = turn_sources(spec, -turn, f"library {spec.name!r}")
        if all(j < 0 for j in perm):
            raise ConfigError(f"library {spec.name!r}: no behavior has a turned image")
    else:
        perm = mirror_permutation(spec, f"library {spec.name!r}")
    if split not in ("train", "test"):
        raise ConfigError(f"split: expected train or test, got {split!r}")
    if configurations < 1:
        raise ConfigError(f"configurations: expected an integer >= 1, got {configurations}")
    chunks = [c for c in (list(range(configurations))[i :: max(1, workers)] for i in range(max(1, workers))) if c]
    spec_dict = dataclasses.asdict(spec)
    start = time.perf_counter()
    rows: list[tuple] = []
    if workers <= 1:
        rows = _check_chunk(spec_dict, catalogue_name, split, chunks[0], turn)
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_check_chunk, spec_dict, catalogue_name, split, c, turn) for c in chunks]
            for fut in tqdm(futures, desc="turn check" if turn else "mirror check", unit="chunk"):
                rows += fut.result()
    rows.sort()
    if len(rows) < configurations:
        raise ConfigError(f"configurations: the {split} split has only {len(rows)}, asked for {configurations}")
    arrays = [np.array([row[k] for row in rows], dtype=np.int64) for k in (1, 2, 3)]
    return MirrorCheck([b.name for b in spec.behaviors], perm, *arrays, time.perf_counter() - start, turn)
