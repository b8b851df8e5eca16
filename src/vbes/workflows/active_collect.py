"""Live active collection (``vbes collect --active``): the loop of :mod:`vbes.selector.active`
run against the simulator, the way a user with a robot would run it.

The candidates are the scenes of ``vbes collect``'s plan for the catalogue split, with every
behavior possible. Each scene is rendered once; a frozen label-free encoder gives its features
at its box, stored in ``OUT/features.npz``. Views cost no robot time. Then each round:

1. fits the heads on the labels so far, from scratch, so a resumed run fits the same heads;
2. scores the untried pairs;
3. picks the scenes whose best ``trials_per_scene`` pairs score highest. A real robot sets a
   scene up once and runs several trials on it; a store holds the same number of trials per
   scene.
4. writes the round's plan (``OUT/round-NN/plan.json``) *before* any trial runs;
5. collects it into ``OUT/round-NN/store`` with ``vbes collect``'s machinery (resumable);
6. records the outcomes in ``OUT/state.json``.

A run killed mid-round finds the plan on disk and resumes that round's store, so no query is
lost or repeated. The round stores are ordinary stores of one library: train a selector on
them with ``--data OUT/round-00/store,OUT/round-01/store,...``.
"""

from __future__ import annotations

import dataclasses
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from vbes.config import ConfigError, read_json, require, to_dict
from vbes.data.collect import Job, SceneWorker, collect
from vbes.data.plan import CollectConfig, resolve
from vbes.data.store import SceneStore
from vbes.files import atomic_write_bytes
from vbes.selector.active import ACQUISITIONS, ActiveConfig, Heads, Pool, acquire_scenes, pair_scores, whiten
from vbes.selector.batches import view_batch
from vbes.selector.checkpoint import checkpoint_path, load_net

STATE = "state.json"


@dataclass
class LiveActiveConfig:
    """What ``vbes collect --active`` decides (not how fast)."""

    collect: CollectConfig
    """The candidates: the catalogue split's scenes (``behaviors_per_scene`` is ignored)."""
    encoder: str
    """A selector trained with ``--mode pretrain``: its frozen features score the pairs."""
    acquisition: str = "decision"
    budget: int = 100
    """Trials in all, over every round."""
    rounds: int = 4
    trials_per_scene: int = 5
    """Trials per scene visited in a round."""
    ensemble: int = 5
    dims: int = 64
    steps: int = 200

    def validate(self, behaviors: int, scenes: int) -> None:
        require(self.acquisition in ACQUISITIONS, "--active", f"one of {', '.join(ACQUISITIONS)}", self.acquisition)
        require(self.rounds >= 1, "--rounds", "an integer >= 1", self.rounds)
        require(1 <= self.trials_per_scene <= behaviors, "--trials-per-scene", f"1..{behaviors}", self.trials_per_scene)
        per_round = self.budget // self.rounds
        if per_round < self.trials_per_scene:
            raise ConfigError(
                f"--budget: {self.budget} trials over {self.rounds} rounds is {per_round} a round, below one scene's "
                f"{self.trials_per_scene} trials (--trials-per-scene)"
            )
        require(self.budget <= behaviors * scenes, "--budget", f"at most the {behaviors * scenes} pairs", self.budget)


def _features(config: LiveActiveConfig, resolved: Any, out: Path) -> Pool:
    """The candidates' frozen features (``OUT/features.npz``, computed once)."""
    path = out / "features.npz"
    behaviors = [b.name for b in resolved.library.behaviors]
    k = len(behaviors)
    if path.is_file():
        with np.load(path, allow_pickle=False) as f:
            x, objects = f["features"], [str(o) for o in f["objects"]]
    else:
        net, train, payload = load_net(checkpoint_path(config.encoder))
        if list(payload["library"]["behaviors"]) != behaviors:
            raise ConfigError(f"--encoder {config.encoder}: a selector of library {payload['library']['name']!r}")
        worker = SceneWorker(Job.of(resolved), worker_process=False)
        rows, objects = [], []
        try:
            with torch.no_grad():
                for scene in resolved.plan:
                    worker.reset(dataclasses.asdict(scene))
                    raw = worker.env.unwrapped
                    cams = np.random.default_rng([config.collect.seed, scene.index]).permutation(len(raw.rig))
                    views = raw.render_views(camera_ids=[int(c) for c in cams[: train.input_views]])
                    arrays = [np.stack([getattr(v, a) for v in views]) for a in ("rgb", "depth", "K", "world_T_cam")]
                    batch = view_batch(*(torch.as_tensor(np.ascontiguousarray(a))[None] for a in arrays))
                    center = torch.as_tensor(raw.abstract_state().box_center, dtype=torch.float32)[None]
                    rows.append(net.object_features(net.encode(batch), center).flatten(1).numpy()[0])
                    objects.append(scene.object)
        finally:
            worker.env.close()
        x = np.stack(rows).astype(np.float32)
        buf = io.BytesIO()
        np.savez(buf, features=x, objects=np.array(objects))
        atomic_write_bytes(path, buf.getvalue())
    n = len(x)
    return Pool(x, np.zeros((n, k), bool), np.zeros((n, k), bool), objects, behaviors)


def _state(out: Path, config: LiveActiveConfig, library: str) -> dict[str, Any]:
    path = out / STATE
    record = {"config": to_dict(config), "library": library}
    if not path.is_file():
        return {**record, "rounds_done": 0, "queried": [], "success": []}
    state = read_json(path)
    if state.get("library") != library:
        raise ConfigError(f"{path}: an active collection of library {state.get('library')!r}, not {library!r}")
    if state.get("config") != record["config"]:
        raise ConfigError(f"{path}: an active collection with other settings; rerun its command or use another --out")
    return state


def _round_plan(
    config: LiveActiveConfig, pool: Pool, x: np.ndarray | None, state: dict[str, Any], r: int
) -> list[dict[str, Any]]:
    """The scenes and behaviors of round ``r`` from the labels so far; ``x``: the pool's
    whitened features (None for random-k, which scores nothing)."""
    queried = np.zeros_like(pool.tried)
    labels = np.zeros_like(pool.tried)
    for (i, b), s in zip(state["queried"], state["success"], strict=True):
        queried[i, b], labels[i, b] = True, bool(s)
    rng = np.random.default_rng([config.collect.seed, 4242, r])
    acquisition = config.acquisition if r > 0 else "random-k"  # nothing to score before any label
    probs = np.zeros((1, *queried.shape))
    if acquisition != "random-k" and x is not None:
        active = ActiveConfig(acquisition, ensemble=config.ensemble, dims=config.dims, steps=config.steps)  # type: ignore[arg-type]
        heads = Heads(config.ensemble, len(pool.behaviors), x.shape[1], config.collect.seed)
        heads.fit(x, labels, queried, active)
        probs = heads.probs(x)
    scenes = (config.budget // config.rounds) // config.trials_per_scene
    picks = acquire_scenes(pair_scores(acquisition, probs, rng), ~queried, scenes, config.trials_per_scene)
    return [{"candidate": i, "behaviors": bs} for i, bs in picks]


def run_live(config: LiveActiveConfig, out: Path, workers: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) the live loop into ``out``; returns the final state."""
    out = Path(out)
    base = dataclasses.replace(config.collect, behaviors_per_scene=None, trials_per_behavior=1)
    resolved = resolve(base)
    library = resolved.library.name
    config.validate(len(resolved.library.behaviors), len(resolved.plan))
    out.mkdir(parents=True, exist_ok=True)
    state = _state(out, config, library)
    pool = _features(config, resolved, out)
    x: np.ndarray | None = None
    for r in range(state["rounds_done"], config.rounds):
        folder = out / f"round-{r:02d}"
        plan_path = folder / "plan.json"
        if not plan_path.is_file():  # decided before any trial runs: a resumed round repeats nothing
            if x is None and config.acquisition != "random-k" and r > 0:
                x, _ = whiten(pool, [], config.dims)  # the features do not change: one projection per run
            atomic_write_bytes(plan_path, json.dumps(_round_plan(config, pool, x, state, r)).encode())
        picks = read_json(plan_path)
        plan = []
        for j, pick in enumerate(picks):
            scene = resolved.plan[pick["candidate"]]
            seeds = (scene.trial_seeds[0],) * len(pick["behaviors"])
            plan.append(dataclasses.replace(scene, index=j, behaviors=tuple(pick["behaviors"]), trial_seeds=seeds))
        collect(base, folder / "store", workers, progress=progress, plan=plan)
        store = SceneStore.open(folder / "store")
        order = np.array(store.committed, dtype=np.int64)
        success = store.read("trials/success", order)
        for j, row in zip(order, success, strict=True):
            pick = picks[int(j)]
            for b, s in zip(pick["behaviors"], row, strict=True):
                state["queried"].append([pick["candidate"], int(b)])
                state["success"].append(int(s))
        state["rounds_done"] = r + 1
        atomic_write_bytes(out / STATE, json.dumps(state).encode())
        if progress:
            print(
                f"[active] round {r}: {len(picks)} scenes x {config.trials_per_scene} trials; "
                f"{len(state['queried'])} labels"
            )
    return state
