"""Behavior libraries: the behavior interface and registry, the grasp controllers, pushers,
library specs, and episode running."""

from vbes.behaviors.base import Behavior, BehaviorSpec, LibrarySpec, build_library, kinds, make_behavior, register
from vbes.behaviors.grasp import GraspController, GraspParams, grasp_library_spec
from vbes.behaviors.push import PusherParams, ScriptedPusher, scripted_push_library_spec
from vbes.behaviors.runner import EpisodeResult, run_episode

__all__ = [
    "Behavior",
    "BehaviorSpec",
    "EpisodeResult",
    "GraspController",
    "GraspParams",
    "LibrarySpec",
    "PusherParams",
    "ScriptedPusher",
    "build_library",
    "grasp_library_spec",
    "kinds",
    "make_behavior",
    "register",
    "run_episode",
    "scripted_push_library_spec",
]
