"""Minimal scripted controllers on the abstract state: pose servoing, one push, one grasp.

They drive the demo and the tests of the control interface; the behavior libraries build
the paper's parameterised controllers on the same :func:`servo_action`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from vbes.sim.env import AbstractState, TabletopEnv


def servo_action(
    env: TabletopEnv,
    state: AbstractState,
    pos: np.ndarray,
    yaw: float = 0.0,
    elevation: float = math.pi / 2,
    roll: float = 0.0,
    fingers: float = 1.0,
) -> np.ndarray:
    """Action that moves the grip site toward ``pos`` (at most ``max_dpos`` per axis) with the
    gripper at (yaw, elevation, roll) and the fingers at ``fingers`` (1 open, 0 closed)."""
    ctl = env.config.control
    delta = np.clip((np.asarray(pos) - state.grip_pos) / ctl.max_dpos, -1.0, 1.0)
    finger_cmd = 2.0 * fingers - 1.0
    if ctl.orientation == "fixed":
        return np.array([*delta, finger_cmd], dtype=np.float32)
    if ctl.orientation == "absolute":
        wrapped = (yaw + math.pi) % (2 * math.pi) - math.pi
        wrapped_roll = (roll + math.pi) % (2 * math.pi) - math.pi
        angles = [wrapped / math.pi, elevation / (math.pi / 4) - 1.0, wrapped_roll / math.pi]
        return np.array([*delta, *angles, finger_cmd], dtype=np.float32)
    raise ValueError("servo_action: delta orientation control is not supported by this helper")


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
    """Go behind the object (seen from the goal), lower the gripper, push it to the goal."""
    s = env.abstract_state()
    direction = s.goal[:2] - s.object_centroid[:2]
    direction /= max(np.linalg.norm(direction), 1e-6)
    radius = float(np.linalg.norm(s.box_half_extents[:2])) + 0.03
    z = env.config.scene.table_height + 0.025
    behind = s.object_centroid[:2] - direction * radius
    for target, n in ((np.array([*behind, z + 0.12]), 20), (np.array([*behind, z]), 15)):
        for _ in range(n):
            s = env.abstract_state()
            yield servo_action(env, s, target, fingers=0.0)
    for _ in range(steps):
        s = env.abstract_state()
        to_goal = s.goal[:2] - s.object_centroid[:2]
        aim = s.object_centroid[:2] - direction * (radius - 0.02) + to_goal
        yield servo_action(env, s, np.array([*aim, z]), fingers=0.0)
