"""Two MuJoCo versions side by side: the same vbes code run by two interpreters (e.g. the
project's venv and one with another ``mujoco`` wheel), in alternating rounds so that load on a
shared machine falls on both alike.

    python scripts/analysis/compare_mujoco.py OLD_PYTHON NEW_PYTHON [--rounds 3] [--out DIR]
        [--matrix grasp-30:grasp-small:test:10] [--matrix push-scripted:push-small:test:12]

Prints, per interpreter, the MuJoCo version, the median over rounds of ``vbes bench sim``'s
rates (push and grasp: env.step, bare mj_step x substeps, the 3-view observation) with the
new/old ratios; then each ``--matrix`` (``vbes library evaluate LIBRARY --catalogue C --split S
--max-configurations N``, run once per interpreter, deterministic) with its wall time and how
many (configuration, behavior) outcomes agree between the versions.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH_ROW = re.compile(r"^(.*?)\s{2,}([\d.]+) (st/s|ms)\s+([\d.]+) (st/s|ms)\s")


def run(python: str, args: list[str]) -> str:
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = subprocess.run([python, "-m", "vbes", *args], capture_output=True, text=True, env=env, check=False)
    if out.returncode:
        raise SystemExit(f"{python} vbes {' '.join(args)}: exit {out.returncode}: {out.stderr.strip()[-500:]}")
    return out.stdout


def version(python: str) -> str:
    code = "import mujoco; print(mujoco.__version__)"
    return subprocess.run([python, "-c", code], capture_output=True, text=True, check=True).stdout.strip()


def bench_rates(text: str, task: str) -> dict[str, float]:
    """``vbes bench sim`` rows as rates (steps/s as printed; per second from ms): its baseline
    (bare MuJoCo) and vbes columns."""
    rates: dict[str, float] = {}
    for line in text.splitlines():
        m = BENCH_ROW.match(line.strip())
        if m:
            label, base, unit, mine, _ = m.groups()
            label = label.removeprefix(f"{task} ")
            per_s = (lambda v: float(v)) if unit == "st/s" else (lambda v: 1000.0 / float(v))
            what, baseline = (x.strip() for x in label.split(" vs "))
            rates[f"{task} {what} (/s)"] = per_s(mine)
            rates[f"{task} {baseline} (/s)"] = per_s(base)
    return rates


def matrix(python: str, spec: str, out: Path) -> tuple[list[list[str]], float]:
    library, catalogue, split, count = spec.split(":")
    start = time.perf_counter()
    args = ["library", "evaluate", library, "--catalogue", catalogue, "--split", split, "--workers", "1"]
    run(python, [*args, "--max-configurations", count, "--out", str(out), "--overwrite"])
    seconds = time.perf_counter() - start
    (path,) = out.glob("*/success.csv")
    with open(path) as f:
        return list(csv.reader(f)), seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("old")
    parser.add_argument("new")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--matrix", action="append", default=[], help="LIBRARY:CATALOGUE:SPLIT:CONFIGURATIONS")
    parser.add_argument("--out", default=None, help="where the matrices go (default: a temporary folder)")
    args = parser.parse_args()
    pythons = {"old": args.old, "new": args.new}
    versions = {k: version(p) for k, p in pythons.items()}
    print(f"old: {args.old} (mujoco {versions['old']}); new: {args.new} (mujoco {versions['new']})")
    samples: dict[str, dict[str, list[float]]] = {"old": {}, "new": {}}
    for r in range(args.rounds):
        for key in ("old", "new") if r % 2 == 0 else ("new", "old"):
            for task in ("push", "grasp"):
                rates = bench_rates(run(pythons[key], ["bench", "sim", "--task", task, "--rounds", "1"]), task)
                for name, value in rates.items():
                    samples[key].setdefault(name, []).append(value)
    print(f"\n{'median of ' + str(args.rounds) + ' rounds':44s} {'old':>10s} {'new':>10s}  new/old")
    for name in samples["old"]:
        old, new = (statistics.median(samples[k][name]) for k in ("old", "new"))
        print(f"{name:44s} {old:10.1f} {new:10.1f}  {new / old:5.2f}x")
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="mujoco-versions-"))
    for spec in args.matrix:
        tables, seconds = {}, {}
        for key in ("old", "new"):
            tables[key], seconds[key] = matrix(pythons[key], spec, root / key / spec.replace(":", "-"))
        head, rows_old, rows_new = tables["old"][0], tables["old"][1:], tables["new"][1:]
        first = head.index("seed") + 1
        cells = [(a[first:], b[first:]) for a, b in zip(rows_old, rows_new, strict=True)]
        same = sum(x == y for a, b in cells for x, y in zip(a, b, strict=True))
        total = sum(len(a) for a, _ in cells)
        rate = {k: sum(int(v) for row in t[1:] for v in row[first:]) / total for k, t in tables.items()}
        print(
            f"\n{spec}: {total} outcomes; agree {same}/{total} = {same / total:.3f}; success old {rate['old']:.3f}, "
            f"new {rate['new']:.3f}; wall old {seconds['old']:.0f} s, new {seconds['new']:.0f} s "
            f"(new/old {seconds['new'] / seconds['old']:.2f}x)"
        )
    print(f"\nmatrices under {root}")


if __name__ == "__main__":
    sys.exit(main())
