"""A lazy PyTorch Dataset over the committed scenes of a store, and its collate function.

Opening reads only the small arrays (which scenes are committed, their splits, categories
and trial outcomes, from which the labels are made); each item then reads its scene's
drawn views and box from disk. The views of item ``i`` are drawn by a generator seeded with
``(seed, scene index, epoch)``: reproducible, different each epoch (:meth:`set_epoch`), and
the same whatever the DataLoader's worker count. Safe to use with DataLoader workers: the
store is reopened in each process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from vbes.behaviors.base import LibrarySpec
from vbes.config import ConfigError, from_dict, require
from vbes.data.schema import SPLITS
from vbes.data.store import SceneStore


class SceneDataset(Dataset):
    """Samples ``(views, box, labels)`` of the committed scenes of the store at ``path``.

    ``split``: None (all) or train/test; ``views``: views drawn per item (None: all);
    ``view_ids``: fixed rig camera ids for every item instead of drawing them.
    Items are dicts of numpy arrays (see :func:`collate` for batches): ``rgb`` uint8
    [S,H,W,3], ``depth`` float32 [S,H,W] metres, ``intrinsics`` float32 [S,3,3],
    ``world_T_cam`` float32 [S,4,4], ``box_center``/``box_half_extents`` float32 [3],
    ``labels`` float32 [N] (mean success of each behavior's trials on the scene),
    ``label_mask`` float32 [N] (1 where tried), ``view_ids`` int64 [S], and ``category``,
    ``object`` (str), ``scene`` (int, the store's scene index).
    """

    def __init__(
        self,
        path: str | Path,
        split: str | None = None,
        views: int | None = 3,
        seed: int = 0,
        view_ids: list[int] | None = None,
    ):
        self.path = Path(path)
        store = SceneStore.open(self.path)
        h = store.header
        self.header = h
        self.behaviors: list[str] = list(h["behaviors"])
        self.library: LibrarySpec = from_dict(LibrarySpec, h["library"], f"{self.path}: library")
        n_views = h["views"]
        require(split in (None, *SPLITS), "split", "None, 'train' or 'test'", split)
        if view_ids is not None:
            ids = [int(v) for v in view_ids]
            require(
                bool(ids) and len(set(ids)) == len(ids) and all(0 <= v < n_views for v in ids),
                "view_ids",
                f"distinct camera ids in 0..{n_views - 1}",
                view_ids,
            )
            self.view_ids: np.ndarray | None = np.array(ids, dtype=np.int64)
        else:
            self.view_ids = None
            require(views is None or 1 <= views <= n_views, "views", f"a count in 1..{n_views} (or None)", views)
        self.views = n_views if views is None else views
        self.seed = seed
        self.epoch = 0

        committed = np.array(store.committed, dtype=np.int64)
        split_of = store.read("scenes/split", committed)
        keep = committed if split is None else committed[split_of == SPLITS.index(split)]
        store.check_readable(keep)  # a deleted or truncated chunk is refused now, not mid-training
        self.scenes = keep
        self.splits = [SPLITS[int(s)] for s in store.read("scenes/split", keep)]
        self.categories = [h["categories"][int(c)] for c in store.read("scenes/category", keep)]
        self.objects = [h["objects"][int(o)] for o in store.read("scenes/object", keep)]
        behavior = store.read("trials/behavior", keep).astype(np.int64)
        success = store.read("trials/success", keep)
        n = len(self.behaviors)
        counts = np.zeros((len(keep), n), dtype=np.float64)
        wins = np.zeros((len(keep), n), dtype=np.float64)
        rows = np.repeat(np.arange(len(keep)), behavior.shape[1])
        np.add.at(counts, (rows, behavior.ravel()), 1.0)
        np.add.at(wins, (rows, behavior.ravel()), success.ravel().astype(np.float64))
        self.label_mask = (counts > 0).astype(np.float32)
        self.labels = np.divide(wins, counts, out=np.zeros_like(wins), where=counts > 0).astype(np.float32)
        self._store: SceneStore | None = None

    def __len__(self) -> int:
        return len(self.scenes)

    def set_epoch(self, epoch: int) -> None:
        """Draw other views from now on (call before each epoch; DataLoader workers see it
        if they are created per epoch, the default)."""
        self.epoch = int(epoch)

    def draw_views(self, scene: int) -> np.ndarray:
        """The rig camera ids item ``scene`` (a store scene index) uses this epoch."""
        if self.view_ids is not None:
            return self.view_ids
        rng = np.random.default_rng([self.seed, int(scene), self.epoch])
        return np.sort(rng.choice(self.header["views"], size=self.views, replace=False)).astype(np.int64)

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(f"item {i} of a dataset of {len(self)} scenes")
        i = int(i) % len(self)
        if self._store is None:
            self._store = SceneStore.open(self.path)
        st = self._store
        s = int(self.scenes[i])
        ids = self.draw_views(s)

        def per_view(name: str, dtype: type) -> np.ndarray:
            return np.asarray(st.read_views(name, s, ids), dtype=dtype)

        return {
            "rgb": per_view("scenes/rgb", np.uint8),
            "depth": per_view("scenes/depth", np.float32),
            "intrinsics": per_view("scenes/intrinsics", np.float32),
            "world_T_cam": per_view("scenes/world_T_cam", np.float32),
            "box_center": np.asarray(st.read("scenes/box_center", s), dtype=np.float32),
            "box_half_extents": np.asarray(st.read("scenes/box_half_extents", s), dtype=np.float32),
            "labels": self.labels[i].copy(),
            "label_mask": self.label_mask[i].copy(),
            "view_ids": ids.copy(),
            "category": self.categories[i],
            "object": self.objects[i],
            "scene": s,
        }

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_store"] = None
        return state


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack items into a batch: arrays and ints become tensors with a leading batch
    dimension, strings become lists (items must share the view count)."""
    if not samples:
        raise ConfigError("collate: expected at least one sample")
    out: dict[str, Any] = {}
    for key, value in samples[0].items():
        values = [s[key] for s in samples]
        if isinstance(value, np.ndarray):
            out[key] = torch.from_numpy(np.stack(values))
        elif isinstance(value, (int, np.integer)):
            out[key] = torch.tensor(values, dtype=torch.int64)
        else:
            out[key] = list(values)
    return out
