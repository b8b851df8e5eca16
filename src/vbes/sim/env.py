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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np

from vbes import geometry
from vbes.config import ConfigError, deep_merge, from_dict, require, to_dict
from vbes.objects.model import ObjectModel, default_objects
from vbes.sim.cameras import Camera, CameraRig, CameraRigConfig
from vbes.sim.render import MultiViewRenderer, View
from vbes.sim.scene import FINGER_RANGE, GRIP_OFFSET, SceneConfig, SceneModel, build_scene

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
        if isinstance(config, EnvConfig):
            if options:
                raise ConfigError(f"{next(iter(options))}: pass options either in config or as keywords")
            cfg = config
        else:
            merged = deep_merge(to_dict(self.default_config()), config or {}, options)
            cfg = from_dict(EnvConfig, merged)
        cfg.scene.validate()
        cfg.control.validate()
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
        self._renderer: MultiViewRenderer | None = None
        self._episode_views: list[tuple[int, Any]] = []

    # ----------------------------------------------------------------- model management
    def _load(self, obj: ObjectModel) -> None:
        key = obj.content_hash() + obj.name
        if key not in self._models:
            if len(self._models) >= self.config.model_cache_size:
                self._models.pop(next(iter(self._models)))
            scene = build_scene(self.config.scene, obj, self.rig)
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
        self._target_pos = self._home.copy()
        self._target_rot = self._home_rot.copy()
        self._target_quat = geometry.matrix_to_quat(self._target_rot)
        self._grip_offset = self._target_rot @ GRIP_OFFSET
        self._fingers = self._start_fingers
        self._apply_target(scene, d, self._target_pos, self._target_rot, self._fingers)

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
        mujoco.mj_forward(m, d)
        self._steps = 0
        self._success_ever = False
        self._blowup: str | None = None
        self._warnings = int(self._v.warnings.sum())
        obs = self._observation()
        info = {
            "is_success": 0.0,
            "blowup": False,
            "object": obj.name,
            "category": obj.category,
            "views": [i for i, _ in self._episode_views],
        }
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

    def step(self, action: np.ndarray):
        scene, d = self.scene, self.data
        if scene is None or d is None:
            raise RuntimeError("step() called before reset()")
        m = scene.model
        ctl = self.config.control
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._action_shape:
            raise ValueError(f"action: expected shape {self._action_shape}, got {a.shape}")
        a = a.clip(-1.0, 1.0)
        target = self._target_pos + a[:3] * ctl.max_dpos
        self._target_pos = target.clip(self._workspace_lo, self._workspace_hi)
        if ctl.orientation == "absolute":
            self._target_rot = geometry.gripper_rotation(a[3] * math.pi, (a[4] + 1.0) * math.pi / 4, a[5] * math.pi)
            self._target_quat = None
        elif ctl.orientation == "delta":
            yaw, el, roll = geometry.gripper_angles(self._target_rot)
            d_ang = a[3:6] * ctl.max_drot
            self._target_rot = geometry.gripper_rotation(
                yaw + d_ang[0], float(np.clip(el + d_ang[1], 0.0, math.pi / 2)), roll + d_ang[2]
            )
            self._target_quat = None
        if not ctl.block_fingers:
            self._fingers = (a[-1] + 1.0) / 2.0
        v = self._v
        if self._target_quat is None:
            self._target_quat = geometry.matrix_to_quat(self._target_rot)
            self._grip_offset = self._target_rot @ GRIP_OFFSET
        v.mocap_pos[:] = self._target_pos - self._grip_offset
        v.mocap_quat[:] = self._target_quat
        v.ctrl_fingers[:] = self._fingers * FINGER_RANGE
        mujoco.mj_step(m, d, nstep=ctl.substeps)
        self._steps += 1
        self._check_blowup()

        obs = self._observation()
        gx, gy, gz = obs["achieved_goal"] - self._goal
        dist = math.sqrt(gx * gx + gy * gy + gz * gz)
        threshold = self.config.task.distance_threshold
        at_goal = dist < threshold and self._blowup is None
        self._success_ever |= at_goal
        success = self._success_ever if self.config.task.success_at == "any_step" else at_goal
        off_table = bool(obs["achieved_goal"][2] < self._table[2] - 0.03)
        info = {
            # A blow-up voids the whole episode: it never counts as a success.
            "is_success": float(success and self._blowup is None),
            "at_goal": at_goal,
            "distance": dist,
            "off_table": off_table,
            "blowup": self._blowup is not None,
        }
        if self._blowup is not None:
            info["blowup_reason"] = self._blowup
        # Same value as compute_reward (tested), without its vectorised overhead.
        reward = -dist if self.config.reward == "dense" else -float(dist >= threshold)
        terminated = self._blowup is not None or off_table
        truncated = self._steps >= self.config.task.max_episode_steps
        return obs, reward, terminated, truncated, info

    def _check_blowup(self) -> None:
        """Flag NaN/unstable physics (MuJoCo counts it and resets the state), a flung object,
        or one outside the workspace. Runs every step, so it reads only a few scalars."""
        if self._blowup is not None:
            return
        scene, d = self.scene, self.data
        assert scene is not None and d is not None
        v = self._v
        warnings = int(v.warnings.sum())
        vx, vy, vz = v.obj_linvel
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        x, y, z = v.centroid
        lo, hi = self._blowup_lo, self._blowup_hi
        if warnings > self._warnings or not math.isfinite(speed):
            self._blowup = "unstable physics (NaN or huge acceleration; MuJoCo reset the state)"
        elif speed > self.config.max_object_speed:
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
            box_center=center,
            box_half_extents=half,
            goal=self._goal.copy(),
            observation=self._observation_vector(center, half) if observation else None,
        )

    def _object_box(self) -> tuple[np.ndarray, np.ndarray]:
        """World axis-aligned box of the object (exact: from its convex hull vertices)."""
        v = self._v
        pts = v.obj_rot @ v.hull_T  # 3 x N: reducing along the last axis is fast in NumPy
        lo, hi = np.minimum.reduce(pts, axis=1), np.maximum.reduce(pts, axis=1)
        return v.obj_pos + (lo + hi) / 2, (hi - lo) / 2

    def _observation_vector(self, center: np.ndarray, half: np.ndarray) -> np.ndarray:
        scene, d, v = self.scene, self.data, self._v
        assert scene is not None and d is not None
        quat = v.obj_quat
        mujoco.mj_objectVelocity(scene.model, d, mujoco.mjtObj.mjOBJ_SITE, scene.grip_site, v.grip_vel, 0)
        vec = np.empty(OBS_DIM, dtype=np.float32)
        np.concatenate(
            [
                v.grip_pos,
                v.grip_rot[:, :2].T.ravel(),
                v.finger_pos,
                v.centroid,
                v.centroid - v.grip_pos,
                center,
                half,
                quat if quat[0] >= 0 else -quat,
                v.obj_linvel,
                v.obj_angvel,
                v.grip_vel[3:],
                v.finger_vel,
            ],
            out=vec,
            casting="same_kind",
        )
        return vec

    def _observation(self) -> dict[str, Any]:
        v = self._v
        obs: dict[str, Any] = {
            "observation": self._observation_vector(*self._object_box()),
            "achieved_goal": v.centroid.astype(np.float32),
            "desired_goal": self._goal.astype(np.float32),
        }
        if self.config.include_views:
            views = self.render_views()
            obs["views"] = {
                "rgb": np.stack([view.rgb for view in views]),
                "depth": np.stack([view.depth for view in views]),
                "intrinsics": np.stack([view.K for view in views]).astype(np.float32),
                "world_T_cam": np.stack([view.world_T_cam for view in views]).astype(np.float32),
            }
        return obs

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
        return self.renderer.render(d, pairs, segment_geom=segment, lamp=self.rig.cameras[0])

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
        views = self.renderer.render(d, pairs, lamp=self.rig.cameras[0])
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
        return self._target_pos.copy(), self._target_rot.copy()

    @property
    def episode_cameras(self) -> list[Any]:
        """The cameras drawn for this episode (with any jitter applied)."""
        return [cam for _, cam in self._episode_views]

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class _DataViews:
    """Live NumPy views into MjData for everything read every step (no per-step lookups)."""

    def __init__(self, scene: SceneModel, d: mujoco.MjData):
        ob, ov, fq, fv = scene.object_body, scene.object_qvel, scene.finger_qpos, scene.finger_qvel
        self.grip_pos = d.site_xpos[scene.grip_site]
        self.grip_rot = d.xmat[scene.gripper_body].reshape(3, 3)
        self.centroid = d.xipos[ob]
        self.obj_pos = d.xpos[ob]
        self.obj_rot = d.xmat[ob].reshape(3, 3)
        self.obj_quat = d.xquat[ob]
        self.obj_linvel = d.qvel[ov : ov + 3]
        self.obj_angvel = d.qvel[ov + 3 : ov + 6]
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
        self.grip_vel = np.empty(6)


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
