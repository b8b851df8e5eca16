"""``vbes library train-push``: goal-conditioned push policies with stable-baselines3 + HER.

One readable recipe (CleanRL-style), used for the generalist (all training configurations;
also Table 1's "Abstract 3D" baseline) and for the specialists (a subset of configurations
by category and initial pose, optionally warm-started from the generalist); with ``task=grasp``
the same recipe in the grasp env gives Table 1's "Abstract 3D" grasp baseline:

* envs: ``n_envs`` copies of ``vbes/Push-v0`` in one process (DummyVecEnv: a step costs
  ~1 ms, far less than a gradient step), each reset drawing a configuration of the subset;
* algorithm: DDPG (TD3, SAC, TQC selectable) with ``HerReplayBuffer`` ('future' goals,
  k = 4), 3 x 256 MLPs, lr 1e-3, polyak 0.95, batch 256 (the paper's);
* optional demonstrations: episodes of the engineered pusher are put in the replay buffer
  before learning starts (a naive single-env recipe stays at chance on a CPU budget);
* checkpoints (model + replay buffer) every ``checkpoint_every`` steps into ``out/<name>/``;
  a rerun of the same command resumes from the latest one; TensorBoard logs, a progress
  bar, and ``curve.csv`` with the success rate on the subset at every evaluation.
"""

from __future__ import annotations

import csv
import io
import json
import pickle
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import gymnasium as gym
import numpy as np

from vbes.behaviors.policies import GoalFeatures, algo_class, policy_class
from vbes.config import ConfigError, from_dict, read_json, require, to_dict
from vbes.files import atomic_write_bytes

if TYPE_CHECKING:
    from vbes.behaviors.base import LibrarySpec as LibrarySpecType


@dataclass
class PushTrainConfig:
    name: str = "generalist"
    """Run name: the run is written to ``out/<name>/``."""
    task: Literal["push", "grasp"] = "push"
    """push: the push library's policies; grasp: Table 1's "Abstract 3D" grasp baseline (one
    policy for every object, on the box and gripper state, with the grasp controllers'
    successes as demonstrations, as the paper did)."""
    catalogue: str = "push-small"
    """Object catalogue (preset or JSON file) whose training configurations the run uses."""
    categories: tuple[str, ...] = ()
    """Only training configurations of these categories (empty: all)."""
    poses: tuple[str, ...] = ()
    """Only these initial poses (``upright``, ``side``; empty: all)."""
    groups: tuple[str, ...] = ()
    """Only these ``category/pose`` groups, e.g. ``bottle/side`` (empty: no such filter)."""
    algo: Literal["ddpg", "td3", "sac", "tqc"] = "td3"
    """td3 by default: with the same recipe DDPG (the paper's) reached 0.70 then fell to 0.50 at
    20k / 40k steps where TD3 reached 0.75 / 0.85 (push-small, BENCHMARKS.md)."""
    total_steps: int = 300_000
    """Env steps in all (over the ``n_envs`` envs); a resumed run trains up to it."""
    n_envs: int = 4
    """Envs stepped together in one process (a vector env)."""
    gradient_steps: int = 2
    """Gradient steps after each vector step (i.e. per ``n_envs`` env steps)."""
    batch_size: int = 256
    learning_rate: float = 1e-3
    buffer_size: int = 300_000
    tau: float = 0.05
    gamma: float = 0.98
    net_arch: tuple[int, ...] = (256, 256, 256)
    action_noise: float = 0.2
    n_sampled_goal: int = 4
    learning_starts: int = 2_000
    demonstrations: int = 300
    """Successful episodes put in the replay buffer before learning (per episode seed, the
    first of the ``demonstrators`` that succeeds)."""
    demonstrators: Literal["scripted", "warm-start+scripted"] = "scripted"
    """Who demonstrates: the task's engineered behaviors (the pushers of ``push-scripted``;
    for grasp the ``grasp-30`` controllers), or the warm-start policy first and then those (an
    oracle over the library a specialist joins: where the generalist already succeeds its own
    episodes are cloned, elsewhere the pushers')."""
    bc_alpha: float = 2.5
    """Weight of the RL term against the Q-filtered behavior-cloning term on the
    demonstrations (ddpg/td3 only; 0: no BC term)."""
    q_filter: bool = True
    """Clone a demonstrated action only where the critic rates it above the policy's own."""
    features: Literal["goal", "flat"] = "goal"
    """goal: table-centred, scaled inputs plus goal-relative vectors (:class:`GoalFeatures`);
    flat: SB3's plain concatenation."""
    warm_start: str | None = None
    """Checkpoint (``.zip``) whose weights initialise the policy (a specialist from the generalist)."""
    keep: Literal["last", "best"] = "last"
    """Which policy the run ships as ``policy.zip``: the last, or the one of the evaluation
    (``eval_every``; step 0 too when warm-starting) with the highest success on the subset,
    for fine-tuning that peaks and then drifts."""
    torch_threads: int = 1
    checkpoint_every: int = 20_000
    """Env steps between checkpoints (model and replay buffer, to resume from)."""
    eval_every: int = 20_000
    """Env steps between evaluations (``eval_episodes`` episodes on the run's subset, in ``curve.csv``)."""
    eval_episodes: int = 40
    seed: int = 0
    """Seed of the envs, the policy and the demonstrations."""
    out: str = "runs/push"
    """Runs folder: the run is written to ``out/<name>/``."""

    def validate(self) -> None:
        require(self.total_steps > 0, "train.total_steps", "> 0", self.total_steps)
        require(self.n_envs >= 1, "train.n_envs", ">= 1", self.n_envs)
        require(self.gradient_steps >= 1, "train.gradient_steps", ">= 1", self.gradient_steps)
        require(all(p in ("upright", "side") for p in self.poses), "train.poses", "upright or side", self.poses)
        require(self.bc_alpha >= 0, "train.bc_alpha", ">= 0", self.bc_alpha)
        require(
            not (self.uses_bc and self.algo in ("sac", "tqc")),
            "train.bc_alpha",
            "0 with sac/tqc (the BC term is implemented for ddpg/td3)",
            self.bc_alpha,
        )
        require(self.features in ("goal", "flat"), "train.features", "goal or flat", self.features)
        require(self.keep in ("last", "best"), "train.keep", "last or best", self.keep)
        require(self.task in ("push", "grasp"), "train.task", "push or grasp", self.task)
        require(
            self.demonstrators in ("scripted", "warm-start+scripted"),
            "train.demonstrators",
            "scripted or warm-start+scripted",
            self.demonstrators,
        )
        require(
            self.demonstrators == "scripted" or bool(self.warm_start),
            "train.demonstrators",
            "scripted when there is no warm_start",
            self.demonstrators,
        )

    @property
    def uses_bc(self) -> bool:
        return self.bc_alpha > 0 and self.demonstrations > 0


class ConfigurationSampler(gym.Wrapper):
    """Each reset places a configuration drawn at random from ``configurations``."""

    def __init__(self, env: gym.Env, catalogue: Any, configurations: list[Any]):
        super().__init__(env)
        self.catalogue, self.configurations = catalogue, configurations
        self._cache: dict[int, Any] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        elif not hasattr(self, "_rng"):
            self._rng = np.random.default_rng()
        k = int(self._rng.integers(len(self.configurations)))
        conf = self.configurations[k]
        if k not in self._cache:
            self._cache[k] = self.catalogue.instantiate(conf)
        obj, tilt = self._cache[k]
        opts = {"object": obj, "object_tilt": tilt, "object_yaw": conf.yaw, **(options or {})}
        return self.env.reset(seed=seed, options=opts)


def in_subset(config: PushTrainConfig, category: str, pose: str) -> bool:
    """Whether a configuration of ``category`` in ``pose`` belongs to a run's subset."""
    return (
        (not config.categories or category in config.categories)
        and (not config.poses or pose in config.poses)
        and (not config.groups or f"{category}/{pose}" in config.groups)
    )


def subset_configurations(config: PushTrainConfig) -> tuple[Any, list[Any]]:
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim.settle import SettleCheck

    catalogue = build_catalogue(catalogue_config(config.catalogue), validator=SettleCheck())
    confs = [c for c in catalogue.configurations["train"] if in_subset(config, catalogue.category_of[c.object], c.pose)]
    if not confs:
        raise ConfigError(
            f"train: no training configurations of {config.catalogue} match categories={list(config.categories)} "
            f"poses={list(config.poses)} groups={list(config.groups)}"
        )
    return catalogue, confs


def _make_env(catalogue: Any, confs: list[Any], task: str = "push"):
    from vbes.sim import ENV_IDS

    return lambda: ConfigurationSampler(gym.make(ENV_IDS[task]), catalogue, confs)


def scripted_library(task: str) -> Any:
    """The engineered behaviors that demonstrate for ``task``."""
    from vbes.behaviors.grasp import grasp_library_spec
    from vbes.behaviors.push import scripted_push_library_spec

    return scripted_push_library_spec() if task == "push" else grasp_library_spec()


def check_spaces(model: Any, env: Any, path: str) -> None:
    """One-line error when a checkpoint's spaces differ from the env's."""
    for kind in ("observation_space", "action_space"):
        have, want = getattr(model, kind), getattr(env, kind)
        if have != want:
            raise ConfigError(f"{path}: {kind} {have} does not match the env's {want}")


def warm_start_weights(path: str, algo: str, env: Any) -> dict[str, Any]:
    """The policy weights of a training checkpoint (``checkpoint.zip``) or of a finished
    run's ``policy.zip`` (the policy alone, as the zoo ships it), checked against the env."""
    import zipfile

    with zipfile.ZipFile(path) as z:
        whole_model = "data" in z.namelist()  # SB3's model archives hold a JSON "data" entry
    if whole_model:
        model = algo_class(algo).load(path, env=env)
        check_spaces(model, env, path)
        return model.policy.state_dict()
    policy = policy_class(algo).load(path, device="cpu")
    check_spaces(policy, env, path)
    return policy.state_dict()


def evaluate_policy_success(
    model: Any, catalogue: Any, confs: list[Any], episodes: int, seed: int, task: str = "push"
) -> float:
    env = _make_env(catalogue, confs, task)()
    wins = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, info = False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
        wins += int(info.get("is_success", 0.0))
    env.close()
    return wins / max(episodes, 1)


def collect_demonstrations(
    catalogue: Any, confs: list[Any], episodes: int, seed: int, first: Any = None, task: str = "push"
) -> list[list[dict]]:
    """``episodes`` successful full-length episodes: for each episode seed, ``first`` (an SB3
    model, if given) and then the task's engineered behaviors (:func:`scripted_library`) are
    tried in turn on the same start and goal, and the first success is kept (an oracle over them)."""
    from vbes.behaviors.base import build_library

    demonstrators = ([first] if first is not None else []) + list(build_library(scripted_library(task)))
    env = _make_env(catalogue, confs, task)()
    raw = env.unwrapped
    kept: list[list[dict]] = []
    k = 0
    while len(kept) < episodes:
        k += 1
        if k > 4 * episodes:  # a subset the demonstrators rarely solve: make do with fewer
            break
        for demonstrator in demonstrators:
            obs, _ = env.reset(seed=seed + k)
            scripted = demonstrator is not first
            if scripted:
                demonstrator.reset(raw.abstract_state(), raw.config.control)
            steps: list[dict] = []
            done, info = False, {}
            while not done:
                action = demonstrator.act(raw.abstract_state()) if scripted else demonstrator.predict(obs, True)[0]
                next_obs, reward, term, trunc, info = env.step(action)
                done = term or trunc
                steps.append(dict(obs=obs, next_obs=next_obs, action=action, reward=reward, term=term, trunc=trunc))
                obs = next_obs
            if info.get("is_success") and not steps[-1]["term"]:
                kept.append(steps)
                break
    env.close()
    return kept


def _stack(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {key: np.stack([o[key] for o in items]) for key in items[0]}


def _add_demonstrations(model: Any, demos: list[list[dict]], n_envs: int) -> int:
    """Put demonstration episodes in the HER buffer, ``n_envs`` at a time (one per env slot,
    all of the same length, as the buffer's episode bookkeeping expects)."""
    added = 0
    for first in range(0, len(demos) - n_envs + 1, n_envs):
        group = demos[first : first + n_envs]
        for t in range(len(group[0])):
            steps = [ep[t] for ep in group]
            model.replay_buffer.add(
                _stack([s["obs"] for s in steps]),
                _stack([s["next_obs"] for s in steps]),
                np.stack([s["action"] for s in steps]),
                np.array([s["reward"] for s in steps], dtype=np.float32),
                np.array([s["term"] or s["trunc"] for s in steps]),
                [{"TimeLimit.truncated": s["trunc"] and not s["term"]} for s in steps],
            )
            added += n_envs
    return added


def _demo_arrays(demos: list[list[dict]]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    steps = [s for ep in demos for s in ep]
    return _stack([s["obs"] for s in steps]), np.stack([s["action"] for s in steps]).astype(np.float32)


def _make_vec_env(config: PushTrainConfig, catalogue: Any, confs: list[Any]) -> Any:
    """``n_envs`` seeded copies of the task's env in one process (a step is far cheaper than a gradient step)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = DummyVecEnv([_make_env(catalogue, confs, config.task)] * config.n_envs)
    env.seed(config.seed)
    return env


def _new_model(config: PushTrainConfig, env: Any, out: Path) -> Any:
    """A fresh model with the HER buffer and the run's hyperparameters, holding the warm start if any."""
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    algo = algo_class(config.algo, bc=config.uses_bc)
    n_actions = env.action_space.shape[0]
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch)}
    if config.features == "goal":
        table = env.envs[0].unwrapped.config.scene.table_top_center
        policy_kwargs["features_extractor_class"] = GoalFeatures
        policy_kwargs["features_extractor_kwargs"] = {"table_center": tuple(float(x) for x in table)}
    kwargs: dict[str, Any] = dict(
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": config.n_sampled_goal, "goal_selection_strategy": "future"},
        learning_rate=config.learning_rate,
        buffer_size=config.buffer_size,
        batch_size=config.batch_size,
        tau=config.tau,
        gamma=config.gamma,
        train_freq=1,
        gradient_steps=config.gradient_steps,
        learning_starts=config.learning_starts,
        policy_kwargs=policy_kwargs,
        tensorboard_log=str(out / "tb"),
        seed=config.seed,
        verbose=0,
    )
    if config.algo in ("ddpg", "td3"):
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), config.action_noise * np.ones(n_actions))
    model = algo("MultiInputPolicy", env, **kwargs)
    if config.warm_start:
        if not Path(config.warm_start).is_file():
            raise ConfigError(f"train.warm_start: {config.warm_start}: no such checkpoint")
        model.policy.load_state_dict(warm_start_weights(config.warm_start, config.algo, env))
    return model


def _resume(config: PushTrainConfig, env: Any, out: Path) -> tuple[Any, list[list[dict]]]:
    """The model, replay buffer and demonstrations of the run's latest checkpoint."""
    ckpt, buffer, demo_path = out / "checkpoint.zip", out / "replay_buffer.pkl", out / "demonstrations.pkl"
    model = algo_class(config.algo, bc=config.uses_bc).load(ckpt, env=env, tensorboard_log=str(out / "tb"))
    check_spaces(model, env, str(ckpt))
    if buffer.exists():
        model.load_replay_buffer(buffer)
    demos = pickle.loads(demo_path.read_bytes()) if demo_path.exists() else []
    return model, demos


def _seed_demonstrations(
    model: Any, config: PushTrainConfig, catalogue: Any, confs: list[Any], out: Path
) -> list[list[dict]]:
    """Collect the run's demonstrations (saved for resuming) and put them in the fresh model's buffer."""
    if not config.demonstrations:
        return []
    first = model if config.demonstrators == "warm-start+scripted" else None  # holds the warm start now
    seed = config.seed * 1_000_003
    demos = collect_demonstrations(catalogue, confs, config.demonstrations, seed, first, config.task)
    atomic_write_bytes(out / "demonstrations.pkl", pickle.dumps(demos))
    added = _add_demonstrations(model, demos, config.n_envs)
    print(f"demonstrations: {len(demos)} successful episodes ({config.demonstrators}), {added} transitions")
    return demos


class _Evaluations:
    """The run's success curve (``curve.csv``, kept across resumes) and, with ``keep=best``,
    the best policy so far (``best_policy.zip``)."""

    def __init__(self, config: PushTrainConfig, catalogue: Any, confs: list[Any], out: Path, resumed: bool):
        self.config, self.catalogue, self.confs, self.out = config, catalogue, confs, out
        self.curve_path, self.best_path = out / "curve.csv", out / "best_policy.zip"
        self.curve = list(csv.DictReader(self.curve_path.open())) if resumed and self.curve_path.exists() else []
        self.best = max((float(r["success"]) for r in self.curve), default=-1.0)

    def success(self, model: Any, seed: int) -> float:
        """Success rate on the run's subset over ``eval_episodes`` episodes from ``seed``."""
        c = self.config
        return evaluate_policy_success(model, self.catalogue, self.confs, c.eval_episodes, seed, c.task)

    def record(self, model: Any, steps: int, success: float, rate: float | None) -> None:
        """A curve row (written atomically) and, when keeping the best, the policy if better."""
        self.curve.append(
            {"steps": steps, "success": success, "env_steps_per_s": None if rate is None else round(rate, 1)}
        )
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=["steps", "success", "env_steps_per_s"])
        w.writeheader()
        w.writerows(self.curve)
        atomic_write_bytes(self.curve_path, buf.getvalue().encode())
        if self.config.keep == "best" and success > self.best:
            self.best = success
            model.policy.save(self.out / "best_policy.tmp.zip")
            (self.out / "best_policy.tmp.zip").replace(self.best_path)


def _save_model(model: Any, out: Path) -> None:
    """``checkpoint.zip``, written via a temporary file so a kill never leaves half of one."""
    model.save(out / "checkpoint.tmp.zip")
    (out / "checkpoint.tmp.zip").replace(out / "checkpoint.zip")


def _learn(model: Any, config: PushTrainConfig, out: Path, evals: _Evaluations, progress: bool) -> float:
    """Train up to ``total_steps``, evaluating every ``eval_every`` and checkpointing model and
    replay buffer every ``checkpoint_every`` steps; returns the wall seconds of this run's training."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.t0, self.s0 = time.perf_counter(), None

        def _on_step(self) -> bool:
            steps = self.model.num_timesteps
            if self.s0 is None:
                self.s0 = steps
            if steps % config.eval_every < config.n_envs:
                success = evals.success(self.model, 10_000)
                rate = (steps - self.s0) / max(time.perf_counter() - self.t0, 1e-9)
                self.logger.record("eval/success_rate", success)
                self.logger.record("time/env_steps_per_s", rate)
                evals.record(self.model, steps, success, rate)
            if steps % config.checkpoint_every < config.n_envs:
                _save_model(self.model, out)
                self.model.save_replay_buffer(out / "replay_buffer.tmp.pkl")
                (out / "replay_buffer.tmp.pkl").replace(out / "replay_buffer.pkl")
            return True

    remaining = config.total_steps - model.num_timesteps
    start = time.perf_counter()
    if remaining > 0:
        model.learn(
            remaining,
            callback=Checkpoints(),
            reset_num_timesteps=False,
            progress_bar=progress,
            tb_log_name=config.name,
        )
    return time.perf_counter() - start


def _finish(
    model: Any, config: PushTrainConfig, out: Path, evals: _Evaluations, resumed: bool, seconds: float, steps0: int
) -> dict[str, Any]:
    """Save the last checkpoint and the kept policy (``policy.zip``), evaluate it, and write ``summary.json``."""
    _save_model(model, out)
    kept = {"steps": model.num_timesteps, "policy": "last"}
    if config.keep == "best" and evals.best_path.is_file():
        model.policy.load_state_dict(policy_class(config.algo).load(evals.best_path, device="cpu").state_dict())
        top = max(evals.curve, key=lambda r: float(r["success"]))  # the first of the best: the one saved
        kept = {"steps": int(top["steps"]), "policy": "best", "eval_success": float(top["success"])}
    model.policy.save(out / "policy.tmp.zip")  # the policy alone: what library behaviors load
    (out / "policy.tmp.zip").replace(out / "policy.zip")
    success = evals.success(model, 20_000)
    trained = model.num_timesteps - steps0
    summary = {
        "name": config.name,
        "resumed": resumed,
        "steps": model.num_timesteps,
        "configurations": len(evals.confs),
        "final_success": success,
        "kept": kept,
        "eval_episodes": config.eval_episodes,
        "wall_s_this_run": round(seconds, 1),
        "env_steps_per_s": round(trained / seconds, 1) if seconds > 0 else None,
        "gradient_steps_per_s": round(trained / config.n_envs * config.gradient_steps / seconds, 1)
        if seconds > 0
        else None,
    }
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=1).encode())
    return summary


def train_push(config: PushTrainConfig, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) one push policy; returns the run summary (also written to disk).

    A rerun of the same config resumes from ``out/<name>/checkpoint.zip`` when there is one."""
    import torch

    config.validate()
    torch.set_num_threads(config.torch_threads)
    out = Path(config.out) / config.name
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "config.json", json.dumps(to_dict(config), indent=1).encode())
    catalogue, confs = subset_configurations(config)
    env = _make_vec_env(config, catalogue, confs)
    resumed = (out / "checkpoint.zip").exists()
    if resumed:
        model, demos = _resume(config, env, out)
    else:
        model = _new_model(config, env, out)
        demos = _seed_demonstrations(model, config, catalogue, confs, out)
    if config.uses_bc and demos:
        model.set_demonstrations(*_demo_arrays(demos), alpha=config.bc_alpha, q_filter=config.q_filter)
    evals = _Evaluations(config, catalogue, confs, out, resumed)
    if config.keep == "best" and config.warm_start and not evals.curve:  # the warm start is a candidate too
        evals.record(model, model.num_timesteps, evals.success(model, 10_000), None)
    steps0 = model.num_timesteps
    seconds = _learn(model, config, out, evals, progress)
    summary = _finish(model, config, out, evals, resumed, seconds, steps0)
    env.close()
    return summary


@dataclass
class PushLibraryPlan:
    """The push library's runs: one generalist, then specialists on disjoint subsets."""

    catalogue: str = "push-small"
    specialists: int = 8
    """How many specialists (paper: 24). Subsets are (category, pose) groups of the training
    configurations, the smallest merged until this many remain."""
    generalist_steps: int = 100_000
    specialist_steps: int = 30_000
    specialist_demonstrations: int = 100
    """Fewer than the generalist's: a subset has fewer configurations, and the pushers solve
    some subsets rarely (collection gives up after 4 tries per wanted episode)."""
    warm_start: bool = True
    """Specialists start from the generalist's weights (as the issue allows; it is recorded)."""
    workers: int = 1
    """Specialists trained at once, one process each (after the generalist)."""
    generalist: str | None = None
    """A finished generalist run folder (e.g. the zoo's) to keep instead of training one: the
    specialists warm-start from its ``policy.zip`` and the spec lists it under its run name."""
    focus: str | None = None
    """A ``success.csv`` of ``vbes library evaluate`` on the training split with a
    ``generalist`` column: specialists then cover only the (category, pose) groups where that
    generalist fails at least once (a specialist where it is perfect cannot add anything)."""
    specialist_overrides: dict[str, Any] = field(default_factory=dict)
    """``PushTrainConfig`` fields set for every specialist on top of ``base`` (e.g. a lower
    learning rate for fine-tuning, no Q-filter)."""
    base: PushTrainConfig = field(default_factory=PushTrainConfig)
    """Settings shared by every run (name, catalogue, subset and steps are set per run)."""


def generalist_failures(success_csv: str | Path) -> set[tuple[str, str]]:
    """The (category, pose) groups on which the ``generalist`` column of a library
    evaluation has at least one failed episode."""
    path = Path(success_csv)
    if not path.is_file():
        raise ConfigError(f"plan.focus: {path}: no such file (want a success.csv of vbes library evaluate)")
    rows = list(csv.DictReader(path.open()))
    if not rows or not {"category", "pose", "generalist"} <= set(rows[0]):
        raise ConfigError(f"plan.focus: {path}: want columns category, pose and generalist")
    return {(r["category"], r["pose"]) for r in rows if r["generalist"] != "1"}


def specialist_subsets(
    catalogue: Any, count: int, keep: set[tuple[str, str]] | None = None
) -> list[list[tuple[str, str]]]:
    """Disjoint groups of (category, pose) covering the training configurations (only those
    in ``keep`` if given): one group per (category, pose), the two smallest merged repeatedly
    until ``count`` remain."""
    sizes: dict[tuple[str, str], int] = {}
    for c in catalogue.configurations["train"]:
        key = (catalogue.category_of[c.object], c.pose)
        if keep is None or key in keep:
            sizes[key] = sizes.get(key, 0) + 1
    if not sizes:
        raise ConfigError("plan.focus: no training configuration of the catalogue is in a failed group")
    groups = [([k], n) for k, n in sorted(sizes.items())]
    while len(groups) > max(1, count):
        groups.sort(key=lambda g: (g[1], g[0]))
        (a, na), (b, nb) = groups[0], groups[1]
        groups = [(sorted(a + b), na + nb), *groups[2:]]
    return sorted(g for g, _ in groups)


def plan_runs(plan: PushLibraryPlan) -> list[PushTrainConfig]:
    """Train configs for the generalist and each specialist, in training order."""
    from vbes.objects.catalogue import build_catalogue, catalogue_config
    from vbes.sim.settle import SettleCheck

    catalogue = build_catalogue(catalogue_config(plan.catalogue), validator=SettleCheck())
    base = to_dict(plan.base)
    base.update(catalogue=plan.catalogue, categories=(), poses=(), groups=())
    base = {k: tuple(v) if isinstance(v, list) else v for k, v in base.items()}
    runs = [PushTrainConfig(**{**base, "name": "generalist", "total_steps": plan.generalist_steps})]
    generalist_policy = str(Path(plan.base.out) / "generalist" / "checkpoint.zip")
    if plan.generalist:
        generalist_policy = str(Path(plan.generalist) / "policy.zip")
        if not Path(generalist_policy).is_file():
            raise ConfigError(f"plan.generalist: {generalist_policy}: no such policy")
    keep = generalist_failures(plan.focus) if plan.focus else None
    fixed = {"name", "groups", "categories", "poses", "catalogue", "out"}
    overrides = dict(plan.specialist_overrides)
    if fixed & set(overrides):
        raise ConfigError(f"specialist_overrides: {sorted(fixed & set(overrides))} are set per run, not overridable")
    for i, group in enumerate(specialist_subsets(catalogue, plan.specialists, keep)):
        label = "+".join(f"{c}-{p}" if p != "upright" else c for c, p in group)
        fields = {
            **base,
            "name": f"specialist-{i:02d}-{label}",
            "groups": tuple(f"{c}/{p}" for c, p in group),
            "total_steps": plan.specialist_steps,
            "demonstrations": plan.specialist_demonstrations,
            "warm_start": generalist_policy if plan.warm_start else None,
        }
        run = from_dict(PushTrainConfig, {**to_dict(PushTrainConfig(**fields)), **overrides}, "specialist_overrides")
        run.validate()
        runs.append(run)
    return runs


def train_push_library(plan: PushLibraryPlan, progress: bool = True) -> LibrarySpecType:
    """Train (or resume) every run of the plan in order, then write and return the library
    spec: the generalist, the specialists and the engineered pushers."""
    from vbes.behaviors.base import BehaviorSpec, LibrarySpec
    from vbes.behaviors.push import scripted_push_library_spec

    runs = plan_runs(plan)
    if plan.generalist:
        given = from_dict(PushTrainConfig, read_json(Path(plan.generalist) / "config.json"), plan.generalist)
        runs[0] = replace(given, out=str(Path(plan.generalist).parent))
    else:
        print(json.dumps(train_push(runs[0], progress=progress)))  # the specialists start from it
    if plan.workers <= 1:
        for run in runs[1:]:
            print(json.dumps(train_push(run, progress=progress)))
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(plan.workers, mp_context=multiprocessing.get_context("spawn")) as pool:  # no fork
            for summary in pool.map(train_push, runs[1:], [False] * len(runs[1:])):
                print(json.dumps(summary))
    members = [
        BehaviorSpec(
            run.name, "sb3-policy", {"checkpoint": str(Path(run.out) / run.name / "policy.zip"), "algo": run.algo}
        )
        for run in runs
    ]
    spec = LibrarySpec(
        name=f"push-{plan.catalogue}",
        task="push",
        behaviors=members + scripted_push_library_spec().behaviors,
        description=f"generalist + {plan.specialists} specialists trained on {plan.catalogue}, plus engineered pushers",
    )
    spec.save(Path(plan.base.out) / "library.json")
    return spec
