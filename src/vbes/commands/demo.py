"""The first jobs of the command line, for :func:`vbes.cli.build_parser` to mount: ``vbes demo``
(``vbes reproduce`` at the tiny scale for each task) and ``vbes scenes`` (each task's scene,
camera rig and one scripted episode)."""

from __future__ import annotations

import argparse
from pathlib import Path

from vbes.commands.guards import claim_out, mark_out, only, visible
from vbes.files import OVERWRITE_HELP

#: The kinds of output folders these commands write (see vbes.files.claim_folder).
SCENES_KIND = "scene check"
DEMO_KIND = "reproduce runs folder"


def scene_check(path: Path) -> bool:
    """A ``vbes scenes`` folder: summary.json and a folder per task."""
    return only(path, {"summary.json", "grasp", "push"})


def reproduce_runs(path: Path) -> bool:
    """A ``vbes demo`` folder: a ``vbes reproduce`` run folder per task and scale."""
    from vbes.files import output_kind
    from vbes.pipeline.reproduce import RUN_KIND, is_reproduce_run

    entries = visible(path)
    return bool(entries) and all(output_kind(p) == RUN_KIND or is_reproduce_run(p) for p in entries)


def _cmd_demo(args: argparse.Namespace) -> int:
    parent = claim_out(args.out or "runs/reproduce", DEMO_KIND, args.overwrite, reproduce_runs)
    mark_out(parent, DEMO_KIND)
    from vbes.commands.evaluation import print_summary
    from vbes.pipeline.reproduce import reproduce

    done = []
    for task in args.tasks:
        out = Path(args.out) / f"{task}-{args.scale}" if args.out else None
        summary, report = reproduce(
            task, args.scale, out, workers=args.workers, progress=not args.no_progress, overwrite=args.overwrite
        )
        done.append((summary, report))
    for summary, report in done:
        print()
        print_summary(summary, report)
    return 0


def _cmd_scenes(args: argparse.Namespace) -> int:
    mark_out(claim_out(args.out, SCENES_KIND, args.overwrite, scene_check), SCENES_KIND)
    from vbes.workflows.scene_check import run_demo

    results = run_demo(Path(args.out), seed=args.seed, tasks=tuple(args.tasks))
    for r in results:
        outcome = "success" if r["success"] else "failure"
        print(
            f"{r['task']:<6} {r['object']:<8} {outcome:<8} final distance {r['final_distance_m'] * 100:5.1f} cm "
            f"after {r['steps']} steps ({r['seconds']:.1f} s)  views: {r['views']}  video: {r['video']}"
        )
    print(f"summary: {Path(args.out) / 'summary.json'}")
    return 0


def _cmd_scenes_export(args: argparse.Namespace) -> int:
    from vbes.workflows.scenes import export_scene

    frames = export_scene(
        Path(args.out),
        args.depth_format,
        args.overwrite,
        catalogue=args.catalogue,
        split=args.split,
        scene=args.scene,
        task=args.task,
        cameras=args.cameras,
    )
    truth = frames.truth
    print(
        f"frames: {args.out} ({len(frames.names)} views of {truth['object']}, {truth['catalogue']} {truth['split']} "
        f"scene {truth['scene']}; true box centre {[round(v, 3) for v in truth['box_center']]})"
    )
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``demo`` and ``scenes`` (with ``scenes export``) to the ``vbes`` subcommands."""
    demo = sub.add_parser(
        "demo",
        help="the main job: vbes reproduce at the tiny scale for each task, then their tables",
        description="Runs `vbes reproduce --scale tiny` for each task (objects -> library -> data -> "
        "selector -> evaluation on unseen objects and an unseen rig -> report), resumable, and "
        "ends by printing each table and the path of its HTML report.",
    )
    demo.add_argument("--tasks", nargs="+", choices=["grasp", "push"], default=["grasp", "push"], help="tasks to run")
    demo.add_argument("--scale", choices=["tiny", "small", "paper"], default="tiny", help="preset scale (default tiny)")
    demo.add_argument("--out", default=None, help="parent folder (default runs/reproduce; TASK-SCALE under it)")
    demo.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    demo.add_argument("--workers", type=int, default=None, help="simulation workers (default: all cores)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    demo.set_defaults(func=_cmd_demo)

    scenes = sub.add_parser(
        "scenes",
        help="build each task's scene, render the camera rig and run one scripted episode",
        description="Build the grasp and push scenes, render all rig views (RGB, depth, projected "
        "object box), run one scripted episode per task and write a video of it.",
    )
    scenes.add_argument("--out", default="runs/scenes", help="output folder (default: runs/scenes)")
    scenes.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    scenes.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    scenes.add_argument("--tasks", nargs="+", choices=["grasp", "push"], default=["grasp", "push"], help="tasks")
    scenes.set_defaults(func=_cmd_scenes)
    actions = scenes.add_subparsers(dest="scenes_cmd", required=False, metavar="ACTION")
    export = actions.add_parser(
        "export",
        help="write one collection scene's RGB-D views as a frames folder (docs/frames.md)",
        description="Reset the task's env to a scene of vbes collect's plan (one scene per configuration of the "
        "catalogue split, seed 0), render it and write the views, intrinsics, camera poses and workspace in the "
        "camera-agnostic frames format that vbes selector predict --frames reads, with the object's true box.",
    )
    export.add_argument("--out", required=True, help="the frames folder to write (refused if it exists)")
    export.add_argument("--overwrite", action="store_true", help="replace an existing frames folder")
    export.add_argument("--task", choices=["grasp", "push", "transport"], default="grasp", help="task (default grasp)")
    export.add_argument("--catalogue", default="grasp-small", help="catalogue preset or JSON (default grasp-small)")
    export.add_argument("--split", choices=["train", "test"], default="test", help="catalogue split (default test)")
    export.add_argument("--scene", type=int, default=0, help="scene index in the split's plan (default 0)")
    export.add_argument(
        "--cameras",
        type=int,
        nargs="+",
        default=None,
        help="rig camera ids to render (default: the views the env draws for the scene)",
    )
    export.add_argument(
        "--depth-format",
        choices=["png16", "npy"],
        default="png16",
        help="16-bit PNG in 0.1 mm units (what RGB-D cameras write) or float32 .npy metres (exact; default png16)",
    )
    export.set_defaults(func=_cmd_scenes_export)
