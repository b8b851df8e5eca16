"""The BC + DAgger baselines: experts from the labels, the algorithm, resuming, the behavior in
the evaluation harness (per rig), and the errors.

Small on purpose: push-tiny's training split (3 scripted pushers, every behavior on every
scene), a 3-camera 64 x 64 rig, one or two DAgger iterations over a handful of scenes.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vbes.baselines.imitation import (
    ImitationBehavior,
    ImitationConfig,
    ImitationParams,
    Samples,
    Trainer,
    load_imitation,
    scene_experts,
    store_plan,
    train_imitation,
)
from vbes.behaviors.base import LibrarySpec, make_behavior
from vbes.behaviors.library import library_spec
from vbes.config import ConfigError
from vbes.data.collect import collect
from vbes.data.plan import CollectConfig
from vbes.data.store import SceneStore
from vbes.evaluation.online import EvalConfig, Replayer, run_rollouts
from vbes.evaluation.policies import PolicyContext, make_policy, score
from vbes.selector.checkpoint import save_checkpoint
from vbes.selector.config import preset
from vbes.selector.model import SelectorNet

torch.set_num_threads(1)

SMALL_RIG = {"cameras": {"azimuths_deg": [0, 120, 240], "elevations_deg": [40], "width": 64, "height": 64}}


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("imitation-data")
    LibrarySpec("push-3", "push", library_spec("push-scripted").behaviors[:3]).save(d / "push-3.json")
    config = CollectConfig(
        catalogue="push-tiny",
        library=str(d / "push-3.json"),
        split="train",
        behaviors_per_scene=None,
        scenes_per_configuration=2,
        max_configurations=4,
        env=SMALL_RIG,
    )
    collect(config, d / "store", workers=1, progress=False)
    return d / "store"


@pytest.fixture(scope="module")
def image_run(tmp_path_factory, store) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("imitation") / "image"
    config = ImitationConfig(data=str(store), inputs="image", views=2, dagger_iterations=1, epochs=3)
    return out, train_imitation(config, out, progress=False)


def test_the_expert_of_a_scene_is_its_most_reliable_successful_behavior(store):
    st = SceneStore.open(store)
    success = st.array("trials/success")[:]
    behavior = st.array("trials/behavior")[:]
    prior = np.array([0.1, 0.9, 0.5])
    trainer = Trainer(ImitationConfig(data=str(store)))
    plan = store_plan(str(store), st.header, trainer.worker.catalogue)
    assert [p.scale for p in plan] == pytest.approx(list(st.array("scenes/scale")[:]), abs=1e-6)
    experts = scene_experts(str(store), plan, prior)
    by_scene = {e.scene: e for e in experts}
    for s in st.committed:
        won = [int(behavior[s, t]) for t in range(behavior.shape[1]) if success[s, t]]
        if not won:
            assert s not in by_scene  # nothing to imitate
            continue
        e = by_scene[s]
        assert e.behavior == max(won, key=lambda b: prior[b])
        t = list(behavior[s]).index(e.behavior)
        assert e.trial_seed == int(st.array("trials/seed")[s, t]) == plan[s].trial_seeds[t]
        assert e.plan["xy"] == plan[s].xy and e.plan["yaw"] == plan[s].yaw  # exact, not the stored float32
    assert 0 < len(experts) <= len(st.committed)


def test_bc_then_dagger_curve_and_outputs(image_run, store):
    out, summary = image_run
    curve = summary["curve"]
    assert [row["rollouts"] for row in curve] == ["expert", "learner"]
    # the experts replay their recorded successes (settling and MuJoCo are deterministic)
    assert curve[0]["success"] == 1.0 and curve[0]["episodes"] == summary["experts"]
    # every step of every expert episode is a sample: as many as the collection's own trials of
    # those (behavior, seed) pairs took (an episode ends early where a push that reached the goal
    # goes on to drop the object off the table, which depends on the platform's floating point)
    st = SceneStore.open(store)
    behavior, steps = st.array("trials/behavior")[:], st.array("trials/steps")[:]
    chosen = {int(k): v for k, v in json.loads((out / "experts.json").read_text()).items()}
    assert len(chosen) == curve[0]["episodes"]
    stored = [int(steps[s, list(behavior[s]).index(b)]) for s, b in chosen.items()]
    assert all(1 <= n <= 50 for n in stored)  # push episodes are 50 steps at most
    assert curve[0]["samples"] == sum(stored)
    # DAgger aggregates the learner's states (its episodes end early where it pushes the object off)
    assert (
        curve[0]["samples"] + curve[1]["episodes"]
        <= curve[1]["samples"]
        <= curve[0]["samples"] + 50 * curve[1]["episodes"]
    )
    assert (out / "policy.pt").is_file() and (out / "curve.csv").read_text().count("\n") == 3
    net, config, grid = load_imitation(str(out / "policy.pt"))
    assert grid is None and config.inputs == "image" and (net.n_obs, net.n_act) == (38, 4)
    assert summary["parameters"] == sum(p.numel() for p in net.parameters())
    assert 0.0 <= summary["final_success"]["rate"] <= 1.0 and summary["final_success"]["n"] == summary["experts"]


def test_cloning_pulls_the_policy_to_the_expert_actions(image_run):
    """The loss after the last retraining is far below that of an untrained net on the same data."""
    out, summary = image_run
    state = torch.load(out / "state.pt", map_location="cpu", weights_only=False)
    samples = state["samples"]
    net, config, _ = load_imitation(str(out / "policy.pt"))
    fresh = type(net)(config, net.n_obs, net.n_act, None)
    obs = {
        "observation": torch.as_tensor(samples["observation"]),
        "achieved_goal": torch.as_tensor(samples["achieved"]),
        "desired_goal": torch.as_tensor(samples["desired"]),
    }
    ctx = torch.zeros(len(samples["action"]), 2, 4, 64, 64)
    target = torch.as_tensor(samples["action"])
    with torch.no_grad():
        trained_loss = torch.nn.functional.mse_loss(net(obs, ctx), target)
        fresh_loss = torch.nn.functional.mse_loss(fresh(obs, ctx), target)
    assert summary["curve"][-1]["loss"] < 0.5 * fresh_loss
    assert trained_loss < fresh_loss


def summary_store(out: Path) -> str:
    return json.loads((out / "config.json").read_text())["data"]


def test_the_kept_policy_is_the_best_fit_on_the_training_scenes(image_run):
    out, summary = image_run
    learner = [row["success"] for row in summary["curve"] if row["rollouts"] == "learner"]
    measured = [*learner, summary["last_fit_success"]["rate"]]  # fits after iterations 0 .. last
    assert summary["final_success"]["rate"] == max(measured)
    assert summary["kept_fit"] == measured.index(max(measured))
    # every behavior ran on every scene of this store: nothing to search, the stored experts stay
    stored = {str(e.scene): e.behavior for e in Trainer(ImitationConfig(data=str(summary_store(out)))).experts}
    assert json.loads((out / "experts.json").read_text()) == stored


def test_expert_search_prefers_more_reliable_behaviors_the_trials_did_not_run(store, monkeypatch):
    trainer = Trainer(ImitationConfig(data=str(store), expert_search=2))
    trainer.prior = np.array([0.9, 0.2, 0.6])
    e = trainer.experts[0]
    trainer.experts = [dataclasses.replace(e, behavior=1, tried=[1])]
    calls = []

    def succeeds(expert, behavior):
        calls.append(behavior)
        return behavior == 2

    monkeypatch.setattr(trainer, "succeeds", succeeds)
    [found] = trainer.search_experts()
    assert calls == [0, 2] and found.behavior == 2  # most reliable first, the first success kept
    calls.clear()
    trainer.config.expert_search = 1
    assert trainer.search_experts()[0].behavior == 1 and calls == [0]  # the budget: stays with the stored one
    trainer.experts = [dataclasses.replace(e, behavior=0, tried=[0])]
    calls.clear()
    assert trainer.search_experts()[0].behavior == 0 and calls == []  # nothing more reliable to try


def test_a_batch_encodes_one_context_per_scene(image_run, store):
    out, _ = image_run
    config = ImitationConfig(data=str(store), inputs="image", views=2, epochs=1, batch_size=8, scenes_per_batch=2)
    trainer = Trainer(config)
    state = torch.load(out / "state.pt", map_location="cpu", weights_only=False)
    samples = Samples.of(state["samples"])
    seen = []
    trainer.net.context.register_forward_hook(lambda module, inputs, output: seen.append(len(inputs[0])))
    trainer.fit(samples, 1)
    n = len(samples.action)
    assert max(seen) <= 2 and sum(seen) >= n / 4  # <= 2 scenes per batch of 8 samples (4 from each)


def test_a_finished_run_resumes_without_new_rollouts_and_refuses_another_config(image_run, store):
    out, summary = image_run
    again = train_imitation(
        ImitationConfig(data=str(store), inputs="image", views=2, dagger_iterations=1, epochs=3), out, progress=False
    )
    assert again["curve"] == summary["curve"]
    with pytest.raises(ConfigError, match="imitation run of another config"):
        train_imitation(ImitationConfig(data=str(store), inputs="image", views=3), out, progress=False)


def test_contextual_3d_reads_a_frozen_grnn_crop(tmp_path, store):
    config = preset("tiny")
    net = SelectorNet(config.model, ["a", "b", "c"])
    selector = tmp_path / "selector.pt"
    save_checkpoint(selector, config, net, "push-3")
    run = ImitationConfig(data=str(store), inputs="grnn", selector=str(selector), views=2, dagger_iterations=0)
    summary = train_imitation(run, tmp_path / "grnn", progress=False)
    _, loaded, grid = load_imitation(str(tmp_path / "grnn" / "policy.pt"))
    assert grid == (config.model.grnn.feature_dim, config.model.crop_cells) and loaded.selector == str(selector)
    assert summary["curve"][0]["success"] == 1.0
    # the encoder stays as it was: only the policy learned
    after = torch.load(selector, map_location="cpu", weights_only=True)["model"]
    assert all(torch.equal(v, net.state_dict()[k]) for k, v in after.items())


def test_imitation_baseline_runs_per_rig_in_the_evaluation(image_run, store, tmp_path):
    out, _ = image_run
    header = SceneStore.open(store).header
    library = tmp_path / "push-3.json"
    library.write_text(json.dumps(header["library"]))
    config = EvalConfig(
        catalogue="push-tiny",
        library=str(library),
        episodes_per_configuration=1,
        max_configurations=2,
        views=2,
        rigs={"training": {}, "unseen": {"azimuths_deg": [60, 180, 300], "distance": 0.6}},
        env=SMALL_RIG,
        baselines={"abstract-3d-image": {"kind": "imitation-policy", "params": {"checkpoint": str(out / "policy.pt")}}},
    )
    r = run_rollouts(config, tmp_path / "eval", workers=1, progress=False)
    assert r.baselines == ["abstract-3d-image"]
    replayer = Replayer(r)
    for e in r.episodes:
        for rig in r.rigs:
            assert e.baseline_success[rig].shape == (1,)
            assert int(replayer.replay(e, 3, rig)[0]) == int(e.baseline_success[rig][0])  # live = recorded
    replayer.close()
    context = PolicyContext(r.behaviors, r.task, "push-3", baselines=r.baselines)
    scores = score(r, {"abstract-3d-image": make_policy("abstract-3d-image", context)}, progress=False)
    for rig in r.rigs:
        assert list(scores.success["abstract-3d-image", rig]) == [int(e.baseline_success[rig][0]) for e in r.episodes]


def test_errors_name_what_is_wrong(tmp_path, store, image_run):
    with pytest.raises(ConfigError, match=r"imitation-policy\.checkpoint: .* not found"):
        load_imitation(str(tmp_path / "none.pt"))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="is not an imitation policy"):
        load_imitation(str(tmp_path / "junk.pt"))
    with pytest.raises(ConfigError, match=r"imitation\.selector: expected a checkpoint for grnn"):
        ImitationConfig(data=str(store), inputs="grnn").validate()
    with pytest.raises(ConfigError, match=r"imitation\.data"):
        ImitationConfig().validate()
    behavior = make_behavior_of(image_run[0] / "policy.pt")
    from vbes.sim.env import ControlConfig

    with pytest.raises(ConfigError, match="needs the episode's views"):
        behavior.reset(None, ControlConfig())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="no baseline named contextual-3d"):
        make_policy("contextual-3d", PolicyContext(["a"], "push", "l"))


def make_behavior_of(path: Path) -> ImitationBehavior:
    from vbes.behaviors.base import BehaviorSpec

    behavior = make_behavior(BehaviorSpec("bc", "imitation-policy", {"checkpoint": str(path)}))
    assert isinstance(behavior, ImitationBehavior) and isinstance(behavior.params, ImitationParams)
    return behavior
