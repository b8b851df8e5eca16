"""Simulated scenes written as frames from files (``vbes scenes export``): the RGB-D views of
one collection scene with their intrinsics, poses and workspace, in the camera-agnostic format
of :mod:`vbes.data.frames`, so that the selector can be run on them as on a real rig's
recordings (and the two paths checked against each other)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from vbes.config import ConfigError
from vbes.data.collect import Job, SceneWorker
from vbes.data.frames import DepthFormat, Frames, Workspace, write_frames
from vbes.data.plan import CollectConfig, resolve
from vbes.selector.items import scene_center

#: The library a task's scenes are planned with when none is named (the plan's drop places and
#: seeds do not depend on it; a cheap one avoids loading policies).
DEFAULT_LIBRARY = {"grasp": "grasp-30", "push": "push-scripted", "transport": "transport-26"}


@dataclasses.dataclass
class ExportedScene:
    frames: Frames
    worker: SceneWorker
    """Holds the env at the scene's start state (for a caller comparing with the simulator)."""


def simulated_frames(
    catalogue: str = "grasp-small",
    split: str = "test",
    scene: int = 0,
    task: str = "grasp",
    cameras: list[int] | None = None,
    env: dict[str, Any] | None = None,
) -> ExportedScene:
    """Scene ``scene`` of ``vbes collect``'s plan for ``catalogue``'s ``split`` (one scene per
    configuration, seed 0), reset to its settled start, rendered from rig ``cameras`` (default
    the views the env draws for it), as :class:`Frames` with the object's start box as truth."""
    if task not in DEFAULT_LIBRARY:
        raise ConfigError(f"--task: expected one of {sorted(DEFAULT_LIBRARY)}, got {task!r}")
    config = CollectConfig(catalogue, DEFAULT_LIBRARY[task], task, split, 1, env=dict(env or {}))  # type: ignore[arg-type]
    resolved = resolve(config)
    if not 0 <= scene < len(resolved.plan):
        raise ConfigError(f"--scene: expected 0..{len(resolved.plan) - 1} (the split's scenes), got {scene}")
    worker = SceneWorker(Job.of(resolved), worker_process=False)
    planned = dataclasses.asdict(resolved.plan[scene])
    worker.reset(planned)
    raw = worker.env.unwrapped
    if cameras is not None and any(not 0 <= c < len(raw.rig) for c in cameras):
        raise ConfigError(f"--cameras: expected rig camera ids 0..{len(raw.rig) - 1}, got {cameras}")
    views = raw.render_views(camera_ids=cameras)
    start = raw.abstract_state()
    center = scene_center({"env": resolved.env})
    if center is None:
        raise ConfigError(f"catalogue {catalogue!r}: the env config names no table centre")
    workspace = Workspace(np.asarray(center, dtype=np.float64), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    truth = {
        "task": task,
        "catalogue": catalogue,
        "split": split,
        "scene": scene,
        "object": planned["object"],
        "category": planned["category"],
        "box_center": np.asarray(start.box_center, dtype=float).tolist(),
        "box_half_extents": np.asarray(start.box_half_extents, dtype=float).tolist(),
    }
    frames = Frames(
        [v.name for v in views],
        np.stack([v.rgb for v in views]),
        np.stack([v.depth for v in views]).astype(np.float32),
        np.stack([v.K for v in views]),
        np.stack([v.world_T_cam for v in views]),
        workspace,
        truth,
    )
    return ExportedScene(frames, worker)


def export_scene(
    out: Path,
    depth_format: DepthFormat = "png16",
    overwrite: bool = False,
    **scene: Any,
) -> Frames:
    """Write :func:`simulated_frames` (``scene``: its arguments) to the frames folder ``out``."""
    exported = simulated_frames(**scene)
    try:
        write_frames(out, exported.frames, depth_format, overwrite)
    finally:
        exported.worker.env.close()
    return exported.frames
