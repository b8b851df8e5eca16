"""The grasp library: the paper's open-loop controllers ``pi(a | g; p_grasp, q_grasp)``.

A controller is fixed by where it grasps relative to the object's (world, axis-aligned) box
and how it approaches: *top* grasps come straight down onto the top centre at one
of six wrist yaws over 180 deg; *side* grasps come from the right (-y), left (+y) or far
(+x) side at an elevation between 45 and 81 deg, pointing at the box centre in the x-y
plane, onto that side's top edge, fingers closing across the wall (roll 90 deg). Both go
``depth`` past the surface point along the approach axis (the authors' 1.0 / 2.3 cm).

Phases: open, to the pre-grasp 8 cm back along the approach axis (once the wrist has turned);
approach; close; carry by (goal - box centre); hold until the episode ends.
:meth:`GraspController.feedback` is the same controller with the phase read off the state
(where the gripper is, the fingers, the object's height) instead of remembered, so it can
label the states of another policy (the DAgger teacher of the imitation baselines).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vbes import geometry
from vbes.behaviors.base import Behavior, BehaviorSpec, LibrarySpec, register
from vbes.config import require
from vbes.sim.env import AbstractState, ControlConfig, unpack_observation
from vbes.sim.scripted import pose_action

#: feedback(): the object is held once it is ``LIFTED`` metres above where it rested with the
#: fingers closed past ``GRIPPING`` (both fingers together, metres; 0.1 is fully open).
LIFTED = 0.01
GRIPPING = 0.095
#: ... the grip has reached the grasp point within ``AT_GRASP`` metres, or stalled (slower
#: than ``STALLED`` m/s) on the second half of its approach; the fingers have stopped when both
#: move slower than ``SETTLED`` m/s; the grip is on the approach line within ``ON_LINE`` metres.
AT_GRASP = 0.012
STALLED = 0.05
SETTLED = 0.01
ON_LINE = 0.015

SIDE_YAW = {"right": math.pi / 2, "left": -math.pi / 2, "far": math.pi}
SIDE_DIR = {"right": (0.0, -1.0), "left": (0.0, 1.0), "far": (1.0, 0.0)}
#: The sides in counter-clockwise order seen from above (directions from the object's centre);
#: "near" (the robot's side) has no grasp.
SIDES_CCW = ("far", "left", "near", "right")


@dataclass
class GraspParams:
    approach: Literal["top", "right", "left", "far"] = "top"
    """Top-down onto the top centre, or from a side onto that side's top edge."""
    yaw_deg: float = 0.0
    """Top grasps: wrist yaw (0: fingers close along world y)."""
    elevation_deg: float = 90.0
    """Side grasps: approach angle below the horizontal (top grasps are 90)."""
    depth: float = 0.01
    """How far past the grasp point along the approach axis the grip site goes (metres)."""
    pregrasp: float = 0.08
    """Distance back along the approach axis of the pre-grasp pose."""
    close_steps: int = 12
    """Control steps with the fingers closing before the carry starts."""
    carry_step: float = 0.025
    """Largest carry motion per control step (metres), slow enough not to lose the object."""
    fingertip_reach: float = 0.0185
    """How far the fingertips reach past the grip point along the approach (Fetch: 1.85 cm);
    grasp points are raised so the fingertips stay ``table_clearance`` above the table."""
    table_clearance: float = 0.003

    def validate(self, field: str = "params") -> None:
        require(0.0 < self.elevation_deg <= 90.0, f"{field}.elevation_deg", "an angle in (0, 90]", self.elevation_deg)
        require(
            self.approach != "top" or self.elevation_deg == 90.0,
            f"{field}.elevation_deg",
            "90 for top",
            self.elevation_deg,
        )
        require(-0.05 <= self.depth <= 0.08, f"{field}.depth", "a depth in -0.05..0.08 m", self.depth)
        require(self.pregrasp > 0.0, f"{field}.pregrasp", "a distance > 0", self.pregrasp)
        require(self.close_steps >= 1, f"{field}.close_steps", "an integer >= 1", self.close_steps)
        require(self.carry_step > 0.0, f"{field}.carry_step", "a step > 0", self.carry_step)


@register("grasp")
class GraspController(Behavior):
    """Open-loop grasp-and-carry (see the module docstring)."""

    Params = GraspParams
    task = "grasp"
    params: GraspParams

    def mirrored(self) -> GraspParams:
        """Through the x-z plane: right and left sides swap, a top grasp's yaw turns to -yaw (the
        fingers are symmetric, so mod 180 deg); far side grasps stay."""
        p = self.params
        if p.approach == "top":
            return dataclasses.replace(p, yaw_deg=(180.0 - p.yaw_deg) % 180.0)
        return dataclasses.replace(p, approach={"right": "left", "left": "right"}.get(p.approach, p.approach))

    def turned(self, quarter_turns: int) -> GraspParams | None:
        """On the scene turned by ``quarter_turns`` x 90 degrees about the vertical: a top grasp's
        yaw turns with it (mod 180 deg), a side grasp moves to the next side counter-clockwise
        per turn; None where that side is the near one (no grasp from the robot's side)."""
        p = self.params
        if p.approach == "top":
            return dataclasses.replace(p, yaw_deg=(p.yaw_deg + 90.0 * quarter_turns) % 180.0)
        side = SIDES_CCW[(SIDES_CCW.index(p.approach) + quarter_turns) % 4]
        return None if side == "near" else dataclasses.replace(p, approach=side)

    def reset(self, state: AbstractState, control: ControlConfig) -> None:
        p = self.params
        self.control = control
        if p.approach == "top":
            yaw, elevation, roll = math.radians(p.yaw_deg), math.pi / 2, 0.0
            surface = state.box_center + [0.0, 0.0, state.box_half_extents[2]]
        else:
            yaw, elevation, roll = SIDE_YAW[p.approach], math.radians(p.elevation_deg), math.pi / 2
            dx, dy = SIDE_DIR[p.approach]
            h = state.box_half_extents
            surface = state.box_center + [dx * h[0], dy * h[1], h[2]]
        self.angles = (yaw, elevation, roll)
        self.rotation = geometry.gripper_rotation(yaw, elevation, roll)
        approach = self.rotation[:, 0]
        self.grasp = surface + approach * p.depth
        # keep the fingertips off the table (the object's box bottom is the table top)
        table_z = state.box_center[2] - state.box_half_extents[2]
        lowest = table_z + p.table_clearance - approach[2] * p.fingertip_reach
        self.grasp[2] = max(self.grasp[2], lowest)
        self.pre = self.grasp - approach * p.pregrasp
        self.carry = self.grasp + (state.goal - state.box_center)
        self.phase, self.steps_in_phase = "pregrasp", 0
        self.rest_center, self.rest_z = state.box_center.copy(), float(state.object_centroid[2])

    @property
    def done(self) -> bool:
        """True once the object has been carried to the goal and is being held there."""
        return getattr(self, "phase", "") == "hold"

    def _next(self, phase: str) -> None:
        self.phase, self.steps_in_phase = phase, 0

    def act(self, state: AbstractState) -> np.ndarray:
        self.steps_in_phase += 1
        if self.phase == "pregrasp":
            turned = geometry.angle_between_rotations(state.grip_rot, self.rotation) < math.radians(12)
            near = np.linalg.norm(state.grip_pos - self.pre) < 0.015
            if (turned and near) or self.steps_in_phase > 30:
                self._next("approach")
        elif self.phase == "approach":
            if np.linalg.norm(state.grip_pos - self.grasp) < 0.006 or self.steps_in_phase > 20:
                self._next("close")
        elif self.phase == "close" and self.steps_in_phase > self.params.close_steps:
            self._next("carry")
        elif self.phase == "carry" and np.linalg.norm(state.grip_pos - self.carry) < 0.01:
            self._next("hold")
        target, fingers, step = {
            "pregrasp": (self.pre, 1.0, None),
            "approach": (self.grasp, 1.0, 0.02),
            "close": (self.grasp, 0.0, 0.0),
            "carry": (self.carry, 0.0, self.params.carry_step),
            "hold": (self.carry, 0.0, self.params.carry_step),
        }[self.phase]
        if step == 0.0:
            target, step = state.grip_pos, None  # hold still while the fingers close
        return pose_action(self.control, state, target, *self.angles, fingers=fingers, max_step=step)

    def feedback(self, state: AbstractState) -> np.ndarray:
        """The phase from the state: carry once the object is lifted in closed fingers, or once
        the fingers have closed and stopped at the grasp point; close at the grasp point (or
        where the approach stalled); approach when on the approach line, turned, fingers open;
        otherwise (re)open and go to the pre-grasp, aiming anew if the object has moved."""
        opening = float(np.sum(state.finger_pos))
        finger_speed, grip_speed = 0.0, 0.0
        if state.observation is not None:
            obs = unpack_observation(state.observation)
            finger_speed = float(np.abs(obs["finger_vel"]).max())
            grip_speed = float(np.linalg.norm(obs["grip_linvel"]))
        held = state.object_centroid[2] > self.rest_z + LIFTED and opening < GRIPPING
        along, off_line = geometry.point_on_segment(state.grip_pos, self.pre, self.grasp)
        turned = geometry.angle_between_rotations(state.grip_rot, self.rotation) < math.radians(12)
        on_line = turned and off_line < ON_LINE and opening > GRIPPING - 0.005
        at_grasp = np.linalg.norm(state.grip_pos - self.grasp) < AT_GRASP or (
            on_line and along > 0.5 and grip_speed < STALLED
        )
        if held or (at_grasp and opening < GRIPPING + 0.003 and finger_speed < SETTLED):
            self.phase = "carry"
            target, fingers, step = self.carry, 0.0, self.params.carry_step
        elif at_grasp:
            self.phase = "close"
            target, fingers, step = state.grip_pos, 0.0, None
        elif on_line:
            self.phase = "approach"
            target, fingers, step = self.grasp, 1.0, 0.02
        else:
            if np.linalg.norm(state.box_center - self.rest_center) > 0.01:
                self.reset(state, self.control)  # the object moved while nothing held it: aim anew
            self.phase = "pregrasp"
            target, fingers, step = self.pre, 1.0, None
        return pose_action(self.control, state, target, *self.angles, fingers=fingers, max_step=step)


TOP_YAWS_DEG = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0)
SIDE_ELEVATIONS_DEG = (45.0, 63.0, 81.0)
DEPTHS = (0.010, 0.023)


def grasp_library_spec() -> LibrarySpec:
    """The 30 grasp controllers: 6 top yaws x 2 depths + 3 sides x 3 elevations x 2 depths."""
    specs = []
    for depth in DEPTHS:
        tag = f"d{round(depth * 1000)}"
        for yaw in TOP_YAWS_DEG:
            specs.append(
                BehaviorSpec(f"top-y{yaw:03.0f}-{tag}", "grasp", {"approach": "top", "yaw_deg": yaw, "depth": depth})
            )
        for side in ("right", "left", "far"):
            for el in SIDE_ELEVATIONS_DEG:
                specs.append(
                    BehaviorSpec(
                        f"{side}-e{el:02.0f}-{tag}",
                        "grasp",
                        {"approach": side, "elevation_deg": el, "depth": depth},
                    )
                )
    return LibrarySpec(
        name="grasp-30",
        task="grasp",
        behaviors=specs,
        description="Paper 3.2 grasp controllers: top grasps at 6 yaws, side grasps from 3 sides "
        "at 3 elevations, 2 depths",
    )
