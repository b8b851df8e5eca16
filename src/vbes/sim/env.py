"""Goal-conditioned Fetch tabletop environments (push and grasp) with calibrated RGB-D views.

Both follow gymnasium-robotics' goal-env convention (dict observation with ``observation``,
``achieved_goal``, ``desired_goal`` and a vectorised ``compute_reward``), so
stable-baselines3's ``HerReplayBuffer`` works on them unchanged.

Control (25 Hz): each step moves the commanded grip-site target by up to ``max_dpos`` per
axis, sets the gripper orientation (held fixed, absolute, or by deltas; see
:class:`ControlConfig`) and the finger opening, then runs ``substeps`` physics steps. The
gripper follows the target through the mocap weld.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np

from vbes import geometry
from vbes.config import ConfigError, config_or_overrides, require
from vbes.objects.model import ObjectModel, default_objects
from vbes.sim import appearance
from vbes.sim.appearance import AppearanceConfig
from vbes.sim.cameras import Camera, CameraRig, CameraRigConfig
from vbes.sim.render import MultiViewRenderer, View
from vbes.sim.scene import FINGER_RANGE, GRIP_OFFSET, SceneConfig, SceneModel, build_scene
from vbes.sim.sensors import episode_rng, sense

#: Name and length of each part of the flat ``observation`` vector, in order.
OBS_LAYOUT: tuple[tuple[str, int], ...] = (
    ("grip_pos", 3),
    ("grip_rot6d", 6),  # first two columns of the gripper rotation matrix
    ("finger_pos", 2),
    ("object_centroid", 3),
    ("object_rel_pos", 3),  # centroid - grip_pos
    ("box_center", 3),  # world axis-aligned box of the object
    ("box_half_extents", 3),
    ("object_quat", 4),
    ("object_linvel", 3),
    ("object_angvel", 3),
    ("grip_linvel", 3),
    ("finger_vel", 2),
)
OBS_SLICES: dict[str, slice] = {}
_start = 0
for _name, _size in OBS_LAYOUT:
    OBS_SLICES[_name] = slice(_start, _start + _size)
    _start += _size
OBS_DIM = _start
_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_OBJ_SITE = int(mujoco.mjtObj.mjOBJ_SITE)  # a plain int is converted faster than the enum


def unpack_observation(obs: np.ndarray) -> dict[str, np.ndarray]:
    """Split flat observation vector(s) into named parts (works on batches too)."""
    return {name: obs[..., s] for name, s in OBS_SLICES.items()}


@dataclass
class ControlConfig:
    """How actions drive the gripper."""

    orientation: Literal["fixed", "absolute", "delta"] = "fixed"
    """fixed: 4-D action (dx, dy, dz, fingers), gripper held top-down at ``fixed_yaw``;
    absolute: 7-D (dx, dy, dz, yaw, elevation, roll, fingers), angles mapped from [-1, 1]
    to yaw/roll in [-pi, pi] and elevation in [0, pi/2]; delta: 7-D with angle deltas of up
    to ``max_drot`` per step."""
    max_dpos: float = 0.05
    """Largest position change per step and axis (metres), the authors' 5 cm."""
    max_drot: float = 0.25
    """Largest angle change per step in ``delta`` mode (radians)."""
    fixed_yaw: float = 0.0
    block_fingers: bool = False
    """Hold the fingers closed and ignore the action's finger entry (as gymnasium-robotics'
    FetchPush does): pushing needs no fingers, and a policy then need not learn to close them."""
    substeps: int = 20
    """Physics steps per control step (20 x 2 ms = 25 Hz)."""

    def validate(self, field: str = "control") -> None:
        require(self.max_dpos > 0, f"{field}.max_dpos", "a positive step", self.max_dpos)
        require(self.max_drot > 0, f"{field}.max_drot", "a positive step", self.max_drot)
        require(
            isinstance(self.substeps, int) and self.substeps >= 1,
            f"{field}.substeps",
            "an integer >= 1",
            self.substeps,
        )


@dataclass
class TaskConfig:
    """Where objects start, where goals go, and when an episode succeeds (the paper's tasks)."""

    kind: Literal["push", "grasp"] = "push"
    object_area: tuple[float, float] = (0.30, 0.30)
    """Size (x, y) of the area around the table centre where objects start (metres)."""
    goal_area: tuple[float, float] = (0.30, 0.30)
    """push: goal x-y area around the table centre; grasp: x-y area of the air goals."""
    goal_height: tuple[float, float] = (0.0, 0.0)
    """Goal height above the table top (grasp: 0.1-0.3 m in the air)."""
    goal_distance_from_gripper: tuple[float, float] | None = None
    """grasp: goal distance range from the gripper's start position (10-30 cm)."""
    min_lift: float = 0.0
    """grasp: the goal is at least this far above the object's resting centroid, so a goal
    cannot be met by an object that was never lifted."""
    min_goal_distance: float = 0.05
    """Resample the goal while it is closer than this to the object's start."""
    distance_threshold: float = 0.05
    """Success radius around the goal (metres)."""
    success_at: Literal["any_step", "final_step"] = "any_step"
    """push: success if the goal is reached within the episode; grasp: at the final step."""
    gripper_home: tuple[float, float, float] = (0.0, 0.0, 0.20)
    """Grip-site start position relative to the table-top centre."""
    drop_height: float = 0.005
    """Height above the table from which objects are released at reset."""
    settle_steps: int = 40
    """Largest number of control steps waited for the dropped object to come to rest."""
    max_episode_steps: int = 50


def push_task() -> TaskConfig:
    return TaskConfig(kind="push", max_episode_steps=50)


def grasp_task() -> TaskConfig:
    return TaskConfig(
        kind="grasp",
        object_area=(0.16, 0.30),
        goal_area=(0.40, 0.60),
        goal_height=(0.10, 0.30),
        goal_distance_from_gripper=(0.10, 0.30),
        min_lift=0.08,
        success_at="final_step",
        gripper_home=(0.0, 0.0, 0.30),
        max_episode_steps=100,
    )


@dataclass
class EnvConfig:
    """Everything that defines an environment instance."""

    task: TaskConfig = field(default_factory=push_task)
    scene: SceneConfig = field(default_factory=SceneConfig)
    cameras: CameraRigConfig = field(default_factory=CameraRigConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    appearance: AppearanceConfig = field(default_factory=AppearanceConfig)
    """Per-episode colour, pattern and light randomisation of the rendered views (off by default)."""
    include_views: bool = False
    """Put the drawn camera views (RGB, depth, K, world_T_cam) into every observation."""
    reward: Literal["sparse", "dense"] = "sparse"
    max_object_speed: float = 4.0
    """An object faster than this (m/s) counts as a physics blow-up."""
    model_cache_size: int = 8
    """Compiled models kept in memory (one per object configuration)."""


@dataclass(frozen=True)
class AbstractState:
    """The state behaviors act on (never pixels)."""

    grip_pos: np.ndarray
    grip_rot: np.ndarray  # 3 x 3
    finger_pos: np.ndarray  # the two fingers' openings, 0..0.05 m each
    object_centroid: np.ndarray
    object_quat: np.ndarray
    box_center: np.ndarray
    box_half_extents: np.ndarray
    goal: np.ndarray
    observation: np.ndarray | None = None
    """The env's flat observation vector (``OBS_LAYOUT``) at this state, for learned policies."""


class TabletopEnv(gym.Env):
    """Fetch + table + one object + camera rig, as a gymnasium goal env."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    #: Defaults of this env; ``config`` and keyword options override them field by field.
    default_config: Callable[[], EnvConfig] = staticmethod(EnvConfig)

    def __init__(
        self,
        config: EnvConfig | dict[str, Any] | None = None,
        objects: list[ObjectModel] | None = None,
        render_mode: str | None = None,
        **options: Any,
    ):
        cfg = config_or_overrides(EnvConfig, self.default_config(), config, options)
        cfg.scene.validate()
        cfg.control.validate()
        cfg.appearance.validate()
        require(
            cfg.task.max_episode_steps >= 1,
            "task.max_episode_steps",
            "an integer >= 1",
            cfg.task.max_episode_steps,
        )
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.config = cfg
        self.render_mode = render_mode
        self.rig = CameraRig(cfg.cameras, cfg.scene.table_top_center)
        self._sensor: tuple[Any, Any] = (None, None)  # the noise model and its episode generator
        self.objects = list(objects) if objects is not None else default_objects()
        if not self.objects:
            raise ConfigError("objects: expected at least one object, got an empty list")
        sizes = {(c.width, c.height) for c in self.rig.cameras}
        if cfg.include_views and len(sizes) > 1:
            raise ConfigError("cameras.views: include_views needs every camera to have the same width and height")

        table = cfg.scene.table_top_center
        self._table = table
        self._home = table + np.asarray(cfg.task.gripper_home)
        self._start_fingers = 0.0 if cfg.control.block_fingers else 1.0
        self._home_rot = geometry.gripper_rotation(cfg.control.fixed_yaw, math.pi / 2)
        self._workspace_lo = table + [-0.45, -0.55, 0.0]
        self._workspace_hi = table + [0.45, 0.55, 0.6]
        self._blowup_lo = (self._workspace_lo - 0.3).tolist()
        self._blowup_hi = (self._workspace_hi + 0.3).tolist()
        # step() reads these as Python floats (the config is fixed at construction, as the
        # action space and the blocked fingers already are).
        self._step_consts = _StepConsts(
            workspace_lo=self._workspace_lo.tolist(),
            workspace_hi=self._workspace_hi.tolist(),
            off_table_z=float(table[2] - 0.03),
            max_dpos=cfg.control.max_dpos,
            max_drot=cfg.control.max_drot,
            orientation=cfg.control.orientation,
            block_fingers=cfg.control.block_fingers,
            substeps=cfg.control.substeps,
            threshold=cfg.task.distance_threshold,
            any_step=cfg.task.success_at == "any_step",
            dense=cfg.reward == "dense",
            max_steps=cfg.task.max_episode_steps,
            max_speed=cfg.max_object_speed,
            views=cfg.include_views,
        )
        act_dim = 4 if cfg.control.orientation == "fixed" else 7
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(act_dim,), dtype=np.float32)
        self._action_shape = (act_dim,)
        goal_box = gym.spaces.Box(-np.inf, np.inf, shape=(3,), dtype=np.float32)
        spaces: dict[str, gym.Space] = {
            "observation": gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32),
            "achieved_goal": goal_box,
            "desired_goal": goal_box,
        }
        if cfg.include_views:
            n = cfg.cameras.views_per_episode
            w, h = next(iter(sizes))
            spaces["views"] = gym.spaces.Dict(
                {
                    "rgb": gym.spaces.Box(0, 255, shape=(n, h, w, 3), dtype=np.uint8),
                    "depth": gym.spaces.Box(0.0, np.inf, shape=(n, h, w), dtype=np.float32),
                    "intrinsics": gym.spaces.Box(-np.inf, np.inf, shape=(n, 3, 3), dtype=np.float32),
                    "world_T_cam": gym.spaces.Box(-np.inf, np.inf, shape=(n, 4, 4), dtype=np.float32),
                }
            )
        self.observation_space = gym.spaces.Dict(spaces)

        self._models: dict[str, tuple[SceneModel, np.ndarray]] = {}
        self.scene: SceneModel | None = None
        self.data: mujoco.MjData | None = None
        self._v: _DataViews | None = None
        self._renderer: MultiViewRenderer | None = None
        self._episode_views: list[tuple[int, Any]] = []

    # ----------------------------------------------------------------- model management
    def _load(self, obj: ObjectModel) -> None:
        key = obj.content_hash() + obj.name
        if key not in self._models:
            if len(self._models) >= self.config.model_cache_size:
                self._models.pop(next(iter(self._models)))
            scene = build_scene(
                self.config.scene, obj, self.rig, patterns=self.config.appearance.pattern_probability > 0
            )
            self._models[key] = (scene, self._settle_home(scene))
        scene, home = self._models[key]
        if self.scene is not scene:
            self.scene = scene
            self.data = mujoco.MjData(scene.model)
            self._v = _DataViews(scene, self.data)
            self._home_state = home
            if self._renderer is not None:
                self._renderer.set_model(scene.model)

    def _settle_home(self, scene: SceneModel) -> np.ndarray:
        """Physics state with the arm at rest at the home pose (computed once per model)."""
        m = scene.model
        d = mujoco.MjData(m)
        self._apply_target(scene, d, self._home, self._home_rot, self._start_fingers)
        # Park the object far from the arm while the arm settles.
        d.qpos[scene.object_qpos : scene.object_qpos + 3] = self._table + [0.0, 0.0, 0.3]
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=400)
        return _get_state(m, d)

    @staticmethod
    def _apply_target(
        scene: SceneModel,
        d: mujoco.MjData,
        pos: np.ndarray,
        rot: np.ndarray,
        fingers: float,
    ) -> None:
        """Set the mocap body so the grip site goes to ``pos`` with orientation ``rot``."""
        d.mocap_pos[scene.mocap] = pos - rot @ GRIP_OFFSET
        d.mocap_quat[scene.mocap] = geometry.matrix_to_quat(rot)
        d.ctrl[scene.finger_actuators] = fingers * FINGER_RANGE

    # ------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        noise = self.config.cameras.noise
        self._sensor = (noise, episode_rng(self.np_random) if noise is not None else None)
        options = dict(options or {})
        rng = self.np_random
        obj = options.pop("object", None)
        if obj is None:
            obj = self.objects[int(rng.integers(len(self.objects)))]
        elif isinstance(obj, int):
            obj = self.objects[obj]
        yaw = options.pop("object_yaw", None)
        xy = options.pop("object_xy", None)
        tilt = options.pop("object_tilt", None)
        if options:
            raise ConfigError(
                f"reset options.{next(iter(options))}: unknown option "
                "(known: object, object_xy, object_yaw, object_tilt)"
            )
        if tilt is not None:
            tilt = np.asarray(tilt, dtype=np.float64)
            if tilt.shape != (3, 3) or not geometry.is_rigid(geometry.make_transform(tilt, np.zeros(3))):
                raise ConfigError("reset options.object_tilt: expected a 3 x 3 rotation matrix")
        self._load(obj)
        scene, m = self.scene, self.scene.model  # type: ignore[union-attr]
        d = self.data
        assert scene is not None and d is not None
        _set_state(m, d, self._home_state)
        self._target_pos: list[float] = self._home.tolist()
        self._set_target_rot(self._home_rot.copy())
        self._fingers = self._start_fingers
        self._apply_target(scene, d, self._home, self._target_rot, self._fingers)

        task = self.config.task
        yaw = float(rng.uniform(0.0, 2 * math.pi)) if yaw is None else float(yaw)
        if xy is None:
            xy = self._table[:2] + rng.uniform(-0.5, 0.5, size=2) * task.object_area
        rot = geometry.rot_z(yaw) if tilt is None else geometry.rot_z(yaw) @ tilt
        lowest = float((scene.obj.hull_vertices @ rot.T)[:, 2].min())
        qadr = scene.object_qpos
        d.qpos[qadr : qadr + 3] = [xy[0], xy[1], self._table[2] - lowest + task.drop_height]
        d.qpos[qadr + 3 : qadr + 7] = geometry.matrix_to_quat(rot)
        d.qvel[scene.object_qvel : scene.object_qvel + 6] = 0.0
        mujoco.mj_forward(m, d)
        for _ in range(task.settle_steps):
            mujoco.mj_step(m, d, nstep=self.config.control.substeps)
            if np.linalg.norm(d.qvel[scene.object_qvel : scene.object_qvel + 6]) < 0.02:
                break
        self._start_centroid = d.xipos[scene.object_body].copy()
        self._goal = self._sample_goal(rng)
        m.site_pos[scene.goal_site] = self._goal

        self._episode_views = self.rig.draw(rng)
        for cam_id, cam in self._episode_views:
            mid = int(scene.rig_cameras[cam_id])
            m.cam_pos[mid] = cam.world_T_cam[:3, 3]
            m.cam_quat[mid] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
        look = appearance.apply(m, scene.look_targets, scene.look, self.config.appearance, rng)
        mujoco.mj_forward(m, d)
        self._steps = 0
        self._success_ever = False
        self._blowup: str | None = None
        self._warnings = int(self._v.warnings.sum())
        obs = self._observation()[0]
        info = {
            "is_success": 0.0,
            "blowup": False,
            "object": obj.name,
            "category": obj.category,
            "views": [i for i, _ in self._episode_views],
        }
        if look:
            info["appearance"] = look
        return obs, info

    def _sample_goal(self, rng: np.random.Generator) -> np.ndarray:
        task = self.config.task
        for _ in range(1000):
            xy = self._table[:2] + rng.uniform(-0.5, 0.5, size=2) * task.goal_area
            z = self._table[2] + rng.uniform(*task.goal_height) if task.kind == "grasp" else self._start_centroid[2]
            goal = np.array([xy[0], xy[1], z])
            if np.linalg.norm(goal - self._start_centroid) < task.min_goal_distance:
                continue
            if task.kind == "grasp":
                if goal[2] < self._start_centroid[2] + task.min_lift:
                    continue
                lo, hi = task.goal_distance_from_gripper or (0.0, np.inf)
                if not lo <= np.linalg.norm(goal - self._home) <= hi:
                    continue
            return goal
        raise RuntimeError("task: could not sample a goal that satisfies the goal constraints")

    def _set_target_rot(self, rot: np.ndarray, key: bytes | None = None) -> None:
        """Command gripper rotation ``rot``; ``key`` names the action angles it came from."""
        self._target_rot = rot
        self._target_quat = _matrix_to_quat(rot)
        self._grip_offset: list[float] = np.dot(rot, GRIP_OFFSET).tolist()  # rot @ GRIP_OFFSET
        self._rot_key = key

    def step(self, action: np.ndarray):
        # The hot path of every rollout: Python floats for the few scalars per step, NumPy
        # only where it does real work (the rotations, the object's box, the float32 arrays
        # returned). Every value is computed with the same IEEE operations as the NumPy
        # expressions it replaces, so trajectories are bit-for-bit those of plain NumPy code
        # (tests/test_sim.py checks them against independently computed values).
        v = self._v
        if v is None:
            raise RuntimeError("step() called before reset()")
        k = self._step_consts
        if type(action) is np.ndarray and action.dtype in _FAST_DTYPES and action.shape == self._action_shape:
            a = action.tolist()  # float32 -> float is exact, as the float64 cast was
        else:
            arr = np.asarray(action, dtype=np.float64)
            if arr.shape != self._action_shape:
                raise ValueError(f"action: expected shape {self._action_shape}, got {arr.shape}")
            a = arr.tolist()
        # np.clip(a, -1, 1), NaN kept
        a = [-1.0 if x < -1.0 else (1.0 if x > 1.0 else x) for x in a]
        # target + a[:3] * max_dpos, clipped to the workspace (unrolled: three scalars)
        lo, hi, tp, dpos = k.workspace_lo, k.workspace_hi, self._target_pos, k.max_dpos
        x, y, z = tp[0] + a[0] * dpos, tp[1] + a[1] * dpos, tp[2] + a[2] * dpos
        tp[0] = lo[0] if x < lo[0] else (hi[0] if x > hi[0] else x)
        tp[1] = lo[1] if y < lo[1] else (hi[1] if y > hi[1] else y)
        tp[2] = lo[2] if z < lo[2] else (hi[2] if z > hi[2] else z)
        if k.orientation == "absolute":
            key = struct.pack("3d", a[3], a[4], a[5])
            if key != self._rot_key:  # the rotation only changes with the angles commanded
                rot = _gripper_rotation(a[3] * math.pi, (a[4] + 1.0) * math.pi / 4, a[5] * math.pi)
                self._set_target_rot(rot, key)
        elif k.orientation == "delta":
            yaw, el, roll = geometry.gripper_angles(self._target_rot)
            dr = k.max_drot
            el += a[4] * dr
            el = 0.0 if el < 0.0 else (math.pi / 2 if el > math.pi / 2 else el)
            self._set_target_rot(_gripper_rotation(yaw + a[3] * dr, el, roll + a[5] * dr))
        if not k.block_fingers:
            self._fingers = (a[-1] + 1.0) / 2.0
        off, mp = self._grip_offset, v.mocap_pos
        mp[0] = tp[0] - off[0]
        mp[1] = tp[1] - off[1]
        mp[2] = tp[2] - off[2]
        v.mocap_quat[:] = self._target_quat
        fingers = self._fingers * FINGER_RANGE
        v.ctrl_fingers[0] = fingers
        v.ctrl_fingers[1] = fingers
        mujoco.mj_step(v.model, v.data, k.substeps)
        self._steps += 1

        obs, centroid, obj_vel = self._observation()
        if self._blowup is None:
            self._check_blowup(centroid, obj_vel)
        blowup = self._blowup is not None
        ax, ay, az = obs["achieved_goal"].tolist()
        gx, gy, gz = self._goal.tolist()
        gx, gy, gz = ax - gx, ay - gy, az - gz
        dist = math.sqrt(gx * gx + gy * gy + gz * gz)
        threshold = k.threshold
        at_goal = dist < threshold and not blowup
        self._success_ever |= at_goal
        success = self._success_ever if k.any_step else at_goal
        off_table = az < k.off_table_z
        info = {
            # A blow-up voids the whole episode: it never counts as a success.
            "is_success": float(success and not blowup),
            "at_goal": at_goal,
            "distance": dist,
            "off_table": off_table,
            "blowup": blowup,
        }
        if blowup:
            info["blowup_reason"] = self._blowup
        # Same value as compute_reward (tested), without its vectorised overhead.
        reward = -dist if k.dense else -float(dist >= threshold)
        terminated = blowup or off_table
        truncated = self._steps >= k.max_steps
        return obs, reward, terminated, truncated, info

    def _check_blowup(self, centroid: list[float], obj_vel: list[float]) -> None:
        """Flag NaN/unstable physics (MuJoCo counts it and resets the state), a flung object,
        or one outside the workspace, from the object's centroid and velocity just read."""
        warnings = sum(self._v.warnings.tolist())
        vx, vy, vz = obj_vel[0], obj_vel[1], obj_vel[2]
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        x, y, z = centroid
        lo, hi = self._blowup_lo, self._blowup_hi
        if warnings > self._warnings or not math.isfinite(speed):
            self._blowup = "unstable physics (NaN or huge acceleration; MuJoCo reset the state)"
        elif speed > self._step_consts.max_speed:
            self._blowup = f"object flung at {speed:.1f} m/s"
        elif not (lo[0] < x < hi[0] and lo[1] < y < hi[1] and lo[2] < z < hi[2]):
            self._blowup = "object left the workspace"

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """Vectorised reward (HER relabels with it): sparse -1/0 or negative distance."""
        dist = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        if self.config.reward == "dense":
            return (-dist).astype(np.float32)
        return -(dist >= self.config.task.distance_threshold).astype(np.float32)

    # ------------------------------------------------------------------- observations
    def abstract_state(self, observation: bool = False) -> AbstractState:
        """The current abstract state (copies, safe to keep); with ``observation``, also the
        flat observation vector (learned policies need it; it costs most of this call)."""
        if self.data is None:
            raise RuntimeError("abstract_state() called before reset()")
        v = self._v
        center, half = self._object_box()
        return AbstractState(
            grip_pos=v.grip_pos.copy(),
            grip_rot=v.grip_rot.copy(),
            finger_pos=v.finger_pos.copy(),
            object_centroid=v.centroid.copy(),
            object_quat=v.obj_quat.copy(),
            box_center=np.array(center),
            box_half_extents=np.array(half),
            goal=self._goal.copy(),
            observation=self._observation_vector(center, half)[0] if observation else None,
        )

    def _object_box(self) -> tuple[list[float], list[float]]:
        """Centre and half extents of the object's world axis-aligned box (exact: from its
        convex hull vertices)."""
        v = self._v
        # The hull's world points (3 x N; np.dot is the BLAS product ``@`` calls, the same
        # bits, into a buffer) and their negatives: one max-reduction gives the box's upper
        # corner and minus its lower one (negation is exact, so -max(-x) is min(x)).
        np.dot(v.obj_rot, v.hull_T, v.hull_pts)
        np.negative(v.hull_pts, v.hull_neg)
        hi, neg_lo = np.maximum.reduce(v.hull_both, 2, None, v.box_ext).tolist()
        lo = [-neg_lo[0], -neg_lo[1], -neg_lo[2]]
        px, py, pz = v.obj_pos.tolist()
        center = [px + (lo[0] + hi[0]) / 2, py + (lo[1] + hi[1]) / 2, pz + (lo[2] + hi[2]) / 2]
        return center, [(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2, (hi[2] - lo[2]) / 2]

    def _observation_vector(
        self, center: list[float], half: list[float]
    ) -> tuple[np.ndarray, list[float], list[float]]:
        """The flat observation (``OBS_LAYOUT``), with the object's centroid and velocity
        (linear, angular) read for it. Built as one list of floats and cast once: the
        float64 values (differences included) rounded to float32, as a float32
        ``np.concatenate`` of the parts would give."""
        v = self._v
        mujoco.mj_objectVelocity(v.model, v.data, _OBJ_SITE, v.grip_site, v.grip_vel, 0)
        gx, gy, gz = v.grip_pos.tolist()
        r = v.grip_xmat.tolist()  # row-major 3 x 3: columns 0 and 1 are r[0::3] and r[1::3]
        centroid = v.centroid.tolist()
        cx, cy, cz = centroid
        q = v.obj_quat.tolist()
        if not q[0] >= 0:
            q = [-q[0], -q[1], -q[2], -q[3]]
        obj_vel = v.obj_vel.tolist()
        gv = v.grip_vel.tolist()
        vec = np.array(
            [
                gx,
                gy,
                gz,
                r[0],
                r[3],
                r[6],
                r[1],
                r[4],
                r[7],
                *v.finger_pos.tolist(),
                cx,
                cy,
                cz,
                cx - gx,
                cy - gy,
                cz - gz,
                *center,
                *half,
                *q,
                *obj_vel,
                gv[3],
                gv[4],
                gv[5],
                *v.finger_vel.tolist(),
            ],
            dtype=np.float32,
        )
        return vec, centroid, obj_vel

    def _observation(self) -> tuple[dict[str, Any], list[float], list[float]]:
        """The observation dict, with the object's centroid and velocity read for it."""
        vec, centroid, obj_vel = self._observation_vector(*self._object_box())
        obs: dict[str, Any] = {
            "observation": vec,
            "achieved_goal": self._v.centroid.astype(np.float32),
            "desired_goal": self._goal.astype(np.float32),
        }
        if self._step_consts.views:
            views = self.render_views()
            obs["views"] = {
                "rgb": np.stack([view.rgb for view in views]),
                "depth": np.stack([view.depth for view in views]),
                "intrinsics": np.stack([view.K for view in views]).astype(np.float32),
                "world_T_cam": np.stack([view.world_T_cam for view in views]).astype(np.float32),
            }
        return obs, centroid, obj_vel

    @property
    def renderer(self) -> MultiViewRenderer:
        if self._renderer is None:
            assert self.scene is not None
            self._renderer = MultiViewRenderer(self.scene.model)
        return self._renderer

    def render_views(self, camera_ids: list[int] | None = None, segmentation: bool | None = None) -> list[View]:
        """Render this episode's drawn views, or the given rig camera ids (nominal poses)."""
        scene, d = self.scene, self.data
        if scene is None or d is None:
            raise RuntimeError("render_views() called before reset()")
        if camera_ids is None:
            cams = self._episode_views
        else:
            cams = [(i, self.rig.cameras[i]) for i in camera_ids]
            for i, cam in cams:
                mid = int(scene.rig_cameras[i])
                scene.model.cam_pos[mid] = cam.world_T_cam[:3, 3]
                scene.model.cam_quat[mid] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
            mujoco.mj_camlight(scene.model, d)
        seg = self.config.cameras.segmentation if segmentation is None else segmentation
        pairs = [(int(scene.rig_cameras[i]), cam) for i, cam in cams]
        segment = scene.object_visual_geom if seg else None
        return sense(self.renderer.render(d, pairs, segment_geom=segment, lamp=self.rig.cameras[0]), *self._sensor)

    def render_cameras(self, cameras: list[Camera]) -> list[View]:
        """Render arbitrary cameras (e.g. of another rig) at the current state, through this
        rig's MuJoCo camera slots; at most one per slot, no larger than the rig's images."""
        scene, d = self.scene, self.data
        if scene is None or d is None:
            raise RuntimeError("render_cameras() called before reset()")
        if len(cameras) > len(self.rig):
            raise ConfigError(f"cameras: at most {len(self.rig)} per render (the rig's slots), got {len(cameras)}")
        width, height = self.rig.max_size
        slots = np.asarray(scene.rig_cameras[: len(cameras)], dtype=int)
        m = scene.model
        saved = (m.cam_pos[slots].copy(), m.cam_quat[slots].copy(), m.cam_fovy[slots].copy())
        pairs = []
        for i, cam in enumerate(cameras):
            if cam.width > width or cam.height > height:
                size = f"{cam.width} x {cam.height}"
                raise ConfigError(f"cameras[{i}]: image {size} exceeds the rig's {width} x {height}")
            mid = int(scene.rig_cameras[i])
            scene.model.cam_pos[mid] = cam.world_T_cam[:3, 3]
            scene.model.cam_quat[mid] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
            scene.model.cam_fovy[mid] = cam.fovy_deg
            pairs.append((mid, cam))
        mujoco.mj_camlight(scene.model, d)
        views = sense(self.renderer.render(d, pairs, lamp=self.rig.cameras[0]), *self._sensor)
        m.cam_pos[slots], m.cam_quat[slots], m.cam_fovy[slots] = saved  # the slots as they were
        mujoco.mj_camlight(m, d)
        return views

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        assert self.scene is not None and self.data is not None
        w, h = self.config.scene.overview_size
        return self.renderer.render_overview(self.data, self.scene.overview_camera, w, h)

    @property
    def commanded_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The grip-site position and gripper rotation the controller currently commands."""
        return np.array(self._target_pos), self._target_rot.copy()

    @property
    def episode_cameras(self) -> list[Any]:
        """The cameras drawn for this episode (with any jitter applied)."""
        return [cam for _, cam in self._episode_views]

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class _DataViews:
    """Live NumPy views into MjData for everything read every step (no per-step lookups),
    and the scratch buffers a step writes into."""

    def __init__(self, scene: SceneModel, d: mujoco.MjData):
        ob, ov, fq, fv = scene.object_body, scene.object_qvel, scene.finger_qpos, scene.finger_qvel
        self.model = scene.model
        self.data = d
        self.grip_site = scene.grip_site
        self.grip_pos = d.site_xpos[scene.grip_site]
        self.grip_xmat = d.xmat[scene.gripper_body]
        self.grip_rot = self.grip_xmat.reshape(3, 3)
        self.centroid = d.xipos[ob]
        self.obj_pos = d.xpos[ob]
        self.obj_rot = d.xmat[ob].reshape(3, 3)
        self.obj_quat = d.xquat[ob]
        self.obj_vel = d.qvel[ov : ov + 6]  # linear, angular
        # The two finger joints are adjacent in qpos/qvel; a slice keeps them a live view.
        self.finger_pos = d.qpos[min(fq) : max(fq) + 1]
        self.finger_vel = d.qvel[min(fv) : max(fv) + 1]
        assert len(self.finger_pos) == 2 and len(self.finger_vel) == 2, "finger joints are not adjacent"
        self.warnings = d.warning.number
        self.mocap_pos = d.mocap_pos[scene.mocap]
        self.mocap_quat = d.mocap_quat[scene.mocap]
        fa = scene.finger_actuators
        self.ctrl_fingers = d.ctrl[min(fa) : max(fa) + 1]
        assert len(self.ctrl_fingers) == 2, "finger actuators are not adjacent"
        self.hull_T = scene.hull_T
        self.hull_both = np.empty((2, *scene.hull_T.shape))  # world hull points, negated
        self.hull_pts, self.hull_neg = self.hull_both
        self.box_ext = np.empty((2, 3))
        self.grip_vel = np.empty(6)


def _gripper_rotation(yaw: float, elevation: float, roll: float) -> np.ndarray:
    """:func:`geometry.gripper_rotation` bit for bit (tested), at half the cost: the three
    factors built as one array, multiplied with ``np.dot`` (the BLAS product ``@`` calls)."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(elevation), math.sin(elevation)
    cx, sx = math.cos(roll), math.sin(roll)
    r = np.array(
        [
            [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]],
            [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]],
            [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]],
        ]
    )
    return np.dot(np.dot(r[0], r[1]), r[2])


def _matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """:func:`geometry.matrix_to_quat` bit for bit (tested): the same operations on Python
    floats, and the same ``x.dot(x)`` norm ``np.linalg.norm`` takes."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = rot.tolist()
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s]
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = [(m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s]
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = [(m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = [(m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s]
    qa = np.array(q)
    qa /= math.sqrt(qa.dot(qa))
    return qa if qa[0] >= 0 else -qa


@dataclass(frozen=True, slots=True)
class _StepConsts:
    """The config values step() reads, as plain Python values."""

    workspace_lo: list[float]
    workspace_hi: list[float]
    off_table_z: float
    max_dpos: float
    max_drot: float
    orientation: str
    block_fingers: bool
    substeps: int
    threshold: float
    any_step: bool
    dense: bool
    max_steps: int
    max_speed: float
    views: bool


def _get_state(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    return state


def _set_state(m: mujoco.MjModel, d: mujoco.MjData, state: np.ndarray) -> None:
    mujoco.mj_resetData(m, d)
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)


def push_config() -> EnvConfig:
    return EnvConfig(task=push_task(), control=ControlConfig(block_fingers=True))


def grasp_config() -> EnvConfig:
    # one no-slip pass: without it held objects creep out of the fingers within a few seconds
    # (its effect on the library's oracle: BENCHMARKS.md)
    return EnvConfig(
        task=grasp_task(),
        control=ControlConfig(orientation="absolute"),
        scene=SceneConfig(noslip_iterations=1),
    )


class PushEnv(TabletopEnv):
    """Push the object to a goal on the table (success: within 5 cm within 50 steps)."""

    default_config = staticmethod(push_config)


class GraspEnv(TabletopEnv):
    """Grasp the object and hold it at a goal in the air (success: within 5 cm at the end)."""

    default_config = staticmethod(grasp_config)
