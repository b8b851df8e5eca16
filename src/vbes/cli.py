"""The ``vbes`` command line: one subcommand per job.

Errors in what the user gave (configs, options, files) print one line naming the field and
exit with status 2; nothing is left half-written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vbes.config import ConfigError


def _cmd_demo(args: argparse.Namespace) -> int:
    from vbes.demo import run_demo

    results = run_demo(Path(args.out), seed=args.seed, tasks=tuple(args.tasks))
    for r in results:
        outcome = "success" if r["success"] else "failure"
        print(
            f"{r['task']:<6} {r['object']:<8} {outcome:<8} final distance {r['final_distance_m'] * 100:5.1f} cm "
            f"after {r['steps']} steps ({r['seconds']:.1f} s)  views: {r['views']}  video: {r['video']}"
        )
    print(f"summary: {Path(args.out) / 'summary.json'}")
    return 0


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from vbes.bench.sim import bench_sim, format_results

    results = bench_sim(task=args.task, steps=args.steps, renders=args.renders, rounds=args.rounds)
    print(format_results(results))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vbes",
        description="Visually-grounded libraries of behaviors: simulation, libraries, selector, evaluation.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    demo = sub.add_parser(
        "demo",
        help="build each task's scene, render the camera rig and run one scripted episode",
        description="Build the grasp and push scenes, render all rig views (RGB, depth, projected "
        "object box), run one scripted episode per task and write a video of it.",
    )
    demo.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    demo.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    demo.add_argument("--tasks", nargs="+", choices=["grasp", "push"], default=["grasp", "push"], help="tasks to run")
    demo.set_defaults(func=_cmd_demo)

    bench = sub.add_parser("bench", help="benchmarks against baselines measured in the same run")
    bench_sub = bench.add_subparsers(dest="bench", required=True, metavar="BENCH")
    sim = bench_sub.add_parser(
        "sim",
        help="env steps/s vs bare mj_step, and 3-view RGB-D cost vs bare mujoco.Renderer",
        description="Times env.step (through gymnasium.make) against mujoco.mj_step with the same "
        "number of substeps on the same compiled model, and the env's 3-view RGB-D observation "
        "against mujoco.Renderer colour + depth calls for the same cameras. Rounds alternate "
        "baseline and vbes; medians are reported.",
    )
    sim.add_argument("--task", choices=["push", "grasp"], default="push", help="environment (default: push)")
    sim.add_argument("--steps", type=int, default=200, help="control steps per round (default: 200)")
    sim.add_argument("--renders", type=int, default=30, help="observations per round (default: 30)")
    sim.add_argument("--rounds", type=int, default=5, help="alternating rounds (default: 5)")
    sim.set_defaults(func=_cmd_bench_sim)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as err:
        print(f"vbes: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
