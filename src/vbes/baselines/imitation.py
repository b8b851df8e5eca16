"""Table 1's imitation baselines: one closed-loop policy for every object, trained by behavior
cloning from the library and then DAgger (Ross et al., 2011).

* **Abstract 3D + Image** (``inputs="image"``): RGB-D views of the scene through a 2D CNN
  (features of the views averaged), plus the abstract state with the ground-truth box.
* **Contextual 3D** (``inputs="grnn"``): the GRNN 3D feature tensor of a trained selector
  (frozen) cropped around the ground-truth box, through 3D convolutions and an FC layer, plus
  the abstract state.

The views are those of the episode's start (what the selector sees too); the abstract state
(gripper, object centroid and box, goal) is read every step. The expert of a scene is the
library behavior that succeeded on it in the training data (the one with the highest
training success when several did), run from the same start towards the same goal.

The algorithm, top to bottom in :func:`train_imitation`: iteration 0 rolls out the experts
and clones their actions; each DAgger iteration then rolls out the learner alone (beta = 0
after the first iteration, the variant of Ross et al.'s analysis), asks the expert for the
action at every visited state, aggregates, and retrains on everything. The expert labels a
learner's state by its feedback form (:meth:`Behavior.feedback`: a grasp controller's phase
read off the state): its phase machine fed the learner's states would time out of phases the
learner never reached and label those states with actions no state explains (BENCHMARKS.md
has what that did to DAgger). Those learner
rollouts are the training curve: success on the training scenes per iteration. Every
iteration ends with a checkpoint; a rerun resumes.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import torch
import torch.nn.functional as nnf
from torch import Tensor, nn

from vbes.behaviors.base import Behavior, register
from vbes.config import ConfigError, from_dict, require, to_dict
from vbes.files import atomic_write_bytes
from vbes.sim.env import AbstractState, ControlConfig
from vbes.stats import Rate

Inputs = Literal["image", "grnn"]

#: Row labels of the two baselines in Table 1.
LABELS = {"image": "Abstract 3D + Image (BC + DAgger)", "grnn": "Contextual 3D (BC + DAgger)"}


@dataclass
class ImitationConfig:
    """One imitation baseline's training run (``vbes train imitation``)."""

    data: str = ""
    """Training scene store (``vbes collect``), required: its scenes, views and trial outcomes."""
    inputs: Inputs = "image"
    """image: RGB-D views + GT box (Abstract 3D + Image); grnn: GRNN features + GT box
    (Contextual 3D)."""
    selector: str | None = None
    """grnn: the selector checkpoint whose (frozen) 3D encoder gives the features."""
    expert_search: int = 3
    """Per scene, up to this many library behaviors more reliable than its stored expert (the
    most reliable that succeeded among those its trials tried) are rolled out, and the first
    that succeeds becomes the expert: fewer distinct experts, a less multimodal target."""
    views: int = 3
    """Views per scene the policy sees (drawn anew for every rollout and batch item)."""
    image_size: int = 64
    """image: views are resized to this many pixels square."""
    hidden: int = 256
    context_dim: int = 128
    dagger_iterations: int = 3
    """Learner rollouts + retraining after the behavior-cloning iteration."""
    scenes_per_iteration: int | None = None
    """Scenes rolled out per iteration (None: every training scene with an expert)."""
    epochs: int = 20
    """Passes over the aggregated data after each iteration."""
    batch_size: int = 256
    scenes_per_batch: int = 8
    """A batch holds samples of this many scenes, so it encodes only this many contexts."""
    lr: float = 1e-3
    seed: int = 0
    """Seed of the weights, the drawn views and the rollouts."""
    threads: int = 1

    def validate(self) -> None:
        require(bool(self.data), "imitation.data", "a scene store (vbes collect)", self.data)
        require(self.inputs in ("image", "grnn"), "imitation.inputs", "image or grnn", self.inputs)
        require(self.inputs != "grnn" or bool(self.selector), "imitation.selector", "a checkpoint for grnn", None)
        require(self.expert_search >= 0, "imitation.expert_search", "an integer >= 0", self.expert_search)
        require(self.views >= 1, "imitation.views", "an integer >= 1", self.views)
        require(self.image_size >= 16, "imitation.image_size", "an integer >= 16", self.image_size)
        require(self.dagger_iterations >= 0, "imitation.dagger_iterations", ">= 0", self.dagger_iterations)
        require(self.epochs >= 1, "imitation.epochs", "an integer >= 1", self.epochs)
        require(self.batch_size >= 1, "imitation.batch_size", "an integer >= 1", self.batch_size)
        g = self.scenes_per_batch
        require(1 <= g <= self.batch_size, "imitation.scenes_per_batch", "an integer in 1..batch_size", g)
        n = self.scenes_per_iteration
        require(n is None or n >= 1, "imitation.scenes_per_iteration", "an integer >= 1 (or null)", n)


# ----------------------------------------------------------------------------- the network
class ImageContext(nn.Module):
    """RGB-D views ``B x S x 4 x H x W`` -> one vector per item (the views' features averaged)."""

    def __init__(self, size: int, dim: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(4, 32, 5, stride=2, padding=2),
            nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        cells = -(-size // 8)
        self.fc = nn.Linear(64 * cells * cells, dim)

    def forward(self, views: Tensor) -> Tensor:
        b, s = views.shape[:2]
        x = self.conv(views.flatten(0, 1)).flatten(1)
        return torch.relu(self.fc(x)).view(b, s, -1).mean(1)


class GridContext(nn.Module):
    """A GRNN feature crop ``B x C x n x n x n`` -> one vector (3D convolutions + FC)."""

    def __init__(self, channels: int, cells: int, dim: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv3d(channels, 32, 3, padding=1),
            nn.ReLU(),
            nn.Conv3d(32, 32, 3, stride=2, padding=1),
            nn.ReLU(),
        )
        half = -(-cells // 2)
        self.fc = nn.Linear(32 * half**3, dim)

    def forward(self, crop: Tensor) -> Tensor:
        return torch.relu(self.fc(self.conv(crop).flatten(1)))


class ImitationNet(nn.Module):
    """[abstract state features, context] -> action in [-1, 1]."""

    def __init__(self, config: ImitationConfig, n_obs: int, n_act: int, grid: tuple[int, int] | None):
        super().__init__()
        from gymnasium import spaces

        from vbes.behaviors.policies import GoalFeatures

        self.n_obs, self.n_act, self.grid = n_obs, n_act, grid
        box = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        obs_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, (n_obs,), np.float32),
                "achieved_goal": box,
                "desired_goal": box,
            }
        )
        self.state = GoalFeatures(obs_space)
        if config.inputs == "image":
            self.context: nn.Module = ImageContext(config.image_size, config.context_dim)
        else:
            assert grid is not None
            self.context = GridContext(grid[0], grid[1], config.context_dim)
        self.head = nn.Sequential(
            nn.Linear(self.state.features_dim + config.context_dim, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, config.hidden),
            nn.ReLU(),
            nn.Linear(config.hidden, n_act),
            nn.Tanh(),
        )

    def forward(self, obs: dict[str, Tensor], context_input: Tensor) -> Tensor:
        return self.act(obs, self.context(context_input))

    def act(self, obs: dict[str, Tensor], context: Tensor) -> Tensor:
        """Actions from already encoded contexts (one per row, or one for all: an episode's is
        constant, so it is encoded once)."""
        return self.head(torch.cat([self.state(obs), context.expand(len(obs["observation"]), -1)], dim=1))


# ----------------------------------------------------------------------------- context inputs
def image_input(rgb: np.ndarray, depth: np.ndarray, size: int) -> Tensor:
    """Views (``S x H x W x 3`` uint8, ``S x H x W`` metres) -> ``S x 4 x size x size``: colour in
    [0, 1] and depth in metres clipped to [0, 2] (0 where invalid)."""
    colour = torch.from_numpy(np.ascontiguousarray(rgb)).permute(0, 3, 1, 2).float() / 255.0
    d = torch.from_numpy(np.nan_to_num(np.asarray(depth, np.float32), nan=0.0, posinf=0.0)).clamp(0, 2)[:, None]
    return nnf.interpolate(torch.cat([colour, d], 1), size=(size, size), mode="area")


class GridFeatures:
    """The frozen 3D encoder of a trained selector: views -> GRNN crop around a box centre."""

    def __init__(self, checkpoint: str):
        from vbes.selector.inference import Selector

        self.selector = Selector.load(checkpoint)
        net = self.selector.net
        if not net.has_3d:
            raise ConfigError(f"imitation.selector: {checkpoint} has 2D features; grnn needs a 3D selector")
        for p in net.parameters():
            p.requires_grad_(False)
        self.shape = (net.config.grnn.feature_dim, net.config.crop_cells)

    @torch.no_grad()
    def __call__(self, views: dict[str, np.ndarray], center: np.ndarray) -> Tensor:
        from vbes.selector.batches import view_batch

        net = self.selector.net
        arrays = [torch.from_numpy(np.ascontiguousarray(views[k]))[None] for k in ("rgb", "depth", "intrinsics")]
        batch = view_batch(*arrays, torch.from_numpy(np.ascontiguousarray(views["world_T_cam"]))[None])
        at = torch.as_tensor(np.asarray(center, np.float32))[None]
        return net.object_features(net.encode(batch), at)[0]


# ----------------------------------------------------------------------------- the behavior
@dataclass
class ImitationParams:
    checkpoint: str = ""
    """``policy.pt`` of ``vbes train imitation``."""


@register("imitation-policy")
class ImitationBehavior(Behavior):
    """A trained imitation baseline as a closed-loop behavior. It looks at views: the caller
    hands them over with :meth:`see` before each episode (the evaluation does, per rig)."""

    Params = ImitationParams
    needs_observation = True
    needs_views: ClassVar[bool] = True
    params: ImitationParams

    def model_files(self) -> list[Path]:
        return [Path(self.params.checkpoint)]

    def load_models(self) -> None:
        self._load()

    def _load(self) -> None:
        if not hasattr(self, "net"):
            self.net, self.config, _ = load_imitation(self.params.checkpoint)
            self.features = GridFeatures(str(self.config.selector)) if self.config.inputs == "grnn" else None

    def see(self, views: dict[str, np.ndarray]) -> None:
        """The episode's views: rgb, depth, intrinsics, world_T_cam (S of each)."""
        self._load()
        self.views = views

    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        self._load()
        if not hasattr(self, "views"):
            raise ConfigError(f"{self.name}: an imitation policy needs the episode's views (see()) before reset")
        n_obs, n_act = self.net.n_obs, self.net.n_act
        want_act = 4 if control.orientation == "fixed" else 7
        if state.observation is None or state.observation.shape != (n_obs,) or n_act != want_act:
            got = None if state.observation is None else state.observation.shape
            raise ConfigError(
                f"{self.params.checkpoint}: policy spaces (observation {n_obs}, action {n_act}) do not match "
                f"the env (observation {got}, action {want_act})"
            )
        if self.features is not None:
            context = self.features(self.views, state.box_center)[None]
        else:
            context = image_input(self.views["rgb"], self.views["depth"], self.config.image_size)[None]
        with torch.no_grad():
            self.context = self.net.context(context)

    @torch.no_grad()
    def act(self, state: AbstractState) -> np.ndarray:
        return self.net.act(obs_tensors([state]), self.context)[0].numpy()


def obs_tensors(states: list[AbstractState]) -> dict[str, Tensor]:
    """The goal-env observation dict of abstract states, batched."""
    return {
        "observation": torch.as_tensor(np.stack([s.observation for s in states]), dtype=torch.float32),
        "achieved_goal": torch.as_tensor(np.stack([s.object_centroid for s in states]), dtype=torch.float32),
        "desired_goal": torch.as_tensor(np.stack([s.goal for s in states]), dtype=torch.float32),
    }


def load_imitation(path: str) -> tuple[ImitationNet, ImitationConfig, tuple[int, int] | None]:
    """A trained imitation network (eval mode), its config and its grid-crop shape."""
    from vbes.behaviors.zoo import resolve

    file = resolve(path)
    if not file.is_file():
        raise ConfigError(f"imitation-policy.checkpoint: {path} not found (train it with vbes train imitation)")
    try:
        payload = torch.load(file, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises many types for a file that is not its own
        raise ConfigError(
            f"imitation-policy.checkpoint: {path} is not an imitation policy ({type(err).__name__})"
        ) from None
    try:
        config = from_dict(ImitationConfig, payload["config"], f"{path}: config")
        grid = tuple(payload["grid"]) if payload["grid"] is not None else None
        net = ImitationNet(config, payload["n_obs"], payload["n_act"], grid)  # type: ignore[arg-type]
        net.load_state_dict(payload["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError, EOFError) as err:
        raise ConfigError(f"imitation-policy.checkpoint: {path} is not an imitation policy ({err})") from err
    return net.eval(), config, grid  # type: ignore[return-value]


# ----------------------------------------------------------------------------- training
@dataclass
class SceneExpert:
    """A training scene with a behavior that succeeded on it, and that trial's goal seed."""

    scene: int
    plan: dict[str, Any]
    behavior: int
    trial_seed: int
    tried: list[int] = field(default_factory=list)
    """The behaviors the scene's trials ran (the store knows their outcomes)."""


@dataclass
class Samples:
    """Aggregated (state, expert action) pairs with the scene each came from."""

    observation: list[np.ndarray] = field(default_factory=list)
    achieved: list[np.ndarray] = field(default_factory=list)
    desired: list[np.ndarray] = field(default_factory=list)
    action: list[np.ndarray] = field(default_factory=list)
    scene: list[int] = field(default_factory=list)

    def add(self, state: AbstractState, action: np.ndarray, scene: int) -> None:
        assert state.observation is not None
        self.observation.append(state.observation.astype(np.float32))
        self.achieved.append(state.object_centroid.astype(np.float32))
        self.desired.append(state.goal.astype(np.float32))
        self.action.append(np.clip(np.asarray(action, np.float32), -1.0, 1.0))
        self.scene.append(scene)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in ("observation", "achieved", "desired", "action", "scene")}

    @classmethod
    def of(cls, arrays: dict[str, np.ndarray]) -> Samples:
        return cls(*[list(arrays[k]) for k in ("observation", "achieved", "desired", "action")], list(arrays["scene"]))


def store_plan(store_path: str, header: dict[str, Any], catalogue: Any) -> list[Any]:
    """The store's work plan, rebuilt exactly (the store keeps scale, yaw and drop position as
    float32, and a scene started from those would not be the recorded one); refused unless it
    is the plan the store was collected from."""
    from vbes.data.plan import CollectConfig, make_plan, plan_digest
    from vbes.sim.scene import SceneConfig

    config = from_dict(CollectConfig, {**header["collect"], "catalogue": "-", "library": "-"}, "collect")
    env = header["env"]
    if "region_center_xy" in env["scene"]:  # the transport task: items start in its region
        from vbes.sim.transport import TransportSceneConfig

        scene = from_dict(TransportSceneConfig, env["scene"], "env.scene")
        table, area = scene.region_center[:2], np.asarray(scene.region_size)
    else:
        table = from_dict(SceneConfig, env["scene"], "env.scene").table_top_center[:2]
        area = np.asarray(env["task"]["object_area"])
    plan = make_plan(config, catalogue, len(header["behaviors"]), table, area)
    if plan_digest(plan) != header["plan_digest"]:
        raise ConfigError(f"imitation.data: {store_path}: its work plan cannot be rebuilt (catalogue changed?)")
    return plan


def training_prior(store_path: str) -> np.ndarray:
    """Each behavior's success rate over the store's committed training trials."""
    from vbes.data.store import SceneStore

    store = SceneStore.open(Path(store_path))
    train = _training_scenes(store, store_path)
    behavior = store.read("trials/behavior", train).astype(np.int64).ravel()
    success = store.read("trials/success", train).ravel().astype(np.float64)
    n = len(store.header["behaviors"])
    wins, counts = np.zeros(n), np.zeros(n)
    np.add.at(counts, behavior, 1.0)
    np.add.at(wins, behavior, success)
    return wins / np.maximum(counts, 1.0)


def _training_scenes(store: Any, store_path: str) -> list[int]:
    from vbes.data.schema import SPLITS

    split = store.read("scenes/split", np.arange(int(store.header["scenes"])))
    train = [int(s) for s in np.asarray(store.committed, np.int64) if SPLITS[int(split[s])] == "train"]
    if not train:
        raise ConfigError(f"imitation.data: {store_path} has no committed training scenes")
    return train


def scene_experts(store_path: str, plan: list[Any], prior: np.ndarray | None = None) -> list[SceneExpert]:
    """Per committed training scene, its expert: the successful trial's behavior with the
    highest training success (ties: library order). Scenes where nothing succeeded have none."""
    from vbes.data.store import SceneStore

    store = SceneStore.open(Path(store_path))
    train = _training_scenes(store, store_path)
    behavior = dict(zip(train, store.read("trials/behavior", train).astype(np.int64), strict=True))
    success = dict(zip(train, store.read("trials/success", train), strict=True))
    prior = training_prior(store_path) if prior is None else prior
    experts = []
    for s in train:
        won = [t for t in range(len(behavior[s])) if success[s][t]]
        if not won:
            continue
        t = max(won, key=lambda t: (prior[behavior[s][t]], -behavior[s][t]))
        p = plan[s]
        scene = {"object": p.object, "scale": p.scale, "yaw": p.yaw, "pose": p.pose, "xy": p.xy, "seed": p.seed}
        experts.append(SceneExpert(s, scene, int(behavior[s][t]), int(p.trial_seeds[t]), list(p.behaviors)))
    if not experts:
        raise ConfigError(f"imitation.data: no training scene of {store_path} has a successful trial to imitate")
    return experts


class Trainer:
    """Holds the env, the experts, the scene views and the network of one run."""

    def __init__(self, config: ImitationConfig):
        from vbes.behaviors.base import LibrarySpec, build_library
        from vbes.data.collect import Job, SceneWorker
        from vbes.data.store import SceneStore

        self.config = config
        self.store = SceneStore.open(Path(config.data))
        header = self.store.header
        self.worker = SceneWorker(
            Job(header["library"]["task"], header["catalogue"], header["library"], header["env"], header["views"]),
            worker_process=False,
        )
        self.prior = training_prior(config.data)
        self.experts = scene_experts(config.data, store_plan(config.data, header, self.worker.catalogue), self.prior)
        self.library = build_library(from_dict(LibrarySpec, header["library"], "library"))
        self.n_views = int(header["views"])
        require(config.views <= self.n_views, "imitation.views", f"at most the store's {self.n_views}", config.views)
        self.features = GridFeatures(config.selector) if config.inputs == "grnn" else None
        env = self.worker.env.unwrapped
        n_obs = int(env.observation_space["observation"].shape[0])
        n_act = int(env.action_space.shape[0])
        self.net = ImitationNet(config, n_obs, n_act, self.features.shape if self.features else None)
        self.optim = torch.optim.Adam(self.net.parameters(), lr=config.lr)
        self.contexts: dict[tuple[int, int], Tensor] = {}

    def succeeds(self, expert: SceneExpert, behavior: int) -> bool:
        """Whether library behavior ``behavior`` succeeds from the scene's start towards the
        expert trial's goal."""
        from vbes.behaviors.runner import run_episode

        options = self.worker.reset(expert.plan)
        return run_episode(self.worker.env, self.library[behavior], expert.trial_seed, options).success

    def search_experts(self) -> list[SceneExpert]:
        """Each scene's expert after trying up to ``expert_search`` more reliable behaviors
        its trials did not run (most reliable first; the first that succeeds is kept)."""
        order = [int(b) for b in np.argsort(-self.prior, kind="stable")]
        found = []
        for e in self.experts:
            better = [b for b in order if self.prior[b] > self.prior[e.behavior] and b not in e.tried]
            for b in better[: self.config.expert_search]:
                if self.succeeds(e, b):
                    e = dataclasses.replace(e, behavior=b)
                    break
            found.append(e)
        return found

    def views(self, scene: int, draw: int) -> dict[str, np.ndarray]:
        """``config.views`` stored views of ``scene``, drawn by (seed, scene, draw)."""
        rng = np.random.default_rng([self.config.seed, scene, draw])
        ids = np.sort(rng.choice(self.n_views, size=self.config.views, replace=False))
        return {
            k: self.store.read_views(f"scenes/{k}", scene, ids) for k in ("rgb", "depth", "intrinsics", "world_T_cam")
        }

    def context(self, scene: int, draw: int) -> Tensor:
        """The network's context input for a scene seen through draw ``draw`` (cached; the
        GRNN crop is centred on the scene's ground-truth box)."""
        key = (scene, draw)
        if key not in self.contexts:
            v = self.views(scene, draw)
            if self.features is not None:
                self.contexts[key] = self.features(v, self.store.read("scenes/box_center", scene))
            else:
                self.contexts[key] = image_input(v["rgb"], v["depth"], self.config.image_size).half()
        return self.contexts[key]

    def rollout(self, expert: SceneExpert, learner: bool, draw: int, samples: Samples) -> bool:
        """One episode from the scene's start towards the expert trial's goal, acting with the
        expert (``learner=False``) or the learner; every visited state is labelled with the
        expert's action (its feedback form on the learner's states). Returns success."""
        env, raw = self.worker.env, self.worker.env.unwrapped
        options = self.worker.reset(expert.plan)
        env.reset(seed=expert.trial_seed, options=options)
        teacher = self.library[expert.behavior]
        state = raw.abstract_state(True)
        teacher.reset(state, raw.config.control)
        with torch.no_grad():
            context = self.net.context(self.context(expert.scene, draw)[None].float())
        info: dict[str, Any] = {"is_success": 0.0}
        while True:
            label = teacher.feedback(state) if learner else teacher.act(state)
            samples.add(state, label, expert.scene)
            if learner:
                with torch.no_grad():
                    action = self.net.act(obs_tensors([state]), context)[0].numpy()
            else:
                action = label
            _, _, terminated, truncated, info = env.step(action)
            state = raw.abstract_state(True)
            if terminated or truncated:
                return bool(info["is_success"])

    def fit(self, data: Samples, iteration: int) -> float:
        """``epochs`` passes of MSE to the expert actions over all aggregated samples. A batch
        takes ``batch_size / scenes_per_batch`` samples from each of ``scenes_per_batch``
        scenes, each scene seen through one of the view draws rolled out so far, so the
        context network runs once per scene, not once per sample."""
        arr = data.arrays()
        gen = torch.Generator().manual_seed(self.config.seed * 1000 + iteration)
        obs = {
            "observation": torch.as_tensor(arr["observation"]),
            "achieved_goal": torch.as_tensor(arr["achieved"]),
            "desired_goal": torch.as_tensor(arr["desired"]),
        }
        target = torch.as_tensor(arr["action"])
        scenes = torch.as_tensor(arr["scene"])
        per_scene = max(1, self.config.batch_size // self.config.scenes_per_batch)
        by_scene = [torch.nonzero(scenes == s).flatten() for s in torch.unique(scenes)]
        loss = torch.zeros(())
        self.net.train()
        for _ in range(self.config.epochs):
            pieces = [
                idx[order[i : i + per_scene]]
                for idx in by_scene
                for order in [torch.randperm(len(idx), generator=gen)]
                for i in range(0, len(idx), per_scene)
            ]
            shuffled = torch.randperm(len(pieces), generator=gen).tolist()
            for start in range(0, len(pieces), self.config.scenes_per_batch):
                group = [pieces[k] for k in shuffled[start : start + self.config.scenes_per_batch]]
                draws = torch.randint(iteration + 1, (len(group),), generator=gen).tolist()
                inputs = torch.stack(
                    [self.context(int(scenes[g[0]]), d) for g, d in zip(group, draws, strict=True)]
                ).float()
                context = self.net.context(inputs)
                idx = torch.cat(group)
                rows = torch.cat([torch.full((len(g),), k) for k, g in enumerate(group)])
                pred = self.net.act({k: v[idx] for k, v in obs.items()}, context[rows])
                loss = nnf.mse_loss(pred, target[idx])
                self.optim.zero_grad()
                loss.backward()
                self.optim.step()
        self.net.eval()
        return float(loss.detach())


def train_imitation(config: ImitationConfig, out: str | Path, progress: bool = True) -> dict[str, Any]:
    """BC on expert rollouts, then ``dagger_iterations`` of learner rollouts labelled by the
    experts, each followed by retraining; resumable per iteration. Each learner pass measures
    the network of the previous fit; ``policy.pt`` is the best of them on the training scenes
    (DAgger returns the best policy of its sequence, Ross et al., 2011). Writes ``policy.pt``,
    ``curve.csv``, ``state.pt``, ``experts.json`` and ``summary.json`` under ``out``."""
    from tqdm import tqdm

    config = from_dict(ImitationConfig, to_dict(config), "imitation")
    config.validate()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    config_path = out / "config.json"
    if config_path.is_file():
        old = json.loads(config_path.read_text())
        if old != to_dict(config):
            raise ConfigError(f"{out}: holds an imitation run of another config; use another --out or delete it")
    else:
        atomic_write_bytes(config_path, json.dumps(to_dict(config), indent=1).encode())
    trainer = Trainer(config)
    experts_path = out / "experts.json"
    if experts_path.is_file():
        chosen = {int(k): v for k, v in json.loads(experts_path.read_text()).items()}
        trainer.experts = [dataclasses.replace(e, behavior=chosen[e.scene]) for e in trainer.experts]
    else:
        trainer.experts = trainer.search_experts()
        atomic_write_bytes(experts_path, json.dumps({e.scene: e.behavior for e in trainer.experts}).encode())
    state_path, curve_path = out / "state.pt", out / "curve.csv"
    data, curve, done = Samples(), [], 0
    best: dict[str, Any] = {"success": -1.0}
    if state_path.is_file():
        state = torch.load(state_path, map_location="cpu", weights_only=False)
        trainer.net.load_state_dict(state["net"])
        trainer.optim.load_state_dict(state["optim"])
        data, curve, done = Samples.of(state["samples"]), state["curve"], state["iterations_done"]
        best = state["best"]

    def keep_if_best(rate: Rate, fitted_after: int) -> None:
        if rate.value > best["success"]:
            net = {k: v.clone() for k, v in trainer.net.state_dict().items()}
            best.update(success=rate.value, rate=rate.as_dict(), fitted_after=fitted_after, net=net)

    experts = trainer.experts
    started = time.perf_counter()
    for iteration in range(done, config.dagger_iterations + 1):
        learner = iteration > 0
        chosen = experts
        if config.scenes_per_iteration is not None and config.scenes_per_iteration < len(experts):
            picks = np.random.default_rng([config.seed, iteration]).choice(
                len(experts), config.scenes_per_iteration, replace=False
            )
            chosen = [experts[i] for i in sorted(picks)]
        wins = 0
        desc = f"{'dagger' if learner else 'bc'} {iteration}/{config.dagger_iterations}"
        for e in tqdm(chosen, desc=desc, unit="episode", disable=not progress):
            wins += trainer.rollout(e, learner, iteration, data)
        rate = Rate(wins, len(chosen))
        if learner:
            keep_if_best(rate, iteration - 1)
        loss = trainer.fit(data, iteration)
        curve.append(
            {
                "iteration": iteration,
                "rollouts": "expert" if not learner else "learner",
                "episodes": len(chosen),
                "success": rate.value,
                "ci95_low": rate.interval[0],
                "ci95_high": rate.interval[1],
                "samples": len(data.action),
                "loss": loss,
                "elapsed_s": round(time.perf_counter() - started, 1),
            }
        )
        buf = io.BytesIO()
        torch.save(
            {
                "net": trainer.net.state_dict(),
                "optim": trainer.optim.state_dict(),
                "samples": data.arrays(),
                "curve": curve,
                "iterations_done": iteration + 1,
                "best": best,
            },
            buf,
        )
        atomic_write_bytes(state_path, buf.getvalue())
        _write_curve(curve_path, curve)
    # the network of the last fit: one more learner pass, not aggregated
    last = Rate(sum(trainer.rollout(e, True, config.dagger_iterations + 1, Samples()) for e in experts), len(experts))
    keep_if_best(last, config.dagger_iterations)
    trainer.net.load_state_dict(best["net"])
    save_imitation(out / "policy.pt", trainer.net, config)
    params = sum(p.numel() for p in trainer.net.parameters())
    summary = {
        "label": LABELS[config.inputs],
        "parameters": params,
        "experts": len(experts),
        "expert_behaviors": dict(Counter(trainer.library[e.behavior].name for e in experts).most_common()),
        "curve": curve,
        "last_fit_success": last.as_dict(),
        "kept_fit": best["fitted_after"],
        "final_success": best["rate"],
        "elapsed_s": round(time.perf_counter() - started, 1),
    }
    atomic_write_bytes(out / "summary.json", json.dumps(summary, indent=1).encode())
    return summary


def save_imitation(path: Path, net: ImitationNet, config: ImitationConfig) -> None:
    """``policy.pt``: what :func:`load_imitation` rebuilds the network from."""
    buf = io.BytesIO()
    grid = list(net.grid) if net.grid is not None else None
    torch.save(
        {
            "config": to_dict(config),
            "state_dict": net.state_dict(),
            "n_obs": net.n_obs,
            "n_act": net.n_act,
            "grid": grid,
        },
        buf,
    )
    atomic_write_bytes(path, buf.getvalue())


def _write_curve(path: Path, curve: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(curve[0]))
    writer.writeheader()
    writer.writerows(curve)
    atomic_write_bytes(path, buf.getvalue().encode())
