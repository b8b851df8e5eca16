"""End-effector targets to env actions: the control interface behaviors are written against.

Behaviors (:mod:`vbes.behaviors`) say where the grip site should go, with which gripper
orientation and finger opening; :func:`pose_action` turns that into the action of the env's
control mode, so no behavior depends on the action layout.
"""

from __future__ import annotations

import math

import numpy as np

from vbes import geometry
from vbes.sim.env import AbstractState, ControlConfig, TabletopEnv


def pose_action(
    control: ControlConfig,
    state: AbstractState,
    pos: np.ndarray,
    yaw: float = 0.0,
    elevation: float = math.pi / 2,
    roll: float = 0.0,
    fingers: float = 1.0,
    max_step: float | None = None,
) -> np.ndarray:
    """Action, under ``control``, that moves the grip site toward ``pos`` (at most ``max_step``,
    default ``control.max_dpos``, per axis) with the gripper at (yaw, elevation, roll) and
    the fingers at ``fingers`` (1 open, 0 closed). The one place that maps end-effector
    targets to env actions, so behaviors stay independent of the action layout."""
    limit = control.max_dpos if max_step is None else min(max_step, control.max_dpos)
    delta = np.clip(np.asarray(pos) - state.grip_pos, -limit, limit) / control.max_dpos
    finger_cmd = 2.0 * fingers - 1.0
    if control.orientation == "fixed":
        return np.array([*delta, finger_cmd], dtype=np.float32)
    if control.orientation == "absolute":
        wrapped = (yaw + math.pi) % (2 * math.pi) - math.pi
        wrapped_roll = (roll + math.pi) % (2 * math.pi) - math.pi
        angles = [wrapped / math.pi, elevation / (math.pi / 4) - 1.0, wrapped_roll / math.pi]
        return np.array([*delta, *angles, finger_cmd], dtype=np.float32)
    raise ValueError("pose_action: delta orientation control is not supported by this helper")


def servo_action(env: TabletopEnv, state: AbstractState, pos: np.ndarray, *args: float, **kwargs: float) -> np.ndarray:
    """:func:`pose_action` with the env's control settings."""
    return pose_action(env.config.control, state, pos, *args, **kwargs)


def action_target(
    control: ControlConfig, state: AbstractState, action: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float]:
    """What an action commands from ``state`` under ``control``, the inverse of
    :func:`pose_action`: the end-effector target position, its 3 x 3 rotation, and the fingers
    (1 open, 0 closed). This is what a robot that is not the simulator needs from a behavior."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    pos = np.asarray(state.grip_pos, dtype=np.float64) + a[:3] * control.max_dpos
    fingers = 0.0 if control.block_fingers else float((a[-1] + 1.0) / 2.0)
    if control.orientation == "fixed":
        return pos, geometry.gripper_rotation(control.fixed_yaw, math.pi / 2, 0.0), fingers
    if control.orientation == "absolute":
        yaw, elevation, roll = a[3] * math.pi, (a[4] + 1.0) * math.pi / 4, a[5] * math.pi
        return pos, geometry.gripper_rotation(yaw, elevation, roll), fingers
    raise ValueError("action_target: delta orientation control is not supported by this helper")
