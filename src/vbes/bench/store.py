"""``vbes bench store``: what the store's integrity checks cost readers, against unchecked
zarr reads of the same chunks measured in the same run.

Cases (each interleaved with its baseline for several rounds, medians kept; see
:mod:`vbes.bench.timing`):

* item: one training item (3 drawn views of rgb and depth, their intrinsics and poses, the
  box) through :class:`vbes.data.SceneDataset`, which hashes each chunk against its digest
  before reading it, against the same zarr reads without any check;
* open: opening the dataset (metadata, plan arrays, commit record, the size of every chunk of
  every scene, the hashed label arrays) against reading the same small arrays unchecked;
* verify: ``vbes data verify`` of the whole store, reported per scene and in MB/s.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vbes.bench.timing import Comparison, compare
from vbes.data.collect import collect
from vbes.data.dataset import SceneDataset
from vbes.data.plan import CollectConfig
from vbes.data.store import SceneStore, disk_usage


@dataclass
class StoreBench:
    path: str
    scenes: int
    views: int
    image_size: tuple[int, int]
    bytes: int
    comparisons: list[Comparison]
    verify_seconds: float


def _raw_item(store: SceneStore, scene: int, ids: np.ndarray) -> None:
    """The zarr reads of one item, no checks (what the dataset read before digests)."""
    for name in ("scenes/rgb", "scenes/depth", "scenes/intrinsics", "scenes/world_T_cam"):
        store.array(name).get_orthogonal_selection((scene, ids))
    for name in ("scenes/box_center", "scenes/box_half_extents"):
        store.array(name)[scene]


def _raw_open(path: Path) -> None:
    store = SceneStore.open(path, check=False)
    committed = np.flatnonzero(np.asarray(store.array("scenes/committed")[:]))
    for name in ("scenes/split", "scenes/category", "scenes/object", "trials/behavior"):
        store.array(name)[:]
    store.array("trials/success").get_orthogonal_selection((committed,))


def bench_store(data: str | None = None, configurations: int = 4, rounds: int = 5) -> StoreBench:
    """Time the cases on ``data`` (a store), or on a push-tiny store collected into a temporary
    folder with the default 30-camera rig (``configurations`` per split, 2 scenes each)."""
    with tempfile.TemporaryDirectory(prefix="vbes-bench-store-") as tmp:
        path = Path(data) if data else Path(tmp) / "store"
        if not data:
            config = CollectConfig(
                catalogue="push-tiny",
                library="push-scripted",
                split="all",
                behaviors_per_scene=2,
                scenes_per_configuration=2,
                max_configurations=configurations,
            )
            collect(config, path, workers=2, progress=False)
        store = SceneStore.open(path)
        ds = SceneDataset(path, views=3)
        scenes = [int(s) for s in ds.scenes]
        draws = [(i, ds.draw_views(s)) for i, s in enumerate(scenes)]
        n = len(draws)
        state = {"k": 0}

        def checked_item() -> None:
            i, _ = draws[state["k"] % n]
            state["k"] += 1
            ds[i]

        def raw_item() -> None:
            i, ids = draws[state["k"] % n]
            _raw_item(store, scenes[i], ids)

        comparisons = [
            compare("item (3 views)", raw_item, checked_item, calls=max(n, 20), rounds=rounds, unit="item"),
            compare("open", lambda: _raw_open(path), lambda: SceneDataset(path, views=3), calls=3, rounds=rounds),
        ]
        start = time.perf_counter()
        damage, checked = SceneStore.open(path, check=False).verify()
        verify_seconds = time.perf_counter() - start
        if damage:
            raise RuntimeError(f"{path}: the benchmark store is damaged: {damage[0]}")
        h = store.header
        return StoreBench(
            str(path), checked, h["views"], (h["height"], h["width"]), disk_usage(path)[0], comparisons, verify_seconds
        )


def format_results(b: StoreBench) -> str:
    lines = [
        f"store {b.path}: {b.scenes} scenes, {b.views} views of {b.image_size[0]}x{b.image_size[1]}, "
        f"{b.bytes / 1e6:.1f} MB",
        f"{'case':<16} {'unchecked':>12} {'checked':>12} {'ratio':>7}",
    ]
    for c in b.comparisons:
        lines.append(f"{c.name:<16} {c.baseline * 1e3:>9.2f} ms {c.candidate * 1e3:>9.2f} ms {c.ratio:>6.2f}x")
    lines.append(
        f"verify (all chunks hashed): {b.verify_seconds:.2f} s, {b.verify_seconds / max(b.scenes, 1) * 1e3:.1f} ms "
        f"per scene, {b.bytes / 1e6 / max(b.verify_seconds, 1e-9):.0f} MB/s"
    )
    return "\n".join(lines)
