"""Training the selector: resumable, checkpointed atomically, logged to TensorBoard.

Every step draws its batch (scenes and views) from a generator seeded by ``(seed, step)``, so
a run killed and resumed from ``checkpoint.pt`` continues exactly as an uninterrupted one.
``best.pt`` keeps the weights of the best validation on held-out objects so far; running the
same command again resumes, and a finished run only reports.

With ``ema_decay`` set, validation, ``best.pt`` and the ``model`` of ``checkpoint.pt`` are an
exponential moving average of the weights; with ``swa_from`` set, from that step on they are the
equal-weight mean of the weights at every validation since (stochastic weight averaging), and
best.pt is the latest mean. Both use ``torch.optim.swa_utils``; ``checkpoint.pt`` then also keeps
the raw training weights to resume from. The learning rate follows ``lr_schedule``, a
function of the step alone, so resuming needs no scheduler state.

A resumed run must ask for the checkpoint's config, but for the fields of
:data:`FREE_ON_RESUME` (when it stops and how it reports, never what a step computes);
any other difference is refused naming every differing field, unless
``allow_config_change``: the run then continues with the new config and records the change
(``config_changes`` in the checkpoints and summary.json, a TensorBoard text and a printed line).
The model and the mode are never changed on resume (the weights and the optimizer would not
fit); the library must be the checkpoint's, by names and by digest where both know it.

In a process group of N (``torchrun``, or ``vbes train selector --ddp N``) the run is data
parallel (DistributedDataParallel): every process draws the whole step's batch as one process
would and loads, lifts and back-propagates only its own contiguous share of the rows; the
losses' denominators are counted over all of them (:mod:`vbes.distributed`), so a step computes
the one-process gradient. Rank 0 alone validates, writes the run folder and shows progress
while the others wait; a checkpoint of N processes resumes in any number that divides the batch.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import torch
from torch import Tensor, nn
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

from vbes import distributed
from vbes.behaviors.base import mirror_permutation, turn_sources
from vbes.config import ConfigError, to_dict
from vbes.files import atomic_write_bytes, claim_folder, mark_folder
from vbes.perception import kernels
from vbes.selector.batches import (
    DataSplits,
    SceneBatch,
    behavior_prior,
    collate,
    corrupt_inputs,
    mirror_item,
    object_weights,
    set_epoch,
    to_batch,
    turn_item,
)
from vbes.selector.checkpoint import (
    check_library,
    checkpoint_config,
    first_difference,
    init_from,
    load_checkpoint,
    save_checkpoint,
)
from vbes.selector.config import Mode, ModelConfig, TrainConfig
from vbes.selector.model import Outputs, SelectorNet, losses
from vbes.selector.validate import headline, validate

#: The kind of output a training run's folder holds (:func:`vbes.files.mark_folder`).
RUN_KIND = "selector run"

#: TrainConfig fields a resumed run may change without ``allow_config_change``: the step to
#: stop at (to extend a run; not under the cosine schedule, whose learning rates follow it),
#: the time limit, the device, its precision and prefetching, and how often it logs and
#: checkpoints. Everything else changes what the steps compute or what validation measures
#: (data split, views, losses, averaging, validation cadence and scenes, best.pt's figure).
FREE_ON_RESUME = ("steps", "time_limit_min", "device", "precision", "prefetch", "log_every", "checkpoint_every")


def is_selector_run(path: Path) -> bool:
    """Whether a folder holds a selector run (made before folders were marked, too)."""
    return (Path(path) / "checkpoint.pt").is_file() or (Path(path) / "best.pt").is_file()


#: What a run writes beside checkpoint.pt: a folder holding any of them without checkpoint.pt
#: holds a run that cannot resume (:func:`refuse_lost_checkpoint`).
RUN_FILES = ("best.pt", "history.json", "summary.json", "config.json")


def refuse_lost_checkpoint(out: Path) -> None:
    """Refuse to start a run from step 0 in a folder holding a run's best.pt, history.json or
    summary.json but not its checkpoint.pt: the new run would overwrite them silently."""
    out = Path(out)
    if out.is_dir() and not (out / "checkpoint.pt").exists() and any((out / n).exists() for n in RUN_FILES):
        raise ConfigError(
            f"{out} holds a run without its checkpoint.pt: it cannot resume; "
            "pass --overwrite to start a new run there, or use another --out"
        )


def config_differences(old: TrainConfig, new: TrainConfig) -> dict[str, list[Any]]:
    """Every field (dotted) where two configs differ, with its ``[old, new]`` values."""
    found: dict[str, list[Any]] = {}

    def walk(a: Any, b: Any, where: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for k in dict.fromkeys([*a, *b]):
                walk(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))
        elif a != b:
            found[where] = [a, b]

    walk(to_dict(old), to_dict(new), "")
    return found


def refused_changes(old: TrainConfig, new: TrainConfig) -> dict[str, list[Any]]:
    """The differences a resume needs ``allow_config_change`` for (see :data:`FREE_ON_RESUME`)."""
    cosine = "cosine" in (old.lr_schedule, new.lr_schedule)
    return {
        k: v for k, v in config_differences(old, new).items() if k not in FREE_ON_RESUME or (k == "steps" and cosine)
    }


def _check_data(config: TrainConfig, data: DataSplits) -> None:
    if len(data.train) == 0 or len(data.val) == 0:
        raise ConfigError(f"data: expected training and held-out scenes, got {len(data.train)} and {len(data.val)}")
    item = data.train[0]
    if config.use_labels and ("labels" not in item or "label_mask" not in item):
        raise ConfigError(
            f"data: mode {config.mode!r} needs interaction labels; use --mode pretrain for unlabelled scenes"
        )
    if config.use_labels and len(item["labels"]) != len(data.behaviors):
        raise ConfigError(f"data: scenes have {len(item['labels'])} labels for {len(data.behaviors)} behaviors")


def place_grid(config: TrainConfig, data: DataSplits) -> TrainConfig:
    """``config`` with its grid around the data's scenes: a grid left at its default (the Fetch
    table's centre) moves to where the data was collected (the transport task's start region);
    one set elsewhere is a ConfigError, since its crops would miss the objects."""
    center = data.scene_center
    have = tuple(float(v) for v in config.model.table_top_center)
    if center is None or np.allclose(have, center, atol=1e-3):
        return config
    if not np.allclose(have, ModelConfig().table_top_center, atol=1e-9):
        raise ConfigError(
            f"model.table_top_center: {list(have)} is not where the data's scenes are ({list(center)}); "
            "leave it out, or set it to that"
        )
    return dataclasses.replace(config, model=dataclasses.replace(config.model, table_top_center=center))


T = TypeVar("T")


def _augmentation(setting: str, build: Callable[[], T]) -> T | None:
    """What an off / on / auto augmentation needs (``build()``), or None where it is off; a
    ConfigError from ``build`` (the library cannot do it) is raised for on and means off for auto."""
    if setting == "off":
        return None
    try:
        return build()
    except ConfigError:
        if setting == "auto":
            return None
        raise


def _mirror(config: TrainConfig, data: DataSplits) -> list[int] | None:
    """The label permutation of mirrored scenes, or None where training does not mirror."""

    def build() -> list[int]:
        if data.spec is None:
            raise ConfigError(f"mirror: no library spec with the data of {data.library!r} to mirror behaviors by")
        return mirror_permutation(data.spec, f"mirror: library {data.library!r}")

    return _augmentation(config.mirror, build)


def _turns(config: TrainConfig, data: DataSplits) -> dict[int, list[int]] | None:
    """The label sources of scenes turned by 1, 2 and 3 quarter turns, or None where training
    does not turn scenes (off, or auto for a library with no turned images)."""

    def build() -> dict[int, list[int]]:
        if data.spec is None:
            raise ConfigError(f"turn: no library spec with the data of {data.library!r} to turn behaviors by")
        sources = {k: turn_sources(data.spec, k, f"turn: library {data.library!r}") for k in (1, 2, 3)}
        if all(i < 0 for src in sources.values() for i in src):
            raise ConfigError(f"turn: no behavior of library {data.library!r} has a turned image")
        return sources

    return _augmentation(config.turn, build)


def check_processes(config: TrainConfig, world: int) -> None:
    """One-line ConfigError unless every one of ``world`` processes gets an equal share of each
    step's batch (the rows of every share then weigh alike in the mean of their gradients)."""
    if config.batch_size % world:
        raise ConfigError(
            f"batch_size: expected a multiple of the world size ({world} processes), got {config.batch_size}"
        )


class _Forward(nn.Module):
    """The network's training forward pass as a module's ``forward``, for
    DistributedDataParallel to wrap (it prepares the gradients' reduction there)."""

    def __init__(self, net: SelectorNet):
        super().__init__()
        self.net = net

    def forward(self, batch: SceneBatch, mode: Mode, crop_center: torch.Tensor | None) -> Outputs:
        return self.net.forward_batch(batch, mode, crop_center)


def learning_rate(config: TrainConfig, step: int) -> float:
    """The learning rate of step ``step`` (0-based): constant, or a cosine from ``lr`` to 0 at ``steps``."""
    if config.lr_schedule == "constant":
        return config.lr
    return 0.5 * config.lr * (1.0 + math.cos(math.pi * min(step, config.steps) / config.steps))


def _write_json(path: Path, value: Any) -> None:
    atomic_write_bytes(path, json.dumps(value, indent=1).encode())


class _Run:
    """The state of one training run and what it does at each step (in a data-parallel run,
    this process's part: its rows of each batch; rank 0's averaging and checkpoints)."""

    def __init__(
        self, config: TrainConfig, data: DataSplits, out: Path, init: Path | None, allow_config_change: bool = False
    ):
        self.config, self.data, self.out = config, data, out
        self.ckpt_path = out / "checkpoint.pt"
        self.world, self.lead = distributed.world_size(), distributed.rank() == 0
        share = config.batch_size // self.world
        self.rows = (distributed.rank() * share, (distributed.rank() + 1) * share)
        self.device = distributed.device(config.torch_device())
        torch.manual_seed(config.seed)
        self.net = SelectorNet(config.model, data.behaviors)
        self.step, self.elapsed, self.best, self.history = 0, 0.0, None, []
        self.config_changes: list[dict[str, Any]] = []
        self.changed: dict[str, list[Any]] = {}
        resume = load_checkpoint(self.ckpt_path) if self.lead and self.ckpt_path.exists() else None
        if self.world > 1:  # rank 0's checkpoint, so the others need not see its run folder
            resume = distributed.broadcast_object(resume)
        if resume is not None:
            self._check_resume(resume, allow_config_change)
            self.net.load_state_dict(resume.get("raw_model", resume["model"]))
            self.step, self.elapsed = resume["step"], resume["elapsed_s"]
            self.best, self.history = resume["best"], resume["history"]
            self.config_changes = list(resume.get("config_changes") or [])
            if self.changed:
                self.config_changes.append({"step": self.step, "changed": self.changed})
            self._say(f"resumed from step {self.step} of {config.steps} ({self.ckpt_path})")
            if self.changed:
                self._say(f"config changed at step {self.step}: {_describe(self.changed, 'before', 'now')}")
        elif init is not None and self.lead:  # the other processes get rank 0's weights from DDP
            added = init_from(self.net, init)
            if added:
                self._say(f"new keys for {len(added)} behaviors: {', '.join(added)}")
        self.net.to(self.device)
        self.mirror = _mirror(config, data)
        self.turns = _turns(config, data)
        self.weights = object_weights(data.train) if config.sample == "objects" else None
        if config.use_labels and self.lead:
            self.net.behavior_prior = behavior_prior(data.train)
        self.average = self._average(resume) if self.lead else None
        self.autocast = config.autocast()
        self._pending: tuple[int, Future] | None = None  # (step, its draw under way)
        self._prefetch = ThreadPoolExecutor(1, thread_name_prefix="draw") if config.prefetches() else None
        fused = kernels.current().fused_adam and self.device.type in ("cpu", "cuda")
        self.optimizer = torch.optim.Adam(self.net.trainable(config.mode), lr=config.lr, fused=fused or None)
        if resume is not None:
            self.optimizer.load_state_dict(resume["optimizer"])
        self.net.train()
        self.forward: Callable[..., Outputs] = self.net.forward_batch
        if self.world > 1:
            ids = None if self.device.type == "cpu" else [self.device]
            self.forward = nn.parallel.DistributedDataParallel(
                _Forward(self.net), device_ids=ids, find_unused_parameters=self._leaves_parameters_unused()
            )

    def _leaves_parameters_unused(self) -> bool:
        """Whether a step leaves some parameter without a gradient (DistributedDataParallel must
        then look for them each step): in modes keys and pretrain, and in mode joint where the
        scenes have no view to spare for view prediction."""
        config = self.config
        if config.mode != "joint":
            return True
        views = int(np.shape(self.data.train[0]["rgb"])[0])
        return config.model.features == "grid3d" and views <= config.input_views

    def _say(self, line: str) -> None:
        if self.lead:
            print(line)

    def _average(self, resume: dict[str, Any] | None) -> AveragedModel | None:
        """The moving average or weight average of ``ema_decay`` / ``swa_from`` (None: neither),
        as the checkpoint left it."""
        config, average = self.config, None
        if config.ema_decay is not None:
            average = AveragedModel(self.net, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay))
        elif config.swa_from is not None:
            average = AveragedModel(self.net, use_buffers=True)
        if average is not None and resume is not None and "raw_model" in resume:
            average.module.load_state_dict(resume["model"])
            average.n_averaged.fill_(resume["ema_updates"])
        return average

    @property
    def averaged(self) -> int:
        """How many updates the average has had (0 where there is none)."""
        return 0 if self.average is None else int(self.average.n_averaged)

    @property
    def served(self) -> SelectorNet:
        """The weights validation sees and best.pt keeps: the average once it has begun."""
        return self.net if self.averaged == 0 else self.average.module  # type: ignore[union-attr, return-value]

    def _check_resume(self, resume: dict[str, Any], allow_config_change: bool) -> None:
        """Refuse a checkpoint of another library, mode or model, and (unless allowed) of a
        config that differs beyond :data:`FREE_ON_RESUME`; sets ``changed`` to every difference."""
        check_library(resume, self.data.behaviors, self.data.library, self.ckpt_path, self.data.digest)
        old = checkpoint_config(resume, self.ckpt_path)
        if old.mode != self.config.mode:
            raise ConfigError(f"{self.ckpt_path}: written in mode {old.mode!r}; use another --out (or --init)")
        if to_dict(old.model) != to_dict(self.config.model):
            diff = first_difference(old.model, self.config.model)
            raise ConfigError(f"{self.ckpt_path}: written by another config ({diff}); use another --out")
        refused = refused_changes(old, self.config)
        have, asked = resume.get("data_plans"), self.data.plans
        other_data = have is not None and asked is not None and have != asked
        if other_data:  # the same library, other scenes: a resume would mix two runs
            refused["data (collection plans)"] = [have, asked]
        if refused and not allow_config_change:
            raise ConfigError(
                f"{self.ckpt_path}: resumed with another config: {_describe(refused, 'in the checkpoint', 'asked')}; "
                "pass --allow-config-change to continue with it, or use another --out"
            )
        self.changed = config_differences(old, self.config)
        if other_data:
            self.changed["data (collection plans)"] = [have, asked]

    def draw(self, step: int) -> tuple[SceneBatch, Tensor | None]:
        """The batch of ``step`` (on the CPU) and its crop-centre jitter (None without), drawn by
        a generator seeded by the step alone: scenes, mirror flips, turns, views and jitter of
        the whole batch, of which this process loads its rows alone. It reads no weights, so
        it can be drawn while the step before trains (``prefetch``)."""
        config, train = self.config, self.data.train
        rng = np.random.default_rng([config.seed, step])
        set_epoch(train, step * config.batch_size // len(train))
        index = rng.choice(len(train), config.batch_size, replace=len(train) < config.batch_size, p=self.weights)
        flips = rng.random(len(index)) < 0.5 if self.mirror is not None else np.zeros(len(index), dtype=bool)
        turns = rng.integers(0, 4, size=len(index)) if self.turns is not None else np.zeros(len(index), dtype=int)
        first, last = self.rows
        scenes = [self._scene(int(index[i]), bool(flips[i]), int(turns[i])) for i in range(first, last)]
        rows = (first, config.batch_size)
        batch = to_batch(
            collate(scenes), config.input_views, config.target_views, rng, others=config.view_consistency, rows=rows
        )
        if config.sensor_noise is not None:
            batch = corrupt_inputs(batch, config.sensor_noise, np.random.default_rng([config.seed, step, 13, first]))
        noise = None
        if config.crop_jitter > 0:
            noise = torch.as_tensor(rng.normal(0.0, config.crop_jitter, size=(config.batch_size, 3))[first:last])
        return batch, noise

    def _batch_of_this_step(self) -> tuple[SceneBatch, Tensor | None]:
        """This step's draw, from the background thread where ``prefetch`` started it, which
        then starts the next one's."""
        pending, self._pending = self._pending, None
        drawn = pending[1].result() if pending is not None and pending[0] == self.step else self.draw(self.step)
        if self._prefetch is not None and self.step + 1 < self.config.steps:
            self._pending = (self.step + 1, self._prefetch.submit(self.draw, self.step + 1))
        return drawn

    def close(self) -> None:
        """Stop the prefetching thread (a draw under way is finished first)."""
        if self._prefetch is not None:
            self._prefetch.shutdown(wait=True, cancel_futures=True)
            self._prefetch, self._pending = None, None

    def train_step(self) -> dict[str, float]:
        """One optimizer step on the batch of this step (:meth:`draw`); returns the loss terms
        of the whole batch."""
        config = self.config
        batch, noise = self._batch_of_this_step()
        batch = batch.to(self.device)
        at = None
        if noise is not None:
            at = batch.box_center + noise.to(dtype=batch.box_center.dtype, device=self.device)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.autocast):
            terms = losses(self.net, self.forward(batch, config.mode, at), batch, config.loss)
        for group in self.optimizer.param_groups:
            group["lr"] = learning_rate(config, self.step)
        self.optimizer.zero_grad(set_to_none=True)
        terms["total"].backward()
        self.optimizer.step()
        self.step += 1
        if self.config.ema_decay is not None and self.average is not None:
            self.average.update_parameters(self.net)
        values = distributed.global_mean(torch.stack([v.detach() for v in terms.values()]))
        return dict(zip(terms, values.tolist(), strict=True))

    def _scene(self, index: int, flip: bool, turns: int) -> dict[str, Any]:
        """Training scene ``index``, mirrored and then turned as drawn."""
        scene = self.data.train[index]
        if flip:
            scene = mirror_item(scene, float(self.config.model.table_top_center[1]), self.mirror)  # type: ignore[arg-type]
        if turns:
            scene = turn_item(scene, turns, self.turns[turns])  # type: ignore[index]
        return scene

    def validate(self, elapsed: float) -> dict[str, Any]:
        """Validate (averaging first, from ``swa_from`` on), record, and keep best.pt when the
        headline figure improved or the weights are a new mean."""
        config = self.config
        swa = config.swa_from is not None and self.step >= config.swa_from
        if swa:
            self.average.update_parameters(self.net)  # type: ignore[union-attr]
        with distributed.alone():  # rank 0 validates alone: no collective in its losses
            metrics = validate(self.served, self.data.val, config, config.val_scenes)
        metrics.update(step=self.step, elapsed_s=round(elapsed, 1))
        if swa:
            metrics["averaged"] = self.averaged
        self.history.append(metrics)
        score = headline(metrics, config.best_metric if config.use_labels else "loss")
        if self.best is None or swa or score > self.best["score"]:
            self.best = {"score": score, "step": self.step, "metrics": metrics}
            save_checkpoint(
                self.out / "best.pt",
                config,
                self.served,
                self.data.library,
                self.data.digest,
                step=self.step,
                metrics=metrics,
                config_changes=self.config_changes,
            )
        _write_json(self.out / "history.json", self.history)
        return metrics

    def checkpoint(self) -> None:
        """Write checkpoint.pt (rank 0's, the only one; ``world_size`` for information only)."""
        raw = {} if self.average is None else {"raw_model": self.net.state_dict(), "ema_updates": self.averaged}
        save_checkpoint(
            self.ckpt_path,
            self.config,
            self.served,
            self.data.library,
            self.data.digest,
            **raw,
            optimizer=self.optimizer.state_dict(),
            step=self.step,
            elapsed_s=self.elapsed,
            best=self.best,
            history=self.history,
            config_changes=self.config_changes,
            data_plans=self.data.plans,
            world_size=self.world,
        )


def _describe(changes: dict[str, list[Any]], old: str, new: str) -> str:
    """``field: x OLD, y NEW; ...`` for every change."""
    return "; ".join(f"{k}: {a!r} {old}, {b!r} {new}" for k, (a, b) in changes.items())


def train_selector(
    config: TrainConfig,
    data: DataSplits,
    out: Path,
    init: Path | None = None,
    progress: bool = True,
    allow_config_change: bool = False,
) -> dict[str, Any]:
    """Train (or resume) into ``out``; returns the summary written to ``out/summary.json``.
    ``out`` must be new, empty or a selector run (a ConfigError otherwise: never writes into
    a data store), and a run there must have its checkpoint.pt (one that lost it is refused,
    never restarted over its best.pt and history); ``allow_config_change``: resume with a config that differs from the
    checkpoint's beyond :data:`FREE_ON_RESUME`, recording the change. In a process group
    (:mod:`vbes.distributed`) every process calls it; rank 0 alone reads and writes ``out``,
    and the others return the steps and why they stopped."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    config.validate()
    check_processes(config, distributed.world_size())
    _check_data(config, data)
    config = place_grid(config, data)
    out, lead = Path(out), distributed.rank() == 0
    if lead:
        out = claim_folder(out, RUN_KIND, recognise=is_selector_run)
        refuse_lost_checkpoint(out)
    run = _Run(config, data, out, init, allow_config_change)
    start, writer = run.step, None
    if lead:
        out.mkdir(parents=True, exist_ok=True)
        mark_folder(out, RUN_KIND)
        writer = SummaryWriter(log_dir=str(out / "tb"), purge_step=start)
        if run.changed:
            writer.add_text("config_change", _describe(run.changed, "before", "now"), start)
    desc = f"train selector ({config.preset})"
    bar = tqdm(total=config.steps, initial=start, desc=desc, disable=not progress or not lead)
    try:
        stopped, train_s = _train(run, writer, bar)
    finally:
        run.close()
    bar.close()
    if writer is not None:
        writer.close()
    if stopped == "time limit" and run.step > start and lead:
        run.checkpoint()
    summary = _summary(run, start, stopped, train_s) if lead else {"steps": run.step, "stopped_by": stopped}
    if lead:
        _write_json(out / "summary.json", summary)
        _write_json(out / "config.json", to_dict(config))
    distributed.barrier()  # every process returns once the run folder is whole
    return summary


def _train(run: _Run, writer: Any, bar: Any) -> tuple[str, float]:
    """Steps until ``steps`` or the time limit (rank 0's clock decides for every process),
    logging, validating and checkpointing on the way (rank 0; the others wait); returns why it
    stopped and the seconds of the training steps alone."""
    config, lead = run.config, run.lead
    start = run.step
    limit_s = None if config.time_limit_min is None else 60.0 * config.time_limit_min
    running: dict[str, list[float]] = {}
    train_s = 0.0
    while run.step < config.steps:
        if limit_s is not None and distributed.agree(run.elapsed >= limit_s):
            return "time limit", train_s
        tick = time.perf_counter()
        for k, v in run.train_step().items():
            running.setdefault(k, []).append(v)
        train_s += time.perf_counter() - tick
        step, last = run.step, run.step == config.steps
        if step % config.log_every == 0 or last:
            means = {k: float(np.mean(v)) for k, v in running.items()}
            if writer is not None:
                for k, v in means.items():
                    writer.add_scalar(f"train/{k}", v, step)
                writer.add_scalar("train/samples_per_s", config.batch_size * (step - start) / max(train_s, 1e-9), step)
            bar.set_postfix(loss=f"{means['total']:.3f}")
            running = {}
        bar.update()
        validating = step % config.val_every == 0 or last
        if validating and lead:
            metrics = run.validate(run.elapsed + time.perf_counter() - tick)
            for k, v in metrics.items():
                if isinstance(v, float):
                    writer.add_scalar(f"val/{k}", v, step)
        run.elapsed += time.perf_counter() - tick
        saving = step % config.checkpoint_every == 0 or last
        if saving and lead:
            run.checkpoint()
        if validating or saving:
            distributed.barrier()
    return "steps", train_s


def _summary(run: _Run, start: int, stopped: str, train_s: float) -> dict[str, Any]:
    """What summary.json records of a run (rank 0's view of it)."""
    config, data = run.config, run.data
    trained = run.step - start
    return {
        "preset": config.preset,
        "mode": config.mode,
        "library": data.library,
        "behaviors": len(data.behaviors),
        "train_scenes": len(data.train),
        "val_scenes": len(data.val),
        "parameters": sum(p.numel() for p in run.net.parameters()),
        "trainable": sum(p.numel() for p in run.net.trainable(config.mode)),
        "key_length": config.model.key_length,
        "mirrored": run.mirror is not None,
        "turned": run.turns is not None,
        "steps": run.step,
        "stopped_by": stopped,
        "elapsed_s": round(run.elapsed, 1),
        "samples_per_s": round(config.batch_size * trained / max(train_s, 1e-9), 2) if trained else None,
        "world_size": run.world,
        "best": run.best,
        "last": run.history[-1] if run.history else None,
        "config_changes": run.config_changes,
        "data_use": data.use,
    }
