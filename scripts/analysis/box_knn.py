"""How far does the object's box alone go? A k-nearest-neighbour selector on the GT box's
half extents (world axes): the behavior with the highest mean success over the k nearest
training scenes (ties to the one most successful in training), scored by its stored outcome
on stores where every behavior was tried. An analysis, not a baseline: it reads labels straight from the stores.

    python scripts/analysis/box_knn.py TRAIN_STORE[,TRAIN_STORE...] EVAL_STORE[:SPLIT][,...]
"""

import sys

import numpy as np

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore


def load(path: str, split: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Half extents [S,3], categories [S] and success [S,N] of the committed scenes."""
    data = SceneDataset(path, split)
    half = SceneStore.open(path).read("scenes/box_half_extents", data.scenes)
    return half, np.array(data.categories), data.labels.astype(np.float64)  # float64: the 1e-6 tie-break


def main(train: str, evaluate: str) -> None:
    parts = [load(p, "train") for p in train.split(",")]
    x_train = np.concatenate([p[0] for p in parts])
    y_train = np.concatenate([p[2] for p in parts])
    for spec in evaluate.split(","):
        path, _, split = spec.partition(":")
        x, cats, y = load(path, split or None)
        dist = ((x[:, None, :] - x_train[None]) ** 2).sum(-1)
        for k in (1, 3, 5, 10):
            pred = y_train[np.argsort(dist, 1)[:, :k]].mean(1) + 1e-6 * y_train.mean(0)
            won = y[np.arange(len(y)), pred.argmax(1)]
            per = " ".join(f"{c} {won[cats == c].sum():.0f}/{y[cats == c].max(1).sum():.0f}" for c in sorted(set(cats)))
            print(f"{spec} k={k}: selection {won.mean():.3f} oracle {y.max(1).mean():.3f} ({len(y)} scenes) | {per}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
