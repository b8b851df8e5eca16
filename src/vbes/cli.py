"""The ``vbes`` command line: one subcommand per job.

Errors in what the user gave (configs, options, files) print one line naming the field and
exit with status 2; nothing is left half-written. Errors of the system (permissions, a full
disk, a path that is not a folder) print one line ``vbes: COMMAND: PATH: REASON`` and exit
with status 1; ``vbes --debug ...`` raises them with their traceback instead.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path

from vbes.config import ConfigError
from vbes.files import OVERWRITE_HELP

#: The kinds of output folders the commands of this module write (see vbes.files.claim_folder).
SCENES_KIND = "scene check"
OBJECTS_KIND = "object summaries folder"
LIBRARY_EVALUATION_KIND = "library evaluation"
PUSH_RUNS_KIND = "push training runs folder"
DEMO_KIND = "reproduce runs folder"


def _visible(path: Path) -> list[Path]:
    """The entries of a folder that are not hidden (markers, partial files)."""
    return [p for p in path.iterdir() if not p.name.startswith(".")]


def _only(path: Path, names: set[str]) -> bool:
    """Whether a folder holds something and only entries named ``names``."""
    entries = _visible(path)
    return bool(entries) and all(p.name in names for p in entries)


def _claim_out(out: str | Path, kind: str, overwrite: bool, recognise: Callable[[Path], bool]) -> Path:
    """Refuse an ``--out`` that holds something other than a ``kind`` (one line, status 2)."""
    from vbes.files import claim_folder

    return claim_folder(Path(out), kind, overwrite=overwrite, recognise=recognise)


def _mark_out(out: str | Path, kind: str) -> None:
    """Create ``out`` and record that it holds a ``kind``."""
    from vbes.files import mark_folder

    Path(out).mkdir(parents=True, exist_ok=True)
    mark_folder(Path(out), kind)


def _scene_check(path: Path) -> bool:
    """A ``vbes scenes`` folder: summary.json and a folder per task."""
    return _only(path, {"summary.json", "grasp", "push"})


def _object_summaries(path: Path) -> bool:
    """A ``vbes objects build`` folder: NAME/catalogue.json per catalogue (and the gallery PNG)."""
    entries = _visible(path)
    return bool(entries) and all((p / "catalogue.json").is_file() or p.suffix == ".png" for p in entries)


def _library_evaluations(path: Path) -> bool:
    """A ``vbes library evaluate`` folder: a folder with success.csv per evaluation."""
    entries = _visible(path)
    return bool(entries) and all((p / "success.csv").is_file() for p in entries)


def _push_runs(path: Path) -> bool:
    """A train-push runs folder: NAME/config.json per run, and library.json of train-push-library."""
    entries = _visible(path)
    return bool(entries) and all((p / "config.json").is_file() or p.name == "library.json" for p in entries)


def _reproduce_runs(path: Path) -> bool:
    """A ``vbes demo`` folder: a ``vbes reproduce`` run folder per task and scale."""
    from vbes.files import output_kind
    from vbes.pipeline.reproduce import RUN_KIND, is_reproduce_run

    entries = _visible(path)
    return bool(entries) and all(output_kind(p) == RUN_KIND or is_reproduce_run(p) for p in entries)


def _cmd_demo(args: argparse.Namespace) -> int:
    parent = _claim_out(args.out or "runs/reproduce", DEMO_KIND, args.overwrite, _reproduce_runs)
    _mark_out(parent, DEMO_KIND)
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
    _mark_out(_claim_out(args.out, SCENES_KIND, args.overwrite, _scene_check), SCENES_KIND)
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


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from vbes.bench.sim import bench_sim, format_results

    results = bench_sim(task=args.task, steps=args.steps, renders=args.renders, rounds=args.rounds)
    print(format_results(results))
    return 0


def _catalogue(name: str, args: argparse.Namespace, progress: bool = True):
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim.settle import SettleCheck

    config = catalogue_config(name)
    validator = None if getattr(args, "no_validate", False) else SettleCheck()
    return build_catalogue(config, validator=validator, workers=args.workers, progress=progress)


def _cmd_objects_list(args: argparse.Namespace) -> int:
    from vbes.objects.families import FAMILIES
    from vbes.objects.report import format_stats

    if args.families:
        for name, fam in FAMILIES.items():
            doc = (fam.generate.__doc__ or "").strip().splitlines()[0]
            print(f"{name:<10} {'(also lying on its side) ' if fam.tilted else ''}{doc}")
        return 0
    for name in args.catalogues:
        print(format_stats(_catalogue(name, args, progress=False)))
    return 0


def _cmd_objects_build(args: argparse.Namespace) -> int:
    import json
    import time

    from vbes.files import atomic_write_bytes
    from vbes.objects.report import format_stats

    _claim_out(args.out, OBJECTS_KIND, args.overwrite, _object_summaries)
    for name in args.catalogues:
        start = time.perf_counter()
        catalogue = _catalogue(name, args)
        seconds = time.perf_counter() - start
        print(format_stats(catalogue))
        print(f"built {catalogue.config.name} in {seconds:.1f} s with {args.workers or 'all'} workers")
        out = Path(args.out) / catalogue.config.name / "catalogue.json"
        summary = {
            "name": catalogue.config.name,
            "seed": catalogue.config.seed,
            "build_seconds": round(seconds, 2),
            "stats": catalogue.stats(),
            "split": catalogue.split,
            "rejected": catalogue.rejected,
            "repaired": list(catalogue.repaired),
            "configurations": {k: [c.__dict__ for c in v] for k, v in catalogue.configurations.items()},
        }
        _mark_out(args.out, OBJECTS_KIND)
        atomic_write_bytes(out, json.dumps(summary, indent=1).encode())
        print(f"summary: {out}")
    return 0


def _cmd_objects_import(args: argparse.Namespace) -> int:
    from vbes.objects.importer import ImportConfig, import_meshes, units_note
    from vbes.sim.settle import SettleCheck

    config = ImportConfig(
        name=args.name,
        units=args.units,
        up_axis=args.up_axis,
        rest=args.rest,
        size_range=tuple(args.size_range),
        root_category=args.category,
        remesh_open=not args.no_remesh,
    )
    validator = None if args.no_validate else SettleCheck()
    report = import_meshes(Path(args.dir), Path(args.out), config, validator, overwrite=args.overwrite)
    for e in report.accepted:
        print(f"imported {e['name']:<28} {e['category']:<10} {e['size_m'] * 100:5.1f} cm  {e['pieces']:>2} pieces")
        note = units_note(e)
        if note:
            print(f"         {note}")
    for e in report.rejected:
        print(f"rejected {e['reason']}")
    where = report.out if report.written else f"nothing written, {report.out} left as it was"
    print(f"{len(report.accepted)} imported, {len(report.rejected)} rejected -> {where}")
    return 0 if report.accepted else 1


def _cmd_objects_gallery(args: argparse.Namespace) -> int:
    from vbes.sim.gallery import gallery

    catalogue = _catalogue(args.catalogue, args)
    rows: dict[str, list] = {}
    for name, obj in catalogue.objects.items():
        if args.split == "all" or catalogue.split[name] == args.split:
            rows.setdefault(obj.category, []).append(obj)
    out = gallery(rows, Path(args.out), columns=args.columns, size=args.size, title=f"catalogue {args.catalogue}")
    print(f"gallery: {out} ({sum(min(len(v), args.columns) for v in rows.values())} objects)")
    return 0


def _cmd_objects_settle(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from vbes.objects.catalogue import rest_poses
    from vbes.sim.settle import SettleCheck

    check = SettleCheck()
    for name in args.catalogues:
        catalogue = _catalogue(name, args, progress=False)
        rows: dict[str, list] = {}
        for obj in tqdm(list(catalogue.objects.values()), desc=f"settle {name}", unit="obj"):
            for pose in rest_poses(obj):
                rows.setdefault(f"{obj.category}/{pose}", []).append(check.run(obj, pose))
        print(f"catalogue {name}: drop {check.drop_height * 100:.0f} cm, limit {check.max_steps} control steps")
        print(f"{'category/pose':<18} {'drops':>5} {'failed':>6}  settled step median/max  penetration max mm")
        for key in sorted(rows):
            res = rows[key]
            steps = [r.settled_step for r in res if r.settled_step is not None] or [0]
            print(
                f"{key:<18} {len(res):>5} {sum(r.reason is not None for r in res):>6}  "
                f"{np.median(steps):>13.0f}/{max(steps):<10} {max(r.max_penetration for r in res) * 1000:>10.2f}"
            )
    return 0


def _cmd_bench_objects(args: argparse.Namespace) -> int:
    from vbes.bench.objects import bench_objects, format_timing

    print(format_timing(bench_objects(tuple(args.catalogues), args.workers)))
    return 0


def _cmd_library_evaluate(args: argparse.Namespace) -> int:
    from vbes.behaviors.library import library_spec
    from vbes.workflows.library_eval import evaluate_library, format_summary, write_results

    spec = library_spec(args.library)
    _claim_out(args.out, LIBRARY_EVALUATION_KIND, args.overwrite, _library_evaluations)
    result = evaluate_library(spec, args.catalogue, args.split, args.seeds, args.workers, args.max_configurations)
    out = Path(args.out) / f"{spec.name}-{Path(args.catalogue).stem}-{args.split}"
    _mark_out(args.out, LIBRARY_EVALUATION_KIND)
    paths = write_results(result, out, f"{spec.name} on {args.catalogue} ({args.split}, {args.seeds} seed(s))")
    print(format_summary(result.summary()))
    print(f"results: {paths['csv']}, {paths['summary']}, {paths['heatmap']}")
    return 0


def _cmd_library_mirror_check(args: argparse.Namespace) -> int:
    from vbes.behaviors.library import library_spec
    from vbes.files import atomic_write_bytes
    from vbes.stats import Rate
    from vbes.workflows.mirror_check import check_mirror

    spec = library_spec(args.library)
    check = check_mirror(spec, args.catalogue, args.split, args.configurations, args.workers, args.turn)
    summary = check.summary()
    print(
        f"{spec.name} on {args.catalogue} ({args.split}), {summary['transform']}: "
        f"{summary['configurations']} configurations, "
        f"{summary['episodes']} episodes in {summary['seconds']} s"
    )
    for name, rate in summary["success"].items():
        print(f"  success, {name}: {Rate(rate['successes'], rate['n'])}")
    for name, rate in summary["agreement"].items():
        print(f"  agreement with the original, {name}: {Rate(rate['successes'], rate['n'])}")
    if args.json:
        atomic_write_bytes(Path(args.json), json.dumps(summary, indent=1).encode())
        print(f"figures: {args.json}")
    return 0


def _library_run_options(parser: argparse.ArgumentParser, library_help: str) -> None:
    """LIBRARY, --catalogue, --split and --workers of the commands that run a library's episodes."""
    parser.add_argument("library", help=library_help)
    catalogue_help = "object catalogue preset or JSON (default: grasp-small)"
    parser.add_argument("--catalogue", default="grasp-small", help=catalogue_help)
    parser.add_argument("--split", choices=["train", "test"], default="train", help="configurations to use")
    parser.add_argument("--workers", type=int, default=2, help="processes (default: 2)")


def _cmd_library_show(args: argparse.Namespace) -> int:
    from vbes.behaviors.base import build_library, kinds
    from vbes.behaviors.library import LIBRARIES, library_spec

    if args.library is None:
        print("libraries: " + ", ".join(LIBRARIES))
        print("behavior kinds: " + ", ".join(f"{k} ({c.task})" for k, c in sorted(kinds().items())))
        return 0
    spec = library_spec(args.library)
    for b in build_library(spec):
        print(f"{b.name:<22} {b.kind:<14} {b.spec().params}")
    if args.save:
        spec.save(Path(args.save))
        print(f"saved: {args.save}")
    return 0


def _cmd_library_train_push(args: argparse.Namespace) -> int:
    import json

    from vbes.config import deep_merge, from_dict, read_json, to_dict
    from vbes.workflows.push_training import PushTrainConfig, train_push

    base = to_dict(PushTrainConfig())
    if args.config:
        base = deep_merge(base, read_json(args.config))
    cli = {k: v for k, v in vars(args).items() if k in base and v is not None}
    for key in ("categories", "poses"):
        if key in cli:
            cli[key] = list(cli[key])
    config = from_dict(PushTrainConfig, deep_merge(base, cli), "train")
    _claim_out(config.out, PUSH_RUNS_KIND, args.overwrite, _push_runs)
    config.validate()
    _mark_out(config.out, PUSH_RUNS_KIND)
    summary = train_push(config)
    print(json.dumps(summary, indent=1))
    return 0


def _cmd_library_train_push_library(args: argparse.Namespace) -> int:
    _claim_out(args.out, PUSH_RUNS_KIND, args.overwrite, _push_runs)
    from vbes.config import read_json
    from vbes.workflows.push_training import PushLibraryPlan, PushTrainConfig, train_push_library

    base = PushTrainConfig(
        out=args.out,
        demonstrations=args.demonstrations,
        algo=args.algo,
        bc_alpha=args.bc_alpha,
        eval_every=args.eval_every,
        checkpoint_every=args.eval_every,
    )
    plan = PushLibraryPlan(
        catalogue=args.catalogue,
        specialists=args.specialists,
        generalist_steps=args.generalist_steps,
        specialist_steps=args.specialist_steps,
        specialist_demonstrations=args.specialist_demonstrations,
        workers=args.workers,
        warm_start=not args.no_warm_start,
        generalist=args.generalist,
        focus=args.focus,
        specialist_overrides=read_json(args.specialist_config) if args.specialist_config else {},
        base=base,
    )
    _mark_out(args.out, PUSH_RUNS_KIND)
    spec = train_push_library(plan)
    print(f"library: {Path(args.out) / 'library.json'} ({len(spec.behaviors)} behaviors)")
    return 0


def _cmd_bench_push_training(args: argparse.Namespace) -> int:
    from vbes.bench.push_training import bench_push_training, format_results

    print(format_results(bench_push_training(args.steps, args.catalogue)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vbes",
        description="Visually-grounded libraries of behaviors: simulation, libraries, selector, evaluation.",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an error, raise it with its full traceback instead of printing one line (before COMMAND)",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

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
    bobj = bench_sub.add_parser(
        "objects",
        help="catalogue build from an empty cache vs the same build from the cache",
        description="Build catalogues (generate, CoACD-decompose, settle-check) into a fresh temporary "
        "cache, then build them again from it; prints both times and their ratio.",
    )
    bobj.add_argument("catalogues", nargs="*", default=["grasp-small", "push-small"], help="catalogue presets")
    bobj.add_argument("--workers", type=int, default=2, help="build processes (default: 2)")
    bobj.set_defaults(func=_cmd_bench_objects)
    bpt = bench_sub.add_parser(
        "push-training",
        help="push-policy training throughput vs the single-env 1:1 DDPG+HER setting",
        description="Train the push recipe (4 envs, 2 gradient steps per vector step) and the baseline "
        "(1 env, 1 gradient step per env step) for --steps env steps each on the same catalogue; print "
        "env and gradient steps per second and their ratio (the time before learning starts included).",
    )
    bpt.add_argument("--steps", type=int, default=3000, help="env steps per configuration (default: 3000)")
    bpt.add_argument("--catalogue", default="push-small", help="object catalogue (default: push-small)")
    bpt.set_defaults(func=_cmd_bench_push_training)

    from vbes.commands.data import add_bench as add_data_bench
    from vbes.commands.data import add_commands as add_data_commands

    add_data_bench(bench_sub)
    add_data_commands(sub)

    from vbes.commands.selector import add_bench as add_selector_bench
    from vbes.commands.selector import add_commands as add_selector_commands

    add_selector_bench(bench_sub)
    train_sub = add_selector_commands(sub)

    from vbes.commands.baselines import add_train_imitation

    add_train_imitation(train_sub)

    from vbes.commands.evaluation import add_commands as add_evaluation_commands

    add_evaluation_commands(sub)

    objects = sub.add_parser("objects", help="object catalogues: list, build, import meshes, gallery")
    obj_sub = objects.add_subparsers(dest="objects", required=True, metavar="ACTION")
    catalogue_help = "catalogue presets (grasp-tiny/small/paper, push-tiny/small/paper) or JSON config files"
    workers_help = "parallel build processes (default: all cores)"

    def catalogue_command(name: str, func, nargs: str, default=None, **texts: str) -> argparse.ArgumentParser:
        cmd = obj_sub.add_parser(name, **texts)
        cmd.add_argument("catalogues", nargs=nargs, default=default, help=catalogue_help)
        cmd.add_argument("--workers", type=int, default=None, help=workers_help)
        cmd.set_defaults(func=func)
        return cmd

    lst = catalogue_command(
        "list",
        _cmd_objects_list,
        "*",
        ["grasp-small", "push-small"],
        help="per-category statistics of catalogues (builds them if needed)",
        description="Print, per category: train/test/rejected counts, base and scaled size range, "
        "whether the objects are concave (decomposed into several pieces), mean solidity (volume / "
        "hull volume) and collision pieces. Builds and validates objects not in the cache yet.",
    )
    lst.add_argument("--families", action="store_true", help="list the procedural families instead")

    build = catalogue_command(
        "build",
        _cmd_objects_build,
        "+",
        help="generate, decompose and settle-check every object of catalogues; time it",
        description="Build catalogues: generate meshes, convex-decompose them (cached by content "
        "hash), drop every object from 10 cm and check it settles (cached too), split by instance "
        "and draw configurations. Writes <out>/<name>/catalogue.json.",
    )
    build.add_argument("--out", default="runs/objects", help="summary folder (default: runs/objects)")
    build.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    build.add_argument("--no-validate", action="store_true", help="skip the settle check")

    catalogue_command(
        "settle",
        _cmd_objects_settle,
        "+",
        help="drop every accepted object again and print settle statistics per category",
        description="Re-run the settle check (drop from 10 cm, at most 100 control steps) on every "
        "accepted object and rest pose; print per category and pose the number of drops, failures, "
        "the control step at which objects came to rest and the deepest table contact.",
    )

    imp = obj_sub.add_parser(
        "import",
        help="import a folder of meshes (one sub-folder per category) as an object set",
        description="Read OBJ/STL/GLB/GLTF/PLY/OFF files from DIR/<category>/ (files directly in DIR "
        "get --category), repair, convert units, stand upright on a resting face, rescale into "
        "--size-range, decompose, settle-check, and write an imported set to --out. Catalogue "
        "configs list such folders in 'imported'. Rejected files are printed with the reason.",
    )
    imp.add_argument("dir", help="folder of meshes")
    imp.add_argument(
        "--out",
        required=True,
        help="imported-set folder to write; a previous imported set there is replaced once the new one "
        "is complete (and kept if every mesh is rejected); anything else there is refused",
    )
    imp.add_argument(
        "--overwrite",
        action="store_true",
        help="replace whatever --out holds (a file, a data store, any folder), not only a previous imported set",
    )
    imp.add_argument("--name", default=None, help="set name (default: the folder name)")
    imp.add_argument("--units", choices=["auto", "m", "cm", "mm"], default="auto", help="file units (default: auto)")
    imp.add_argument(
        "--up-axis", choices=["+z", "-z", "+y", "-y", "+x", "-x"], default="+z", help="mesh up axis (ShapeNet: +y)"
    )
    imp.add_argument(
        "--rest",
        choices=["as-is", "nearest-stable", "most-stable"],
        default="nearest-stable",
        help="resting face: nearest to upright (default), most probable, or keep orientation",
    )
    imp.add_argument(
        "--size-range", nargs=2, type=float, default=[0.08, 0.25], metavar=("LO", "HI"), help="largest extent, metres"
    )
    imp.add_argument("--category", default="misc", help="category of files directly in DIR (default: misc)")
    imp.add_argument(
        "--no-remesh",
        action="store_true",
        help="reject open or self-intersecting meshes instead of closing them by voxel remeshing",
    )
    imp.add_argument("--no-validate", action="store_true", help="skip the settle check")
    imp.set_defaults(func=_cmd_objects_import)

    gal = obj_sub.add_parser(
        "gallery",
        help="render a catalogue as a PNG grid, a row per category",
        description="Drop every object on the table and photograph it at rest; one row per "
        "category, up to --columns objects each.",
    )
    gal.add_argument("catalogue", nargs="?", default="push-small", help=catalogue_help)
    gal.add_argument("--out", default="runs/objects/gallery.png", help="PNG to write")
    gal.add_argument("--columns", type=int, default=8, help="objects per row (default: 8)")
    gal.add_argument("--size", type=int, default=160, help="pixels per picture (default: 160)")
    gal.add_argument("--split", choices=["all", "train", "test"], default="all", help="which objects")
    gal.add_argument("--workers", type=int, default=None, help=workers_help)
    gal.set_defaults(func=_cmd_objects_gallery)
    library = sub.add_parser("library", help="behavior libraries: show, save and evaluate them")
    lib_sub = library.add_subparsers(dest="library_cmd", required=True, metavar="ACTION")
    show = lib_sub.add_parser(
        "show",
        help="list built-in libraries and behavior kinds, or the members of one library",
        description="Without LIBRARY: the built-in libraries and all registered behavior kinds. With "
        "LIBRARY (a built-in name or a saved JSON spec): its behaviors and their parameters.",
    )
    show.add_argument("library", nargs="?", default=None, help="built-in library name or JSON spec")
    show.add_argument("--save", default=None, help="write the library spec as JSON to this file")
    show.set_defaults(func=_cmd_library_show)
    ev = lib_sub.add_parser(
        "evaluate",
        help="run every behavior on every configuration; success matrix CSV, summary, heatmap",
        description="Run every behavior of LIBRARY on every configuration of a catalogue split over "
        "--seeds seeds (the same start and goal for every behavior), in --workers processes. Writes "
        "success.csv, summary.json (rates with 95% intervals, oracle, best single, best per "
        "category) and heatmap.png (behavior x category) under --out.",
    )
    _library_run_options(ev, "built-in library (grasp-30, push-scripted) or JSON spec")
    ev.add_argument("--seeds", type=int, default=1, help="episodes per configuration and behavior (default: 1)")
    ev.add_argument("--max-configurations", type=int, default=None, help="use only the first N configurations")
    ev.add_argument("--out", default="runs/library", help="output folder (default: runs/library)")
    ev.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    ev.set_defaults(func=_cmd_library_evaluate)

    mc = lib_sub.add_parser(
        "mirror-check",
        help="does the library act mirror-symmetrically? (the selector's --mirror relies on it)",
        description="On each configuration run every behavior on the object, every behavior on its "
        "mirror image (mirrored mesh, pose and position through the table's x-z plane), and every "
        "behavior on the object again with another seed; print how often the original outcome agrees "
        "with the mirror image's behavior on the mirrored object, against the rerun (the labels' own "
        "noise) and the unpermuted behaviors, with 95% intervals.",
    )
    _library_run_options(mc, "built-in library (grasp-30) or JSON spec")
    mc.add_argument("--configurations", type=int, default=20, help="first N configurations (default: 20)")
    mc.add_argument(
        "--turn",
        type=int,
        choices=[0, 1, 2, 3],
        default=0,
        help="0: the mirror image (default); 1-3: instead the object turned by that many quarter turns "
        "about the vertical where it stands, each behavior against its turned image (the selector's --turn)",
    )
    mc.add_argument("--json", default=None, help="also write the figures to this JSON file")
    mc.set_defaults(func=_cmd_library_mirror_check)
    tp = lib_sub.add_parser(
        "train-push",
        help="train (or resume) a goal-conditioned push policy with SB3 + HER",
        description="Train a push policy on the training configurations of a catalogue (optionally "
        "a subset by category and pose) with DDPG/TD3/SAC/TQC and HerReplayBuffer. Writes "
        "checkpoint.zip, replay_buffer.pkl, curve.csv, tb/ and summary.json under OUT/NAME; "
        "running the same command again resumes from the checkpoint.",
    )
    tp.add_argument("--config", default=None, help="JSON file of PushTrainConfig fields (flags override it)")
    tp.add_argument("--name", default=None, help="run name (default: generalist)")
    tp.add_argument("--catalogue", default=None, help="object catalogue (default: push-small)")
    tp.add_argument("--categories", nargs="+", default=None, help="train only on these categories")
    tp.add_argument("--poses", nargs="+", default=None, choices=["upright", "side"], help="initial poses")
    tp.add_argument(
        "--task",
        choices=["push", "grasp"],
        default=None,
        help="push (default) or grasp: Table 1's Abstract 3D grasp baseline, demonstrated by the grasp-30 controllers",
    )
    tp.add_argument("--algo", choices=["ddpg", "td3", "sac", "tqc"], default=None, help="algorithm (default: td3)")
    tp.add_argument("--total-steps", dest="total_steps", type=int, default=None, help="env steps in all")
    tp.add_argument("--n-envs", dest="n_envs", type=int, default=None, help="envs stepped together (default: 4)")
    tp.add_argument("--gradient-steps", dest="gradient_steps", type=int, default=None, help="per vector step")
    tp.add_argument("--demonstrations", type=int, default=None, help="engineered-pusher episodes to seed the buffer")
    tp.add_argument("--warm-start", dest="warm_start", default=None, help="checkpoint to initialise from")
    tp.add_argument(
        "--bc-alpha",
        dest="bc_alpha",
        type=float,
        default=None,
        help="RL-term weight against the Q-filtered BC term on the demonstrations (0: no BC; default 2.5)",
    )
    tp.add_argument(
        "--features",
        choices=["goal", "flat"],
        default=None,
        help="policy inputs: goal = table-centred + goal-relative (default), flat = SB3's concatenation",
    )
    tp.add_argument("--eval-every", dest="eval_every", type=int, default=None, help="env steps between evaluations")
    tp.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None, help="env steps")
    tp.add_argument("--seed", type=int, default=None, help="seed (default: 0)")
    tp.add_argument("--out", default=None, help="runs folder (default: runs/push)")
    tp.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    tp.set_defaults(func=_cmd_library_train_push)
    tl = lib_sub.add_parser(
        "train-push-library",
        help="train (or resume) the generalist and the specialists, then write the push library spec",
        description="Train the generalist on all training configurations, then one specialist per "
        "disjoint (category, pose) group (the smallest groups merged until --specialists remain), "
        "each warm-started from the generalist unless --no-warm-start. Every run resumes from its "
        "checkpoint; the library spec is written to OUT/library.json.",
    )
    tl.add_argument("--catalogue", default="push-small", help="object catalogue (default: push-small)")
    tl.add_argument("--specialists", type=int, default=8, help="number of specialists (paper: 24; default 8)")
    tl.add_argument("--generalist-steps", type=int, default=100_000, help="env steps of the generalist (default 100k)")
    tl.add_argument("--specialist-steps", type=int, default=30_000, help="env steps of each specialist (default 30k)")
    tl.add_argument(
        "--specialist-demonstrations", type=int, default=100, help="successful pusher episodes per specialist"
    )
    tl.add_argument(
        "--demonstrations", type=int, default=300, help="successful engineered-pusher episodes per run (default 300)"
    )
    tl.add_argument("--bc-alpha", type=float, default=2.5, help="RL-term weight against the BC term (0: no BC)")
    tl.add_argument("--algo", choices=["ddpg", "td3", "sac", "tqc"], default="td3", help="algorithm (default td3)")
    tl.add_argument("--no-warm-start", action="store_true", help="train specialists from scratch")
    tl.add_argument("--workers", type=int, default=1, help="specialists trained at once, one process each")
    tl.add_argument(
        "--generalist",
        default=None,
        help="a finished generalist run folder to keep (e.g. src/vbes/zoo/push/generalist) instead of training one",
    )
    tl.add_argument(
        "--specialist-config",
        default=None,
        help="JSON of train-push config fields applied to every specialist (e.g. learning_rate, q_filter)",
    )
    tl.add_argument(
        "--focus",
        default=None,
        help="success.csv of `vbes library evaluate` (training split, a generalist column): specialists only "
        "for the (category, pose) groups where the generalist fails at least once",
    )
    tl.add_argument(
        "--eval-every", type=int, default=20_000, help="env steps between evaluations and checkpoints (default 20k)"
    )
    tl.add_argument("--out", default="runs/push", help="runs folder (default: runs/push)")
    tl.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    tl.set_defaults(func=_cmd_library_train_push_library)

    zoo = lib_sub.add_parser(
        "zoo",
        help="the model zoo of shipped push policies: list, add a finished run, retrain one",
        description="Shipped policies live in src/vbes/zoo/push/<name>/ with their config, seed, training "
        "curve, measured success and retrain command; the library 'push-zoo' holds them all.",
    )
    zoo_sub = zoo.add_subparsers(dest="zoo_cmd", required=True, metavar="ACTION")
    zl = zoo_sub.add_parser("list", help="the entries, their steps and measured success")
    zl.set_defaults(func=_cmd_zoo_list)
    za = zoo_sub.add_parser("add", help="measure a finished train-push run and copy it into the zoo")
    za.add_argument("run", help="the run folder (OUT/NAME of vbes library train-push)")
    za.add_argument("--name", default=None, help="entry name (default: the run's name)")
    za.add_argument("--seeds", type=int, default=3, help="episodes per training configuration measured (default 3)")
    za.add_argument("--workers", type=int, default=2, help="evaluation processes (default 2)")
    za.add_argument(
        "--evaluation",
        default=None,
        help="read the success from this success.csv (vbes library evaluate of the training split, the run "
        "a column of it) instead of measuring again",
    )
    za.set_defaults(func=_cmd_zoo_add)
    zr = zoo_sub.add_parser("retrain", help="train an entry's recorded config from scratch")
    zr.add_argument("name", help="zoo entry")
    zr.add_argument("--out", default="runs/zoo-retrain", help="runs folder (default: runs/zoo-retrain)")
    zr.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    zr.set_defaults(func=_cmd_zoo_retrain)
    return parser


def _cmd_zoo_list(args: argparse.Namespace) -> int:
    from vbes.behaviors import zoo

    cards = zoo.entries("push")
    if not cards:
        print(f"the zoo is empty ({zoo.zoo_dir() / 'push'})")
    for name, card in cards.items():
        r = card["success_on_training_configurations"]
        print(
            f"{name:<40} {card['algo']:<5} {card['steps']:>8} steps  success {r['rate']:.3f} "
            f"[{r['ci95_low']:.3f}, {r['ci95_high']:.3f}] (n={r['n']})"
        )
    return 0


def _cmd_zoo_add(args: argparse.Namespace) -> int:
    from vbes.workflows import zoo

    evaluation = Path(args.evaluation) if args.evaluation else None
    dest = zoo.add(Path(args.run), args.name, seeds=args.seeds, workers=args.workers, evaluation=evaluation)
    print(f"added: {dest}")
    return 0


def _cmd_zoo_retrain(args: argparse.Namespace) -> int:
    import json

    from vbes.workflows import zoo

    _claim_out(args.out, PUSH_RUNS_KIND, args.overwrite, _push_runs)
    if args.name in zoo.entries("push"):  # else retrain names the known entries
        _mark_out(args.out, PUSH_RUNS_KIND)
    print(json.dumps(zoo.retrain(args.name, args.out), indent=1))
    return 0


def _command_words(parser: argparse.ArgumentParser, args: argparse.Namespace | None) -> list[str]:
    """The subcommand words ``args`` ran, e.g. ``["data", "info"]``."""
    words: list[str] = []
    while args is not None:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        if sub is None or getattr(args, sub.dest, None) not in sub.choices:
            break
        words.append(getattr(args, sub.dest))
        parser = sub.choices[words[-1]]
    return words


def _os_error(err: BaseException) -> OSError | None:
    """``err`` if it is an OSError, else the OSError it was raised from (``raise ... from err``)."""
    for _ in range(8):
        if isinstance(err, OSError):
            return err
        if err.__cause__ is None:
            return None
        err = err.__cause__
    return None


#: The temporary names a file or folder is written under before its rename (vbes.files, the data store).
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.(?:[a-z0-9_]{8}\.partial|(?:staging|creating)-[\w-]+)")


def _shown_path(filename: object) -> str:
    """``filename`` as the user named it: a temporary ``.NAME.*.partial`` beside it shows as NAME."""
    path = os.fsdecode(filename) if isinstance(filename, (str, bytes)) else str(filename)
    head, sep, name = path.rpartition("/")
    temporary = _TEMPORARY.fullmatch(name)
    return head + sep + temporary["name"] if temporary else path


def _os_error_line(command: list[str], err: OSError) -> str:
    """``vbes: COMMAND: PATH: REASON`` on one line."""
    parts = ["vbes", " ".join(command)]
    if err.filename is not None:
        parts.append(_shown_path(err.filename))
    parts.append(err.strerror or str(err) or type(err).__name__)
    return " ".join(": ".join(p for p in parts if p).splitlines())


def _silence_stdout() -> None:
    """Point stdout at os.devnull, so the interpreter's last flush after a broken pipe does not
    fail again (the recipe in the docs of Python's signal module)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (left open until exit)
    finally:
        os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run one command: a ConfigError prints one line and gives status 2, an OSError one line
    and 1, a closed stdout (``vbes ... | head``) ends quietly with 1; ``--debug`` raises them."""
    parser = build_parser()
    args = None
    try:
        try:
            args = parser.parse_args(argv)
            code = int(args.func(args))
        except SystemExit:  # --help and usage errors: their text may meet a closed pipe too
            sys.stdout.flush()
            raise
        sys.stdout.flush()
        return code
    except ConfigError as err:
        if getattr(args, "debug", False):
            raise
        print(f"vbes: error: {err}", file=sys.stderr)
        return 2
    except Exception as err:
        os_err = _os_error(err)
        if os_err is None or getattr(args, "debug", False):
            raise
        if isinstance(os_err, BrokenPipeError):
            _silence_stdout()
            return 1
        print(_os_error_line(_command_words(parser, args), os_err), file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
