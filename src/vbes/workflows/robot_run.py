"""From recorded RGB-D frames to a planned behavior, end to end (``vbes run``): the selector
finds the object and chooses a behavior, the behavior runs on a :class:`~vbes.behaviors.robot.Robot`
(the recorder by default) in the table frame the selector and the behaviors were made in, and
the commanded poses come back in the world of the frames."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from vbes import geometry
from vbes.behaviors.base import build_library
from vbes.behaviors.library import library_spec
from vbes.behaviors.robot import RecordingRobot, run_behavior, start_state
from vbes.config import ConfigError
from vbes.data.frames import read_frames
from vbes.selector.inference import IMAGE_SIZE, BoxSource, Prediction, Selector
from vbes.sim.env import grasp_config, push_config

#: The control layout each task's behaviors were made for (the env's).
CONTROL = {"grasp": lambda: grasp_config().control, "push": lambda: push_config().control}
#: A grasp's goal when none is given: this far above the object's box centre (a lift).
LIFT_M = 0.15
#: Where the gripper starts when not given: this far above the box centre, top-down.
START_ABOVE_M = 0.30


@dataclass
class PlannedRun:
    prediction: Prediction
    behavior: str
    steps: int
    robot: RecordingRobot


def plan_from_frames(
    frames_dir: Path | str,
    checkpoint: str,
    library: str | None = None,
    goal: np.ndarray | None = None,
    gripper: np.ndarray | None = None,
    max_steps: int = 150,
    box_source: BoxSource = "detector+depth",
) -> PlannedRun:
    """Choose a behavior for the object in ``frames_dir`` and run it on a recording robot.
    ``goal`` and ``gripper`` (the grip's start position) are in the frames' world; a grasp's
    goal defaults to a lift of :data:`LIFT_M`, a push needs one; the gripper starts
    :data:`START_ABOVE_M` above the box, top-down, fingers open. ``box_source``: as
    :meth:`~vbes.selector.inference.Selector.predict` (``detector`` for a rig whose calibration is
    uncertain to 1-2 cm: BENCHMARKS.md, "Sensor noise")."""
    if max_steps < 1:
        raise ConfigError(f"--max-steps: expected an integer >= 1, got {max_steps}")
    selector = Selector.load(checkpoint, library)
    spec = library_spec(library or selector.library)
    if spec.task not in CONTROL:
        raise ConfigError(f"library {spec.name!r}: vbes run plans grasp and push behaviors, not {spec.task!r} ones")
    frames = read_frames(frames_dir, size=IMAGE_SIZE)
    pred = selector.predict_frames(frames, box_source=box_source)
    world_T_sel = frames.world_T_sel(np.asarray(selector.net.config.table_top_center))
    sel_T_world = geometry.invert_transform(world_T_sel)

    def to_sel(point: np.ndarray) -> np.ndarray:
        return geometry.transform_points(sel_T_world, np.asarray(point, dtype=np.float64).reshape(1, 3))[0]

    center = to_sel(pred.box_center)
    if goal is None:
        if spec.task == "push":
            raise ConfigError("--goal: a push needs the goal position (x y z in the frames' world)")
        goal_sel = center + [0.0, 0.0, LIFT_M]
    else:
        goal_sel = to_sel(goal)
    grip = center + [0.0, 0.0, START_ABOVE_M] if gripper is None else to_sel(gripper)
    behaviors = {b.name: b for b in build_library(spec)}
    behavior = behaviors[pred.best]
    robot = RecordingRobot(
        start_state(center, pred.box_half_extents, goal_sel, grip), CONTROL[spec.task](), world_T_sel
    )
    steps = run_behavior(robot, behavior, max_steps)
    return PlannedRun(pred, pred.best, steps, robot)


def run_record(run: PlannedRun, out: Path, frames_dir: str, checkpoint: str) -> Path:
    """Write a planned run's trajectory (JSON with the choice and box, or CSV)."""
    pred = run.prediction
    extra: dict[str, Any] = {
        "frames": str(frames_dir),
        "selector": checkpoint,
        "behavior": run.behavior,
        "steps": run.steps,
        "ranking": [[name, round(p, 4)] for name, p in pred.ranking[:5]],
        "box_center": [float(v) for v in pred.box_center],
        "box_half_extents": [float(v) for v in pred.box_half_extents],
        "frame": "the frames' world (their world_T_cam and workspace)",
    }
    return run.robot.write(out, extra)
