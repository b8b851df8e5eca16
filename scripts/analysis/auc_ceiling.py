"""How high can success-prediction AUC and selection go on a store from what is known of each
object? Per scene, behavior b is scored by its mean success over the *other* scenes of the
same object (leave one scene out): a predictor that knows the object and how every behavior
fares on it, but nothing about this scene's scale, yaw and drop place. The same with the
configuration (the object at the same scale and yaw: only the drop place differs), with the
category in place of the object, and with the box (k nearest scenes of the store by box
half extents, other objects only). An analysis, not a baseline: it reads labels straight from the store.

    python scripts/analysis/auc_ceiling.py STORE[:SPLIT] [STORE[:SPLIT] ...]
"""

import sys

import numpy as np

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore
from vbes.selector.metrics import roc_auc


def leave_one_out(y: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """Per scene, the mean success of each behavior over the other scenes of its group (NaN alone)."""
    p = np.full_like(y, np.nan)
    for g in np.unique(groups):
        rows = np.flatnonzero(groups == g)
        if len(rows) > 1:
            total = y[rows].sum(0)
            p[rows] = (total[None] - y[rows]) / (len(rows) - 1)
    return p


def report(name: str, p: np.ndarray, y: np.ndarray) -> str:
    ok = ~np.isnan(p).any(1)
    p, y = p[ok] + 1e-6 * y.mean(0), y[ok]
    won = y[np.arange(len(y)), p.argmax(1)]
    oracle = y.max(1).mean()
    return f"{name}: AUC {roc_auc(p, y):.3f}, selection {won.mean():.3f} (oracle {oracle:.3f}, {ok.sum()} scenes)"


def main(specs: list[str]) -> None:
    for spec in specs:
        path, _, split = spec.partition(":")
        data = SceneDataset(path, split or None)
        y = data.labels.astype(np.float64)
        objects, cats = np.array(data.objects), np.array(data.categories)
        store = SceneStore.open(path)
        half = store.read("scenes/box_half_extents", data.scenes)
        confs = np.char.add(np.array(data.splits), store.read("scenes/configuration", data.scenes).astype(str))
        print(spec)
        print("  " + report("the configuration known (its other scenes)", leave_one_out(y, confs), y))
        print("  " + report("the object known (other scenes of it)", leave_one_out(y, objects), y))
        print("  " + report("the category known", leave_one_out(y, cats), y))
        dist = ((half[:, None] - half[None]) ** 2).sum(-1)
        dist[objects[:, None] == objects[None]] = np.inf  # other objects only
        for k in (3, 10):
            near = np.argsort(dist, 1)[:, :k]
            print("  " + report(f"the box known (k={k} nearest other-object scenes)", y[near].mean(1), y))


if __name__ == "__main__":
    main(sys.argv[1:])
