"""The transport library (paper 4.4): 13 grasp angles, each as pick-and-place and as pick-and-pour.

A grasp angle is a *top* grasp (straight down, fingers straddling the item's top at one of four
wrist yaws) or a *side* grasp from the right (-y), near (the robot's, -x) or left (+y) side at an
elevation of 0, 30 or 60 degrees below the horizontal (the far side is out: the Panda cannot fold
its hand back toward itself there), fingers horizontal, the grip point ``depth`` past the
item's vertical axis (closing at the axis lets a round item squeeze out toward the fingertips).

Phases: open and go to the pre-grasp ``pregrasp`` back along the approach; approach; close;
lift; carry, keeping the grip's offset from the item's box so the item's centre arrives over the
plate's; then *place*: lower until the item's bottom is ``place_clearance`` over the plate, open,
back away; or *pour*: from ``pour_height`` over the plate tilt by ``pour_deg`` (side grasps roll
about the approach, top grasps turn about the axis across the fingers, so the item turns with
the hand instead of pivoting between the pads), hold, turn back upright and hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vbes import geometry
from vbes.behaviors.base import Behavior, BehaviorSpec, LibrarySpec, register
from vbes.config import ConfigError, require
from vbes.sim.env import AbstractState, ControlConfig
from vbes.sim.transport import transport_action

SIDE_YAW = {"right": math.pi / 2, "left": -math.pi / 2, "near": 0.0}
TOP_YAWS_DEG = (0.0, 45.0, 90.0, 135.0)
SIDE_ELEVATIONS_DEG = (0.0, 30.0, 60.0)
#: A tilt that lags its command by more than this has met a joint limit (the Panda's wrist turns
#: 332 degrees): the pour turns the other way.
STALLED_DEG = 20.0


@dataclass
class TransportParams:
    approach: Literal["top", "right", "near", "left"] = "top"
    yaw_deg: float = 0.0
    """Top grasps: wrist yaw (0: fingers close along world y)."""
    elevation_deg: float = 90.0
    """Side grasps: approach angle below the horizontal, 0..60 (top grasps are 90)."""
    mode: Literal["place", "pour"] = "place"
    depth: float = 0.008
    """Side grasps: how far past the item's vertical axis the grip point goes (metres)."""
    top_depth: float = 0.03
    """Top grasps: how far below the item's top the grip point goes (at most half its height)."""
    grasp_height: float = 0.055
    """Side grasps: grip height above the item's bottom (at most 0.6 of its height)."""
    pregrasp: float = 0.12
    close_steps: int = 15
    lift: float = 0.15
    move_step: float = 0.006
    """Largest move per control step while holding the item (metres)."""
    place_clearance: float = 0.01
    pour_height: float = 0.16
    """Grip height above the plate's top while pouring."""
    pour_deg: float = 120.0
    pour_steps: int = 60
    hold_steps: int = 40

    def validate(self, field: str = "params") -> None:
        top = self.approach == "top"
        require(
            self.elevation_deg == 90.0 if top else 0.0 <= self.elevation_deg <= 75.0,
            f"{field}.elevation_deg",
            "90 for top, 0..75 for side grasps",
            self.elevation_deg,
        )
        require(-0.02 <= self.depth <= 0.03, f"{field}.depth", "a depth in -0.02..0.03 m", self.depth)
        require(self.pregrasp > 0, f"{field}.pregrasp", "a distance > 0", self.pregrasp)
        require(self.close_steps >= 1, f"{field}.close_steps", "an integer >= 1", self.close_steps)
        require(0 < self.pour_deg <= 170, f"{field}.pour_deg", "an angle in (0, 170]", self.pour_deg)
        require(self.pour_steps >= 1, f"{field}.pour_steps", "an integer >= 1", self.pour_steps)


@register("transport")
class TransportController(Behavior):
    """Open-loop pick-and-place or pick-and-pour (see the module docstring)."""

    Params = TransportParams
    task = "transport"
    params: TransportParams

    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        p = self.params
        self.control = control
        c, h = state.box_center, state.box_half_extents
        table = float(c[2] - h[2])
        if p.approach == "top":
            self.rotation = geometry.gripper_rotation(math.radians(p.yaw_deg), math.pi / 2, 0.0)
            self.grasp = np.array([c[0], c[1], c[2] + h[2] - min(p.top_depth, h[2])])
            self.grasp[2] = max(self.grasp[2], table + 0.015)
        else:
            elevation = math.radians(p.elevation_deg)
            self.rotation = geometry.gripper_rotation(SIDE_YAW[p.approach], elevation, 0.0)
            approach = self.rotation[:, 0]
            flat = approach[:2] / max(float(np.linalg.norm(approach[:2])), 1e-9)
            height = min(p.grasp_height, 1.2 * h[2])
            self.grasp = np.array([c[0] + flat[0] * p.depth, c[1] + flat[1] * p.depth, table + height])
            self.grasp[2] = max(self.grasp[2], table + 0.015 + 0.03 * math.cos(elevation))
        self.pre = self.grasp - self.rotation[:, 0] * p.pregrasp
        self.lifted = self.grasp + [0.0, 0.0, p.lift]
        self.plate = np.asarray(state.goal, dtype=np.float64)
        self.height = float(2 * h[2])
        self.phase, self.steps_in_phase = "pregrasp", 0
        self.offset = np.zeros(3)
        self.tilt, self.tilt_sign = 0.0, 1.0

    @property
    def done(self) -> bool:
        return getattr(self, "phase", "") == "done"

    def feedback(self, state: AbstractState) -> np.ndarray:
        """Refused: the phases (grasped? over the plate? tilted how far?) are not read off a
        state this behavior did not drive, so a DAgger teacher's labels would be its own
        trajectory's, not the learner's state's. Transport's imitation baseline is BC alone."""
        raise ConfigError(
            f"behavior {self.name!r}: transport behaviors give no feedback on states they did not drive "
            "(DAgger needs it); train the transport imitation baselines with dagger_iterations 0"
        )

    def _next(self, phase: str) -> None:
        self.phase, self.steps_in_phase = phase, 0

    def _tilted(self, angle: float) -> np.ndarray:
        turn = geometry.rot_z(angle) if self.params.approach == "top" else geometry.rot_x(angle)
        return self.rotation @ turn

    def _lag_deg(self, state: AbstractState) -> float:
        """How far the hand is from the commanded tilt (either twin: the fingers are symmetric)."""
        want = self._tilted(self.tilt)
        twin = want @ geometry.rot_x(math.pi)
        return math.degrees(min(geometry.angle_between_rotations(state.grip_rot, r) for r in (want, twin)))

    def act(self, state: AbstractState) -> np.ndarray:
        p = self.params
        self.steps_in_phase += 1
        n = self.steps_in_phase

        def near(target: np.ndarray, tol: float = 0.008) -> bool:
            return float(np.linalg.norm(state.grip_pos - target)) < tol

        if self.phase == "pregrasp" and (near(self.pre, 0.012) or n > 40):
            self._next("approach")
        elif self.phase == "approach" and (near(self.grasp, 0.005) or n > 35):
            self._next("close")
        elif self.phase == "close" and n > p.close_steps:
            self._next("lift")
        elif self.phase == "lift" and (near(self.lifted) or n > 40):
            self.offset = state.grip_pos - state.box_center
            self._next("carry")
        elif self.phase == "carry" and (near(self._carry_target()) or n > 90):
            self._next("lower" if p.mode == "place" else "tilt")
        elif self.phase == "lower" and (near(self._lowered()) or n > 40):
            self._next("release")
        elif self.phase == "release" and n > 12:
            self._next("retreat")
        elif self.phase == "tilt" and abs(self.tilt) >= math.radians(p.pour_deg):
            self._next("hold")
        elif self.phase == "hold" and n > p.hold_steps:
            self._next("untilt")
        elif self.phase in ("retreat", "untilt") and n > 30:
            self._next("done")
        return self._command(state)

    def _carry_target(self) -> np.ndarray:
        if self.params.mode == "pour":
            return self.plate + [0.0, 0.0, self.params.pour_height] + self.offset * [1.0, 1.0, 0.0]
        return np.array([*(self.plate[:2] + self.offset[:2]), self.lifted[2]])

    def _lowered(self) -> np.ndarray:
        bottom_to_grip = self.offset[2] + self.height / 2
        return np.array([*self._carry_target()[:2], self.plate[2] + self.params.place_clearance + bottom_to_grip])

    def _command(self, state: AbstractState) -> np.ndarray:
        p, rot = self.params, self.rotation
        fingers, step, target = 0.0, p.move_step, state.grip_pos
        if self.phase == "pregrasp":
            target, fingers, step = self.pre, 1.0, None
        elif self.phase == "approach":
            target, fingers = self.grasp, 1.0
        elif self.phase == "lift":
            target = self.lifted
        elif self.phase in ("carry", "tilt", "hold", "untilt"):
            target = self._carry_target()
        elif self.phase == "lower":
            target = self._lowered()
        elif self.phase == "release":
            fingers = 1.0
        elif self.phase in ("retreat", "done") and p.mode == "place":
            target, fingers = self._lowered() - rot[:, 0] * p.pregrasp + [0.0, 0.0, 0.05], 1.0
        rate = math.radians(p.pour_deg) / p.pour_steps
        if self.phase == "tilt":
            if self._lag_deg(state) > STALLED_DEG and self.tilt * self.tilt_sign > 0:
                self.tilt_sign = -self.tilt_sign
            self.tilt += self.tilt_sign * rate
        elif self.phase == "untilt":
            self.tilt -= math.copysign(min(abs(self.tilt), 2 * rate), self.tilt)
        if self.phase in ("tilt", "hold", "untilt"):
            rot = self._tilted(self.tilt)
        return transport_action(state, target, rot, fingers, self.control.max_dpos, step)


def transport_library_spec() -> LibrarySpec:
    """The 26 transport behaviors: 13 grasp angles (4 top yaws, 3 sides x 3 elevations), each as
    pick-and-place and pick-and-pour."""
    angles: list[tuple[str, dict]] = [
        (f"top-y{yaw:03.0f}", {"approach": "top", "yaw_deg": yaw}) for yaw in TOP_YAWS_DEG
    ]
    for side in ("right", "near", "left"):
        for el in SIDE_ELEVATIONS_DEG:
            angles.append((f"{side}-e{el:02.0f}", {"approach": side, "elevation_deg": el}))
    specs = [
        BehaviorSpec(f"{mode}-{name}", "transport", {**params, "mode": mode})
        for mode in ("place", "pour")
        for name, params in angles
    ]
    return LibrarySpec(
        name="transport-26",
        task="transport",
        behaviors=specs,
        description="Paper 4.4 transport behaviors: 13 grasp angles, each as pick-and-place and pick-and-pour",
    )
