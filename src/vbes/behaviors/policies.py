"""What the push recipe adds to stable-baselines3: goal-relative input features and a
behavior-cloning term on demonstrations.

* :class:`GoalFeatures` replaces SB3's flattening extractor. Raw observations are world
  positions around the table centre (~1.3, 0.75, 0.4 m) whose task-relevant differences are a
  few centimetres; the extractor re-centres every position on the table, scales it to the
  workspace (``position_scale``), and appends the goal relative to the object and to the
  gripper. A fixed affine map (from the env's geometry) rather than running statistics, so a
  saved policy carries everything it needs (the HER paper normalises inputs for the same
  reason).
* :class:`BCMixin` (for DDPG and TD3) adds to the actor loss a behavior-cloning term on
  demonstration transitions, kept only where the critic rates the demonstrated action above
  the policy's own (the Q-filter of Nair et al., 2018), with the RL term scaled by the
  critic's magnitude as in TD3+BC (Fujimoto & Gu, 2021). Demonstrations also sit in the
  replay buffer, so the critic learns their values and HER relabels them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.utils import polyak_update

from vbes.sim.env import OBS_SLICES

#: Parts of the observation vector that are world positions (re-centred on the table).
_POSITIONS = ("grip_pos", "object_centroid", "box_center")
#: Parts that are lengths or relative positions (scaled, not re-centred).
_LENGTHS = ("object_rel_pos", "box_half_extents")


class GoalFeatures(BaseFeaturesExtractor):
    """[observation (table-centred, scaled), goal, achieved goal, goal - object, goal - gripper]."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        table_center: tuple[float, float, float] = (1.3, 0.75, 0.4),
        position_scale: float = 0.15,
    ):
        n_obs = int(observation_space["observation"].shape[0])
        super().__init__(observation_space, features_dim=n_obs + 4 * 3)
        offset, scale = np.zeros(n_obs, np.float32), np.ones(n_obs, np.float32)
        for name in _POSITIONS:
            offset[OBS_SLICES[name]] = table_center
        for name in _POSITIONS + _LENGTHS:
            scale[OBS_SLICES[name]] = 1.0 / position_scale
        self.register_buffer("offset", th.as_tensor(offset))
        self.register_buffer("scale", th.as_tensor(scale))
        self.register_buffer("center", th.as_tensor(table_center, dtype=th.float32))
        self.inv_pos_scale = 1.0 / position_scale
        self.grip = OBS_SLICES["grip_pos"]

    def forward(self, obs: dict[str, th.Tensor]) -> th.Tensor:
        o, goal, achieved = obs["observation"], obs["desired_goal"], obs["achieved_goal"]
        s = self.inv_pos_scale
        return th.cat(
            [
                (o - self.offset) * self.scale,
                (goal - self.center) * s,
                (achieved - self.center) * s,
                (goal - achieved) * s,
                (goal - o[:, self.grip]) * s,
            ],
            dim=1,
        )


class BCMixin:
    """TD3's update with a Q-filtered behavior-cloning term on ``demonstrations``."""

    bc_alpha: float = 2.5
    q_filter: bool = True
    demo_observations: dict[str, th.Tensor] | None = None
    demo_actions: th.Tensor | None = None

    def _excluded_save_params(self) -> list[str]:  # demonstrations are saved beside the run
        return [*super()._excluded_save_params(), "demo_observations", "demo_actions"]  # type: ignore[misc]

    def set_demonstrations(
        self, observations: dict[str, np.ndarray], actions: np.ndarray, alpha: float, q_filter: bool = True
    ) -> None:
        device = self.device  # type: ignore[attr-defined]
        self.q_filter = q_filter
        self.demo_observations = {k: th.as_tensor(v, device=device) for k, v in observations.items()}
        self.demo_actions = th.as_tensor(actions, device=device)
        self.bc_alpha = alpha

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self: Any
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses, bc_losses, kept = [], [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            with th.no_grad():
                noise = batch.actions.clone().data.normal_(0, self.target_policy_noise)
                noise = noise.clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (self.actor_target(batch.next_observations) + noise).clamp(-1, 1)
                next_q = th.cat(self.critic_target(batch.next_observations, next_actions), dim=1)
                next_q, _ = th.min(next_q, dim=1, keepdim=True)
                # sparse -1/0 rewards: returns lie in [-1 / (1 - gamma), 0] (clipped as in HER)
                target_q = (batch.rewards + (1 - batch.dones) * self.gamma * next_q).clamp(-1 / (1 - self.gamma), 0)
            current_q = self.critic(batch.observations, batch.actions)
            critic_loss = sum(th.nn.functional.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(float(critic_loss.item()))
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            if self._n_updates % self.policy_delay != 0:
                continue
            q_pi = self.critic.q1_forward(batch.observations, self.actor(batch.observations))
            lam = 1.0 / q_pi.abs().mean().detach().clamp(min=1e-3)
            actor_loss = -lam * q_pi.mean()
            if self.demo_actions is not None and len(self.demo_actions):
                idx = th.randint(len(self.demo_actions), (batch_size,), device=self.device)
                d_obs = {k: v[idx] for k, v in self.demo_observations.items()}
                d_act = self.demo_actions[idx]
                pi_d = self.actor(d_obs)
                with th.no_grad():
                    if self.q_filter:
                        better = (self.critic.q1_forward(d_obs, d_act) > self.critic.q1_forward(d_obs, pi_d)).float()
                    else:
                        better = th.ones(batch_size, 1, device=self.device)
                bc = (((pi_d - d_act) ** 2).sum(1) * better.squeeze(1)).mean()
                actor_loss = actor_loss * self.bc_alpha + bc
                bc_losses.append(float(bc.item()))
                kept.append(float(better.mean().item()))
            actor_losses.append(float(actor_loss.item()))
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
            polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        if bc_losses:
            self.logger.record("train/bc_loss", np.mean(bc_losses))
            self.logger.record("train/q_filter_kept", np.mean(kept))


class DDPGBC(BCMixin, DDPG):
    """DDPG (+HER) with the Q-filtered behavior-cloning term."""


class TD3BC(BCMixin, TD3):
    """TD3 (+HER) with the Q-filtered behavior-cloning term."""


def algo_class(name: str, bc: bool = False):
    """The SB3 algorithm class for ``name`` (the BC variants for ddpg/td3 when ``bc``)."""
    import stable_baselines3 as sb3

    if name == "tqc":
        from sb3_contrib import TQC

        return TQC
    if bc:
        return {"ddpg": DDPGBC, "td3": TD3BC}[name]
    return {"ddpg": sb3.DDPG, "td3": sb3.TD3, "sac": sb3.SAC}[name]


def policy_class(name: str):
    """The SB3 policy class an algorithm's ``MultiInputPolicy`` resolves to (for loading)."""
    if name == "tqc":
        from sb3_contrib.tqc.policies import MultiInputPolicy
    elif name == "sac":
        from stable_baselines3.sac.policies import MultiInputPolicy
    else:  # ddpg is TD3 without its tricks: same policy class
        from stable_baselines3.td3.policies import MultiInputPolicy
    return MultiInputPolicy
