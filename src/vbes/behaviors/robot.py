"""The robot a behavior runs on: a small protocol (read the abstract state, command an
end-effector target and the fingers, step), so a chosen behavior runs unchanged on the simulator,
on a recorder that writes the commanded poses for a real controller to play, or on a real arm
(docs/real-robot.md shows one).

Behaviors act on :class:`~vbes.sim.env.AbstractState` and return actions in the layout of a
:class:`~vbes.sim.env.ControlConfig`. :func:`~vbes.sim.scripted.action_target` reads an action
back as the target it means, so a robot only ever sees poses:

    robot = RecordingRobot(start, control)
    steps = run_behavior(robot, behavior, max_steps=120)
    robot.write("trajectory.json")
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from vbes import geometry
from vbes.behaviors.base import Behavior
from vbes.config import ConfigError
from vbes.files import atomic_write_bytes
from vbes.sim.env import AbstractState, ControlConfig
from vbes.sim.scripted import action_target, pose_action

#: Each finger's opening when the fingers are fully open (the Fetch's, metres).
FINGER_OPEN_M = 0.05
#: The envs' physics step (a control period is ``control.substeps`` of them).
PHYSICS_STEP_S = 0.002


@dataclass(frozen=True)
class Target:
    """One command: where the grip site should go, turned how, with the fingers how open."""

    position: np.ndarray  # 3, metres
    rotation: np.ndarray  # 3 x 3, the gripper frame of vbes.geometry.gripper_rotation
    fingers: float  # 1 open, 0 closed


@runtime_checkable
class Robot(Protocol):
    """What a behavior needs from a robot. ``control`` is the action layout the behaviors were
    made for (the env's); targets are at most ``control.max_dpos`` per axis from the grip."""

    control: ControlConfig

    def observe(self) -> AbstractState:
        """The abstract state now: gripper pose, finger openings, the object's box, the goal."""
        ...

    def command(self, target: Target) -> None:
        """Set the end-effector target and the fingers for the next control period."""
        ...

    def step(self) -> None:
        """Run one control period (1 / 25 s in vbes's envs) towards the target."""
        ...


def run_behavior(robot: Robot, behavior: Behavior, max_steps: int) -> int:
    """Reset ``behavior`` on the robot's state and run it until it is done or ``max_steps``
    control periods have passed; returns the periods run."""
    behavior.reset(robot.observe(), robot.control)
    for step in range(max_steps):
        state = robot.observe()
        pos, rot, fingers = action_target(robot.control, state, behavior.act(state))
        robot.command(Target(pos, rot, fingers))
        robot.step()
        if behavior.done:
            return step + 1
    return max_steps


class SimRobot:
    """The simulated env as a :class:`Robot`: targets become the env's actions again."""

    def __init__(self, env: Any, full_observation: bool = False):
        self.env, self.raw, self.full = env, env.unwrapped, full_observation
        self.control = self.raw.config.control
        self.action: np.ndarray | None = None
        self.info: dict[str, Any] = {}
        self.ended = False

    def observe(self) -> AbstractState:
        return self.raw.abstract_state(self.full)

    def command(self, target: Target) -> None:
        yaw, elevation, roll = geometry.gripper_angles(target.rotation)
        state = self.observe()
        self.action = pose_action(self.control, state, target.position, yaw, elevation, roll, target.fingers)

    def step(self) -> None:
        if self.action is None:
            raise RuntimeError("SimRobot.step() before command()")
        _, _, terminated, truncated, self.info = self.env.step(self.action)
        self.ended = bool(terminated or truncated)


class RecordingRobot:
    """A kinematic stand-in that records: each step the grip reaches the commanded pose and the
    fingers the commanded opening, the object stays where the cameras saw it, and every command
    is kept as a row, for a real controller to play. Poses are recorded in the frame the
    behavior runs in and, through ``world_T_frame``, in the world of the cameras' frames."""

    def __init__(self, start: AbstractState, control: ControlConfig, world_T_frame: np.ndarray | None = None):
        self.state, self.control = start, control
        self.world_T_frame = np.eye(4) if world_T_frame is None else np.asarray(world_T_frame, dtype=np.float64)
        self.pending: Target | None = None
        self.rows: list[dict[str, Any]] = [
            self._row(0, start.grip_pos, start.grip_rot, float(start.finger_pos.sum()) / 2)
        ]

    def observe(self) -> AbstractState:
        return self.state

    def command(self, target: Target) -> None:
        self.pending = target

    def step(self) -> None:
        if self.pending is None:
            raise RuntimeError("RecordingRobot.step() before command()")
        t = self.pending
        opening = np.full(2, FINGER_OPEN_M * float(np.clip(t.fingers, 0.0, 1.0)))
        self.state = replace(
            self.state,
            grip_pos=np.asarray(t.position, float),
            grip_rot=np.asarray(t.rotation, float),
            finger_pos=opening,
        )
        self.rows.append(self._row(len(self.rows), t.position, t.rotation, float(t.fingers) * FINGER_OPEN_M))

    def _row(self, step: int, pos: np.ndarray, rot: np.ndarray, finger_m: float) -> dict[str, Any]:
        pose = self.world_T_frame @ geometry.make_transform(rot, pos)
        return {
            "step": step,
            "time_s": step * self.control.substeps * PHYSICS_STEP_S,
            "position": [float(v) for v in pose[:3, 3]],
            "quaternion_wxyz": [float(v) for v in geometry.matrix_to_quat(pose[:3, :3])],
            "finger_opening_m": finger_m,
        }

    def write(self, path: Path | str, extra: dict[str, Any] | None = None) -> Path:
        """The recorded poses as JSON (with ``extra`` beside them) or CSV (by the suffix),
        written atomically."""
        path = Path(path)
        if path.suffix == ".csv":
            buf = io.StringIO()
            out = csv.writer(buf)
            out.writerow(["step", "time_s", "x", "y", "z", "qw", "qx", "qy", "qz", "finger_opening_m"])
            for r in self.rows:
                out.writerow(
                    [r["step"], f"{r['time_s']:.3f}", *r["position"], *r["quaternion_wxyz"], r["finger_opening_m"]]
                )
            data = buf.getvalue().encode()
        elif path.suffix == ".json":
            body = {**(extra or {}), "control_period_s": self.control.substeps * PHYSICS_STEP_S, "poses": self.rows}
            data = (json.dumps(body, indent=1) + "\n").encode()
        else:
            raise ConfigError(f"{path}: expected a .json or .csv trajectory file")
        atomic_write_bytes(path, data)
        return path


def start_state(
    box_center: np.ndarray,
    box_half_extents: np.ndarray,
    goal: np.ndarray,
    grip_pos: np.ndarray,
    grip_rot: np.ndarray | None = None,
) -> AbstractState:
    """An abstract state from what the cameras and the robot know: the object's box (its centroid
    taken as the box centre, upright), the goal, and the gripper (default: top-down, fingers open)."""
    rot = geometry.gripper_rotation(0.0, math.pi / 2, 0.0) if grip_rot is None else np.asarray(grip_rot, float)
    center = np.asarray(box_center, dtype=np.float64)
    return AbstractState(
        grip_pos=np.asarray(grip_pos, dtype=np.float64),
        grip_rot=rot,
        finger_pos=np.full(2, FINGER_OPEN_M),
        object_centroid=center.copy(),
        object_quat=np.array([1.0, 0.0, 0.0, 0.0]),
        box_center=center,
        box_half_extents=np.asarray(box_half_extents, dtype=np.float64),
        goal=np.asarray(goal, dtype=np.float64),
    )
