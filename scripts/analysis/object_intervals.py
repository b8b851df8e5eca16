"""Object-level intervals for an evaluation report written before reports had them: from its
``episodes.csv``, every row's success with its Wilson interval over episodes and its bootstrap
over objects, and V-BEs minus every row with the paired bootstrap over objects.

    python scripts/analysis/object_intervals.py REPORT/episodes.csv [--key vbes] [--rig training]
"""

import argparse
import csv

from vbes.stats import Rate, object_bootstrap, paired_object_bootstrap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("episodes")
    parser.add_argument("--key", default="vbes", help="the row the differences are taken from (default: vbes)")
    parser.add_argument("--rig", default="training", help="camera rig (default: training)")
    args = parser.parse_args()
    with open(args.episodes) as f:
        rows = list(csv.DictReader(f))
    suffix = f"@{args.rig}:success"
    keys = [c[: -len(suffix)] for c in rows[0] if c.endswith(suffix)]
    if args.key not in keys:
        raise SystemExit(f"{args.episodes}: no column {args.key}{suffix}; rows: {', '.join(keys)}")
    objects = sorted({r["object"] for r in rows})
    counts = [sum(r["object"] == o for r in rows) for o in objects]

    def wins(key: str) -> list[int]:
        return [sum(int(r[key + suffix]) for r in rows if r["object"] == o) for o in objects]

    print(f"{args.episodes}: {len(rows)} episodes of {len(objects)} objects, rig {args.rig}")
    print(f"{'row':22s} {'success [Wilson over episodes]':38s} {'[over objects]':18s} {args.key} minus row [paired]")
    for key in keys:
        w = wins(key)
        lo, hi = object_bootstrap(w, counts)
        line = f"{key:22s} {Rate(sum(w), len(rows))!s:38s} [{lo:.3f}, {hi:.3f}]"
        if key != args.key:
            d, dlo, dhi = paired_object_bootstrap(wins(args.key), w, counts)
            line += f"   {d:+.3f} [{dlo:+.3f}, {dhi:+.3f}]"
        print(line)


if __name__ == "__main__":
    main()
