"""Push training: a tiny run that checkpoints, resumes, and loads as a library behavior."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

from vbes.behaviors import BehaviorSpec, make_behavior, run_episode
from vbes.config import ConfigError
from vbes.sim import ENV_IDS
from vbes.workflows.push_training import PushTrainConfig, subset_configurations, train_push

#: Small enough to train in seconds; learning starts after the first 50-step episodes end.
TINY = {
    "n_envs": 2,
    "gradient_steps": 1,
    "batch_size": 32,
    "buffer_size": 5_000,
    "net_arch": (32, 32),
    "learning_starts": 110,
    "demonstrations": 2,
}


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("push")
    config = PushTrainConfig(
        **TINY,
        name="tiny",
        catalogue="push-tiny",
        categories=("can", "bowl"),
        total_steps=400,
        checkpoint_every=200,
        eval_every=200,
        eval_episodes=2,
        out=str(out),
    )
    return config, train_push(config, progress=False)


def test_tiny_training_checkpoints_and_resumes(tiny_run):
    config, summary = tiny_run
    folder = f"{config.out}/tiny"
    assert summary["steps"] == 400 and not summary["resumed"]
    assert summary["env_steps_per_s"] > 0 and summary["gradient_steps_per_s"] > 0
    curve = (Path(folder) / "curve.csv").read_text().splitlines()
    assert curve[0] == "steps,success,env_steps_per_s" and len(curve) == 3  # evaluations at 200 and 400
    assert json.loads((Path(folder) / "config.json").read_text())["categories"] == ["can", "bowl"]
    longer = PushTrainConfig(**{**config.__dict__, "total_steps": 600})
    again = train_push(longer, progress=False)
    assert again["resumed"] and again["steps"] == 600


def test_trained_policy_runs_as_a_library_behavior(tiny_run):
    config, _ = tiny_run
    policy = make_behavior(BehaviorSpec("gen", "sb3-policy", {"checkpoint": f"{config.out}/tiny/policy.zip"}))
    env = gym.make(ENV_IDS["push"])
    result = run_episode(env, policy, seed=0, options={"object": 0})
    assert result.steps == 50
    # the same checkpoint in the grasp env (7-D actions) is refused with one line naming it
    grasp = gym.make(ENV_IDS["grasp"])
    with pytest.raises(ConfigError, match=r"policy\.zip: policy spaces .* do not match the env"):
        run_episode(grasp, policy, seed=0)
    env.close()
    grasp.close()


def test_bad_checkpoints_and_subsets_fail_with_one_line(tmp_path):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    env = gym.make(ENV_IDS["push"])
    for path, message in ((bad, "not a td3 policy"), (tmp_path / "none.zip", "no such policy checkpoint")):
        policy = make_behavior(BehaviorSpec("p", "sb3-policy", {"checkpoint": str(path)}))
        with pytest.raises(ConfigError, match=message):
            run_episode(env, policy, seed=0)
    env.close()
    with pytest.raises(ConfigError, match="no training configurations"):
        subset_configurations(PushTrainConfig(catalogue="push-tiny", categories=("teapot",)))
    with pytest.raises(ConfigError, match=r"train\.poses"):
        PushTrainConfig(poses=("flying",)).validate()


def test_push_library_plan_trains_generalist_and_disjoint_specialists(tmp_path):
    from vbes.behaviors import LibrarySpec, build_library
    from vbes.workflows.push_training import PushLibraryPlan, plan_runs, train_push_library

    base = PushTrainConfig(**TINY, checkpoint_every=10**9, eval_every=10**9, eval_episodes=1, out=str(tmp_path))
    plan = PushLibraryPlan(
        catalogue="push-tiny",
        specialists=2,
        generalist_steps=160,
        specialist_steps=130,
        specialist_demonstrations=2,
        base=base,
        workers=2,
    )
    runs = plan_runs(plan)
    assert runs[0].name == "generalist" and len(runs) == 3
    covered = [set(subset_configurations(r)[1]) for r in runs[1:]]
    everything = set(subset_configurations(runs[0])[1])
    assert covered[0].isdisjoint(covered[1]) and covered[0] | covered[1] == everything
    assert all(r.warm_start == str(tmp_path / "generalist" / "checkpoint.zip") for r in runs[1:])
    spec = train_push_library(plan, progress=False)
    assert len(spec.behaviors) == 3 + 6  # generalist, 2 specialists, 6 engineered pushers
    again = LibrarySpec.load(tmp_path / "library.json")
    assert [b.name for b in build_library(again)][:3] == [r.name for r in runs]


def test_goal_features_match_an_independent_computation():
    import numpy as np
    import torch

    from vbes.behaviors.policies import GoalFeatures
    from vbes.sim.env import OBS_SLICES, unpack_observation

    env = gym.make(ENV_IDS["push"])
    obs, _ = env.reset(seed=3, options={"object": 0})
    table = env.unwrapped.config.scene.table_top_center
    extractor = GoalFeatures(env.observation_space, table_center=tuple(table), position_scale=0.1)
    batch = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    feats = extractor(batch)[0].numpy()
    assert feats.shape == (extractor.features_dim,) == (len(obs["observation"]) + 12,)
    n = len(obs["observation"])
    parts = unpack_observation(obs["observation"])
    head = unpack_observation(feats[:n])
    np.testing.assert_allclose(head["grip_pos"], (parts["grip_pos"] - table) * 10, atol=1e-5)
    np.testing.assert_allclose(head["object_rel_pos"], parts["object_rel_pos"] * 10, atol=1e-5)
    np.testing.assert_allclose(head["object_quat"], parts["object_quat"], atol=1e-6)  # unitless: untouched
    goal_minus_object = (obs["desired_goal"] - obs["achieved_goal"]) * 10
    np.testing.assert_allclose(feats[n + 6 : n + 9], goal_minus_object, atol=1e-5)
    goal_minus_grip = (obs["desired_goal"] - obs["observation"][OBS_SLICES["grip_pos"]]) * 10
    np.testing.assert_allclose(feats[n + 9 :], goal_minus_grip, atol=1e-5)
    env.close()


def test_demonstrations_are_successful_full_episodes_and_bc_pulls_the_actor_to_them():
    import torch
    from stable_baselines3 import HerReplayBuffer

    from vbes.behaviors.policies import DDPGBC
    from vbes.workflows.push_training import _demo_arrays, collect_demonstrations

    catalogue, confs = subset_configurations(PushTrainConfig(catalogue="push-tiny", categories=("can",)))
    demos = collect_demonstrations(catalogue, confs, episodes=2, seed=0)
    assert len(demos) == 2
    for episode in demos:
        assert len(episode) == 50 and not episode[-1]["term"] and episode[-1]["trunc"]
        assert max(step["reward"] for step in episode) == 0.0  # the goal was reached (sparse reward 0)
    observations, actions = _demo_arrays(demos)
    assert actions.shape == (100, 4) and observations["observation"].shape[0] == 100

    env = gym.make(ENV_IDS["push"])
    model = DDPGBC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        learning_starts=0,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    from stable_baselines3.common.logger import configure

    from vbes.workflows.push_training import _add_demonstrations

    model.set_logger(configure(None, []))
    assert _add_demonstrations(model, demos, n_envs=1) == 100
    # without the Q-filter and with a negligible RL term, the actor loss is plain BC
    model.set_demonstrations(observations, actions, alpha=1e-6, q_filter=False)
    obs_t = {k: torch.as_tensor(v) for k, v in observations.items()}

    def gap() -> float:
        with torch.no_grad():
            return float(((model.actor(obs_t) - torch.as_tensor(actions)) ** 2).sum(1).mean())

    before = gap()
    model.train(gradient_steps=300, batch_size=32)
    assert gap() < 0.3 * before
    env.close()


def test_bc_with_sac_is_refused():
    with pytest.raises(ConfigError, match=r"train\.bc_alpha"):
        PushTrainConfig(algo="sac", demonstrations=10).validate()
    PushTrainConfig(algo="sac", demonstrations=10, bc_alpha=0).validate()


def test_zoo_add_records_success_and_retrain_refuses_unknown_or_existing(tiny_run, tmp_path, monkeypatch):
    from vbes.behaviors.library import library_spec
    from vbes.workflows import zoo

    config, _ = tiny_run
    monkeypatch.setenv("VBES_ZOO_DIR", str(tmp_path / "zoo"))
    with pytest.raises(ConfigError, match="no push policies"):
        library_spec("push-zoo")
    with pytest.raises(ConfigError, match="not a finished vbes train-push run"):
        zoo.add(tmp_path)
    dest = zoo.add(Path(config.out) / "tiny", seeds=1, workers=1)
    card = json.loads((dest / "card.json").read_text())
    success = card["success_on_training_configurations"]
    configurations = len(subset_configurations(config)[1])
    assert success["n"] == configurations and 0 <= success["successes"] <= configurations
    assert card["seed"] == config.seed and card["command"] == "vbes library zoo retrain tiny --out runs/zoo-retrain"
    assert json.loads((dest / "config.json").read_text())["categories"] == ["can", "bowl"]
    spec = library_spec("push-zoo")
    assert spec.behaviors[0].params["checkpoint"] == "zoo:push/tiny/policy.zip" and len(spec.behaviors) == 7
    policy = make_behavior(spec.behaviors[0])
    env = gym.make(ENV_IDS["push"])
    assert run_episode(env, policy, seed=0, options={"object": 0}).steps == 50  # zoo: paths resolve
    env.close()
    # the same success read from a library evaluation in which the run is a column
    from vbes.behaviors.base import LibrarySpec
    from vbes.workflows.library_eval import evaluate_library, write_results

    lib = LibrarySpec(
        "one", "push", [BehaviorSpec("tiny", "sb3-policy", {"checkpoint": f"{config.out}/tiny/policy.zip"})]
    )
    paths = write_results(evaluate_library(lib, "push-tiny", seeds=1, workers=1, progress=False), tmp_path / "ev", "t")
    again = zoo.add(Path(config.out) / "tiny", name="tiny-again", evaluation=paths["csv"])
    assert json.loads((again / "card.json").read_text())["success_on_training_configurations"] == success
    with pytest.raises(ConfigError, match="has no column 'tiny'"):
        bad = tmp_path / "bad.csv"
        bad.write_text("configuration,category,pose,seed,other\n0,can,upright,0,1\n")
        zoo.success_from_evaluation(bad, Path(config.out) / "tiny")
    with pytest.raises(ConfigError, match="no entry 'nope'"):
        zoo.retrain("nope", str(tmp_path / "retrain"))
    with pytest.raises(ConfigError, match="already there"):
        zoo.retrain("tiny", config.out)


def test_library_evaluation_compares_each_specialist_with_the_generalist_on_its_subset(tmp_path):
    from vbes.behaviors import BehaviorSpec, LibrarySpec
    from vbes.workflows.library_eval import evaluate_library

    runs = {}
    for name, cats in (("gen", ()), ("spec-can", ("can",))):
        config = PushTrainConfig(
            **TINY,
            name=name,
            catalogue="push-tiny",
            categories=cats,
            total_steps=120,
            eval_episodes=1,
            out=str(tmp_path),
        )
        train_push(config, progress=False)
        runs[name] = BehaviorSpec(name, "sb3-policy", {"checkpoint": str(tmp_path / name / "policy.zip")})
    spec = LibrarySpec("two", "push", list(runs.values()))
    result = evaluate_library(spec, "push-tiny", seeds=1, workers=1, progress=False)
    assert set(result.subsets) == {"gen", "spec-can"}
    comparison = result.summary()["specialists"]
    cans = [r for r in result.rows if r["category"] == "can"]
    assert list(comparison) == ["spec-can"] and comparison["spec-can"]["episodes"] == len(cans) > 0
    assert comparison["spec-can"]["gen"]["successes"] == sum(r["gen"] for r in cans)
    assert comparison["spec-can"]["oracle"]["successes"] == sum(max(r["gen"], r["spec-can"]) for r in cans)


def test_specialists_around_a_given_generalist_focus_on_its_failures(tiny_run, tmp_path):
    """--generalist keeps a finished run, --focus trains specialists only where it fails, and a
    specialist fine-tuned with keep=best ships the best evaluated policy (step 0 included)."""
    import torch

    from vbes.behaviors.policies import policy_class
    from vbes.workflows.push_training import PushLibraryPlan, plan_runs, train_push_library

    config, _ = tiny_run
    given = Path(config.out) / "tiny"
    focus = tmp_path / "success.csv"
    rows = ["configuration,category,pose,generalist", "0,can,upright,1", "1,can,upright,0", "2,bowl,upright,1"]
    focus.write_text("\n".join(rows) + "\n")
    base = PushTrainConfig(**TINY, checkpoint_every=10**9, eval_every=60, eval_episodes=1, out=str(tmp_path / "lib"))
    overrides = {"q_filter": False, "demonstrators": "warm-start+scripted", "keep": "best", "learning_rate": 3e-4}
    plan = PushLibraryPlan(
        catalogue="push-tiny",
        specialists=8,
        specialist_steps=130,
        specialist_demonstrations=2,
        generalist=str(given),
        focus=str(focus),
        specialist_overrides=overrides,
        base=base,
    )
    runs = plan_runs(plan)
    assert [r.name for r in runs[1:]] == ["specialist-00-can"] and runs[1].groups == ("can/upright",)
    assert runs[1].warm_start == str(given / "policy.zip")
    assert (runs[1].q_filter, runs[1].keep, runs[1].learning_rate) == (False, "best", 3e-4)
    spec = train_push_library(plan, progress=False)
    assert spec.behaviors[0].params["checkpoint"] == str(given / "policy.zip")  # kept, not retrained
    assert not (tmp_path / "lib" / "generalist").exists()
    run = tmp_path / "lib" / "specialist-00-can"
    curve = (run / "curve.csv").read_text().splitlines()[1:]
    assert curve[0].startswith("0,")  # the warm start itself was evaluated
    summary = json.loads((run / "summary.json").read_text())
    best = max(curve, key=lambda r: float(r.split(",")[1]))
    assert summary["kept"] == {
        "policy": "best",
        "steps": int(best.split(",")[0]),
        "eval_success": float(best.split(",")[1]),
    }
    shipped = policy_class("td3").load(run / "policy.zip", device="cpu").state_dict()
    kept = policy_class("td3").load(run / "best_policy.zip", device="cpu").state_dict()
    assert all(torch.equal(shipped[k], kept[k]) for k in kept)


def test_specialist_plan_inputs_fail_with_one_line(tmp_path):
    from vbes.workflows.push_training import PushLibraryPlan, plan_runs

    bad = tmp_path / "bad.csv"
    bad.write_text("configuration,category\n0,can\n")
    cases = [
        ({"focus": str(tmp_path / "missing.csv")}, r"plan\.focus: .*missing\.csv: no such file"),
        ({"focus": str(bad)}, r"plan\.focus: .*bad\.csv: want columns category, pose and generalist"),
        ({"generalist": str(tmp_path)}, r"plan\.generalist: .*policy\.zip: no such policy"),
        ({"specialist_overrides": {"name": "x"}}, r"specialist_overrides: \['name'\] are set per run"),
        ({"specialist_overrides": {"keep": "worst"}}, r"keep"),
        ({"specialist_overrides": {"lr": 1.0}}, r"specialist_overrides\.lr: unknown option"),
    ]
    for fields, message in cases:
        with pytest.raises(ConfigError, match=message):
            plan_runs(PushLibraryPlan(catalogue="push-tiny", specialists=2, **fields))
    with pytest.raises(ConfigError, match=r"train\.demonstrators: expected scripted when there is no warm_start"):
        PushTrainConfig(demonstrators="warm-start+scripted").validate()


def test_the_grasp_abstract_3d_baseline_trains_from_grasp_controller_demonstrations(tmp_path):
    """task=grasp: the same recipe in the grasp env (7-D actions), demonstrated by grasp-30."""
    import pickle

    config = PushTrainConfig(
        **{**TINY, "demonstrations": 2},
        name="abstract-3d",
        task="grasp",
        catalogue="grasp-tiny",
        total_steps=200,
        checkpoint_every=200,
        eval_every=200,
        eval_episodes=1,
        out=str(tmp_path),
    )
    summary = train_push(config, progress=False)
    assert summary["steps"] == 200
    demos = pickle.loads((tmp_path / "abstract-3d" / "demonstrations.pkl").read_bytes())
    assert len(demos) == 2 and all(ep[-1]["action"].shape == (7,) for ep in demos)
    checkpoint = str(tmp_path / "abstract-3d" / "policy.zip")
    policy = make_behavior(BehaviorSpec("a3d", "sb3-policy", {"checkpoint": checkpoint}))
    env = gym.make(ENV_IDS["grasp"])
    assert run_episode(env, policy, seed=0, options={"object": 0}).steps > 0
    env.close()
    with pytest.raises(ConfigError, match=r"train\.task: expected push or grasp"):
        PushTrainConfig(task="pour").validate()
