"""The transport task (paper 4.4): a Panda moves a rigid item, or a container of granular or
liquid particles, from a start region onto a plate; ``vbes/Transport-v0``.

The scene, built here with ``mujoco.MjSpec`` beside the env that uses it: a table, the Panda
(:mod:`vbes.sim.panda`) at its near edge, a start region 50 cm deep by 30 cm wide in front of it,
a rimmed plate 25 cm to the left of the region's centre (+y), one item, and four RGB-D cameras
with the whole workspace in view (three drawn per episode, as the paper's). The paper says only
"a 50 x 30 cm region" and "a plate 25 cm to the left of the starting region"; with the region 30
cm wide, its left edge and the plate's rim meet, so no item starts on the plate.

Particles are free spheres (MuJoCo 4 has no particle or fluid model): granular ones have
friction, liquid ones none. Collision bits keep it cheap and the containers tight: particles
(bit 2) touch each other, the container's wall pieces, the table and the plate, never the robot;
the container's convex hull (bit 1) is what the fingers, table and plate touch.

Success (checked at every step, reported as ``is_success``; episodes are scored at their last
step, as grasp's are): a rigid item rests on the plate (centroid over the plate, lowest point
within 2 cm of its top, not held: the fingers open); a filled container has at least
``success_fraction`` of its particles over the plate, within 5 cm above its top. Observations
follow the grasp env's layout (:data:`vbes.sim.env.OBS_LAYOUT`); the goal is the fraction on
the plate (``achieved_goal``) against the fraction needed (``desired_goal``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import trimesh

from vbes import geometry
from vbes.config import ConfigError, config_or_overrides, require
from vbes.objects.containers import ContainerShape, Contents, TransportItem, container_model, fill_positions
from vbes.objects.model import primitive_object
from vbes.sim.cameras import Camera, CameraRig, CameraRigConfig, ViewSpec
from vbes.sim.env import OBS_DIM, AbstractState, ControlConfig
from vbes.sim.panda import (
    ARM_JOINTS,
    FETCH_T_HAND,
    FINGER_JOINTS,
    FINGER_RANGE,
    HOME_QPOS,
    PREFIX,
    PandaConfig,
    PandaIK,
    attach_panda,
)
from vbes.sim.render import MultiViewRenderer, View
from vbes.sim.scene import add_rig_cameras
from vbes.sim.sensors import episode_rng, sense

HIDDEN_GROUP = 3
#: Collision bits: 1 robot / grip hull / rigid items, 2 particles and what holds them.
ROBOT_BITS, PARTICLE_BITS, SURFACE_BITS = 1, 2, 3
#: Farthest grip point from the Panda's shoulder axis it is asked to reach (its reach is ~0.85 m).
REACH = 0.80
#: Particles counted on the plate lie at most this high above its top.
ABOVE_PLATE = 0.05


#: (azimuth, elevation) of the four cameras around the workspace, 1 m from its centre.
RIG_VIEWS = ((20.0, 50.0), (100.0, 40.0), (260.0, 40.0), (340.0, 55.0))


def default_rig() -> CameraRigConfig:
    """Four cameras around the workspace, each seeing all of it; three drawn per episode."""
    views = tuple(ViewSpec(azimuth_deg=az, elevation_deg=el, distance=1.0, fovy_deg=55.0) for az, el in RIG_VIEWS)
    return CameraRigConfig(views=views, views_per_episode=3)


def unseen_rig() -> dict[str, Any]:
    """CameraRigConfig fields of four cameras no training scene saw: each turned 25 degrees about
    the workspace, 12 degrees lower or higher (alternately) and 0.2 m farther."""
    views = [
        {"azimuth_deg": az + 25.0, "elevation_deg": el + (-12.0 if i % 2 else 12.0), "distance": 1.2, "fovy_deg": 55.0}
        for i, (az, el) in enumerate(RIG_VIEWS)
    ]
    return {"views": views}


@dataclass
class TransportSceneConfig:
    """Geometry and physics of the transport scene (metres; the Panda's base is the origin in x-y)."""

    table_height: float = 0.4
    region_center_xy: tuple[float, float] = (0.50, -0.10)
    region_size: tuple[float, float] = (0.50, 0.30)
    """Depth (x) and width (y) of the start region."""
    plate_offset_y: float = 0.25
    """The plate's centre lies this far to the left (+y) of the region's centre."""
    plate_radius: float = 0.10
    plate_thickness: float = 0.016
    rim_height: float = 0.015
    """Height of the plate's rim above its top (keeps spilt particles from rolling off)."""
    timestep: float = 0.002
    solver_iterations: int = 20
    """Conjugate-gradient iterations (Newton's cost grows too fast with hundreds of spheres)."""
    particle_solref: float = 0.004
    """Contact time constant of particles (stiff: default ones sink into the plate)."""
    granular_friction: float = 0.8
    settle_steps: int = 150
    """Physics steps the item (and its fill) settles at reset before the first observation."""

    @property
    def base_pos(self) -> np.ndarray:
        """Where the Panda's link0 stands: the origin, on the table."""
        return np.array([0.0, 0.0, self.table_height])

    @property
    def region_center(self) -> np.ndarray:
        return np.array([*self.region_center_xy, self.table_height])

    @property
    def plate_center(self) -> np.ndarray:
        """Centre of the plate's top surface (the goal)."""
        x, y = self.region_center_xy
        return np.array([x, y + self.plate_offset_y, self.table_height + self.plate_thickness])

    @property
    def workspace_center(self) -> np.ndarray:
        """Midway between the region and the plate, on the table: where the cameras look."""
        return (self.region_center + self.plate_center * [1, 1, 0] + [0, 0, self.table_height]) / 2

    def validate(self, field: str = "scene") -> None:
        require(self.table_height > 0, f"{field}.table_height", "a positive height", self.table_height)
        require(min(self.region_size) > 0, f"{field}.region_size", "positive sizes", self.region_size)
        require(0.03 <= self.plate_radius <= 0.2, f"{field}.plate_radius", "a radius in 0.03..0.2 m", self.plate_radius)
        require(self.plate_thickness >= 0.015, f"{field}.plate_thickness", ">= 0.015 m", self.plate_thickness)
        require(0 < self.timestep <= 0.005, f"{field}.timestep", "a timestep in (0, 0.005] s", self.timestep)
        reach = float(np.hypot(*self.plate_center[:2]) + self.plate_radius)
        if reach > REACH:
            raise ConfigError(
                f"{field}.plate_offset_y: the plate's far edge is {reach:.2f} m from the Panda's base; "
                f"expected within its reach ({REACH} m)"
            )
        x, y = self.region_center_xy
        dx, dy = self.region_size[0] / 2, self.region_size[1] / 2
        far = max(float(np.hypot(x + dx, y + s * dy)) for s in (-1, 1))
        if far > REACH or x - dx < 0.15:
            raise ConfigError(
                f"{field}.region_center_xy: the start region spans {x - dx:.2f}..{far:.2f} m from the "
                f"Panda's base; expected 0.15..{REACH} m"
            )


def transport_control() -> ControlConfig:
    """Absolute gripper angles, 2 cm per step and axis, 25 Hz."""
    return ControlConfig(orientation="absolute", max_dpos=0.02, substeps=20)


@dataclass
class TransportConfig:
    """Everything that defines a transport env instance."""

    scene: TransportSceneConfig = field(default_factory=TransportSceneConfig)
    panda: PandaConfig = field(default_factory=PandaConfig)
    cameras: CameraRigConfig = field(default_factory=default_rig)
    control: ControlConfig = field(default_factory=transport_control)
    """Only ``max_dpos`` (grip-target move per step and axis) and ``substeps`` (physics steps per
    control step) apply: the orientation is always absolute (see :class:`TransportEnv`)."""
    max_episode_steps: int = 250
    success_fraction: float = 0.5
    """Share of the particles that must land on the plate (the paper's half)."""
    max_speed: float = 5.0
    """A particle or item faster than this (m/s) counts as a physics blow-up."""
    gripper_home: tuple[float, float, float] = (0.45, 0.0, 0.30)
    """Grip start position (x, y from the base; z above the table)."""
    model_cache_size: int = 4

    def validate(self) -> None:
        self.scene.validate()
        self.panda.validate()
        self.control.validate()
        require(self.control.orientation == "absolute", "control.orientation", "'absolute'", self.control.orientation)
        require(self.max_episode_steps >= 1, "max_episode_steps", "an integer >= 1", self.max_episode_steps)
        require(0 < self.success_fraction <= 1, "success_fraction", "a fraction in (0, 1]", self.success_fraction)


@dataclass
class TransportScene:
    """A compiled transport scene for one item, with the ids the env reads and drives."""

    model: mujoco.MjModel
    item: TransportItem
    item_body: int
    item_qpos: int
    particle_qpos: np.ndarray
    """qpos address of each particle's free joint (empty for a rigid item)."""
    particle_dof: np.ndarray
    fill: np.ndarray
    """Particle start positions in the container's frame (N x 3)."""
    arm_qpos: np.ndarray
    arm_actuators: np.ndarray
    finger_qpos: np.ndarray
    finger_dof: np.ndarray
    finger_bodies: frozenset[int]
    item_dof: int
    finger_actuator: int
    grip_site: int
    hand_body: int
    rig_cameras: np.ndarray
    overview_camera: int


def _mesh_geom(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, verts: np.ndarray, faces: np.ndarray, **kw: Any):
    spec.add_mesh(name=name, uservert=np.asarray(verts).ravel(), userface=np.asarray(faces).ravel())
    return body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, mass=0.0, **kw)


def build_transport_scene(config: TransportConfig, item: TransportItem, rig: CameraRig) -> TransportScene:
    """Compose and compile the scene for one item and one camera rig."""
    sc = config.scene
    spec = mujoco.MjSpec()
    spec.option.timestep = sc.timestep
    spec.option.solver = mujoco.mjtSolver.mjSOL_CG
    spec.option.iterations = sc.solver_iterations
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 0
    width, height = rig.max_size
    spec.visual.global_.offwidth, spec.visual.global_.offheight = max(width, 320), max(height, 240)
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.stat.extent, spec.stat.center = 2.0, list(sc.workspace_center)
    world = spec.worldbody
    surface = {"contype": SURFACE_BITS, "conaffinity": SURFACE_BITS}
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1], rgba=[0.25, 0.25, 0.27, 1], **surface
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0.40, 0.0, sc.table_height / 2],
        size=[0.55, 0.55, sc.table_height / 2],
        rgba=[0.93, 0.93, 0.93, 1],
        **surface,
    )
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.5, 0.0, 3.0],
        dir=[0.3, 0.2, -1.0],
        diffuse=[0.6, 0.6, 0.6],
        castshadow=False,
    )
    _add_plate(world, sc, surface)
    attach_panda(spec, config.panda, sc.base_pos)
    _add_item(spec, sc, item)
    add_rig_cameras(world, rig)
    eye = geometry.orbit_eye(sc.workspace_center, 20.0, 40.0, 0.85)
    overview = geometry.look_at(eye, sc.workspace_center)
    world.add_camera(name="overview", pos=eye, quat=geometry.opencv_to_mujoco_quat(overview), fovy=50.0)
    return _index(spec.compile(), item, rig)


def _add_plate(world: mujoco.MjsBody, sc: TransportSceneConfig, surface: dict[str, int]) -> None:
    """A disc on the table with a rim of overlapping boxes."""
    top = sc.plate_center
    world.add_geom(
        name="plate",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        pos=top - [0, 0, sc.plate_thickness / 2],
        size=[sc.plate_radius, sc.plate_thickness / 2, 0],
        rgba=[0.97, 0.97, 0.95, 1],
        **surface,
    )
    n, wall = 32, 0.005
    for i in range(n):
        a = 2 * math.pi * i / n
        r = sc.plate_radius + wall / 2
        world.add_geom(
            name=f"plate_rim{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=top + [r * math.cos(a), r * math.sin(a), sc.rim_height / 2],
            size=[wall / 2, r * math.tan(math.pi / n) * 1.2, sc.rim_height / 2],
            quat=geometry.matrix_to_quat(geometry.rot_z(a)),
            rgba=[0.97, 0.97, 0.95, 1],
            **surface,
        )


def _add_item(spec: mujoco.MjSpec, sc: TransportSceneConfig, item: TransportItem) -> None:
    """The item's free body (visual mesh, colliders, explicit inertia) and its particles."""
    obj = item.model
    body = spec.worldbody.add_body(name="item", pos=sc.region_center + [0, 0, 0.002])
    body.add_freejoint(name="item")
    com, inertia = obj.mass_properties()
    body.explicitinertial = True
    body.mass, body.ipos = obj.mass, com
    body.fullinertia = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    _mesh_geom(spec, body, "item_visual", obj.vertices, obj.faces, contype=0, conaffinity=0, rgba=list(obj.rgba))
    hidden = {"group": HIDDEN_GROUP, "friction": list(obj.friction), "condim": 4}
    if item.contents is None:
        for i, (verts, faces) in enumerate(obj.collision):
            _mesh_geom(
                spec, body, f"item_piece{i}", verts, faces, contype=SURFACE_BITS, conaffinity=SURFACE_BITS, **hidden
            )
        return
    hull = trimesh.Trimesh(obj.hull_vertices).convex_hull
    _mesh_geom(spec, body, "item_hull", hull.vertices, hull.faces, contype=ROBOT_BITS, conaffinity=ROBOT_BITS, **hidden)
    for i, (verts, faces) in enumerate(obj.collision):
        bits = {"contype": PARTICLE_BITS, "conaffinity": PARTICLE_BITS}
        _mesh_geom(spec, body, f"item_piece{i}", verts, faces, **bits, **hidden)
    contents = item.contents
    liquid = contents.kind == "liquid"
    rgba = [0.35, 0.55, 0.95, 1.0] if liquid else [0.85, 0.65, 0.25, 1.0]
    for i, point in enumerate(fill_positions(item.container, contents, f"items[{item.name}].contents")):
        particle = spec.worldbody.add_body(name=f"particle{i}", pos=body.pos + point)
        particle.add_freejoint(name=f"particle{i}")
        particle.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[contents.radius, 0, 0],
            mass=contents.mass,
            condim=1 if liquid else 3,
            friction=[0.0 if liquid else sc.granular_friction, 0.005, 0.0001],
            solref=[sc.particle_solref, 1.0],
            contype=PARTICLE_BITS,
            conaffinity=PARTICLE_BITS,
            rgba=rgba,
        )


def _index(model: mujoco.MjModel, item: TransportItem, rig: CameraRig) -> TransportScene:
    def mid(kind: mujoco.mjtObj, name: str) -> int:
        idx = mujoco.mj_name2id(model, kind, name)
        if idx < 0:
            raise RuntimeError(f"transport scene: {name!r} missing from the compiled model")
        return idx

    joint, body = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY
    count = 0 if item.contents is None else item.contents.count
    particles = [mid(joint, f"particle{i}") for i in range(count)]
    fill = np.zeros((0, 3)) if item.contents is None else fill_positions(item.container, item.contents)
    return TransportScene(
        model=model,
        item=item,
        item_body=mid(body, "item"),
        item_qpos=int(model.jnt_qposadr[mid(joint, "item")]),
        particle_qpos=np.asarray(model.jnt_qposadr[particles], dtype=int),
        particle_dof=np.asarray(model.jnt_dofadr[particles], dtype=int),
        fill=fill,
        arm_qpos=np.array([model.jnt_qposadr[mid(joint, PREFIX + j)] for j in ARM_JOINTS]),
        arm_actuators=np.array([mid(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{PREFIX}actuator{i}") for i in range(1, 8)]),
        finger_qpos=np.array([model.jnt_qposadr[mid(joint, PREFIX + j)] for j in FINGER_JOINTS]),
        finger_dof=np.array([model.jnt_dofadr[mid(joint, PREFIX + j)] for j in FINGER_JOINTS]),
        finger_bodies=frozenset(mid(body, PREFIX + f) for f in ("left_finger", "right_finger")),
        item_dof=int(model.jnt_dofadr[mid(joint, "item")]),
        finger_actuator=mid(mujoco.mjtObj.mjOBJ_ACTUATOR, f"{PREFIX}actuator8"),
        grip_site=mid(mujoco.mjtObj.mjOBJ_SITE, PREFIX + "grip"),
        hand_body=mid(body, PREFIX + "hand"),
        rig_cameras=np.array([mid(mujoco.mjtObj.mjOBJ_CAMERA, c.name) for c in rig.cameras]),
        overview_camera=mid(mujoco.mjtObj.mjOBJ_CAMERA, "overview"),
    )


class TransportEnv(gym.Env):
    """Panda + table + plate + one item + camera rig, as a gymnasium env (see the module docstring).

    Action (7, in [-1, 1]): grip-target move (x, y, z; times ``max_dpos``), absolute gripper
    yaw (x pi), elevation (x pi/2: below the horizontal, negative tilts the approach upward, as
    a pour from a top grasp does) and roll (x pi) in :func:`vbes.geometry.gripper_rotation`'s
    convention, and the fingers (1 open, -1 closed).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}
    default_config: Callable[[], TransportConfig] = staticmethod(TransportConfig)

    def __init__(
        self,
        config: TransportConfig | dict[str, Any] | None = None,
        items: list[TransportItem] | None = None,
        render_mode: str | None = None,
        **options: Any,
    ):
        cfg = config_or_overrides(TransportConfig, self.default_config(), config, options)
        cfg.validate()
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.config, self.render_mode = cfg, render_mode
        self.items = list(items) if items is not None else default_items()
        if not self.items:
            raise ConfigError("items: expected at least one item, got an empty list")
        for item in self.items:
            item.validate()
        self.rig = CameraRig(cfg.cameras, cfg.scene.workspace_center)
        self._sensor: tuple[Any, Any] = (None, None)  # the noise model and its episode generator
        self.ik = PandaIK(cfg.panda, cfg.scene.base_pos)
        self._goal = cfg.scene.plate_center
        self._home = np.array([cfg.gripper_home[0], cfg.gripper_home[1], cfg.scene.table_height + cfg.gripper_home[2]])
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        frac = gym.spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32),
                "achieved_goal": frac,
                "desired_goal": frac,
            }
        )
        self._models: dict[str, TransportScene] = {}
        self.scene: TransportScene | None = None
        self.data: mujoco.MjData | None = None
        self._renderer: MultiViewRenderer | None = None
        self._episode_views: list[tuple[int, Any]] = []

    # ------------------------------------------------------------------ models and reset
    def _load(self, item: TransportItem) -> None:
        key = item.key()
        if key not in self._models:
            if len(self._models) >= self.config.model_cache_size:
                self._models.pop(next(iter(self._models)))
            self._models[key] = build_transport_scene(self.config, item, self.rig)
        scene = self._models[key]
        if self.scene is not scene:
            self.scene, self.data = scene, mujoco.MjData(scene.model)
            if self._renderer is not None:
                self._renderer.set_model(scene.model)

    def sample_pose(self, item: TransportItem, rng: np.random.Generator) -> tuple[float, float, float]:
        """An item pose (x, y, yaw) in the start region whose footprint stays off the plate."""
        sc = self.config.scene
        x, y = sc.region_center[:2] + (rng.uniform(-0.5, 0.5, 2) * sc.region_size)
        return (*self.off_plate(item, (float(x), float(y))), float(rng.uniform(-math.pi, math.pi)))

    def off_plate(self, item: TransportItem, xy: tuple[float, float]) -> tuple[float, float]:
        """``xy``, moved right (-y) just as far as the item's footprint needs to clear the plate's
        rim by 1 cm (the region's left edge meets the rim, so a wide item there would overlap it)."""
        sc = self.config.scene
        radius = float(np.max(np.linalg.norm(item.model.hull_vertices[:, :2], axis=1)))
        clear = sc.plate_radius + radius + 0.01
        x, y = xy
        dx, dy = x - sc.plate_center[0], y - sc.plate_center[1]
        if math.hypot(dx, dy) < clear:
            y = sc.plate_center[1] - math.sqrt(max(clear**2 - dx**2, 0.0))
        return x, y

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        noise = self.config.cameras.noise
        self._sensor = (noise, episode_rng(self.np_random) if noise is not None else None)
        options = dict(options or {})
        rng = self.np_random
        item = options.pop("item", None)
        if item is None:
            item = self.items[int(rng.integers(len(self.items)))]
        elif isinstance(item, int):
            item = self.items[item]
        pose = options.pop("pose", None)
        yaw = options.pop("yaw", None)
        at = options.pop("xy", None)
        if options:
            raise ConfigError(f"reset options: unknown key {next(iter(options))!r} (expected item, pose, yaw, xy)")
        self._load(item)
        x, y, drawn = pose if pose is not None else self.sample_pose(item, rng)
        if at is not None:
            x, y = self.off_plate(item, (float(at[0]), float(at[1])))
        yaw = drawn if yaw is None else float(yaw)
        s, m, d = self.scene, self.scene.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[s.arm_qpos] = self.ik.solve(HOME_QPOS, self._home, self._home_rot())
        d.ctrl[s.arm_actuators] = d.qpos[s.arm_qpos]
        d.qpos[s.finger_qpos] = FINGER_RANGE
        d.ctrl[s.finger_actuator] = FINGER_RANGE
        rot = geometry.rot_z(yaw)
        base = np.array([x, y, self.config.scene.table_height + 0.001])
        d.qpos[s.item_qpos : s.item_qpos + 7] = [*base, *geometry.matrix_to_quat(rot)]
        for adr, point in zip(s.particle_qpos, s.fill, strict=True):
            d.qpos[adr : adr + 7] = [*(base + rot @ point), 1.0, 0.0, 0.0, 0.0]
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=self.config.scene.settle_steps)
        self._target_pos = d.site_xpos[s.grip_site].copy()
        self._target_rot = self._home_rot()
        self._fingers = 1.0
        self._steps, self._blowup = 0, None
        self._episode_views = self.rig.draw(rng)
        for i, cam in self._episode_views:
            m.cam_pos[s.rig_cameras[i]] = cam.world_T_cam[:3, 3]
            m.cam_quat[s.rig_cameras[i]] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
        mujoco.mj_camlight(m, d)
        obs = self._observation()
        return obs, {"item": item.name, "kind": item.kind, "pose": (x, y, yaw)}

    @staticmethod
    def _home_rot() -> np.ndarray:
        return geometry.gripper_rotation(0.0, math.pi / 2, 0.0)

    # ------------------------------------------------------------------------ stepping
    def step(self, action: np.ndarray):
        s, d = self.scene, self.data
        if s is None or d is None:
            raise RuntimeError("step() called before reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,):
            raise ValueError(f"action: expected shape (7,), got {a.shape}")
        a = np.clip(a, -1.0, 1.0)
        lo = np.array([0.0, -0.6, self.config.scene.table_height])
        hi = np.array([0.9, 0.6, self.config.scene.table_height + 0.6])
        self._target_pos = np.clip(self._target_pos + a[:3] * self.config.control.max_dpos, lo, hi)
        self._target_rot = geometry.gripper_rotation(a[3] * math.pi, a[4] * math.pi / 2, a[5] * math.pi)
        self._fingers = (a[6] + 1.0) / 2.0
        d.ctrl[s.arm_actuators] = self.ik.solve(d.qpos[s.arm_qpos], self._target_pos, self._target_rot)
        d.ctrl[s.finger_actuator] = self._fingers * FINGER_RANGE
        mujoco.mj_step(s.model, d, nstep=self.config.control.substeps)
        self._steps += 1
        if self._blowup is None:
            self._blowup = self._check_blowup()
        obs = self._observation()
        blowup = self._blowup is not None
        fraction = float(obs["achieved_goal"][0])
        success = fraction >= self.config.success_fraction and not blowup
        distance = float(np.linalg.norm(d.xipos[s.item_body] - self._goal))
        info = {"is_success": float(success), "on_plate": fraction, "distance": distance, "blowup": blowup}
        if blowup:
            info["blowup_reason"] = self._blowup
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        truncated = self._steps >= self.config.max_episode_steps
        return obs, reward, blowup, truncated, info

    def _check_blowup(self) -> str | None:
        """NaN or unstable physics (MuJoCo's warnings), a flung item or particle."""
        s, d = self.scene, self.data
        if int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number) > 0 or not np.all(np.isfinite(d.qpos)):
            return "unstable physics"
        dofs = [s.item_dof, *s.particle_dof]
        speeds = np.linalg.norm(d.qvel[np.asarray(dofs)[:, None] + np.arange(3)], axis=1)
        if float(speeds.max()) > self.config.max_speed:
            return f"a body moved at {float(speeds.max()):.1f} m/s"
        return None

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any) -> np.ndarray:
        """0 where the share on the plate reaches the share needed, else -1 (vectorised)."""
        achieved, desired = np.asarray(achieved_goal), np.asarray(desired_goal)
        return -(achieved[..., 0] < desired[..., 0]).astype(np.float32)

    def on_plate(self) -> float:
        """The share of the item on the plate now: particles over it (within 5 cm above its top) and
        out of their container (a filled cup set down on the plate has transported nothing), or
        1.0 for a rigid item resting on it with the fingers open, else 0.0."""
        s, d, sc = self.scene, self.data, self.config.scene
        plate = sc.plate_center
        if s.item.contents is not None:
            pos = d.qpos[s.particle_qpos[:, None] + np.arange(3)]
            local = (pos - d.xpos[s.item_body]) @ d.xmat[s.item_body].reshape(3, 3)
            held = inside_container(local, s.item.container)
            return float(np.mean(points_on_plate(pos, plate, sc.plate_radius) & ~held))
        centroid = d.xipos[s.item_body]
        lowest = float(self._item_points()[:, 2].min())
        over = bool(points_on_plate(centroid[None], plate, sc.plate_radius, above=1.0)[0])
        resting = lowest <= plate[2] + 0.02
        released = float(np.mean(d.qpos[s.finger_qpos])) > 0.8 * FINGER_RANGE or not self._touching_fingers()
        return float(over and resting and released)

    def _touching_fingers(self) -> bool:
        s, d = self.scene, self.data
        for c in d.contact[: d.ncon]:
            bodies = {int(s.model.geom_bodyid[c.geom1]), int(s.model.geom_bodyid[c.geom2])}
            if s.item_body in bodies and bodies & s.finger_bodies:
                return True
        return False

    def _item_points(self) -> np.ndarray:
        """The item's convex hull vertices in the world (N x 3)."""
        s, d = self.scene, self.data
        return d.xpos[s.item_body] + s.item.model.hull_vertices @ d.xmat[s.item_body].reshape(3, 3).T

    # ---------------------------------------------------------------- observations
    def abstract_state(self, observation: bool = False) -> AbstractState:
        """The state behaviors act on (copies): grip pose in vbes's gripper convention, the two
        finger openings (0..0.04 m), the item's centroid, orientation and world box, the plate."""
        s, d = self.scene, self.data
        if s is None or d is None:
            raise RuntimeError("abstract_state() called before reset()")
        points = self._item_points()
        lo, hi = points.min(axis=0), points.max(axis=0)
        hand = d.xmat[s.hand_body].reshape(3, 3)
        return AbstractState(
            grip_pos=d.site_xpos[s.grip_site].copy(),
            grip_rot=hand @ FETCH_T_HAND.T,
            finger_pos=d.qpos[s.finger_qpos].copy(),
            object_centroid=d.xipos[s.item_body].copy(),
            object_quat=d.xquat[s.item_body].copy(),
            box_center=(lo + hi) / 2,
            box_half_extents=(hi - lo) / 2,
            goal=self._goal.copy(),
            observation=self._vector() if observation else None,
        )

    def _vector(self) -> np.ndarray:
        """The flat observation, in :data:`vbes.sim.env.OBS_LAYOUT`'s order."""
        s, d = self.scene, self.data
        st = self.abstract_state()
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(s.model, d, mujoco.mjtObj.mjOBJ_BODY, s.item_body, vel, 0)
        grip_vel = np.zeros(6)
        mujoco.mj_objectVelocity(s.model, d, mujoco.mjtObj.mjOBJ_SITE, s.grip_site, grip_vel, 0)
        quat = st.object_quat if st.object_quat[0] >= 0 else -st.object_quat
        finger_vel = d.qvel[s.finger_dof]
        parts = [
            st.grip_pos,
            st.grip_rot[:, 0],
            st.grip_rot[:, 1],
            st.finger_pos,
            st.object_centroid,
            st.object_centroid - st.grip_pos,
            st.box_center,
            st.box_half_extents,
            quat,
            vel[3:],
            vel[:3],
            grip_vel[3:],
            finger_vel,
        ]
        return np.concatenate(parts).astype(np.float32)

    def _observation(self) -> dict[str, np.ndarray]:
        return {
            "observation": self._vector(),
            "achieved_goal": np.array([self.on_plate()], dtype=np.float32),
            "desired_goal": np.array([self.config.success_fraction], dtype=np.float32),
        }

    # -------------------------------------------------------------------- rendering
    @property
    def renderer(self) -> MultiViewRenderer:
        if self._renderer is None:
            assert self.scene is not None
            self._renderer = MultiViewRenderer(self.scene.model)
        return self._renderer

    def render_views(self, camera_ids: list[int] | None = None, segmentation: bool = False) -> list[View]:
        """This episode's drawn RGB-D views, or the given rig cameras' (calibrated: K and
        world_T_cam of each). Segmentation masks are not rendered for this task."""
        s, d = self.scene, self.data
        if s is None or d is None:
            raise RuntimeError("render_views() called before reset()")
        if segmentation:
            raise ConfigError("cameras.segmentation: the transport env renders no object masks")
        if camera_ids is None:
            cams = self._episode_views
        else:
            cams = [(i, self.rig.cameras[i]) for i in camera_ids]
            for i, cam in cams:
                s.model.cam_pos[s.rig_cameras[i]] = cam.world_T_cam[:3, 3]
                s.model.cam_quat[s.rig_cameras[i]] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
            mujoco.mj_camlight(s.model, d)
        pairs = [(int(s.rig_cameras[i]), cam) for i, cam in cams]
        return sense(self.renderer.render(d, pairs, lamp=self.rig.cameras[0]), *self._sensor)

    def render_cameras(self, cameras: list[Camera]) -> list[View]:
        """Render arbitrary cameras (another rig's) at the current state through this rig's camera
        slots, at most one per slot, no larger than the rig's images; the slots are restored."""
        s, d = self.scene, self.data
        if s is None or d is None:
            raise RuntimeError("render_cameras() called before reset()")
        if len(cameras) > len(self.rig):
            raise ConfigError(f"cameras: at most {len(self.rig)} per render (the rig's slots), got {len(cameras)}")
        width, height = self.rig.max_size
        m, slots = s.model, np.asarray(s.rig_cameras[: len(cameras)], dtype=int)
        saved = (m.cam_pos[slots].copy(), m.cam_quat[slots].copy(), m.cam_fovy[slots].copy())
        pairs = []
        for i, cam in enumerate(cameras):
            if cam.width > width or cam.height > height:
                raise ConfigError(
                    f"cameras[{i}]: image {cam.width} x {cam.height} exceeds the rig's {width} x {height}"
                )
            m.cam_pos[slots[i]] = cam.world_T_cam[:3, 3]
            m.cam_quat[slots[i]] = geometry.opencv_to_mujoco_quat(cam.world_T_cam)
            m.cam_fovy[slots[i]] = cam.fovy_deg
            pairs.append((int(slots[i]), cam))
        mujoco.mj_camlight(m, d)  # the cameras' world poses in the data follow the model's
        views = sense(self.renderer.render(d, pairs, lamp=self.rig.cameras[0]), *self._sensor)
        m.cam_pos[slots], m.cam_quat[slots], m.cam_fovy[slots] = saved
        mujoco.mj_camlight(m, d)
        return views

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        assert self.scene is not None and self.data is not None
        return self.renderer.render_overview(self.data, self.scene.overview_camera, 320, 240)

    @property
    def episode_cameras(self) -> list[Any]:
        return [cam for _, cam in self._episode_views]

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def transport_action(
    state: AbstractState,
    pos: np.ndarray,
    rot: np.ndarray,
    fingers: float,
    max_dpos: float,
    max_step: float | None = None,
) -> np.ndarray:
    """The TransportEnv action that moves the grip toward ``pos`` (at most ``max_step`` per axis)
    with gripper rotation ``rot`` and the fingers at ``fingers`` (1 open, 0 closed)."""
    limit = max_dpos if max_step is None else min(max_step, max_dpos)
    delta = np.clip(np.asarray(pos) - state.grip_pos, -limit, limit) / max_dpos
    yaw, elevation, roll = geometry.gripper_angles(rot)
    angles = [geometry.wrap_angle(yaw) / math.pi, elevation / (math.pi / 2), geometry.wrap_angle(roll) / math.pi]
    return np.array([*delta, *angles, 2.0 * fingers - 1.0], dtype=np.float32)


def inside_container(local: np.ndarray, shape: ContainerShape) -> np.ndarray:
    """Which points (N x 3, in the container's frame) lie in its cavity, between base and rim."""
    p = np.asarray(local, dtype=np.float64)
    radius = np.array([shape.inner_radius(z) for z in p[:, 2]])
    return (np.hypot(p[:, 0], p[:, 1]) <= radius) & (p[:, 2] >= 0.0) & (p[:, 2] <= shape.height)


def points_on_plate(points: np.ndarray, plate_top: np.ndarray, radius: float, above: float = ABOVE_PLATE) -> np.ndarray:
    """Which points (N x 3) lie over the plate's disc, from 5 mm under its top to ``above`` over it."""
    p = np.asarray(points, dtype=np.float64)
    inside = np.hypot(p[:, 0] - plate_top[0], p[:, 1] - plate_top[1]) <= radius
    height = p[:, 2] - plate_top[2]
    return inside & (height >= -0.005) & (height <= above)


def default_items() -> list[TransportItem]:
    """The embedded default items: a block (rigid), a cup of grains and a cup of liquid."""
    cup = ContainerShape()
    return [
        TransportItem("block", "rigid", primitive_object("box", (0.05, 0.05, 0.05), name="block")),
        TransportItem("cup-grains", "granular", container_model(cup, name="cup"), cup, Contents("granular", 100)),
        TransportItem("cup-water", "liquid", container_model(cup, name="cup"), cup, Contents("liquid", 100)),
    ]
