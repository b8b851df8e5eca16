"""Command-line parts of the data pipeline, for :func:`vbes.cli.build_parser` to mount.

:func:`add_commands` adds ``vbes collect`` and ``vbes data {info,verify,show}``; :func:`add_bench`
adds ``vbes bench collect``. Handlers return an exit status; bad input raises ConfigError
(``vbes.cli.main`` prints it on one line and exits 2). ``python -m vbes.commands.data`` runs
these commands alone.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from vbes.commands.flags import ConfigFlags, Flag
from vbes.config import ConfigError, read_json

#: The CollectConfig fields ``vbes collect`` sets by flag (name, type, help and default from the
#: config; :mod:`vbes.commands.flags`); --all-behaviors and --env-config set behaviors_per_scene and env.
COLLECT_FLAGS = ConfigFlags(
    "vbes.data.plan:CollectConfig",
    [
        "catalogue",
        "library",
        Flag("task", choices=("grasp", "push", "transport")),
        "split",
        "scenes_per_configuration",
        "trials_per_behavior",
        "max_configurations",
        "seed",
        "behaviors_per_scene",
    ],
)


def _cmd_collect(args: argparse.Namespace) -> int:
    from vbes.data.collect import collect

    env = read_json(args.env_config) if args.env_config else {}
    if not isinstance(env, dict):
        raise ConfigError(f"{args.env_config}: expected a JSON object of EnvConfig fields")
    base = {"env": env, **({"behaviors_per_scene": None} if args.all_behaviors else {})}
    config = COLLECT_FLAGS.build(args, base, path="collect")
    if args.active:
        return _collect_active(args, config)
    try:
        report = collect(config, args.out, args.workers, args.backend, args.ray_address, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"interrupted: committed scenes are kept in {args.out}; rerun the same command to resume")
        return 130
    done = report.committed_before + report.new_scenes
    if report.repaired:
        shown = "; ".join(report.repaired[:5]) + (
            f"; and {len(report.repaired) - 5} more" if len(report.repaired) > 5 else ""
        )
        print(f"{args.out}: repaired {len(report.repaired)} damaged piece(s), their scenes collected again: {shown}")
    if not report.new_scenes:
        print(f"{args.out}: complete, {done}/{report.scenes} scenes ({report.trials} trials); nothing to do")
        return 0
    print(
        f"{args.out}: {done}/{report.scenes} scenes ({report.trials} trials planned); this run: "
        f"{report.new_scenes} scenes, {report.new_trials} trials in {report.seconds:.1f} s, "
        f"{report.trials_per_s:.2f} trials/s "
        f"({report.backend}, {report.workers} workers, start-up {report.startup_seconds:.1f} s)"
    )
    return 0


def _collect_active(args: argparse.Namespace, config: Any) -> int:
    from vbes.workflows.active_collect import LiveActiveConfig, run_live

    if not args.encoder:
        raise ConfigError("--encoder: --active needs a label-free selector (vbes train selector --mode pretrain)")
    live = LiveActiveConfig(config, args.encoder, args.active, args.budget, args.rounds, args.trials_per_scene)
    state = run_live(live, args.out, args.workers, progress=not args.no_progress)
    stores = ",".join(f"{args.out}/round-{r:02d}/store" for r in range(state["rounds_done"]))
    wins = sum(state["success"])
    print(f"{args.out}: {state['rounds_done']} rounds, {len(state['queried'])} trials, {wins} successes")
    print(f"train on them: vbes train selector --data {stores}")
    return 0


def _cmd_data_info(args: argparse.Namespace) -> int:
    from vbes.data.inspect import format_info, info

    d = info(args.path)
    print(json.dumps(d, indent=1) if args.json else format_info(d))
    return 0


def _cmd_data_verify(args: argparse.Namespace) -> int:
    from vbes.data.store import SceneStore

    store = SceneStore.open(args.path, check=False)
    damage, scenes = store.verify(full=not args.quick, progress=not args.no_progress)
    what = "sizes" if args.quick else "sizes and digests"
    if args.json:
        print(
            json.dumps(
                {
                    "path": str(args.path),
                    "scenes_checked": scenes,
                    "checked": what,
                    "damage": [{"scene": d.scene, "array": d.array, "problem": d.problem} for d in damage],
                },
                indent=1,
            )
        )
    else:
        for d in damage:
            print(d)
        bad = len({d.scene for d in damage if d.scene is not None})
        wide = sum(d.scene is None for d in damage)
        verdict = "intact" if not damage else f"DAMAGED: {bad} scene(s) and {wide} store-wide array(s)"
        print(f"{args.path}: {scenes} committed scenes, chunk {what} checked: {verdict}")
        if damage:
            print("rerun the `vbes collect` command that made this store to collect the damaged scenes again")
    return 1 if damage else 0


def _cmd_data_show(args: argparse.Namespace) -> int:
    from vbes.commands.guards import claim_file
    from vbes.data.inspect import show

    if args.columns < 1:
        raise ConfigError(f"--columns: expected views per row >= 1, got {args.columns}")
    claim_file(args.out, "--out", ".png", "PNG")
    out = show(args.path, args.scene, args.out, columns=args.columns, depth=args.depth)
    print(f"scene {args.scene}: {out}")
    return 0


def _cmd_bench_collect(args: argparse.Namespace) -> int:
    from vbes.bench.collect import bench_collect, format_results

    results = bench_collect(
        catalogue=args.catalogue,
        library=args.library,
        configurations=args.configurations,
        scenes_per_configuration=args.scenes_per_configuration,
        behaviors_per_scene=args.behaviors_per_scene,
        rounds=args.rounds,
        ray=not args.no_ray,
    )
    print(format_results(results))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``collect`` and ``data`` (``info``, ``show``) to the ``vbes`` subcommands."""
    col = sub.add_parser(
        "collect",
        help="collect interaction labels: render scenes once, run behaviors from them (resumable)",
        description="Render every scene of a catalogue split once from all rig cameras, then run "
        "behaviors from it (K random ones per scene as in the paper, or all) and store the outcomes "
        "in a zarr store at --out. The work plan depends only on the arguments, so the store does "
        "not depend on --workers or --backend; a killed run resumes where it stopped when the same "
        "command is run again, and a store made with other arguments is refused.",
    )
    col.add_argument("--out", required=True, help="store folder (created, or resumed if it holds this collection)")
    k = col.add_mutually_exclusive_group()
    COLLECT_FLAGS.add_to(col, into={"behaviors_per_scene": k})
    k.add_argument("--all-behaviors", action="store_true", help="run every behavior of the library on every scene")
    col.add_argument("--env-config", default=None, help="JSON file of EnvConfig overrides (e.g. another camera rig)")
    col.add_argument(
        "--workers", type=int, default=None, help="worker processes or Ray actors, >= 1 (default: all cores)"
    )
    col.add_argument("--backend", choices=["local", "ray"], default="local", help="local processes or Ray")
    col.add_argument(
        "--ray-address", default=None, help="existing Ray cluster (e.g. auto); default: a local one with --workers CPUs"
    )
    col.add_argument("--no-progress", action="store_true", help="no progress bar")
    col.add_argument(
        "--active",
        default=None,
        metavar="ACQUISITION",
        help="collect actively instead (vbes.workflows.active_collect): rounds of the trials this acquisition "
        "(random-k, uncertainty, disagreement or decision) scores best, by an ensemble on --encoder's frozen "
        "features; resumable per round",
    )
    col.add_argument("--encoder", default=None, help="with --active: a selector trained with --mode pretrain")
    col.add_argument("--budget", type=int, default=100, help="with --active: trials in all (default 100)")
    col.add_argument("--rounds", type=int, default=4, help="with --active: rounds (default 4)")
    col.add_argument(
        "--trials-per-scene", type=int, default=5, help="with --active: trials per scene visited in a round (default 5)"
    )
    col.set_defaults(func=_cmd_collect)

    data = sub.add_parser("data", help="interaction-label stores: info, verify, show")
    data_sub = data.add_subparsers(dest="data_cmd", required=True, metavar="ACTION")
    inf = data_sub.add_parser(
        "info",
        help="counts per category and behavior, success rates with 95%% intervals, size on disk",
        description="Summarise a store: what was collected (task, catalogue, library, plan), committed "
        "scenes and trials, success rates with 95% Wilson intervals overall, per category (with the "
        "oracle: any behavior succeeded) and per behavior, bytes on disk and per scene.",
    )
    inf.add_argument("path", help="store folder")
    inf.add_argument("--json", action="store_true", help="print the numbers as JSON")
    inf.set_defaults(func=_cmd_data_info)
    ver = data_sub.add_parser(
        "verify",
        help="read every chunk of a store and list the missing or damaged ones by scene",
        description="Check a store against the digests it recorded as it was written: array metadata, "
        "the plan arrays, the commit record, and every chunk of every committed scene (exists, has its "
        "size, hashes to its digest). Lists each damaged piece; exits 1 if there is any, 0 if the store is "
        "intact. Rerunning the collection that made the store collects the damaged scenes again.",
    )
    ver.add_argument("path", help="store folder")
    ver.add_argument("--quick", action="store_true", help="check that chunks exist and have their size only")
    ver.add_argument("--json", action="store_true", help="print the damage list as JSON")
    ver.add_argument("--no-progress", action="store_true", help="no progress bar")
    ver.set_defaults(func=_cmd_data_verify)
    sh = data_sub.add_parser(
        "show",
        help="a PNG of one scene's views with the ground-truth box drawn in each",
        description="Draw every camera view of a committed scene with the object's 3D box projected "
        "into it (image rectangle and corners), titled with the scene's trial outcomes.",
    )
    sh.add_argument("path", help="store folder")
    sh.add_argument("--scene", type=int, required=True, help="store scene index (see vbes data info)")
    sh.add_argument("--out", default="scene.png", help="PNG to write (default: scene.png)")
    sh.add_argument("--columns", type=int, default=10, help="views per row (default: 10)")
    sh.add_argument("--depth", action="store_true", help="also show each view's depth image")
    sh.set_defaults(func=_cmd_data_show)


def _cmd_bench_store(args: argparse.Namespace) -> int:
    from vbes.bench.store import bench_store, format_results

    print(format_results(bench_store(args.data, args.configurations, args.rounds)))
    return 0


def add_bench(bench_sub: argparse._SubParsersAction) -> None:
    """Add ``collect`` and ``store`` to the ``vbes bench`` subcommands."""
    b = bench_sub.add_parser(
        "collect",
        help="collection trials/s with 1 and 2 local workers and with Ray on 2 CPUs",
        description="Collect the same small work plan into fresh temporary stores with 1 local worker "
        "(the baseline), 2 local workers and Ray on a local 2-CPU instance, interleaved for several "
        "rounds; print trials/s (workers already started), ratios to the baseline, start-up times, "
        "bytes per scene, and whether the stores are identical.",
    )
    b.add_argument("--catalogue", default="grasp-tiny", help="object catalogue (default: grasp-tiny)")
    b.add_argument("--library", default="grasp-30", help="behavior library (default: grasp-30)")
    b.add_argument(
        "--configurations", type=int, default=12, help="object configurations in the work plan (default: 12)"
    )
    b.add_argument(
        "--scenes-per-configuration",
        type=int,
        default=2,
        help="scenes (drop positions) per configuration: the plan has configurations x this (default: 2)",
    )
    b.add_argument("--behaviors-per-scene", type=int, default=3, help="behaviors per scene (default: 3)")
    b.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved rounds of all cases; ratios are medians of per-round ratios (default: 3)",
    )
    b.add_argument("--no-ray", action="store_true", help="skip the Ray measurement")
    b.set_defaults(func=_cmd_bench_collect)

    st = bench_sub.add_parser(
        "store",
        help="what the store's integrity checks cost readers, against unchecked zarr reads",
        description="Time reading training items and opening a dataset with the integrity checks "
        "(every chunk hashed against its digest) against the same zarr reads unchecked, interleaved "
        "for several rounds in one run, and the full verify of the store.",
    )
    st.add_argument("--data", default=None, help="a store to read (default: collect a push-tiny one, 30 views)")
    st.add_argument(
        "--configurations", type=int, default=4, help="configurations per split of the collected store (default: 4)"
    )
    st.add_argument("--rounds", type=int, default=5, help="interleaved rounds; medians are kept (default: 5)")
    st.set_defaults(func=_cmd_bench_store)
