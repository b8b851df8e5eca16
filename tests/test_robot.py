"""The robot interface: actions read back as the targets they mean, the simulator as a robot,
the recording robot, and ``vbes run`` from frames to a trajectory."""

import csv
import json
import math

import gymnasium as gym
import numpy as np
import pytest

from vbes import cli, geometry
from vbes.behaviors.base import build_library
from vbes.behaviors.library import library_spec
from vbes.behaviors.robot import FINGER_OPEN_M, RecordingRobot, Robot, SimRobot, Target, run_behavior, start_state
from vbes.config import ConfigError
from vbes.sim.env import ControlConfig, grasp_config
from vbes.sim.scripted import action_target, pose_action
from vbes.workflows.robot_run import plan_from_frames
from vbes.workflows.scenes import export_scene


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("frames") / "can"
    export_scene(out, "npy", catalogue="grasp-small", split="test", scene=3, task="grasp")
    return out


def grasp(name: str):
    return {b.name: b for b in build_library(library_spec("grasp-30"))}[name]


@pytest.mark.parametrize("orientation", ["fixed", "absolute"])
def test_actions_read_back_as_the_targets_they_command(orientation):
    control = ControlConfig(orientation=orientation, max_dpos=0.03)
    state = start_state(np.array([1.3, 0.7, 0.45]), np.full(3, 0.03), np.zeros(3), np.array([1.3, 0.7, 0.7]))
    rng = np.random.default_rng(0)
    for _ in range(50):
        pos = state.grip_pos + rng.uniform(-0.03, 0.03, 3)
        yaw, elevation, roll = (
            rng.uniform(-math.pi, math.pi),
            rng.uniform(0, math.pi / 2),
            rng.uniform(-math.pi, math.pi),
        )
        fingers = float(rng.uniform())
        action = pose_action(control, state, pos, yaw, elevation, roll, fingers)
        got_pos, got_rot, got_fingers = action_target(control, state, action)
        np.testing.assert_allclose(got_pos, pos, atol=1e-6)
        assert got_fingers == pytest.approx(fingers, abs=1e-6)
        want = (
            geometry.gripper_rotation(yaw, elevation, roll)
            if orientation == "absolute"
            else geometry.gripper_rotation(0.0, math.pi / 2)
        )
        assert geometry.angle_between_rotations(got_rot, want) < 1e-5
        np.testing.assert_allclose(
            pose_action(control, state, got_pos, *geometry.gripper_angles(got_rot), got_fingers), action, atol=1e-5
        )


def test_the_simulator_as_a_robot_sends_the_behaviors_own_actions():
    env = gym.make("vbes/Grasp-v0", disable_env_checker=True)
    env.reset(seed=3)
    robot = SimRobot(env)
    assert isinstance(robot, Robot)
    behavior = grasp("left-e45-d23")
    behavior.reset(robot.observe(), robot.control)
    for _ in range(40):
        state = robot.observe()
        action = behavior.act(state)
        robot.command(Target(*action_target(robot.control, state, action)))
        np.testing.assert_allclose(robot.action, action, atol=1e-5)
        robot.step()
    env.close()


def test_recording_robot_runs_a_grasp_to_its_hold_and_records_it_in_the_world_frame(tmp_path):
    world_T_frame = geometry.make_transform(geometry.rot_z(0.7), [0.2, -0.1, 0.05])
    box = np.array([1.3, 0.75, 0.46])
    start = start_state(box, np.array([0.03, 0.03, 0.06]), box + [0, 0, 0.15], box + [0, 0, 0.3])
    robot = RecordingRobot(start, grasp_config().control, world_T_frame)
    behavior = grasp("top-y000-d10")
    steps = run_behavior(robot, behavior, 150)
    assert behavior.done and steps < 150 and len(robot.rows) == steps + 1
    frame_T_world = geometry.invert_transform(world_T_frame)
    path = np.array([geometry.transform_points(frame_T_world, np.array([r["position"]]))[0] for r in robot.rows])
    assert path[:, 2].min() < box[2] + 0.06 and path[:, 2].min() > box[2] - 0.06  # down to the object
    np.testing.assert_allclose(path[-1], behavior.carry, atol=0.011)  # and carried towards the goal
    openings = [r["finger_opening_m"] for r in robot.rows]
    assert openings[0] == pytest.approx(FINGER_OPEN_M) and openings[-1] == 0.0
    top_down = world_T_frame[:3, :3] @ geometry.gripper_rotation(0.0, math.pi / 2)
    assert (
        geometry.angle_between_rotations(geometry.quat_to_matrix(np.array(robot.rows[5]["quaternion_wxyz"])), top_down)
        < 1e-6
    )
    robot.write(tmp_path / "t.csv")
    rows = list(csv.reader((tmp_path / "t.csv").read_text().splitlines()))
    assert rows[0][:5] == ["step", "time_s", "x", "y", "z"] and len(rows) == len(robot.rows) + 1
    with pytest.raises(ConfigError, match=r"t\.txt: expected a \.json or \.csv trajectory file"):
        robot.write(tmp_path / "t.txt")


def test_plan_from_frames_chooses_and_plans_the_selectors_behavior(frames_dir):
    run = plan_from_frames(frames_dir, "zoo:selector/grasp")
    truth = json.loads((frames_dir / "frames.json").read_text())["truth"]
    assert run.behavior == run.prediction.best and run.steps < 150
    lowest = min(r["position"][2] for r in run.robot.rows)
    top = truth["box_center"][2] + truth["box_half_extents"][2]
    assert top - 0.08 < lowest < top + 0.01  # a top grasp goes down into the can's top
    with pytest.raises(ConfigError, match=r"^--goal: a push needs the goal position"):
        plan_from_frames(frames_dir, "zoo:selector/push")
    with pytest.raises(ConfigError, match=r"--max-steps: expected an integer >= 1"):
        plan_from_frames(frames_dir, "zoo:selector/grasp", max_steps=0)


def test_vbes_run_writes_the_trajectory(frames_dir, tmp_path, capsys):
    out = tmp_path / "traj.json"
    assert cli.main(["run", "--frames", str(frames_dir), "--robot", "record", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "chosen behavior: " in printed and "trajectory: " in printed
    body = json.loads(out.read_text())
    assert body["behavior"] in printed and len(body["poses"]) == body["steps"] + 1 and body["control_period_s"] == 0.04
    assert cli.main(["run", "--frames", str(frames_dir), "--box", "detector", "--out", str(out)]) == 0
    assert "(detector); chosen behavior" in capsys.readouterr().out
    assert cli.main(["run", "--frames", str(tmp_path / "none"), "--out", str(tmp_path / "x.json")]) == 2
    assert "frames.json: no such file" in capsys.readouterr().err and not (tmp_path / "x.json").exists()
