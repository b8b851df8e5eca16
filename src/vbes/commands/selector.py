"""Command-line entry points of the selector, for :func:`vbes.cli.build_parser` to attach:
:func:`add_commands` (``vbes train selector``, ``vbes selector predict|pictures``) and
:func:`add_bench` (``vbes bench selector``)."""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from vbes.commands.flags import ConfigFlags, Flag
from vbes.commands.guards import claim_out, clear_out, visible
from vbes.config import ConfigError

VIEW_KEYS = ("rgb", "depth", "intrinsics", "world_T_cam")
DATA_HELP = (
    "scene store written by vbes collect (several of one library: comma-separated paths, e.g. "
    "collected on different machines), or sim:CATALOGUE[:SCENES] to render scenes from the simulator"
)


def _threads(args: argparse.Namespace, processes: int = 1) -> None:
    """torch's CPU threads: ``--threads``, else where ``processes`` share this machine's cores
    (a data-parallel run) an equal share of them, at least 1; otherwise torch's choice."""
    threads = getattr(args, "threads", None)
    if not threads and processes > 1:
        threads = max(1, _cores() // processes)
    if threads:
        import torch

        torch.set_num_threads(threads)


def _cores() -> int:
    """CPU cores this process may run on."""
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


#: The TrainConfig fields ``vbes train selector`` sets by flag (name, type, help and the presets'
#: defaults from the config; :mod:`vbes.commands.flags`).
TRAIN_FLAGS = ConfigFlags(
    "vbes.selector.config:TrainConfig",
    [
        "mode",
        "model.features",
        "steps",
        "batch_size",
        Flag("time_limit_min", name="time-limit"),
        "val_every",
        "lr_schedule",
        "ema_decay",
        Flag("swa_from", none="0"),
        "crop_jitter",
        Flag("loss.choice", name="choice-loss"),
        "mirror",
        "turn",
        "sample",
        "choice_margin",
        "seed",
        "device",
        "precision",
        "prefetch",
    ],
    presets="vbes.selector.config:PRESETS",
)


def _train_config(args: argparse.Namespace):
    """The TrainConfig of a ``vbes train selector`` command line: --preset, --config, the flags."""
    from vbes.selector.config import preset

    config = TRAIN_FLAGS.build(args, preset(args.preset), args.config, "train")
    if getattr(args, "sensor_noise", None):
        from dataclasses import replace

        from vbes.sim.sensors import sensor_noise

        config = replace(config, sensor_noise=sensor_noise(args.sensor_noise))
    return config


#: vbes.selector.active.ACQUISITIONS, written here so that --help does not import torch.
ACTIVE_ACQUISITIONS = ("random-k", "uncertainty", "disagreement", "decision")

SENSOR_NOISE_HELP = (
    "the input views as a real RGB-D camera would give them (vbes.sim.sensors): a preset (none, depth, "
    "colour, calib1 = 1 cm / 1 deg, calib2 = 2 cm / 2 deg, all1, all2 = depth + colour + calib1 / calib2), a "
    "JSON file or inline JSON of SensorNoiseConfig fields"
)


def _cmd_train_selector(args: argparse.Namespace) -> int:
    """``vbes train selector``: one process, one of a process group (torchrun), or ``--ddp N``."""
    from vbes import distributed
    from vbes.selector.train import check_processes

    if getattr(args, "ddp", None) is not None:
        return _launch_ddp(args)
    config = _train_config(args)
    device = config.torch_device().type
    _threads(args, distributed.local_processes() if device == "cpu" else 1)
    check_processes(config, distributed.env_world_size())
    started = distributed.start(device)
    try:
        return _train_selector(args, config, distributed.rank() == 0)
    finally:
        if started:
            distributed.stop()


def _train_selector(args: argparse.Namespace, config: Any, lead: bool) -> int:
    """Check --out, read the data and train; ``lead``: rank 0 of a process group (or the only
    process), which alone checks, clears and writes --out and prints."""
    from vbes.selector.batches import open_data
    from vbes.selector.train import train_selector

    out = Path(args.out)
    if lead:
        out = _claim_run_folder(args)
    progress = lead and not args.no_progress
    data = open_data(
        args.data, config.views_per_scene, config.val_fraction, config.seed, progress, args.val_data, args.test_set
    )
    init = Path(args.init) if args.init else None
    if args.overwrite and lead:
        clear_out(out)
    summary = train_selector(
        config, data, out, init=init, progress=progress, allow_config_change=args.allow_config_change
    )
    if not lead:
        return 0
    best = summary["best"] or {}
    metrics = best.get("metrics", {})
    print(
        f"selector {config.preset}: {summary['steps']} steps ({summary['stopped_by']}), "
        f"{summary['elapsed_s']:.0f} s, {summary['samples_per_s']} samples/s; best at step {best.get('step')}: "
        + ", ".join(f"{k} {_fmt(metrics.get(k))}" for k in ("auc", "selection", "oracle", "best_single", "random"))
    )
    out = Path(args.out)
    print(f"checkpoints: {out / 'best.pt'}, {out / 'checkpoint.pt'}; summary: {out / 'summary.json'}")
    return 0


def _claim_run_folder(args: argparse.Namespace) -> Path:
    """--out checked before the data is read: a new, empty or selector run folder that kept its
    checkpoint.pt (any folder with --overwrite), never one of the inputs."""
    from vbes.selector.train import RUN_KIND, is_selector_run, refuse_lost_checkpoint

    inputs = [args.data, args.val_data, args.init]
    out = claim_out(Path(args.out), RUN_KIND, args.overwrite, is_selector_run, inputs)
    if not args.overwrite:
        refuse_lost_checkpoint(out)  # before reading the data (train_selector checks it again)
    return out


def _launch_ddp(args: argparse.Namespace) -> int:
    """``--ddp N``: check the config and --out here, then run this command (without --ddp) in N
    processes on this machine through torch's elastic launcher, as ``torchrun --standalone``
    would (a free port, all stopped when one fails); a failed process's error is printed by it."""
    import sys
    import uuid

    from torch.distributed.elastic.multiprocessing.errors import ChildFailedError
    from torch.distributed.launcher.api import LaunchConfig, elastic_launch

    from vbes import distributed
    from vbes.selector.train import check_processes

    n = args.ddp
    if n < 1:
        raise ConfigError(f"--ddp: expected a number of processes >= 1, got {n}")
    if distributed.env_world_size() > 1:
        raise ConfigError("--ddp: this command already runs in a process group (torchrun); drop --ddp")
    config = _train_config(args)
    config.validate()
    check_processes(config, n)
    if config.torch_device().type == "cuda":
        import torch

        if torch.cuda.device_count() < n:
            raise ConfigError(f"--ddp: {n} processes need {n} GPUs, this machine has {torch.cuda.device_count()}")
    _claim_run_folder(args)
    launch = LaunchConfig(
        min_nodes=1,
        max_nodes=1,
        nproc_per_node=n,
        run_id=f"vbes-{uuid.uuid4().hex[:12]}",
        rdzv_backend="c10d",
        rdzv_endpoint="localhost:0",
        max_restarts=0,
    )
    try:
        with _launcher_quiet():
            elastic_launch(launch, _ddp_process)(argparse.Namespace(**{**vars(args), "ddp": None}))
    except ChildFailedError as err:
        codes = sorted({f.exitcode for f in err.failures.values()})
        if codes != [2]:  # not one of the command's own one-line errors: the tracebacks
            print(str(err), file=sys.stderr)
        ranks = ", ".join(str(r) for r in sorted(err.failures))
        print(f"vbes: train selector --ddp {n}: process {ranks} failed (exit code {codes})", file=sys.stderr)
        return 2 if codes == [2] else 1
    return 0


@contextmanager
def _launcher_quiet() -> Iterator[None]:
    """Silence the launcher's own log lines (a failed process's error is printed once, by it or after)."""
    import logging

    names = [
        n
        for n in logging.root.manager.loggerDict
        if n.startswith(("torch.distributed.elastic", "torch.multiprocessing"))
    ]
    levels = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for n, level in levels.items():
            logging.getLogger(n).setLevel(level)


def _ddp_process(args: argparse.Namespace) -> int:
    """One process of ``--ddp N``: the command, its input errors one line and status 2 as ``vbes``'s."""
    import sys

    try:
        return _cmd_train_selector(args)
    except ConfigError as err:
        if getattr(args, "debug", False):
            raise
        print("vbes: error: " + " ".join(str(err).splitlines()), file=sys.stderr)
        raise SystemExit(2) from None


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.3f}" if isinstance(value, float) else str(value)


def _scene_items(args: argparse.Namespace, count: int, views: int) -> tuple[list[dict[str, Any]], Any]:
    """``count`` scene items of ``views`` views named by --views FILE.npz or --data SPEC (+ --split, --scene)."""
    import numpy as np

    from vbes.selector.batches import open_data

    if args.views:
        path = Path(args.views)
        if not path.is_file():
            raise ConfigError(f"--views {path}: no such file")
        with np.load(path, allow_pickle=False) as f:
            item = {k: f[k] for k in f.files}
        missing = [k for k in VIEW_KEYS if k not in item]
        if missing:
            raise ConfigError(f"--views {path}: missing arrays {missing} (need rgb, depth, intrinsics, world_T_cam)")
        return [item], None
    if not args.data:
        raise ConfigError("give the scene with --views FILE.npz or --data SPEC")
    data = open_data(args.data, views, progress=False, test_set=True)  # scoring, not tuning: all splits
    source = data.val if args.split == "val" else data.train
    if not 0 <= args.scene < len(source):
        raise ConfigError(f"--scene: expected 0..{len(source) - 1} ({args.split} scenes), got {args.scene}")
    return [source[i] for i in range(args.scene, min(len(source), args.scene + count))], data


def _margin_note(pred: Any, margin: float) -> str:
    """Why the choice is not the most probable behavior, when it is not."""
    if pred.best == pred.ranking[0][0]:
        return ""
    p = dict(pred.ranking)[pred.best]
    return f" (p {p:.3f}: within the checkpoint's choice margin {margin} of the top, the one best on its training data)"


def _predict_frames(args: argparse.Namespace) -> int:
    """``selector predict --frames DIR``: views from files, box in their world frame."""
    import numpy as np

    from vbes.data.frames import read_frames
    from vbes.files import atomic_write_bytes
    from vbes.selector.inference import Selector
    from vbes.selector.pictures import prediction_picture

    if args.views or args.data or args.box == "gt":
        raise ConfigError("--frames: give the scene by --frames alone (not with --views, --data or --box gt)")
    size = tuple(args.image_size)
    if len(size) != 2 or min(size) < 16:
        raise ConfigError(f"--image-size: expected WIDTH HEIGHT of at least 16 pixels, got {args.image_size}")
    selector = Selector.load(args.checkpoint, args.library, device=args.device)
    frames = read_frames(args.frames, size=size)  # type: ignore[arg-type]
    pred = selector.predict_frames(frames, box_source=args.box)
    c, h = (np.round(a.astype(float), 3).tolist() for a in (pred.box_center, pred.box_half_extents))
    plane = frames.workspace.plane_source
    print(f"box ({pred.box_source}): centre {c} half-extents {h} (frames' world; table plane {plane})")
    for name, p in pred.ranking[: args.top]:
        print(f"{name:<24} {p:.3f}")
    print(f"choice: {pred.best}" + _margin_note(pred, selector.config.choice_margin))
    print(f"latency: {pred.latency_ms:.1f} ms ({len(frames.names)} views at {size[0]} x {size[1]})")
    if args.picture:
        atomic_write_bytes(Path(args.picture), prediction_picture(frames.item(), pred, top=args.top))
        print(f"picture: {args.picture}")
    if args.json:
        record = {"box_source": pred.box_source, "box_center": c, "box_half_extents": h, "choice": pred.best}
        print(json.dumps({**record, "ranking": pred.ranking}))
    return 0


def _cmd_selector_predict(args: argparse.Namespace) -> int:
    import numpy as np

    from vbes.selector.inference import Selector

    _threads(args)
    if args.frames:
        return _predict_frames(args)
    items, data = _scene_items(args, 1, args.num_views)
    library = data.behaviors if data is not None else args.library
    if data is not None:
        from vbes.selector.checkpoint import check_library, load_checkpoint

        path = Path(args.checkpoint)
        check_library(load_checkpoint(path), data.behaviors, data.library, path, data.digest)
    selector = Selector.load(args.checkpoint, library, device=args.device)
    item = {k: v[: args.num_views] if k in VIEW_KEYS else v for k, v in items[0].items()}
    box = None
    if args.box == "gt":
        if "box_center" not in item:
            raise ConfigError("--box gt: the scene has no box_center / box_half_extents")
        box = (item["box_center"], item["box_half_extents"])
    source = "detector" if args.box == "gt" else args.box
    pred = selector.predict(item, box=box, box_source=source)
    again = selector.predict(item, box=box, box_source=source)  # warm: the latency a loop sees
    c, h = (np.round(a.astype(float), 3).tolist() for a in (pred.box_center, pred.box_half_extents))
    print(f"box ({pred.box_source}): centre {c} half-extents {h}")
    labels = dict(zip(selector.behaviors, item.get("labels", []), strict=False))
    tried = dict(zip(selector.behaviors, item.get("label_mask", np.ones(len(labels))), strict=False))
    for name, p in pred.ranking[: args.top]:
        outcome = "" if name not in labels else "success" if labels[name] > 0.5 else "failure"
        outcome = "not tried" if outcome and tried[name] < 0.5 else outcome
        print(f"{name:<24} {p:.3f}" + (f"  stored: {outcome}" if outcome else ""))
    print(f"choice: {pred.best}" + _margin_note(pred, selector.config.choice_margin))
    print(f"latency: {pred.latency_ms:.1f} ms first call, {again.latency_ms:.1f} ms warm ({len(item['rgb'])} views)")
    if args.json:
        record = {"box_source": pred.box_source, "box_center": c, "choice": pred.best, "ranking": pred.ranking}
        print(json.dumps(record))
    return 0


#: What ``vbes selector validate`` prints, in order: (key, label).
VALIDATE_FIGURES = (
    ("auc", "success-prediction ROC-AUC"),
    ("oracle", "oracle (any behavior succeeded)"),
    ("best_single", "best single behavior, in hindsight (the one best on these scenes)"),
    ("trained_single", "best single behavior, as deployed (the one best on the training data)"),
    ("random", "random behavior"),
    ("selection_over_oracle", "selection / oracle"),
    ("selection_argmax", "selection, plain argmax"),
    ("selection_detected", "selection, detected box"),
    ("selection_refined", "selection, detected box refined by the depth points"),
    ("selection_depth_box", "selection, box from depth"),
    ("view_invariance", "view invariance (the same choice from 3 other views)"),
    ("view_invariance_argmax", "view invariance, plain argmax"),
    ("view_invariance_outcome", "same stored outcome from 3 other views"),
    ("detector_iou", "detector mean 3D IoU"),
    ("detector_ap25", "detector AP@0.25"),
    ("refined_iou", "detected box refined by the depth points, mean 3D IoU"),
    ("depth_box_iou", "box from depth mean 3D IoU"),
    ("occupancy_iou", "occupancy IoU"),
    ("occupancy_iou_above_table", "occupancy IoU above the table"),
    ("view_l2", "view-prediction L2"),
)


def _cmd_selector_validate(args: argparse.Namespace) -> int:
    from vbes.config import to_dict
    from vbes.files import atomic_write_bytes
    from vbes.selector.batches import Concat, open_data
    from vbes.selector.checkpoint import check_library, load_net
    from vbes.selector.validate import validate
    from vbes.stats import Rate

    _threads(args)
    path = Path(args.checkpoint)
    net, config, payload = load_net(path, choice_margin=args.choice_margin, input_views=args.input_views)
    data = open_data(args.data, config.views_per_scene, config.val_fraction, config.seed, False, test_set=True)
    check_library(payload, data.behaviors, data.library, path, data.digest)
    source = {"val": data.val, "train": data.train, "all": Concat([data.train, data.val])}[args.split]
    from vbes.sim.sensors import sensor_noise

    noise = sensor_noise(args.sensor_noise)
    metrics = validate(net, source, config, args.scenes, sensor_noise=noise)
    n = metrics.get("selection_scenes") or 0
    what = {"val": "held-out", "train": "training", "all": "(all)"}[args.split]
    seen = f"; views with sensor noise {args.sensor_noise}" if noise is not None else ""
    print(f"{path} (step {payload.get('step')}) on {metrics['scenes']} {what} scenes of {args.data}{seen}")
    if config.choice_margin > 0 and net.behavior_prior is not None:
        print(f"  choice: of the behaviors within {config.choice_margin} of the top, the most successful in training")
    if n:
        picked = Rate(round(metrics["selection"] * n), n)
        print(f"  selection (stored outcome of the chosen behavior): {picked} on {n} scenes with every behavior tried")
        if metrics.get("selection_object_interval"):
            lo, hi = metrics["selection_object_interval"]
            k = len(metrics["selection_by_object"])
            print(f"  selection, 95% interval over objects (bootstrap of {k} objects): [{lo:.3f}, {hi:.3f}]")
    for key, label in VALIDATE_FIGURES:
        if metrics.get(key) is not None:
            print(f"  {label}: {_fmt(metrics[key])}")
    by = metrics.get("selection_by_category") or {}
    if by:
        cells = [
            f"{c} {round(v['selection'] * v['scenes'])}/{v['scenes']} (oracle {v['oracle']:.2f})" for c, v in by.items()
        ]
        print("  selection by category: " + ", ".join(cells))
    if args.by_object and metrics.get("selection_by_object"):
        print(f"  {'object':<34} scenes  selection  oracle  best single (hindsight / deployed)  AUC")
        for name, v in metrics["selection_by_object"].items():
            auc = "  -  " if v.get("auc") is None else f"{v['auc']:.3f}"
            deployed = f"{v['trained_single']:.2f}" if "trained_single" in v else "-"
            print(
                f"  {name:<34} {v['scenes']:>6}  {v['selection']:>9.2f}  {v['oracle']:>6.2f}"
                f"  {v['best_single']:>17.2f} / {deployed:<15}  {auc}"
            )
    if args.json:
        record = {"checkpoint": str(path), "step": payload.get("step"), "data": args.data, "split": args.split}
        record["sensor_noise"] = args.sensor_noise
        body = {**record, "config": to_dict(config), "metrics": metrics}
        atomic_write_bytes(Path(args.json), json.dumps(body, indent=1).encode())
        print(f"figures: {args.json}")
    return 0


#: The kind of output ``vbes selector pictures --out`` holds: a folder of PNGs, known by them
#: (:func:`_is_pictures`; not marked, so it stays a folder of pictures only).
PICTURES_KIND = "selector pictures"


def _is_pictures(path: Path) -> bool:
    """Whether a folder holds pictures only: PNG files (hidden entries aside, e.g. partial writes)."""
    entries = visible(Path(path))
    return bool(entries) and all(p.suffix.lower() == ".png" and p.is_file() for p in entries)


def _cmd_selector_pictures(args: argparse.Namespace) -> int:
    from vbes.files import refuse_inside_store
    from vbes.selector.checkpoint import checkpoint_config, load_checkpoint, load_net
    from vbes.selector.pictures import write_pictures

    out = Path(args.out)
    refuse_inside_store(out, itself=True)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, expected a folder for the {PICTURES_KIND}; choose another --out")
    claim_out(out, PICTURES_KIND, args.overwrite, _is_pictures)  # adds PNGs only: --overwrite deletes nothing
    _threads(args)
    path = Path(args.checkpoint)
    items, data = _scene_items(args, args.scenes, checkpoint_config(load_checkpoint(path), path).views_per_scene)
    names, library, digest = (data.behaviors, data.library, data.digest) if data is not None else (None, None, None)
    net, config, _ = load_net(path, names, library, digest)
    if not net.has_3d:
        raise ConfigError(f"{path}: a 2D-feature selector has no 3D grid, occupancy or view to picture")
    for path in write_pictures(net, config, items, out):  # unmarked: a folder of PNGs only is known as such
        print(f"picture: {path}")
    return 0


def _cmd_bench_selector(args: argparse.Namespace) -> int:
    from vbes.bench.selector import (
        bench_selector,
        compare_kernels,
        format_kernels,
        format_profile,
        format_results,
        profile_selector,
    )

    _threads(args)
    if args.profile and args.compare:
        raise ConfigError("--profile, --compare: expected at most one of them")
    if args.compare:
        print(format_kernels(compare_kernels(args.preset, args.steps or 10, args.rounds)))
    elif args.profile:
        print(format_profile(profile_selector(args.preset, args.steps or 3)))
    else:
        print(format_results(bench_selector(args.preset, args.steps or 10, args.rounds)))
    return 0


def _threads_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch CPU threads (default: torch's choice, all cores); 1 where other jobs share the cores",
    )


def add_train_selector(train_sub: Any) -> argparse.ArgumentParser:
    """``selector`` under an existing ``train`` subcommand group."""
    tr = train_sub.add_parser(
        "selector",
        help="train (or resume) the visually-grounded selector on scenes with interaction labels",
        description="Train the GRNN 3D features, the self-supervised heads (occupancy, view prediction), the "
        "3D detector and one key per behavior (eq. 4) on a scene store, validating on held-out objects. "
        "Writes checkpoint.pt (resumable), best.pt (best validation), history.json, summary.json and tb/ "
        "under --out; running the same command again resumes. Data parallel on several processes: --ddp N "
        "on this machine, or under torchrun (e.g. torchrun --nproc-per-node N -m vbes train selector ...; "
        "several machines: --nnodes, --rdzv-backend c10d, --rdzv-endpoint HOST:PORT), gloo on CPUs, NCCL on "
        "GPUs (one per process); each process computes its share of every batch of --batch-size, so the "
        "steps are one process's, and a checkpoint resumes in any number of processes (docs/selector.md).",
    )
    tr.add_argument("--data", required=True, help=DATA_HELP)
    tr.add_argument(
        "--preset", choices=["tiny", "small", "paper"], default="small", help="config preset (default: small)"
    )
    tr.add_argument(
        "--config", default=None, help="JSON file of TrainConfig fields over the preset (flags override it)"
    )
    tr.add_argument(
        "--val-data",
        default=None,
        help="scene stores (comma-separated) to validate on: held-out objects collected with --all-behaviors, "
        "e.g. a validation catalogue seed; default: a held-out share (val_fraction) of --data's training "
        "objects. Stores of the training catalogues' test objects, or of test-only (imported_test) objects, "
        "are refused: the test split is sealed (docs/evaluation.md)",
    )
    tr.add_argument(
        "--i-know-this-is-the-test-set",
        dest="test_set",
        action="store_true",
        help="let --val-data hold sealed test objects, and validate on --data's own test scenes where it "
        "has them (figures tuned this way are not test figures: docs/evaluation.md)",
    )
    _run_folder_options(tr)
    tr.add_argument("--init", default=None, help="warm-start from this checkpoint (new behaviors get new keys)")
    TRAIN_FLAGS.add_to(tr)
    tr.add_argument("--sensor-noise", default=None, help=SENSOR_NOISE_HELP + " (default: none; overrides --config's)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    tr.add_argument(
        "--ddp",
        type=int,
        default=None,
        metavar="N",
        help="train in N data-parallel processes on this machine (--batch-size a multiple of N; on CPUs each "
        "gets cores / N threads unless --threads); without it, under torchrun, the run is torchrun's processes",
    )
    _threads_option(tr)
    tr.set_defaults(func=_cmd_train_selector)
    return tr


def _run_folder_options(tr: argparse.ArgumentParser) -> None:
    """--out and what may happen to what it holds (a new run, a resume, a replacement)."""
    tr.add_argument(
        "--out",
        default="runs/selector",
        help="run folder: new, empty or a selector run to resume (default: runs/selector)",
    )
    tr.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what --out holds (another run, other files) with a new run; never an input of this run",
    )
    tr.add_argument(
        "--allow-config-change",
        action="store_true",
        help="resume --out's run with a config that differs from its checkpoint's (recorded in the "
        "checkpoint and summary.json); without it only steps (constant lr), the time limit, the device "
        "and the log and checkpoint intervals may change; the model and mode never do",
    )


def _choice_margin_option(parser: argparse.ArgumentParser, default: str) -> None:
    parser.add_argument(
        "--choice-margin",
        type=float,
        default=None,
        help="choose, of the behaviors within this predicted probability of the most likely one, the one "
        f"most successful on the training data; 0: the plain argmax (default: {default})",
    )


def _scene_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "checkpoint", help="selector checkpoint (best.pt or checkpoint.pt of a run, or zoo:selector/NAME)"
    )
    parser.add_argument("--data", default=None, help=DATA_HELP)
    parser.add_argument("--split", choices=["val", "train"], default="val", help="scenes of --data (default: val)")
    parser.add_argument("--scene", type=int, default=0, help="index of the (first) scene in the split (default: 0)")
    parser.add_argument("--views", default=None, help="NPZ file with arrays rgb, depth, intrinsics, world_T_cam")
    _threads_option(parser)


def add_commands(sub: Any) -> Any:
    """Add ``train selector`` and the ``selector`` group (predict, validate, pictures) to the top-level
    subparsers of ``vbes``; returns the ``train`` group for other trainable parts."""
    train = sub.add_parser("train", help="train learned components (the selector, the imitation baselines)")
    train_sub = train.add_subparsers(dest="train", required=True, metavar="WHAT")
    add_train_selector(train_sub)

    sel = sub.add_parser("selector", help="use a trained selector: predict, validate, pictures")
    sel_sub = sel.add_subparsers(dest="selector_cmd", required=True, metavar="ACTION")
    pr = sel_sub.add_parser(
        "predict",
        help="rank the behaviors for one scene, with the object's box and the latency",
        description="Load a checkpoint, lift the scene's views, find the object (detector, classical box from "
        "depth, or the ground truth) and print the behaviors ranked by predicted success.",
    )
    _scene_options(pr)
    pr.add_argument(
        "--box",
        choices=["detector+depth", "detector", "depth", "gt"],
        default="detector+depth",
        help="where the box comes from: the learned detector's box fitted to the depth cluster it "
        "lands on, the detector's box as it is, the classical box from depth, or the scene's true box "
        "(default: detector+depth)",
    )
    pr.add_argument(
        "--frames",
        default=None,
        help="a frames folder (frames.json + colour/depth images of calibrated cameras, docs/frames.md; "
        "vbes scenes export writes one): rank the behaviors for the object in it",
    )
    pr.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=[128, 128],
        metavar=("WIDTH", "HEIGHT"),
        help="with --frames: resize every view to this (intrinsics with it; default 128 128, the training size)",
    )
    pr.add_argument("--picture", default=None, help="with --frames: write a PNG of the views, box and ranking here")
    pr.add_argument("--library", default=None, help="with --views or --frames: refuse a checkpoint of another library")
    pr.add_argument("--top", type=int, default=10, help="behaviors to print (default: 10)")
    pr.add_argument("--num-views", type=int, default=3, help="views of the scene to use (default: 3)")
    pr.add_argument("--device", default="cpu", help="cpu or cuda[:N] (default: cpu)")
    pr.add_argument("--json", action="store_true", help="also print the result as one JSON line")
    pr.set_defaults(func=_cmd_selector_predict)
    val = sel_sub.add_parser(
        "validate",
        help="every held-out figure of a checkpoint on a scene store (selection, view invariance, detector...)",
        description="Validate a checkpoint as training does, on --data's held-out scenes: its test split, or "
        "else the share of training objects the training run held out (same seed). Prints selection success "
        "with its 95% interval against the oracle, best single and random behavior, ROC-AUC, view invariance, "
        "the detector's IoU and AP@0.25, occupancy IoU and view-prediction L2. It scores any store, test "
        "stores too; choosing anything by a test store's figures breaks the sealed test split "
        "(docs/evaluation.md): choose on validation stores.",
    )
    val.add_argument("checkpoint", help="selector checkpoint (best.pt or checkpoint.pt of a run)")
    val.add_argument("--data", required=True, help=DATA_HELP)
    val.add_argument(
        "--split",
        choices=["val", "train", "all"],
        default="val",
        help="scenes of --data: val (held out), train, or all of them, for a store of objects the checkpoint "
        "never saw, e.g. another catalogue seed (default: val)",
    )
    val.add_argument("--scenes", type=int, default=None, help="validate on at most this many scenes (default: all)")
    val.add_argument(
        "--input-views",
        type=int,
        default=None,
        help="views lifted per scene, and per draw of the view-invariance check (default: the checkpoint's)",
    )
    val.add_argument("--json", default=None, help="also write the figures, checkpoint and config to this file")
    val.add_argument("--by-object", action="store_true", help="also print a row of figures per object")
    _choice_margin_option(val, "the checkpoint's")
    val.add_argument("--sensor-noise", default=None, help=SENSOR_NOISE_HELP + " (default: none)")
    _threads_option(val)
    val.set_defaults(func=_cmd_selector_validate)
    pic = sel_sub.add_parser(
        "pictures",
        help="input views, predicted vs true occupancy and held-out view, behavior scores (PNG)",
        description="For --scenes scenes from --scene on: a PNG with the input views, predicted and true "
        "occupancy (top-down and a slice through the object), the predicted and the real held-out view and "
        "the behavior scores coloured by the stored outcomes.",
    )
    _scene_options(pic)
    pic.add_argument("--scenes", type=int, default=3, help="how many scenes (default: 3)")
    pic.add_argument(
        "--out",
        default="runs/selector/pictures",
        help="folder for the PNGs (scene-N.png): new, empty or one of pictures; never in a data store "
        "(default: runs/selector/pictures)",
    )
    pic.add_argument(
        "--overwrite",
        action="store_true",
        help="write into --out even if it holds other files or another kind of vbes output; PNGs of the "
        "same names are replaced, nothing else is removed",
    )
    pic.set_defaults(func=_cmd_selector_pictures)
    return train_sub


def _cmd_bench_sensor_noise(args: argparse.Namespace) -> int:
    from vbes.bench.sensors import presets_of, run_presets, table
    from vbes.files import atomic_write_bytes

    _threads(args)
    presets = presets_of(args.presets)
    rows = [run_presets(c, args.data, args.split, presets, args.scenes) for c in args.checkpoints]
    print(f"selection on {args.data} ({args.split} scenes), each preset against no noise in this run:")
    print(table(rows))
    if args.json:
        body = [{"checkpoint": r.checkpoint, "preset": r.preset, "metrics": r.metrics} for rs in rows for r in rs]
        atomic_write_bytes(Path(args.json), json.dumps({"data": args.data, "split": args.split, "rows": body}).encode())
        print(f"figures: {args.json}")
    return 0


def _cmd_bench_active(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from vbes.bench.active import curves, open_pools, plot, report
    from vbes.files import atomic_write_bytes
    from vbes.selector.active import ActiveConfig

    _threads(args)
    try:
        fractions = tuple(float(f) for f in args.fractions.split(","))
    except ValueError:
        raise ConfigError(f"--fractions: expected comma-separated shares, got {args.fractions!r}") from None
    config = ActiveConfig(fractions=fractions, ensemble=args.ensemble, dims=args.dims, steps=args.steps)
    config.validate()
    acquisitions = [a for a in args.acquisitions.split(",") if a]
    pool, val, feature_s = open_pools(args.encoder, args.data, args.val_data)
    start = time.perf_counter()
    results = curves(pool, val, config, acquisitions, args.seeds)
    loop_s = time.perf_counter() - start
    labels = int(pool.tried.sum())
    print(
        f"pool: {len(pool)} scenes, {labels} labels of {len(pool.behaviors)} behaviors; validation: {len(val)} scenes "
        f"of {len(set(val.objects))} held-out objects; {args.seeds} seeds"
    )
    print(report(results, val, fractions))
    train_s = sum(r.train_s for runs in results.values() for run in runs for r in run)
    print(
        f"time: features {feature_s:.0f} s (0 when cached), active loops {loop_s:.0f} s, "
        f"of which training {train_s:.0f} s"
    )
    out = Path(args.out)
    plot(results, out / "curves.png", f"{'/'.join(Path(args.data).parts[-3:])} ({labels} labels)")
    body = {
        "encoder": args.encoder,
        "data": args.data,
        "val_data": args.val_data,
        "config": asdict(config),
        "runs": {a: [[asdict(r) for r in run] for run in runs] for a, runs in results.items()},
    }
    atomic_write_bytes(out / "curves.json", json.dumps(body, indent=1).encode())
    print(f"curves: {out / 'curves.png'}, {out / 'curves.json'}")
    return 0


def add_bench(bench_sub: Any) -> None:
    """Add ``selector``, ``sensor-noise`` and ``active`` to the subparsers of ``vbes bench``."""
    ac = bench_sub.add_parser(
        "active",
        help="label-efficiency curves of active interaction-label acquisitions against random-k, in one run",
        description="Simulate active label collection on an all-behaviors store (vbes.selector.active): frozen "
        "features of a label-free encoder, an ensemble of linear heads retrained each round, acquisitions "
        "querying the untried (scene, behavior) pairs; validation selection and AUC on held-out objects per "
        "share of the labels, per acquisition and seed.",
    )
    ac.add_argument("encoder", help="a selector trained with --mode pretrain (its 3D encoder is frozen)")
    ac.add_argument("--data", required=True, help="an all-behaviors store (its training objects are the pool)")
    ac.add_argument("--val-data", default=None, help="validation store (default: --data's held-out objects)")
    ac.add_argument("--acquisitions", default=",".join(ACTIVE_ACQUISITIONS), help="comma-separated (default: all)")
    ac.add_argument(
        "--fractions",
        default="0.1,0.2,0.3333,0.5,1.0",
        help="label shares of the rounds (default 0.1,0.2,0.3333,0.5,1.0)",
    )
    ac.add_argument("--seeds", type=int, default=3, help="runs per acquisition (default 3)")
    ac.add_argument("--ensemble", type=int, default=5, help="heads per run (default 5)")
    ac.add_argument("--dims", type=int, default=256, help="principal components of the features (default 256)")
    ac.add_argument("--steps", type=int, default=300, help="Adam steps per round (default 300)")
    ac.add_argument("--out", default="runs/bench-active", help="folder for curves.png and curves.json")
    _threads_option(ac)
    ac.set_defaults(func=_cmd_bench_active)
    sn = bench_sub.add_parser(
        "sensor-noise",
        help="a selector's selection with real-camera noise on its input views, against none, in one run",
        description="Validate each checkpoint on --data's scenes once per noise preset (vbes.sim.sensors: depth "
        "noise and holes, colour jitter, calibration error) and print selection with the true box and with the "
        "box the selector finds, each against the noise-free row with a paired 95% interval over objects "
        "(vbes.bench.sensors).",
    )
    sn.add_argument("checkpoints", nargs="+", help="selector checkpoints or zoo names; the first is the reference")
    sn.add_argument("--data", required=True, help=DATA_HELP)
    sn.add_argument(
        "--split", choices=["val", "all"], default="all", help="scenes of --data: held out, or all (default all)"
    )
    sn.add_argument(
        "--presets",
        default="none,depth,colour,calib1,calib2,all1,all2",
        help="comma-separated noise presets (none is always measured; default: all of them)",
    )
    sn.add_argument("--scenes", type=int, default=None, help="at most this many scenes (default: all)")
    sn.add_argument("--json", default=None, help="also write every row's figures to this file")
    _threads_option(sn)
    sn.set_defaults(func=_cmd_bench_sensor_noise)
    b = bench_sub.add_parser(
        "selector",
        help="selector training samples/s and 3-view inference ms beside the FLOPs of one forward pass",
        description="Count the FLOPs of one forward pass (torch.utils.flop_counter), time training steps and "
        "3-view inference of a preset on synthetic scenes, and a dense matmul measured in the same run as the "
        "baseline rate of this CPU; prints achieved GFLOP/s of each.",
    )
    b.add_argument(
        "--preset", choices=["tiny", "small", "paper"], default="small", help="config preset (default: small)"
    )
    b.add_argument("--steps", type=int, default=None, help="timed training steps per round (default: 10; --profile: 3)")
    b.add_argument(
        "--profile",
        action="store_true",
        help="instead: profile training steps and 3-view inferences (torch.profiler, CPU) and print where the "
        "time goes per part of the selector (lift, 3D encoder, crops, heads, losses, backward, optimizer, data)",
    )
    b.add_argument(
        "--compare",
        action="store_true",
        help="instead: time today's kernels against the reference ones (every speed-up of "
        "vbes.perception.kernels off: the code before them) side by side in one run, with the matmul rate "
        "of each, and print how far their losses and predictions differ",
    )
    b.add_argument("--rounds", type=int, default=3, help="alternating rounds (default: 3)")
    _threads_option(b)
    b.set_defaults(func=_cmd_bench_selector)
