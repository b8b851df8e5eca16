"""Simulation: the Fetch tabletop scene, the Panda transport scene, camera rigs, rendering and
the gymnasium envs.

Importing this package registers ``vbes/Push-v0``, ``vbes/Grasp-v0`` and ``vbes/Transport-v0``
with gymnasium.
"""

import gymnasium as gym

from vbes.sim.cameras import Camera, CameraRig, CameraRigConfig, ViewSpec
from vbes.sim.env import (
    OBS_LAYOUT,
    AbstractState,
    ControlConfig,
    EnvConfig,
    GraspEnv,
    PushEnv,
    TabletopEnv,
    TaskConfig,
    grasp_config,
    push_config,
    unpack_observation,
)
from vbes.sim.render import View
from vbes.sim.scene import SceneConfig

ENV_IDS = {"push": "vbes/Push-v0", "grasp": "vbes/Grasp-v0", "transport": "vbes/Transport-v0"}
_ENTRIES = {
    "push": "vbes.sim.env:PushEnv",
    "grasp": "vbes.sim.env:GraspEnv",
    "transport": "vbes.sim.transport:TransportEnv",
}

for _id, _entry in ((ENV_IDS[task], _ENTRIES[task]) for task in ENV_IDS):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry)

__all__ = [
    "ENV_IDS",
    "OBS_LAYOUT",
    "AbstractState",
    "Camera",
    "CameraRig",
    "CameraRigConfig",
    "ControlConfig",
    "EnvConfig",
    "GraspEnv",
    "PushEnv",
    "SceneConfig",
    "TabletopEnv",
    "TaskConfig",
    "View",
    "ViewSpec",
    "grasp_config",
    "push_config",
    "unpack_observation",
]
