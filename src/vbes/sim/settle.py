"""The settle check: an object dropped onto the table must come to rest, stay on the table,
not sink into it and not blow up. Catalogues use it to validate every object (the
authors drop objects from 10 cm and let them settle).

It runs in the task scene itself (same table, contact and solver settings), with the arm
parked out of the way.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import asdict, dataclass, field

import mujoco
import numpy as np

from vbes import geometry
from vbes.objects.catalogue import pose_tilt
from vbes.objects.model import ObjectModel
from vbes.sim.cameras import CameraRig, CameraRigConfig, ViewSpec
from vbes.sim.scene import GRIP_OFFSET, SceneConfig, SceneModel, build_scene

_RIG = CameraRigConfig(views=(ViewSpec(width=16, height=16),), views_per_episode=1)


@dataclass(frozen=True)
class SettleResult:
    settled_step: int | None
    """First control step of the still run that ended the check (None: never came to rest)."""
    final_position: np.ndarray
    max_penetration: float
    reason: str | None
    """Why the object fails, or None."""


@dataclass(frozen=True)
class SettleCheck:
    """Drop the object from ``drop_height`` (lowest point above the table) and watch it."""

    drop_height: float = 0.10
    max_steps: int = 100
    """Control steps allowed to come to rest."""
    substeps: int = 20
    """Physics steps per control step (as in the envs)."""
    still_speed: float = 0.01
    """m/s: below this linear speed ..."""
    still_angular: float = 0.1
    """rad/s: ... and this angular speed the object counts as still ..."""
    still_steps: int = 5
    """... for this many consecutive control steps."""
    max_penetration: float = 0.004
    """Largest allowed depth of an object-table contact once at rest (m)."""
    max_speed: float = 5.0
    """m/s: faster than this counts as a blow-up."""
    scene: SceneConfig = field(default_factory=SceneConfig)

    @property
    def key(self) -> str:
        return hashlib.sha256(repr(sorted(asdict(self).items())).encode()).hexdigest()[:12]

    def __call__(self, obj: ObjectModel, pose: str = "upright") -> str | None:
        return self.run(obj, pose).reason

    def run(self, obj: ObjectModel, pose: str = "upright", yaw: float = 0.0) -> SettleResult:
        return self.simulate(obj, pose, yaw)[2]

    def simulate(
        self, obj: ObjectModel, pose: str = "upright", yaw: float = 0.0
    ) -> tuple[SceneModel, mujoco.MjData, SettleResult]:
        """Run the check; also return the scene and its final state (the gallery renders it)."""
        scene = build_scene(self.scene, obj, CameraRig(_RIG, self.scene.table_top_center))
        m = scene.model
        d = mujoco.MjData(m)
        table = self.scene.table_top_center
        # park the gripper high above the robot's side of the table, the object on the floor far away
        park = np.array([self.scene.robot_base_xy[0] + 0.25, self.scene.robot_base_xy[1], table[2] + 0.6])
        rot = geometry.gripper_rotation(0.0, math.pi / 2, 0.0)
        d.mocap_pos[scene.mocap] = park - rot @ GRIP_OFFSET
        d.mocap_quat[scene.mocap] = geometry.matrix_to_quat(rot)
        q, v = scene.object_qpos, scene.object_qvel
        d.qpos[q : q + 3] = [table[0] + 3.0, table[1], 0.5]
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=400)

        R = geometry.rot_z(yaw) @ pose_tilt(pose)
        lowest = float((obj.hull_vertices @ R.T)[:, 2].min())
        d.qpos[q : q + 3] = [table[0], table[1], table[2] - lowest + self.drop_height]
        d.qpos[q + 3 : q + 7] = geometry.matrix_to_quat(R)
        d.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(m, d)
        warnings0 = int(d.warning.number.sum())
        geoms = set(int(g) for g in scene.object_geoms)
        still, settled, depth = 0, None, 0.0
        for step in range(1, self.max_steps + 1):
            mujoco.mj_step(m, d, nstep=self.substeps)
            lin = float(np.linalg.norm(d.qvel[v : v + 3]))
            ang = float(np.linalg.norm(d.qvel[v + 3 : v + 6]))
            if not np.all(np.isfinite(d.qpos)) or lin > self.max_speed or int(d.warning.number.sum()) > warnings0:
                result = SettleResult(None, d.xipos[scene.object_body].copy(), depth, f"blow-up at step {step}")
                return scene, d, result
            still = still + 1 if lin < self.still_speed and ang < self.still_angular else 0
            if still >= self.still_steps:
                settled = step - self.still_steps + 1
                break
        pos = d.xipos[scene.object_body].copy()
        for c in d.contact[: d.ncon]:
            if int(c.geom1) in geoms or int(c.geom2) in geoms:
                depth = max(depth, -float(c.dist))
        half = np.asarray(self.scene.table_half_size)
        reason = None
        if np.any(np.abs(pos[:2] - table[:2]) > half) or pos[2] < table[2]:
            reason = f"left the table (centroid at {np.round(pos, 3).tolist()})"
        elif settled is None:
            reason = f"still moving after {self.max_steps} control steps ({lin:.3f} m/s, {ang:.2f} rad/s)"
        elif depth > self.max_penetration:
            reason = f"sinks {depth * 1000:.1f} mm into the table (limit {self.max_penetration * 1000:.1f} mm)"
        return scene, d, SettleResult(settled, pos, depth, reason)
