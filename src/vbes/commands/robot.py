"""``vbes run``: from recorded RGB-D frames to a chosen and planned behavior, on a robot."""

from __future__ import annotations

import argparse
from pathlib import Path


def _cmd_run(args: argparse.Namespace) -> int:
    import numpy as np

    from vbes.workflows.robot_run import plan_from_frames, run_record

    goal = np.asarray(args.goal, dtype=np.float64) if args.goal else None
    gripper = np.asarray(args.gripper, dtype=np.float64) if args.gripper else None
    run = plan_from_frames(args.frames, args.checkpoint, args.library, goal, gripper, args.max_steps, args.box)
    pred = run.prediction
    c = [round(float(v), 3) for v in pred.box_center]
    print(f"object: box centre {c} ({pred.box_source}); chosen behavior: {run.behavior}")
    print(f"planned: {run.steps} control periods, {len(run.robot.rows)} poses")
    path = run_record(run, Path(args.out), args.frames, args.checkpoint)
    print(f"trajectory: {path} (poses in the frames' world)")
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``run`` to the ``vbes`` subcommands."""
    run = sub.add_parser(
        "run",
        help="frames from files -> the selector's choice -> the behavior run on a robot (end to end)",
        description="Read a frames folder (docs/frames.md), find the object and choose a behavior with the "
        "selector, and run that behavior on the robot: 'record' is a kinematic recorder that writes every "
        "commanded gripper pose and finger opening (in the frames' world) for a real controller to play; "
        "docs/real-robot.md shows how to run it on a real arm instead.",
    )
    run.add_argument("--frames", required=True, help="the frames folder (frames.json + images)")
    run.add_argument("--checkpoint", default="zoo:selector/grasp", help="selector (default zoo:selector/grasp)")
    run.add_argument("--library", default=None, help="behavior library (default: the checkpoint's)")
    run.add_argument("--robot", choices=["record"], default="record", help="the robot to run on (default record)")
    run.add_argument(
        "--out", default="trajectory.json", help="trajectory file, .json or .csv (default trajectory.json)"
    )
    run.add_argument(
        "--goal",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="goal (frames' world; grasp default: a 15 cm lift; push: required)",
    )
    run.add_argument(
        "--gripper",
        type=float,
        nargs=3,
        default=None,
        metavar=("X", "Y", "Z"),
        help="the grip's start (frames' world; default 30 cm above the object)",
    )
    run.add_argument(
        "--box",
        choices=["detector+depth", "detector", "depth"],
        default="detector+depth",
        help="where the object's box comes from (as vbes selector predict; detector for a rig calibrated no better "
        "than 1-2 cm, BENCHMARKS.md 'Sensor noise'; default detector+depth)",
    )
    run.add_argument("--max-steps", type=int, default=150, help="control periods at most (default 150, 6 s)")
    run.set_defaults(func=_cmd_run)
