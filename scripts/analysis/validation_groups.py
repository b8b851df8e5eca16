"""Validation figures of `vbes selector validate --json` files by family group: the grasp
categories, the other families grasp-broad trains on, and the families it never trains on
(BROAD_VAL_FAMILIES). Selection and oracle are summed over the group's scenes; AUC is the mean
of its categories' AUCs (the JSON keeps no scores to pool).

    python scripts/analysis/validation_groups.py FIGURES.json [FIGURES.json ...]
"""

import json
import sys

import numpy as np

from vbes.objects.catalogue import BROAD_TRAIN_FAMILIES, BROAD_VAL_FAMILIES, GRASP_CATEGORIES
from vbes.stats import wilson_interval

GROUPS = {
    "grasp categories": GRASP_CATEGORIES,
    "other training families": BROAD_TRAIN_FAMILIES,
    "families never trained on": BROAD_VAL_FAMILIES,
}


def main(paths: list[str]) -> None:
    for path in paths:
        with open(path) as f:
            m = json.load(f)["metrics"]
        by = m["selection_by_category"]
        n_all = m["selection_scenes"]
        print(f"{path}: all {m['selection']:.3f} (oracle {m['oracle']:.3f}, AUC {m['auc']:.3f}, {n_all} scenes)")
        for group, cats in GROUPS.items():
            rows = [by[c] for c in cats if c in by]
            n = sum(r["scenes"] for r in rows)
            if not n:
                continue
            won = round(sum(r["selection"] * r["scenes"] for r in rows))
            oracle = sum(r["oracle"] * r["scenes"] for r in rows) / n
            lo, hi = wilson_interval(won, n)
            aucs = [r["auc"] for r in rows if r.get("auc") is not None]
            auc = f"{np.mean(aucs):.3f}" if aucs else "-"
            print(
                f"  {group:<26} selection {won / n:.3f} [{lo:.3f}, {hi:.3f}] x oracle {won / n / oracle:.3f}"
                f" (oracle {oracle:.3f}, {n} scenes), mean category AUC {auc}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
