"""Does a grasp's success depend on where the object stands on the table? The selector's crop is
centred on the object, so it cannot see the table position; this measures what that costs. Per
behavior, each scene's label minus the mean of the other scenes of its configuration (same
object, scale and yaw at other table positions) is fit linearly on the object's table x, y:
the slopes (success per metre) and the share of that residual's variance the position explains.

    python scripts/analysis/position_effect.py STORE
"""

import argparse

import numpy as np
from blend_labels import others_mean

from vbes.data.dataset import SceneDataset
from vbes.data.store import SceneStore


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("store")
    args = parser.parse_args()
    data = SceneDataset(args.store)
    store = SceneStore.open(args.store)
    xy = store.read("scenes/xy", data.scenes)
    configuration = store.read("scenes/configuration", data.scenes)
    if not (np.asarray(data.label_mask) > 0.5).all():
        raise SystemExit(f"{args.store}: not every behavior tried in every scene (collect with --all-behaviors)")
    y = np.asarray(data.labels, dtype=np.float64)
    residual = y - others_mean(y, np.ones_like(y), configuration)
    keep = ~np.isnan(residual[:, 0])
    design = np.c_[xy[keep] - xy[keep].mean(0), np.ones(int(keep.sum()))]
    print(
        f"{int(keep.sum())} scenes; table x {xy[:, 0].min():.3f}-{xy[:, 0].max():.3f} m, "
        f"y {xy[:, 1].min():.3f}-{xy[:, 1].max():.3f} m"
    )
    explained = []
    for j, name in enumerate(data.behaviors):
        r = residual[keep, j]
        coef, *_ = np.linalg.lstsq(design, r, rcond=None)
        spread = ((r - r.mean()) ** 2).sum()
        r2 = 1.0 - ((r - design @ coef) ** 2).sum() / spread if spread > 0 else 0.0
        explained.append(r2)
        print(f"{name:16s} success {y[:, j].mean():.2f}  per m of x {coef[0]:+.2f}, of y {coef[1]:+.2f}  R^2 {r2:.3f}")

    top = int(np.argmax(explained))
    print(f"R^2 mean {np.mean(explained):.3f}, largest {explained[top]:.3f} ({data.behaviors[top]})")


if __name__ == "__main__":
    main()
