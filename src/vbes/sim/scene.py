"""The tabletop scene, composed in code with ``mujoco.MjSpec``.

The Fetch robot comes from gymnasium-robotics' installed asset files (read, never written);
everything else (table, object slot, goal marker, lights, cameras) is added here. One
compiled model holds one object; :class:`SceneModel` keeps the ids the env needs.
"""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from vbes import geometry
from vbes.config import require
from vbes.objects.model import ObjectModel
from vbes.sim import appearance
from vbes.sim.cameras import CameraRig

#: Geom/site group never drawn by the rig cameras (goal marker, collision pieces, mocap).
HIDDEN_GROUP = 3
#: Offset of the grip site (between the fingertips' centre) in the gripper_link frame.
GRIP_OFFSET = np.array([0.02, 0.0, 0.0])
#: Finger joint travel: each finger opens 0..5 cm.
FINGER_RANGE = 0.05


@dataclass
class SceneConfig:
    """Geometry and physics of the tabletop (defaults: the paper / gymnasium Fetch setting)."""

    table_center_xy: tuple[float, float] = (1.3, 0.75)
    table_height: float = 0.4
    """Height of the table top above the floor (metres); the paper's 0.4 m."""
    table_half_size: tuple[float, float] = (0.25, 0.35)
    robot_base_xy: tuple[float, float] = (0.6919, 0.7441)
    """Where the Fetch base stands (gymnasium-robotics' placement for its Fetch tasks)."""
    timestep: float = 0.002
    noslip_iterations: int = 0
    """MuJoCo's no-slip solver passes (removes the slow creep of held objects; costs time)."""
    impratio: float = 1.0
    """Frictional-to-normal constraint impedance ratio (> 1 makes friction stiffer)."""
    elliptic_cones: bool = False
    """Elliptic friction cones (MuJoCo recommends them with impratio > 1) instead of pyramidal."""
    finger_kp: float = 30000.0
    """Stiffness of the finger position actuators (gymnasium-robotics' value)."""
    overview_size: tuple[int, int] = (320, 240)
    """Width, height of the overview camera used for videos (``render()``)."""

    def validate(self, field: str = "scene") -> None:
        require(self.table_height > 0, f"{field}.table_height", "a positive height", self.table_height)
        require(min(self.table_half_size) > 0, f"{field}.table_half_size", "positive sizes", self.table_half_size)
        require(0 < self.timestep <= 0.01, f"{field}.timestep", "a timestep in (0, 0.01] s", self.timestep)

    @property
    def table_top_center(self) -> np.ndarray:
        return np.array([*self.table_center_xy, self.table_height])


def fetch_asset_dir() -> str:
    """Folder of gymnasium-robotics' MuJoCo assets, found without importing the package."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("gymnasium-robotics is not installed: it provides the Fetch robot model")
    return os.path.join(next(iter(spec.submodule_search_locations)), "envs", "assets")


def _robot_spec(assets: str) -> mujoco.MjSpec:
    """MjSpec holding only the Fetch robot (its two fragments: shared.xml and robot.xml)."""
    fetch = os.path.join(assets, "fetch")
    root = (
        f'<mujoco><compiler angle="radian" meshdir="{assets}/stls/fetch" texturedir="{assets}/textures"/>'
        f'<include file="{fetch}/shared.xml"/>'
        f'<worldbody><include file="{fetch}/robot.xml"/></worldbody></mujoco>'
    )
    return mujoco.MjSpec.from_string(root)


@dataclass
class SceneModel:
    """A compiled scene with the ids of everything the env reads or drives."""

    model: mujoco.MjModel
    config: SceneConfig
    obj: ObjectModel
    object_body: int
    object_qpos: int  # address of the free joint in qpos (7 values)
    object_qvel: int  # address in qvel (6 values)
    object_visual_geom: int
    object_geoms: np.ndarray  # collision geoms
    mocap: int
    gripper_body: int
    grip_site: int
    finger_qpos: np.ndarray
    finger_qvel: np.ndarray
    finger_actuators: np.ndarray
    goal_site: int
    rig_cameras: np.ndarray  # model camera id of each rig camera
    overview_camera: int
    look: appearance.Look
    """The look the scene was built with (appearance jitter starts from it every episode)."""
    look_targets: appearance.Targets

    def __post_init__(self) -> None:
        #: Convex hull vertices of the object, 3 x N, for its exact world box every step.
        self.hull_T = np.ascontiguousarray(self.obj.hull_vertices.T)


def build_scene(config: SceneConfig, obj: ObjectModel, rig: CameraRig, patterns: bool = False) -> SceneModel:
    """Compose and compile the scene for one object (already scaled) and one camera rig;
    ``patterns`` also compiles the appearance patterns (vbes.sim.appearance)."""
    spec = _robot_spec(fetch_asset_dir())
    if patterns:
        appearance.add_patterns(spec)
    _set_options(spec, config, rig)
    _add_robot(spec, config)
    _add_table(spec, config)
    _add_object_slot(spec, config, obj)
    _add_cameras(spec, config, rig)
    return _index(spec.compile(), config, obj, rig)


def _set_options(spec: mujoco.MjSpec, config: SceneConfig, rig: CameraRig) -> None:
    """Physics and rendering options: solver settings, offscreen size, lighting, clip planes."""
    spec.option.timestep = config.timestep
    spec.option.noslip_iterations = config.noslip_iterations
    spec.option.impratio = config.impratio
    if config.elliptic_cones:
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.visual.quality.offsamples = 0  # no MSAA: 128 px views render several times faster
    spec.visual.quality.shadowsize = 0
    width, height = rig.max_size
    spec.visual.global_.offwidth = max(width, config.overview_size[0])
    spec.visual.global_.offheight = max(height, config.overview_size[1])
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.stat.extent = 2.0  # fixes near/far clip planes (znear 2 cm) independently of the object
    spec.stat.center = [*config.table_center_xy, config.table_height]


def _add_robot(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    """Stand the base where gymnasium's Fetch tasks put it, drop the (immovable) base
    slides, weld the gripper to the mocap body with identity relative pose, add the fingers."""
    base = spec.body("robot0:base_link")
    base.pos = [config.robot_base_xy[0], config.robot_base_xy[1], 0.0]
    for name in ("robot0:slide0", "robot0:slide1", "robot0:slide2"):
        spec.delete(spec.joint(name))
    weld = spec.equalities[0]
    weld.data[3:6] = 0.0
    weld.data[6:10] = [1.0, 0.0, 0.0, 0.0]
    for geom in spec.body("robot0:mocap").geoms:
        geom.group = HIDDEN_GROUP
    for side in ("l", "r"):
        spec.add_actuator(
            name=f"robot0:{side}_gripper_finger_joint",
            target=f"robot0:{side}_gripper_finger_joint",
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            ctrllimited=True,
            ctrlrange=[0.0, FINGER_RANGE],
        ).set_to_position(kp=config.finger_kp)


def _add_table(spec: mujoco.MjSpec, config: SceneConfig) -> None:
    """The floor, the table, a shadow-free sun and the goal marker no rig camera sees."""
    world = spec.worldbody
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3.0, 3.0, 0.1], rgba=[0.25, 0.25, 0.27, 1])
    table = world.add_body(name="table", pos=[*config.table_center_xy, config.table_height / 2])
    table.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[*config.table_half_size, config.table_height / 2],
        rgba=[0.93, 0.93, 0.93, 1],
        mass=2000.0,
    )
    world.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[config.table_center_xy[0], config.table_center_xy[1], 3.0],
        dir=[0.3, 0.2, -1.0],
        diffuse=[0.6, 0.6, 0.6],
        specular=[0.2, 0.2, 0.2],
        castshadow=False,
    )
    world.add_site(
        name="goal",
        pos=config.table_top_center + [0, 0, 0.1],
        size=[0.02, 0.02, 0.02],
        rgba=[1.0, 0.1, 0.1, 0.8],
        group=HIDDEN_GROUP,
    )


def _add_object_slot(spec: mujoco.MjSpec, config: SceneConfig, obj: ObjectModel) -> None:
    """Object slot: free body, rendered visual mesh, hidden convex pieces that collide, and
    an explicit inertial so every object has the configured mass."""
    world = spec.worldbody
    spec.add_mesh(name="object_visual", uservert=obj.vertices.ravel(), userface=obj.faces.ravel())
    spec.mesh("object_visual").inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
    body = world.add_body(name="object", pos=config.table_top_center + [0, 0, 0.01])
    body.add_freejoint(name="object")
    com, inertia = obj.mass_properties()
    body.explicitinertial = True
    body.mass = obj.mass
    body.ipos = com
    body.fullinertia = [
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    ]
    body.add_geom(
        name="object_visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname="object_visual",
        contype=0,
        conaffinity=0,
        group=0,
        rgba=list(obj.rgba),
        mass=0.0,
    )
    for i, (verts, faces) in enumerate(obj.collision):
        spec.add_mesh(name=f"object_piece{i}", uservert=verts.ravel(), userface=faces.ravel())
        body.add_geom(
            name=f"object_piece{i}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"object_piece{i}",
            group=HIDDEN_GROUP,
            friction=list(obj.friction),
            condim=4,
            mass=0.0,
        )


def add_rig_cameras(world: mujoco.MjsBody, rig: CameraRig) -> None:
    """The rig's cameras, named as the rig names them (OpenCV poses converted to MuJoCo's)."""
    for cam in rig.cameras:
        world.add_camera(
            name=cam.name,
            pos=cam.world_T_cam[:3, 3],
            quat=geometry.opencv_to_mujoco_quat(cam.world_T_cam),
            fovy=cam.fovy_deg,
        )


def _add_cameras(spec: mujoco.MjSpec, config: SceneConfig, rig: CameraRig) -> None:
    """The rig's cameras and the overview camera."""
    world = spec.worldbody
    add_rig_cameras(world, rig)
    eye = geometry.orbit_eye(config.table_top_center, 215.0, 35.0, 1.1)
    overview = geometry.look_at(eye, config.table_top_center + [0, 0, 0.08])
    world.add_camera(name="overview", pos=eye, quat=geometry.opencv_to_mujoco_quat(overview), fovy=45.0)


def _index(model: mujoco.MjModel, config: SceneConfig, obj: ObjectModel, rig: CameraRig) -> SceneModel:
    """The compiled model with the ids the env needs (a missing name is a RuntimeError)."""

    def mid(kind: mujoco.mjtObj, name: str) -> int:
        idx = mujoco.mj_name2id(model, kind, name)
        if idx < 0:
            raise RuntimeError(f"scene: {name!r} missing from the compiled model")
        return idx

    obj_body = mid(mujoco.mjtObj.mjOBJ_BODY, "object")
    obj_joint = mid(mujoco.mjtObj.mjOBJ_JOINT, "object")
    fingers = [mid(mujoco.mjtObj.mjOBJ_JOINT, f"robot0:{s}_gripper_finger_joint") for s in ("l", "r")]
    visual, table, sun = (
        mid(mujoco.mjtObj.mjOBJ_GEOM, "object_visual"),
        mid(mujoco.mjtObj.mjOBJ_GEOM, "table"),
        mid(mujoco.mjtObj.mjOBJ_LIGHT, "sun"),
    )
    patterns = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, f"pattern_{n}") for n in appearance.PATTERNS]

    def vec(a: np.ndarray) -> tuple[float, ...]:
        return tuple(float(x) for x in a)

    look = appearance.Look(
        object_rgba=vec(model.geom_rgba[visual]),  # type: ignore[arg-type]
        sun_diffuse=vec(model.light_diffuse[sun]),  # type: ignore[arg-type]
        sun_dir=vec(model.light_dir[sun]),  # type: ignore[arg-type]
        headlight_diffuse=vec(model.vis.headlight.diffuse),  # type: ignore[arg-type]
        headlight_ambient=vec(model.vis.headlight.ambient),  # type: ignore[arg-type]
        table_rgba=vec(model.geom_rgba[table]),  # type: ignore[arg-type]
    )
    targets = appearance.Targets(visual, table, sun, tuple(p for p in patterns if p >= 0))
    return SceneModel(
        model=model,
        config=config,
        obj=obj,
        object_body=obj_body,
        object_qpos=int(model.jnt_qposadr[obj_joint]),
        object_qvel=int(model.jnt_dofadr[obj_joint]),
        object_visual_geom=visual,
        object_geoms=np.array([mid(mujoco.mjtObj.mjOBJ_GEOM, f"object_piece{i}") for i in range(len(obj.collision))]),
        mocap=int(model.body_mocapid[mid(mujoco.mjtObj.mjOBJ_BODY, "robot0:mocap")]),
        gripper_body=mid(mujoco.mjtObj.mjOBJ_BODY, "robot0:gripper_link"),
        grip_site=mid(mujoco.mjtObj.mjOBJ_SITE, "robot0:grip"),
        finger_qpos=model.jnt_qposadr[fingers].copy(),
        finger_qvel=model.jnt_dofadr[fingers].copy(),
        finger_actuators=np.array(
            [mid(mujoco.mjtObj.mjOBJ_ACTUATOR, f"robot0:{s}_gripper_finger_joint") for s in ("l", "r")]
        ),
        goal_site=mid(mujoco.mjtObj.mjOBJ_SITE, "goal"),
        rig_cameras=np.array([mid(mujoco.mjtObj.mjOBJ_CAMERA, c.name) for c in rig.cameras]),
        overview_camera=mid(mujoco.mjtObj.mjOBJ_CAMERA, "overview"),
        look=look,
        look_targets=targets,
    )
