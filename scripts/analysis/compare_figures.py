"""Two checkpoints on the same scenes: the difference of their selection success with a paired
bootstrap over objects (each object keeps all its scenes, both rows resampled together), and
of their AUC, from `vbes selector validate --json` files of one store.

    python scripts/analysis/compare_figures.py A.json B.json [A2.json B2.json ...]
"""

import json
import sys

from vbes.stats import paired_object_bootstrap


def load(path: str) -> dict:
    with open(path) as f:
        return json.load(f)


def main(paths: list[str]) -> None:
    for a_path, b_path in zip(paths[::2], paths[1::2], strict=True):
        a, b = load(a_path), load(b_path)
        if a["data"] != b["data"] or a["split"] != b["split"]:
            raise SystemExit(f"{a_path} and {b_path}: figures of different scenes ({a['data']} / {b['data']})")
        pa, pb = a["metrics"]["selection_by_object"], b["metrics"]["selection_by_object"]
        names = sorted(pa)
        if sorted(pb) != names:
            raise SystemExit(f"{a_path} and {b_path}: different objects")
        n = [pa[k]["scenes"] for k in names]
        wa = [round(pa[k]["selection"] * pa[k]["scenes"]) for k in names]
        wb = [round(pb[k]["selection"] * pb[k]["scenes"]) for k in names]
        d, lo, hi = paired_object_bootstrap(wa, wb, n)
        auc = a["metrics"]["auc"] - b["metrics"]["auc"]
        print(
            f"{a_path} - {b_path} on {a['data']}: selection {d:+.3f} [{lo:+.3f}, {hi:+.3f}] (paired over "
            f"{len(names)} objects, {sum(n)} scenes), AUC {auc:+.3f}"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
