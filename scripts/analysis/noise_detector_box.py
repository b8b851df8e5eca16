"""Selection with the learned detector's box under each noise preset, from a ``vbes bench
sensor-noise --json`` file, each against the first checkpoint's noise-free found-box figure
(paired 95% interval over objects).

    python scripts/analysis/noise_detector_box.py docs/results/sensor-noise-grasp/bench.json
"""

import argparse
import json

from vbes.stats import paired_object_bootstrap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench_json")
    with open(parser.parse_args().bench_json) as f:
        rows = json.load(f)["rows"]
    first = rows[0]["checkpoint"]
    reference = next(r["metrics"] for r in rows if r["checkpoint"] == first and r["preset"] == "none")
    counts = {k: v["scenes"] for k, v in reference["selection_by_object"].items()}
    objects = sorted(counts)
    base = [reference["selection_refined_wins_by_object"][o] for o in objects]
    n = [counts[o] for o in objects]
    for r in rows:
        m = r["metrics"]
        wins = [m["selection_detected_wins_by_object"][o] for o in objects]
        d, lo, hi = paired_object_bootstrap(wins, base, n)
        print(
            f"{r['checkpoint']} {r['preset']}: detector box {m['selection_detected']:.3f} "
            f"({d:+.3f} [{lo:+.3f}, {hi:+.3f}]), detector IoU {m['detector_iou']:.3f}"
        )


if __name__ == "__main__":
    main()
