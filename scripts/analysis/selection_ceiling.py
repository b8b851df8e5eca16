"""How close to the oracle can any selector get on a store? The oracle counts a scene won when
any behavior succeeded there, and with stochastic behaviors some of those are luck. From the
stored labels alone (no network), on the scenes where every behavior was tried, this prints
the oracle beside choosers that know more than a selector may:

- per object, in hindsight: the behavior best over that object's scenes, scored on the same scenes;
- per object, leave one out: the behavior best over the object's other scenes;
- per configuration, leave one out: the best over the other scenes of the same object pose
  (what the outcomes of a repeated pose allow).

    python scripts/analysis/selection_ceiling.py STORE [STORE ...] [--split test]
"""

import argparse

import numpy as np

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore
from vbes.selector.metrics import best_elsewhere, selection


def ceilings(path: str, split: str | None) -> dict[str, float]:
    """Share of the store's fully tried scenes won by each chooser, and the scene count."""
    data = SceneDataset(path, split=split)
    full = (data.label_mask > 0.5).all(1)
    won = (data.labels > 0.5)[full]
    base = selection(won.astype(float), won, np.ones_like(won), data.behaviors)  # oracle, best single
    objects = np.asarray(data.objects)[full]
    configurations = SceneStore.open(path).read("scenes/configuration", data.scenes)[full]
    hindsight = 0
    for o in np.unique(objects):
        mine = won[objects == o]
        hindsight += int(mine[:, mine.mean(0).argmax()].sum())
    per_object, n_object = best_elsewhere(won, objects)
    poses = np.array([f"{o}/{c}" for o, c in zip(objects, configurations, strict=True)])
    per_pose, n_pose = best_elsewhere(won, poses)
    n = len(won)
    return {
        "scenes": n,
        "oracle": base.get("oracle", 0.0),
        "best single": base.get("best_single", 0.0),
        "per object, hindsight": hindsight / max(n, 1),
        "per object, leave one out": per_object / max(n_object, 1),
        "per configuration, leave one out": per_pose / max(n_pose, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stores", nargs="+")
    parser.add_argument("--split", choices=["train", "test"], default=None, help="only this split (default: all)")
    args = parser.parse_args()
    for store in args.stores:
        c = ceilings(store, args.split)
        cells = [f"{k} {v:.3f} ({v / c['oracle']:.3f} x)" for k, v in c.items() if k not in ("scenes", "oracle")]
        print(f"{store}: {c['scenes']} scenes, oracle {c['oracle']:.3f}; " + "; ".join(cells))


if __name__ == "__main__":
    main()
