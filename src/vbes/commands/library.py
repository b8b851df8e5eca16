"""The ``vbes library`` group, for :func:`vbes.cli.build_parser` to mount: behavior libraries
(show, evaluate, mirror-check), the training of push policies and libraries of them, and the
model zoo of shipped push policies (list, add, retrain)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vbes.commands.flags import ConfigFlags, Flag
from vbes.commands.guards import claim_file, claim_out, mark_out, visible
from vbes.files import OVERWRITE_HELP

#: The kinds of output folders these commands write (see vbes.files.claim_folder).
LIBRARY_EVALUATION_KIND = "library evaluation"
PUSH_RUNS_KIND = "push training runs folder"


def library_evaluations(path: Path) -> bool:
    """A ``vbes library evaluate`` folder: a folder with success.csv per evaluation."""
    entries = visible(path)
    return bool(entries) and all((p / "success.csv").is_file() for p in entries)


def push_runs(path: Path) -> bool:
    """A train-push runs folder: NAME/config.json per run, and library.json of train-push-library."""
    entries = visible(path)
    return bool(entries) and all((p / "config.json").is_file() or p.name == "library.json" for p in entries)


def _cmd_library_evaluate(args: argparse.Namespace) -> int:
    from vbes.behaviors.library import library_spec
    from vbes.workflows.library_eval import evaluate_library, format_summary, write_results

    spec = library_spec(args.library)
    claim_out(args.out, LIBRARY_EVALUATION_KIND, args.overwrite, library_evaluations)
    result = evaluate_library(spec, args.catalogue, args.split, args.seeds, args.workers, args.max_configurations)
    out = Path(args.out) / f"{spec.name}-{Path(args.catalogue).stem}-{args.split}"
    mark_out(args.out, LIBRARY_EVALUATION_KIND)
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
    if args.json:
        claim_file(args.json, "--json", ".json", "JSON")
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
    catalogue_help = (
        "object catalogue preset or JSON (default: grasp-small; the transport task: transport-tiny, -small, -paper)"
    )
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
    if args.save:
        claim_file(args.save, "--save", ".json", "JSON library spec")
    for b in build_library(spec):
        print(f"{b.name:<22} {b.kind:<14} {b.spec().params}")
    if args.save:
        spec.save(Path(args.save))
        print(f"saved: {args.save}")
    return 0


#: The PushTrainConfig fields ``vbes library train-push`` sets by flag (name, type, help and default
#: from the config; :mod:`vbes.commands.flags`).
TRAIN_PUSH_FLAGS = ConfigFlags(
    "vbes.workflows.push_training:PushTrainConfig",
    [
        "name",
        "catalogue",
        Flag("categories", nargs="+"),
        Flag("poses", nargs="+", choices=("upright", "side")),
        "task",
        "algo",
        "total_steps",
        "n_envs",
        "gradient_steps",
        "demonstrations",
        "warm_start",
        "bc_alpha",
        "features",
        "eval_every",
        "checkpoint_every",
        "seed",
        "out",
    ],
)


def _cmd_library_train_push(args: argparse.Namespace) -> int:
    from vbes.workflows.push_training import PushTrainConfig, train_push

    config = TRAIN_PUSH_FLAGS.build(args, PushTrainConfig(), args.config, "train")
    claim_out(config.out, PUSH_RUNS_KIND, args.overwrite, push_runs)
    mark_out(config.out, PUSH_RUNS_KIND)
    print(json.dumps(train_push(config), indent=1))
    return 0


def _cmd_library_train_push_library(args: argparse.Namespace) -> int:
    claim_out(args.out, PUSH_RUNS_KIND, args.overwrite, push_runs)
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
    mark_out(args.out, PUSH_RUNS_KIND)
    spec = train_push_library(plan)
    print(f"library: {Path(args.out) / 'library.json'} ({len(spec.behaviors)} behaviors)")
    return 0


def _cmd_zoo_list(args: argparse.Namespace) -> int:
    from vbes.behaviors import zoo

    cards = zoo.entries("push")
    if not cards:
        print(f"the zoo is empty (searched: {zoo.describe()})")
    for name, card in cards.items():
        r = card["success_on_training_configurations"]
        print(
            f"{name:<40} {card['algo']:<5} {card['steps']:>8} steps  success {r['rate']:.3f} "
            f"[{r['ci95_low']:.3f}, {r['ci95_high']:.3f}] (n={r['n']})"
        )
    for name, card in zoo.entries("selector").items():
        v = card.get("validation", {})
        figures = ", ".join(f"{k} {v[k]:.3f}" for k in ("selection", "auc", "trained_single") if k in v)
        print(f"zoo:selector/{name:<27} {card['library']:<10} validation ({v.get('scenes', '?')} scenes): {figures}")
    return 0


def _cmd_zoo_add_selector(args: argparse.Namespace) -> int:
    from vbes.workflows import zoo

    where = Path(args.zoo) if args.zoo else None
    dest = zoo.add_selector(Path(args.run), args.name, args.train_command, args.data, args.commit, zoo=where)
    print(f"added: {dest} (load it as zoo:selector/{args.name})")
    return 0


def _cmd_zoo_add(args: argparse.Namespace) -> int:
    from vbes.workflows import zoo

    evaluation = Path(args.evaluation) if args.evaluation else None
    where = Path(args.zoo) if args.zoo else None
    dest = zoo.add(Path(args.run), args.name, seeds=args.seeds, workers=args.workers, evaluation=evaluation, zoo=where)
    print(f"added: {dest}")
    return 0


def _cmd_zoo_retrain(args: argparse.Namespace) -> int:
    import json

    from vbes.workflows import zoo

    claim_out(args.out, PUSH_RUNS_KIND, args.overwrite, push_runs)
    if args.name in zoo.entries("push"):  # else retrain names the known entries
        mark_out(args.out, PUSH_RUNS_KIND)
    print(json.dumps(zoo.retrain(args.name, args.out), indent=1))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``library`` (``show``, ``evaluate``, ``mirror-check``, ``train-push``, ``train-push-library``,
    ``zoo``) to the ``vbes`` subcommands."""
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
    _add_evaluate(lib_sub)
    _add_mirror_check(lib_sub)
    _add_train_push(lib_sub)
    _add_train_push_library(lib_sub)
    _add_zoo(lib_sub)


def _add_evaluate(lib_sub: argparse._SubParsersAction) -> None:
    """``vbes library evaluate``."""
    ev = lib_sub.add_parser(
        "evaluate",
        help="run every behavior on every configuration; success matrix CSV, summary, heatmap",
        description="Run every behavior of LIBRARY on every configuration of a catalogue split over "
        "--seeds seeds (the same start and goal for every behavior), in --workers processes. Writes "
        "success.csv, summary.json (rates with 95% intervals, oracle, best single, best per "
        "category) and heatmap.png (behavior x category) under --out.",
    )
    _library_run_options(ev, "built-in library (grasp-30, push-scripted, push-zoo, transport-26) or JSON spec")
    ev.add_argument("--seeds", type=int, default=1, help="episodes per configuration and behavior (default: 1)")
    ev.add_argument("--max-configurations", type=int, default=None, help="use only the first N configurations")
    ev.add_argument("--out", default="runs/library", help="output folder (default: runs/library)")
    ev.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    ev.set_defaults(func=_cmd_library_evaluate)


def _add_mirror_check(lib_sub: argparse._SubParsersAction) -> None:
    """``vbes library mirror-check``."""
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


def _add_train_push(lib_sub: argparse._SubParsersAction) -> None:
    """``vbes library train-push``."""
    tp = lib_sub.add_parser(
        "train-push",
        help="train (or resume) a goal-conditioned push policy with SB3 + HER",
        description="Train a push policy on the training configurations of a catalogue (optionally "
        "a subset by category and pose) with DDPG/TD3/SAC/TQC and HerReplayBuffer. Writes "
        "checkpoint.zip, replay_buffer.pkl, curve.csv, tb/ and summary.json under OUT/NAME; "
        "running the same command again resumes from the checkpoint.",
    )
    tp.add_argument("--config", default=None, help="JSON file of PushTrainConfig fields (flags override it)")
    TRAIN_PUSH_FLAGS.add_to(tp)
    tp.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    tp.set_defaults(func=_cmd_library_train_push)


def _add_train_push_library(lib_sub: argparse._SubParsersAction) -> None:
    """``vbes library train-push-library``."""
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
        help="a finished generalist run folder to keep (e.g. zoo/push/generalist) instead of training one",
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


def _add_zoo(lib_sub: argparse._SubParsersAction) -> None:
    """``vbes library zoo`` (``list``, ``add``, ``retrain``)."""
    zoo = lib_sub.add_parser(
        "zoo",
        help="the model zoo of shipped push policies and selectors: list, add a finished run, retrain one",
        description="Shipped policies live in the vbes-zoo data package (zoo/push/<name>/ of the repository) "
        "with their config, seed, training curve, measured success and retrain command; entries you add go to "
        "your own zoo ($VBES_CACHE_DIR/zoo, or --zoo), which shadows shipped entries of the same name; the "
        "library 'push-zoo' holds them all.",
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
    za.add_argument(
        "--zoo",
        default=None,
        help="zoo folder to add to (default: your zoo, $VBES_CACHE_DIR/zoo; never the shipped one)",
    )
    za.set_defaults(func=_cmd_zoo_add)
    zs = zoo_sub.add_parser(
        "add-selector",
        help="copy a finished train-selector run into the zoo (then zoo:selector/NAME loads it)",
        description="Copy RUN's best.pt, config and summary into the zoo's selector/NAME/ with a card: the "
        "library and its digest, the training command and data, the validation figures and the commit.",
    )
    zs.add_argument("run", help="the run folder of vbes train selector (holds best.pt, config.json, summary.json)")
    zs.add_argument("--name", required=True, help="entry name: zoo:selector/NAME")
    zs.add_argument("--train-command", required=True, help="the command that trained the run, for the card")
    zs.add_argument("--data", required=True, help="what the run trained and validated on, for the card")
    zs.add_argument("--commit", default=None, help="the vbes commit that trained it (default: this checkout's)")
    zs.add_argument("--zoo", default=None, help="zoo folder to add to (default: your zoo; never the shipped one)")
    zs.set_defaults(func=_cmd_zoo_add_selector)
    zr = zoo_sub.add_parser("retrain", help="train an entry's recorded config from scratch")
    zr.add_argument("name", help="zoo entry")
    zr.add_argument("--out", default="runs/zoo-retrain", help="runs folder (default: runs/zoo-retrain)")
    zr.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    zr.set_defaults(func=_cmd_zoo_retrain)
