"""Minimal scripted controllers on the abstract state: pose servoing, one push, one grasp.

They drive the demo and the tests of the control interface; the behavior libraries build
the paper's parameterised controllers on the same :func:`servo_action`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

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


def grasp_script(env: TabletopEnv, hold_steps: int = 100) -> Iterator[np.ndarray]:
    """Top-down grasp of the object's box, then carry it to the goal and hold it there."""
    s = env.abstract_state()
    top = s.box_center + [0.0, 0.0, s.box_half_extents[2]]
    grip_z = max(s.box_center[2], env.config.scene.table_height + 0.02)
    phases = [
        (np.array([top[0], top[1], top[2] + 0.08]), 1.0, 25),
        (np.array([top[0], top[1], grip_z]), 1.0, 20),
        (None, 0.0, 15),
    ]
    for target, fingers, steps in phases:
        for _ in range(steps):
            s = env.abstract_state()
            yield servo_action(env, s, s.grip_pos if target is None else target, fingers=fingers)
    start_grip, start_obj = env.abstract_state().grip_pos, env.abstract_state().object_centroid
    carry = start_grip + (s.goal - start_obj)
    for _ in range(hold_steps):
        s = env.abstract_state()
        yield servo_action(env, s, carry, fingers=0.0)


def push_script(env: TabletopEnv, steps: int = 200) -> Iterator[np.ndarray]:
    """Closed-loop pusher: get behind the object (seen from the goal), then push through it;
    re-approach from behind whenever the object drifts off the line to the goal."""
    z = env.config.scene.table_height + 0.025
    s = env.abstract_state()
    radius = float(np.linalg.norm(s.box_half_extents[:2])) + 0.02
    for _ in range(steps):
        s = env.abstract_state()
        to_goal = s.goal[:2] - s.object_centroid[:2]
        dist = float(np.linalg.norm(to_goal))
        if dist < 0.01:
            yield servo_action(env, s, np.array([*s.grip_pos[:2], z + 0.05]), fingers=0.0)
            continue
        direction = to_goal / dist
        behind = s.object_centroid[:2] - direction * radius
        rel = s.grip_pos[:2] - s.object_centroid[:2]
        along = float(rel @ direction)
        lateral = float(np.linalg.norm(rel - along * direction))
        if along > -radius * 0.6 or lateral > 0.02:
            # Not behind the object: go there above the object's height, then descend.
            high = s.box_center[2] + s.box_half_extents[2] + 0.03
            far = float(np.linalg.norm(s.grip_pos[:2] - behind))
            target_z = z if far < 0.015 else max(high, z)
            yield servo_action(env, s, np.array([*behind, target_z]), fingers=0.0, max_step=0.03)
        else:
            # Push slowly (1.5 cm per step) so the object slides rather than flies.
            push_to = s.object_centroid[:2] + direction * min(dist, 0.05)
            yield servo_action(env, s, np.array([*push_to, z]), fingers=0.0, max_step=0.015)
