"""Does a box fit robust to outlying points survive calibration error? Validates a selector with
the depth-fitted box taken from per-axis percentiles of its cluster instead of min/max (a patch
of ``vbes.perception.detector._bounds`` in this process only), without noise and under presets.

    MUJOCO_GL=egl python scripts/analysis/percentile_box.py runs/data/grasp-broad-val --quantile 0.05
        [--presets none,all2]
"""

import argparse
from pathlib import Path

import numpy as np

import vbes.perception.detector as detector
from vbes.selector.batches import Concat, open_data
from vbes.selector.checkpoint import load_net
from vbes.selector.validate import validate
from vbes.sim.sensors import sensor_noise


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", help="a store of held-out objects with every behavior tried")
    parser.add_argument("--checkpoint", default="zoo:selector/grasp")
    parser.add_argument("--quantile", type=float, default=0.05, help="0: min/max, as vbes does")
    parser.add_argument("--presets", default="none,all2")
    args = parser.parse_args()
    q = args.quantile
    if q > 0:

        def bounds(pts: np.ndarray, table_z: float) -> tuple[np.ndarray, np.ndarray]:
            lo, hi = np.quantile(pts, q, axis=0), np.quantile(pts, 1 - q, axis=0)
            lo[2] = table_z
            return (lo + hi) / 2, (hi - lo) / 2

        detector._bounds = bounds
    net, config, _ = load_net(Path(args.checkpoint))
    data = open_data(args.data, config.views_per_scene, config.val_fraction, config.seed, False, test_set=True)
    source = Concat([data.train, data.val])
    for preset in args.presets.split(","):
        m = validate(net, source, config, None, sensor_noise=sensor_noise(preset))
        found, iou = m["selection_refined"], m["refined_iou"]
        print(f"quantile {q} {preset}: selection, found box {found:.3f}, found-box IoU {iou:.3f}")


if __name__ == "__main__":
    main()
