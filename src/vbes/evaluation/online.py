"""Closed-loop evaluation on held-out objects, stage one: the rollouts.

An episode is a scene of the collection plan (:mod:`vbes.data.plan`) on the evaluation split:
an object configuration, a drop position and a seed. A worker resets the env to the scene's
settled state and, for every camera rig under test, draws ``views`` of the rig's cameras
(seeded by the episode and the rig) and renders them; then every behavior of the library
runs from that state towards the same goal. Policies under test (:mod:`vbes.evaluation.policies`)
later look at an episode's views only and name a behavior; its success is the outcome of that
behavior's run in that episode. MuJoCo is deterministic, so that run is the one the policy's
choice would have started; the report replays sample episodes live and checks they agree.
Running every behavior is needed anyway for the oracle, and it scores all policies on the
very same episodes (paired comparisons).

Rollouts run on the collection's backends (local processes or Ray). Each finished episode is
written atomically to ``rollouts/episode-NNNNN.npz``; a rerun of the same config does only
the missing ones, a rerun with another config into the same folder is refused.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from vbes.config import ConfigError, deep_merge, from_dict, require, to_dict
from vbes.data.collect import CPU_SECONDS, Job, SceneWorker, make_backend, run_scenes
from vbes.data.plan import CollectConfig, Resolved, resolve
from vbes.data.store import first_difference
from vbes.files import atomic_write_bytes

#: The training rig (the env's default: 10 azimuths x 3 elevations at 0.5 m) and a rig the
#: selector never saw: azimuths offset by half a step (18 degrees), 0.6 m away (the transport
#: task's own: :func:`vbes.sim.transport.unseen_rig`).
TRAINING_RIG: dict[str, Any] = {}
UNSEEN_RIG: dict[str, Any] = {"azimuths_deg": [float(a) for a in range(18, 360, 36)], "distance": 0.6}
#: 2: baseline outcomes per rig (a baseline that looks at views can differ between rigs).
ROLLOUT_VERSION = 2


@dataclass
class EvalConfig:
    """What an evaluation runs (not how fast): the episodes, the rigs and the views."""

    catalogue: str = "grasp-small"
    """Catalogue preset or JSON file; its ``split`` configurations are the episodes' objects."""
    library: str = "grasp-30"
    """Built-in library name or saved library spec (JSON)."""
    task: str | None = None
    """grasp, push or transport (None: the library's task)."""
    split: str = "test"
    """Which objects: test (held out from training, the default) or train."""
    episodes_per_configuration: int = 3
    """Episodes per object configuration."""
    max_configurations: int | None = None
    """Only the first N configurations (None: all)."""
    seed: int = 1
    """Episode seeds (drop positions, goals, drawn views) derive from it; collections use 0."""
    views: int = 3
    """Cameras drawn from each rig per episode (the selector's input views)."""
    rigs: dict[str, dict[str, Any]] = field(default_factory=lambda: {"training": TRAINING_RIG, "unseen": UNSEEN_RIG})
    """Rig name -> CameraRigConfig fields over the env's rig ({} is the training rig)."""
    env: dict[str, Any] = field(default_factory=dict)
    """Overrides of the task env's EnvConfig."""
    baselines: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Name -> behavior spec fields (``kind``, ``params``) of closed-loop baselines that are
    run in every episode (same start and goal as the library's first behavior) but are not
    library members: no selector, random pick or oracle chooses them (Table 1's Abstract 3D)."""

    def validate(self) -> None:
        require(self.split in ("train", "test"), "evaluate.split", "train or test", self.split)
        for name, spec in self.baselines.items():
            where = f"evaluate.baselines.{name}"
            require(isinstance(spec, dict) and "kind" in spec, where, "a mapping with kind (and params)", spec)
            require(set(spec) <= {"kind", "params"}, where, "only the fields kind and params", sorted(spec))
        n = self.episodes_per_configuration
        require(n >= 1, "evaluate.episodes_per_configuration", "an integer >= 1", n)
        require(self.views >= 1, "evaluate.views", "an integer >= 1", self.views)
        require(bool(self.rigs), "evaluate.rigs", "at least one rig", self.rigs)
        for name, rig in self.rigs.items():
            require(isinstance(rig, dict), f"evaluate.rigs.{name}", "a mapping of CameraRigConfig fields", rig)

    def collect_config(self) -> CollectConfig:
        return CollectConfig(
            catalogue=self.catalogue,
            library=self.library,
            task=self.task,
            split=self.split,  # type: ignore[arg-type]
            behaviors_per_scene=None,
            scenes_per_configuration=self.episodes_per_configuration,
            max_configurations=self.max_configurations,
            seed=self.seed,
            env=self.env,
        )


def is_transport_env(env: dict[str, Any]) -> bool:
    """Whether an env config given as a dict is the transport task's (it has a start region)."""
    return "region_center_xy" in env.get("scene", {})


def table_center(env: dict[str, Any]) -> np.ndarray:
    """The point an env config's rigs orbit (given as a dict): the table-top centre, or the
    transport task's workspace centre."""
    if is_transport_env(env):
        from vbes.sim.transport import TransportSceneConfig

        return from_dict(TransportSceneConfig, env["scene"], "env.scene").workspace_center
    from vbes.sim.scene import SceneConfig

    return from_dict(SceneConfig, env["scene"], "env.scene").table_top_center


def resolve_rigs(config: EvalConfig, env: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each rig as complete CameraRigConfig fields, checked (cameras see the table, enough of them)."""
    from vbes.sim.cameras import CameraRig, CameraRigConfig

    out = {}
    table = table_center(env)
    base = CameraRig(from_dict(CameraRigConfig, env["cameras"], "env.cameras"), table)
    require(config.views <= len(base), "evaluate.views", f"at most the env rig's {len(base)} cameras", config.views)
    for name, overrides in config.rigs.items():
        where = f"evaluate.rigs.{name}"
        if overrides == UNSEEN_RIG and is_transport_env(env):
            from vbes.sim.transport import unseen_rig

            overrides = unseen_rig()  # the transport rig lists its cameras: turn each of them
        merged = deep_merge(env["cameras"], overrides)
        merged["views_per_episode"] = config.views
        rig = CameraRig(from_dict(CameraRigConfig, merged, where), table, where)
        (w, h), (bw, bh) = rig.max_size, base.max_size
        require(w <= bw and h <= bh, where, f"images no larger than the env rig's {bw} x {bh}", f"{w} x {h}")
        out[name] = to_dict(rig.config)
    return out


@dataclass
class EvalJob(Job):
    """A collection job plus the rigs each episode renders."""

    rigs: dict[str, dict[str, Any]] = field(default_factory=dict)
    draw: int = 3
    baselines: dict[str, dict[str, Any]] = field(default_factory=dict)

    def worker_class(self) -> type:
        return RolloutWorker


def baseline_specs(specs: dict[str, dict[str, Any]]) -> list[Any]:
    """An evaluation's baselines as behavior specs."""
    from vbes.behaviors.base import BehaviorSpec

    return [BehaviorSpec(n, s["kind"], dict(s.get("params", {}))) for n, s in specs.items()]


def build_baselines(specs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The baseline behaviors of an evaluation, by name (one-line errors for bad specs)."""
    from vbes.behaviors.base import make_behavior

    return {b.name: make_behavior(b) for b in baseline_specs(specs)}


def rig_generator(scene_seed: int, rig_index: int) -> np.random.Generator:
    """The stream that draws a rig's cameras for an episode (independent of the other rigs)."""
    return np.random.default_rng(np.random.SeedSequence([scene_seed, 7919, rig_index]))


class RolloutWorker(SceneWorker):
    """Renders the drawn views of every rig at the settled state, then runs every behavior."""

    def __init__(self, job: EvalJob, worker_process: bool = True):
        from vbes.sim.cameras import CameraRig, CameraRigConfig

        super().__init__(job, worker_process)
        table = table_center(job.env)
        self.rigs = {
            name: CameraRig(from_dict(CameraRigConfig, rig, f"rigs.{name}"), table) for name, rig in job.rigs.items()
        }
        self.baselines = build_baselines(job.baselines)

    def run(self, scene: dict[str, Any]) -> dict[str, np.ndarray]:
        cpu = time.process_time()
        options = self.reset(scene)
        raw = self.env.unwrapped
        out: dict[str, np.ndarray] = {}
        for r, (name, rig) in enumerate(self.rigs.items()):
            drawn = rig.draw(rig_generator(scene["seed"], r), self.job.draw)  # type: ignore[attr-defined]
            views = raw.render_cameras([cam for _, cam in drawn])
            out[f"rigs/{name}/camera_ids"] = np.asarray([i for i, _ in drawn], np.int32)
            out[f"rigs/{name}/rgb"] = np.stack([v.rgb for v in views])
            out[f"rigs/{name}/depth"] = np.stack([v.depth for v in views])
            out[f"rigs/{name}/intrinsics"] = np.stack([v.K for v in views]).astype(np.float32)
            out[f"rigs/{name}/world_T_cam"] = np.stack([v.world_T_cam for v in views]).astype(np.float32)
        out.update(self.run_trials(scene, options))
        if self.baselines:
            out.update(self.run_baselines(scene, options, out))
        out[CPU_SECONDS] = np.float64(time.process_time() - cpu)
        return out

    def run_baselines(
        self, scene: dict[str, Any], options: dict[str, Any], out: dict[str, np.ndarray]
    ) -> dict[str, np.ndarray]:
        """``R x B`` outcomes: a baseline that looks at views (``needs_views``) runs once per rig
        with that rig's views; the others run once, the same for every rig."""
        from vbes.behaviors.runner import run_episode

        success = np.zeros((len(self.rigs), len(self.baselines)), np.uint8)
        distance = np.zeros(success.shape, np.float32)
        for j, behavior in enumerate(self.baselines.values()):
            for r, name in enumerate(self.rigs):
                if getattr(behavior, "needs_views", False):
                    behavior.see(rig_views(out, name))
                elif r:
                    success[r, j], distance[r, j] = success[0, j], distance[0, j]
                    continue
                result = run_episode(self.env, behavior, scene["trial_seeds"][0], options)
                success[r, j], distance[r, j] = result.success, result.final_distance
        return {"baselines/success": success, "baselines/final_distance": distance}


def rig_views(arrays: dict[str, np.ndarray], rig: str, sep: str = "/") -> dict[str, np.ndarray]:
    """A rig's views (rgb, depth, intrinsics, world_T_cam, camera_ids) out of rollout arrays."""
    keys = ("rgb", "depth", "intrinsics", "world_T_cam", "camera_ids")
    return {k: arrays[f"rigs{sep}{rig}{sep}{k}"] for k in keys}


@dataclass
class Episode:
    """One finished rollout: where it was, what every behavior did, what every rig saw."""

    index: int
    configuration: int
    object: str
    category: str
    pose: str
    scale: float
    yaw: float
    seed: int
    xy: tuple[float, float]
    trial_seeds: tuple[int, ...]
    """Per behavior: the seed its run was reset with (the goal)."""
    success: np.ndarray
    """K: 0/1 per library behavior."""
    final_distance: np.ndarray
    box_center: np.ndarray
    box_half_extents: np.ndarray
    views: dict[str, dict[str, np.ndarray]]
    """Rig name -> rgb (S x H x W x 3), depth, intrinsics, world_T_cam, camera_ids."""
    baseline_success: dict[str, np.ndarray] = field(default_factory=dict)
    """Rig name -> B: 0/1 per baseline behavior (the header's ``baselines``, in order) run with
    what that rig saw."""

    def outcome(self, choice: int, rig: str) -> int:
        """Success of choice ``choice`` seen from ``rig``: a library behavior (< K, the same for
        every rig) or baseline ``choice - K``."""
        k = len(self.success)
        return int(self.success[choice] if choice < k else self.baseline_success[rig][choice - k])

    def scene(self) -> dict[str, Any]:
        return {
            "object": self.object,
            "scale": self.scale,
            "yaw": self.yaw,
            "pose": self.pose,
            "xy": self.xy,
            "seed": self.seed,
        }


@dataclass
class Rollouts:
    """Every episode of an evaluation, with what produced them."""

    config: EvalConfig
    header: dict[str, Any]
    episodes: list[Episode]

    @property
    def behaviors(self) -> list[str]:
        return list(self.header["behaviors"])

    @property
    def baselines(self) -> list[str]:
        """Baseline behaviors run in every episode; choice ``K + j`` is baseline j."""
        return list(self.header.get("baselines", []))

    @property
    def task(self) -> str:
        return str(self.header["task"])

    @property
    def rigs(self) -> list[str]:
        return list(self.header["rigs"])


def checkpoint_digests(resolved: Resolved) -> dict[str, str]:
    """sha256 of every learned behavior's policy file: rollouts of changed weights are refused."""
    return _policy_digests(resolved.library)


def _policy_digests(library: Any) -> dict[str, str]:
    import hashlib

    from vbes.behaviors.zoo import resolve as resolve_checkpoint

    out = {}
    for b in library.behaviors:
        path = b.params.get("checkpoint") if isinstance(b.params, dict) else None
        if path:
            file = resolve_checkpoint(str(path))
            out[b.name] = hashlib.sha256(file.read_bytes()).hexdigest() if file.is_file() else "missing"
    return out


def baseline_digests(config: EvalConfig, task: str) -> dict[str, str]:
    """sha256 of every rollout baseline's policy file (a header's ``baseline_checkpoints``)."""
    from vbes.behaviors.base import LibrarySpec

    return _policy_digests(LibrarySpec("baselines", task, baseline_specs(config.baselines)))


def _header(config: EvalConfig, resolved: Resolved, rigs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {
        "checkpoints": checkpoint_digests(resolved),
        "baselines": list(config.baselines),
        "baseline_checkpoints": baseline_digests(config, str(resolved.config.task)),
        "version": ROLLOUT_VERSION,
        "config": to_dict(config),
        "task": resolved.config.task,
        "catalogue": to_dict(resolved.catalogue_config),
        "library": dataclasses.asdict(resolved.library),
        "behaviors": resolved.behaviors,
        "env": resolved.env,
        "rigs": rigs,
        "plan_digest": resolved.digest(),
        "episodes": len(resolved.plan),
    }


def _episode_path(folder: Path, index: int) -> Path:
    return folder / f"episode-{index:05d}.npz"


def _encode(result: dict[str, np.ndarray], meta: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    arrays = {k.replace("/", "."): v for k, v in result.items() if k != CPU_SECONDS}
    np.savez_compressed(buf, meta=np.asarray(json.dumps(meta)), **arrays)
    return buf.getvalue()


def run_rollouts(
    config: EvalConfig,
    out: str | os.PathLike,
    workers: int | None = None,
    backend: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
) -> Rollouts:
    """Run (or finish) the rollouts of ``config`` into ``out/rollouts``; load and return them."""
    config = from_dict(EvalConfig, to_dict(config), "evaluate")
    config.validate()
    workers = workers or os.cpu_count() or 1
    resolved = resolve(config.collect_config(), workers=workers)
    rigs = resolve_rigs(config, resolved.env)
    header = json.loads(json.dumps(_header(config, resolved, rigs)))  # as it reads back from disk
    folder = Path(out) / "rollouts"
    head_path = folder / "header.json"
    if head_path.is_file():
        old = json.loads(head_path.read_text())
        diff = first_difference(old, header, "rollouts", have="recorded")
        if diff:
            hint = "use another --out or delete it"
            raise ConfigError(f"{folder}: holds rollouts of another evaluation ({diff}); {hint}")
    else:
        atomic_write_bytes(head_path, json.dumps(header, indent=1).encode())
    todo = [s for s in resolved.plan if not _episode_path(folder, s.index).is_file()]
    if todo:
        job = EvalJob(**dataclasses.asdict(Job.of(resolved)), rigs=rigs, draw=config.views, baselines=config.baselines)
        runner = make_backend(job, backend, min(workers, len(todo)), ray_address)
        bar = tqdm(
            total=len(resolved.plan),
            initial=len(resolved.plan) - len(todo),
            desc=f"rollouts {resolved.library.name}",
            unit="episode",
            disable=not progress,
        )
        try:
            runner.start()
            for plan, result in run_scenes(runner, todo):
                meta = dataclasses.asdict(plan)
                atomic_write_bytes(_episode_path(folder, plan.index), _encode(result, meta))
                bar.update()
        finally:
            runner.stop()
            bar.close()
    return load_rollouts(out)


def load_rollouts(out: str | os.PathLike) -> Rollouts:
    """The rollouts under ``out/rollouts``; an error naming what is missing if incomplete."""
    folder = Path(out) / "rollouts"
    head_path = folder / "header.json"
    if not head_path.is_file():
        raise ConfigError(f"{folder}: no rollouts (header.json missing); run vbes evaluate first")
    header = json.loads(head_path.read_text())
    config = from_dict(EvalConfig, header["config"], f"{head_path}: config")
    episodes = []
    missing = [i for i in range(header["episodes"]) if not _episode_path(folder, i).is_file()]
    if missing:
        raise ConfigError(f"{folder}: {len(missing)} of {header['episodes']} episodes missing (first {missing[0]})")
    for i in range(header["episodes"]):
        with np.load(_episode_path(folder, i)) as z:
            meta = json.loads(str(z["meta"]))
            views = {rig: rig_views(z, rig, ".") for rig in header["rigs"]}
            base = z["baselines.success"].astype(np.int64) if "baselines.success" in z else None
            episodes.append(
                Episode(
                    index=meta["index"],
                    configuration=meta["configuration"],
                    object=meta["object"],
                    category=meta["category"],
                    pose=meta["pose"],
                    scale=meta["scale"],
                    yaw=meta["yaw"],
                    seed=meta["seed"],
                    xy=tuple(meta["xy"]),
                    trial_seeds=tuple(meta["trial_seeds"]),
                    success=z["trials.success"].astype(np.int64),
                    final_distance=z["trials.final_distance"],
                    box_center=z["scenes.box_center"],
                    box_half_extents=z["scenes.box_half_extents"],
                    views=views,
                    baseline_success={
                        rig: base[r] if base is not None else np.zeros(0, np.int64)
                        for r, rig in enumerate(header["rigs"])
                    },
                )
            )
    return Rollouts(config, header, episodes)


class Replayer(SceneWorker):
    """Runs one behavior of a recorded episode again, live, filming it (for the report)."""

    def __init__(self, rollouts: Rollouts):
        import gymnasium as gym

        from vbes.sim import ENV_IDS

        h = rollouts.header
        super().__init__(Job(h["task"], h["catalogue"], h["library"], h["env"], 1), worker_process=False)
        self.env.close()
        self.env = gym.make(ENV_IDS[h["task"]], config=h["env"], render_mode="rgb_array", disable_env_checker=True)
        self.baselines = list(build_baselines(rollouts.config.baselines).values())

    def replay(self, episode: Episode, behavior: int, rig: str | None = None) -> tuple[bool, list[np.ndarray]]:
        """Success of choice ``behavior`` (a library behavior, or a baseline past them; one that
        looks at views sees ``rig``'s, default the first rig) run from the episode's start, and
        the overview frames."""
        from vbes.behaviors.runner import run_episode

        options = self.reset(episode.scene())
        frames: list[np.ndarray] = []
        k = len(self.behaviors)
        if behavior < k:
            result = run_episode(self.env, self.behaviors[behavior], episode.trial_seeds[behavior], options, frames)
        else:
            baseline = self.baselines[behavior - k]
            if getattr(baseline, "needs_views", False):
                baseline.see(episode.views[rig or next(iter(episode.views))])
            result = run_episode(self.env, baseline, episode.trial_seeds[0], options, frames)
        return result.success, frames

    def close(self) -> None:
        self.env.close()
