"""Push behaviors: learned goal-conditioned policies (:class:`PolicyBehavior`, trained by
:mod:`vbes.workflows.push_training`) and an engineered closed-loop pusher
(:class:`ScriptedPusher`), an extra library member."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from vbes.behaviors.base import Behavior, BehaviorSpec, LibrarySpec, register
from vbes.config import ConfigError, require
from vbes.sim.env import AbstractState, ControlConfig
from vbes.sim.scripted import pose_action


@dataclass
class PusherParams:
    height: float = 0.025
    """Grip-site height above the table while pushing (metres)."""
    margin: float = 0.02
    """Clearance behind the object's box before a push starts."""
    push_step: float = 0.015
    """Largest motion per control step while pushing, slow enough for the object to slide."""
    lateral_tolerance: float = 0.02
    """Re-approach from behind when the object drifts this far off the line to the goal."""

    def validate(self, field: str = "params") -> None:
        for name in ("height", "margin", "push_step", "lateral_tolerance"):
            value = getattr(self, name)
            require(value > 0, f"{field}.{name}", "a positive distance", value)


@register("push-scripted")
class ScriptedPusher(Behavior):
    """Get behind the object as seen from the goal, then push through it; go round again
    whenever the object drifts off the line to the goal."""

    Params = PusherParams
    task = "push"
    params: PusherParams

    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        self.control = control
        self.table_z = float(state.box_center[2] - state.box_half_extents[2])
        self.radius = float(np.linalg.norm(state.box_half_extents[:2])) + self.params.margin

    def act(self, state: AbstractState) -> np.ndarray:
        p = self.params
        z = self.table_z + p.height
        to_goal = state.goal[:2] - state.object_centroid[:2]
        dist = float(np.linalg.norm(to_goal))
        if dist < 0.01:
            return pose_action(self.control, state, np.array([*state.grip_pos[:2], z + 0.05]), fingers=0.0)
        direction = to_goal / dist
        behind = state.object_centroid[:2] - direction * self.radius
        rel = state.grip_pos[:2] - state.object_centroid[:2]
        along = float(rel @ direction)
        lateral = float(np.linalg.norm(rel - along * direction))
        # re-approach only once the gripper has passed the centroid, drifted sideways or is not
        # down at push height (a long object is first touched well inside its box radius: do not
        # back off while closing in; a gripper that starts above a wide object must not push
        # down onto it)
        low = float(state.grip_pos[2]) < z + 0.015
        if along > -0.02 or lateral > p.lateral_tolerance or not low:
            high = state.box_center[2] + state.box_half_extents[2] + 0.03
            far = float(np.linalg.norm(state.grip_pos[:2] - behind))
            target_z = z if far < 0.015 else max(high, z)
            return pose_action(self.control, state, np.array([*behind, target_z]), fingers=0.0, max_step=0.03)
        push_to = state.object_centroid[:2] + direction * min(dist, 0.05)
        return pose_action(self.control, state, np.array([*push_to, z]), fingers=0.0, max_step=p.push_step)


@dataclass
class PolicyParams:
    checkpoint: str = ""
    """The ``policy.zip`` of a ``vbes library train-push`` run (``zoo:push/<name>/policy.zip``
    for one shipped in the model zoo)."""
    algo: Literal["ddpg", "td3", "sac", "tqc"] = "td3"
    """Its algorithm."""

    def validate(self, field: str = "params") -> None:
        require(bool(self.checkpoint), f"{field}.checkpoint", "a checkpoint path", self.checkpoint)


@register("sb3-policy")
class PolicyBehavior(Behavior):
    """A learned goal-conditioned policy acting on the env's state observation and goal."""

    Params = PolicyParams
    task = "push"
    needs_observation = True
    params: PolicyParams

    def model_files(self) -> list[Path]:
        from vbes.behaviors.zoo import resolve

        return [resolve(self.params.checkpoint)]

    def load_models(self) -> None:
        if not hasattr(self, "model"):
            self.model = load_policy(self.params.checkpoint, self.params.algo)

    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        self.load_models()
        n_obs = self.model.observation_space["observation"].shape
        n_act = self.model.action_space.shape
        want_act = (4,) if control.orientation == "fixed" else (7,)
        if state.observation is None or n_obs != state.observation.shape or n_act != want_act:
            got = None if state.observation is None else state.observation.shape
            raise ConfigError(
                f"{self.params.checkpoint}: policy spaces (observation {n_obs}, action {n_act}) do not match "
                f"the env (observation {got}, action {want_act})"
            )

    def act(self, state: AbstractState) -> np.ndarray:
        obs = {
            "observation": state.observation,
            "achieved_goal": state.object_centroid.astype(np.float32),
            "desired_goal": state.goal.astype(np.float32),
        }
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float32)


def load_policy(path: str, algo: str):
    """Load a saved SB3 policy (``policy.zip`` of a training run; no replay buffer, no env
    needed) with a one-line error for a missing or unreadable file."""
    from vbes.behaviors.policies import policy_class
    from vbes.behaviors.zoo import resolve

    if not resolve(path).is_file():
        raise ConfigError(f"{path}: no such policy checkpoint")
    try:
        return policy_class(algo).load(resolve(path), device="cpu")
    except Exception as err:  # torch/SB3 raise many types for foreign or corrupt files
        raise ConfigError(f"{path}: not a {algo} policy ({type(err).__name__}: {err})") from None


def scripted_push_library_spec() -> LibrarySpec:
    """Engineered pushers at three pushing heights and two clearances (extra library members)."""
    specs = [
        BehaviorSpec(f"pusher-h{round(h * 1000)}-m{round(m * 1000)}", "push-scripted", {"height": h, "margin": m})
        for h in (0.015, 0.025, 0.045)
        for m in (0.02, 0.04)
    ]
    return LibrarySpec("push-scripted", "push", specs, description="Closed-loop engineered pushers")
