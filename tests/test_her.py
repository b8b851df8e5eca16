"""stable-baselines3's HER runs on the envs unchanged and relabels with their reward."""

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DDPG, HerReplayBuffer

from vbes.sim import ENV_IDS


def test_her_replay_buffer_relabels_with_the_env_reward():
    torch.set_num_threads(1)
    env = gym.make(ENV_IDS["push"], task={"max_episode_steps": 10})
    model = DDPG(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        learning_starts=20,
        batch_size=16,
        policy_kwargs={"net_arch": [16, 16]},
        seed=0,
        verbose=0,
    )
    model.learn(total_timesteps=40)
    buffer = model.replay_buffer
    assert buffer.size() == 40
    batch = buffer.sample(64)
    raw = env.unwrapped
    expected = raw.compute_reward(
        batch.next_observations["achieved_goal"].cpu().numpy(), batch.observations["desired_goal"].cpu().numpy(), None
    )
    np.testing.assert_array_equal(batch.rewards.cpu().numpy().ravel(), expected.ravel())
    # 'future' relabelling put some successes (reward 0) among the otherwise failing pushes.
    assert (batch.rewards.cpu().numpy() == 0).any()
    env.close()
