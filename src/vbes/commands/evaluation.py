"""Command-line parts of the evaluation, for :func:`vbes.cli.build_parser` to mount:
``vbes evaluate`` and ``vbes reproduce``."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from vbes.commands.flags import ConfigFlags, Flag
from vbes.config import ConfigError, read_json
from vbes.pipeline.scales import SCALE_NAMES

#: The kind of a ``vbes evaluate`` folder (see :func:`vbes.files.claim_folder`).
REPORT_KIND = "evaluation report"

#: The EvalConfig fields ``vbes evaluate`` sets by flag (:mod:`vbes.commands.flags`).
EVAL_FLAGS = ConfigFlags(
    "vbes.evaluation.online:EvalConfig",
    [
        "catalogue",
        "library",
        Flag("task", choices=("grasp", "push", "transport")),
        Flag("split", choices=("test", "train")),
    ]
    + [Flag("episodes_per_configuration", name="episodes"), "max_configurations", "seed", "views"],
)


def is_report(path: Path) -> bool:
    """Whether ``path`` is a report folder made before reports were marked: its rollouts, or
    its table and summary (and not a data store)."""
    if (path / "zarr.json").exists():
        return False
    return (path / "rollouts").is_dir() or ((path / "table.md").is_file() and (path / "summary.json").is_file())


def _rigs(specs: list[str] | None) -> dict[str, dict] | None:
    """``NAME=JSON`` or ``NAME=FILE.json`` -> CameraRigConfig overrides per rig name."""
    if not specs:
        return None
    out = {}
    for spec in specs:
        name, sep, value = spec.partition("=")
        if not sep or not name:
            raise ConfigError(f"--rig {spec!r}: expected NAME=JSON or NAME=FILE.json")
        if Path(value).is_file():
            rig = read_json(value)
        else:
            try:
                rig = json.loads(value)
            except json.JSONDecodeError as err:
                raise ConfigError(f"--rig {name}: not JSON nor a file: {err.msg}") from None
        if not isinstance(rig, dict):
            raise ConfigError(f"--rig {name}: expected a JSON object of CameraRigConfig fields, got {rig!r}")
        out[name] = rig
    return out


def _checkpoints(specs: list[str] | None, flag: str = "--checkpoint") -> dict[str, str]:
    """``NAME=PATH`` -> the model file of policy NAME."""
    out = {}
    for spec in specs or []:
        name, sep, value = spec.partition("=")
        if not sep or not name or not value:
            raise ConfigError(f"{flag} {spec!r}: expected NAME=PATH, e.g. vbes-2d=runs/selector-2d/best.pt")
        out[name] = value
    return out


def _baselines(specs: list[str] | None) -> dict[str, dict]:
    """``NAME=POLICY.zip`` (a trained SB3 policy), ``NAME=POLICY.pt`` (an imitation policy of
    ``vbes train imitation``) or ``NAME=SPEC.json`` (kind + params) -> the evaluation's
    baseline behaviors."""
    out: dict[str, dict] = {}
    for name, value in _checkpoints(specs, "--baseline").items():
        if not Path(value).is_file():
            raise ConfigError(f"--baseline {name}: no such file {value}")
        if value.endswith(".zip"):
            out[name] = {"kind": "sb3-policy", "params": {"checkpoint": value}}
        elif value.endswith(".pt"):
            out[name] = {"kind": "imitation-policy", "params": {"checkpoint": value}}
        else:
            out[name] = read_json(value)
    return out


def _plugins(modules: list[str] | None) -> None:
    for module in modules or []:
        try:
            importlib.import_module(module)
        except ImportError as err:
            raise ConfigError(f"--plugin {module}: cannot import it ({err})") from None


def print_summary(summary: dict, out: Path) -> None:
    print((out / "table.md").read_text())
    agree, n = summary["replay_agrees"], len(summary["samples"])
    print(f"replayed sample episodes agreeing with the rollouts: {agree}/{n}")
    if (out / "training.md").is_file():  # vbes reproduce: what each learned row cost
        print((out / "training.md").read_text())
    for real in sorted(out.glob("real-*/table.md")):  # vbes reproduce: the real-mesh test rows
        print(f"## {real.parent.name} (test-only real meshes)\n\n{real.read_text()}")
    print(f"report: {(out / 'index.html').resolve()}")


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from vbes.evaluation.run import evaluate
    from vbes.files import claim_folder, mark_folder

    config = EVAL_FLAGS.build(args, {}, path="evaluate")
    out = claim_folder(Path(args.out), REPORT_KIND, overwrite=args.overwrite, recognise=is_report)
    _plugins(args.plugin)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    rigs = _rigs(args.rig)
    if rigs is not None:
        config.rigs = rigs
    config.baselines = _baselines(args.baseline)
    summary = evaluate(
        config,
        out,
        selector=args.selector,
        train_data=args.train_data,
        policies=args.policies,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
        samples=args.samples,
        progress=not args.no_progress,
        checkpoints=_checkpoints(args.checkpoint),
    )
    mark_folder(out, REPORT_KIND)
    print_summary(summary, out)
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from vbes.pipeline.reproduce import reproduce

    summary, out = reproduce(
        args.task,
        args.scale,
        Path(args.out) if args.out else None,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
        progress=not args.no_progress,
        overwrite=args.overwrite,
        stop_after=args.stop_after,
    )
    if summary is None:
        print(f"[reproduce] stopped after {args.stop_after}; the same command without --stop-after goes on from there")
        return 0
    print_summary(summary, out)
    return 0


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, help="parallel simulation workers (default: all cores)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local processes or Ray actors")
    p.add_argument("--ray-address", default=None, help="an existing Ray cluster (with --backend ray)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def add_commands(sub: argparse._SubParsersAction) -> None:
    from vbes.evaluation.policies import DEFAULT_POLICIES, policy_names
    from vbes.files import OVERWRITE_HELP

    ev = sub.add_parser(
        "evaluate",
        help="closed-loop evaluation on unseen objects and views, with a report",
        description="Run every library behavior on episodes of held-out objects while rendering "
        "views from each camera rig, let every policy (the selector, random, the best single "
        "behavior, the oracle, registered baselines) choose from the views, and write table.md, "
        "CSV/JSON of every episode, charts, replayed sample episodes and index.html under --out. "
        "Rerunning the same command reuses the finished rollouts.",
    )
    EVAL_FLAGS.add_to(ev)
    ev.add_argument(
        "--rig",
        action="append",
        metavar="NAME=JSON",
        help="a camera rig as CameraRigConfig fields over the training rig, e.g. "
        'unseen=\'{"azimuths_deg": [18, 54], "distance": 0.6}\' (repeatable; default: the training rig '
        "and one with azimuths offset by 18 degrees at 0.6 m)",
    )
    ev.add_argument("--selector", default=None, help="trained selector checkpoint (best.pt)")
    ev.add_argument(
        "--checkpoint",
        action="append",
        metavar="NAME=PATH",
        help="the model of policy NAME, e.g. vbes-2d=runs/selector-2d/best.pt (repeatable; the ablations)",
    )
    ev.add_argument(
        "--baseline",
        action="append",
        metavar="NAME=PATH",
        help="a closed-loop baseline run in every episode beside the library: a trained policy (.zip, e.g. "
        "abstract-3d=runs/grasp-a3d/abstract-3d/policy.zip for vbes library train-push --task grasp; .pt, e.g. "
        "contextual-3d=runs/imitation/policy.pt for vbes train imitation, run once per rig with its views) or a "
        "behavior spec (.json with kind and params); its row is the policy of the same name (repeatable)",
    )
    ev.add_argument("--train-data", default=None, help="training scene store (picks the best single behavior)")
    ev.add_argument(
        "--policies",
        nargs="+",
        default=None,
        help=f"policies to score (registered: {', '.join(policy_names())}; default: "
        f"{' '.join(DEFAULT_POLICIES)}, those whose inputs are given)",
    )
    ev.add_argument("--plugin", action="append", help="import this module first (it may register policies)")
    ev.add_argument("--samples", type=int, default=4, help="episodes to replay live as GIFs (default 4)")
    ev.add_argument("--threads", type=int, default=None, help="torch CPU threads for the selector")
    ev.add_argument("--out", default="runs/evaluate", help="report folder (default runs/evaluate)")
    ev.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    _backend_args(ev)
    ev.set_defaults(func=_cmd_evaluate)

    rp = sub.add_parser(
        "reproduce",
        help="the whole pipeline for one task and scale, stage by stage, resumable",
        description="objects -> library -> collection -> selector (+ detector) -> baselines -> "
        "evaluation -> report. Each stage is skipped when its output exists and matches its "
        "config; an interrupted run resumes where it stopped.",
    )
    rp.add_argument(
        "--task", choices=["grasp", "push", "transport"], default="grasp", help="which task (default grasp)"
    )
    rp.add_argument(
        "--scale",
        choices=SCALE_NAMES,
        default="tiny",
        help="preset scale: tiny (minutes), small (the CPU reference), paper-objects (small's networks on the "
        "paper's catalogues: 207/67 grasp, 75/25 push objects, 200 test episodes per cell), paper (needs a GPU); "
        "default tiny",
    )
    rp.add_argument("--out", default=None, help="run folder (default runs/reproduce/TASK-SCALE)")
    rp.add_argument(
        "--stop-after",
        default=None,
        metavar="STAGE",
        help="stop once this stage is done (objects, library, collection, selector, baselines, imitation, "
        "evaluation, real-meshes, report), to cut a long run into sessions; rerun to go on",
    )
    rp.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    _backend_args(rp)
    rp.set_defaults(func=_cmd_reproduce)
