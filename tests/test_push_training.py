"""Push training: a tiny run that checkpoints, resumes, and loads as a library behavior."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

from vbes.behaviors import BehaviorSpec, make_behavior, run_episode
from vbes.behaviors.push_training import PushTrainConfig, subset_configurations, train_push
from vbes.config import ConfigError
from vbes.sim import ENV_IDS

#: Small enough to train in seconds; learning starts after the first 50-step episodes end.
TINY = {
    "n_envs": 2,
    "gradient_steps": 1,
    "batch_size": 32,
    "buffer_size": 5_000,
    "net_arch": (32, 32),
    "learning_starts": 110,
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
        demonstrations=2,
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
    for path, message in ((bad, "not a ddpg policy"), (tmp_path / "none.zip", "no such policy checkpoint")):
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
    from vbes.behaviors.push_training import PushLibraryPlan, plan_runs, train_push_library

    base = PushTrainConfig(**TINY, checkpoint_every=10**9, eval_every=10**9, eval_episodes=1, out=str(tmp_path))
    plan = PushLibraryPlan(catalogue="push-tiny", specialists=2, generalist_steps=160, specialist_steps=130, base=base)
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
