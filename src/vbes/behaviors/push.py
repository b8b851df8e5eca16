"""Push behaviors. The learned goal-conditioned policies join this module with the push
training; :class:`ScriptedPusher` is an engineered closed-loop member of the library."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vbes.behaviors.base import Behavior, BehaviorSpec, LibrarySpec, register
from vbes.config import require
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
        if along > -self.radius * 0.6 or lateral > p.lateral_tolerance:
            high = state.box_center[2] + state.box_half_extents[2] + 0.03
            far = float(np.linalg.norm(state.grip_pos[:2] - behind))
            target_z = z if far < 0.015 else max(high, z)
            return pose_action(self.control, state, np.array([*behind, target_z]), fingers=0.0, max_step=0.03)
        push_to = state.object_centroid[:2] + direction * min(dist, 0.05)
        return pose_action(self.control, state, np.array([*push_to, z]), fingers=0.0, max_step=p.push_step)


def scripted_push_library_spec() -> LibrarySpec:
    """Engineered pushers at three pushing heights and two clearances (extra library members)."""
    specs = [
        BehaviorSpec(f"pusher-h{round(h * 1000)}-m{round(m * 1000)}", "push-scripted", {"height": h, "margin": m})
        for h in (0.015, 0.025, 0.045)
        for m in (0.02, 0.04)
    ]
    return LibrarySpec("push-scripted", "push", specs, description="Closed-loop engineered pushers")
