"""Does a library really act mirror-symmetrically in the simulator? The check behind the
selector's mirror augmentation, which labels a mirrored scene with the outcomes of each
behavior's mirror image (:func:`vbes.behaviors.base.mirror_permutation`).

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
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from vbes.behaviors.base import LibrarySpec, build_library, mirror_permutation
from vbes.config import ConfigError
from vbes.evaluation.stats import Rate

FLIP_Y = np.diag([1.0, -1.0, 1.0])


def mirrored_rotation(rotation: np.ndarray) -> np.ndarray:
    """World rotation of the mirrored object (frame mirrored too): ``M R M`` with ``M`` = y -> -y;
    a proper rotation again. ``rot_z(yaw)`` becomes ``rot_z(-yaw)``."""
    return FLIP_Y @ np.asarray(rotation, dtype=np.float64) @ FLIP_Y


@dataclass
class MirrorCheck:
    behaviors: list[str]
    perm: list[int]
    original: np.ndarray
    """configurations x behaviors, 1 = success."""
    mirrored: np.ndarray
    rerun: np.ndarray
    seconds: float

    def summary(self) -> dict[str, Any]:
        a, m, r = self.original, self.mirrored, self.rerun
        moved = np.array([j != i for i, j in enumerate(self.perm)])

        def agree(x: np.ndarray, y: np.ndarray, cols: np.ndarray) -> dict[str, float | int]:
            same = x[:, cols] == y[:, cols]
            return Rate(int(same.sum()), int(same.size)).as_dict()

        every = np.ones(len(self.perm), dtype=bool)
        return {
            "configurations": int(a.shape[0]),
            "behaviors": len(self.behaviors),
            "episodes": int(3 * a.size),
            "success": {k: Rate(int(v.sum()), int(v.size)).as_dict() for k, v in (("original", a), ("mirrored", m))},
            "agreement": {
                "mirror_image": agree(a, m[:, self.perm], every),
                "rerun": agree(a, r, every),
                "mirror_image_moved": agree(a, m[:, self.perm], moved),
                "unpermuted_moved": agree(a, m, moved),
                "rerun_moved": agree(a, r, moved),
            },
            "seconds": round(self.seconds, 1),
        }


def _check_chunk(spec_dict: dict[str, Any], catalogue_name: str, split: str, indices: list[int]) -> list[tuple]:
    """(configuration, original, mirrored, rerun) rows; runs in a worker process."""
    import gymnasium as gym

    from vbes.behaviors.evaluate import one_thread
    from vbes.behaviors.runner import run_episode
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
        mirror = {
            "object": obj.mirrored(),
            "object_tilt": mirrored_rotation(tilt),
            "object_yaw": -confs[ci].yaw,
            "object_xy": np.array([xy[0], 2.0 * table[1] - xy[1]]),
        }
        runs = [(original, ci), (mirror, ci), (original, 100_000 + ci)]
        rows.append((ci, *([int(run_episode(env, b, seed, opts).success) for b in library] for opts, seed in runs)))
    env.close()
    return rows


def check_mirror(
    spec: LibrarySpec, catalogue_name: str, split: str = "train", configurations: int = 20, workers: int = 2
) -> MirrorCheck:
    """Run the check on the first ``configurations`` of a catalogue split (3 x behaviors episodes each)."""
    from tqdm import tqdm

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
        rows = _check_chunk(spec_dict, catalogue_name, split, chunks[0])
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_check_chunk, spec_dict, catalogue_name, split, c) for c in chunks]
            for fut in tqdm(futures, desc="mirror check", unit="chunk"):
                rows += fut.result()
    rows.sort()
    if len(rows) < configurations:
        raise ConfigError(f"configurations: the {split} split has only {len(rows)}, asked for {configurations}")
    arrays = [np.array([row[k] for row in rows], dtype=np.int64) for k in (1, 2, 3)]
    return MirrorCheck([b.name for b in spec.behaviors], perm, *arrays, time.perf_counter() - start)
