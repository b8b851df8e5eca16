"""The simulated tabletop: cameras agree with geometry, envs follow the goal-env API."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env

from vbes import geometry
from vbes.config import ConfigError
from vbes.objects import default_objects
from vbes.sim import ENV_IDS, OBS_LAYOUT, unpack_observation
from vbes.sim.env import OBS_DIM, _gripper_rotation, _matrix_to_quat
from vbes.sim.scene import FINGER_RANGE, GRIP_OFFSET
from vbes.sim.scripted import servo_action


@pytest.fixture(scope="module")
def push_env():
    env = gym.make(ENV_IDS["push"], cameras={"segmentation": True})
    yield env
    env.close()


def object_mesh_world(raw):
    """The object's visual mesh at its simulated pose (the reference surface)."""
    scene, d = raw.scene, raw.data
    pose = geometry.make_transform(d.xmat[scene.object_body].reshape(3, 3), d.xpos[scene.object_body])
    return trimesh.Trimesh(geometry.transform_points(pose, scene.obj.vertices), scene.obj.faces, process=False)


@pytest.mark.parametrize("obj_index", [0, 1])
def test_unprojected_object_pixels_lie_on_the_object_surface(push_env, obj_index):
    raw = push_env.unwrapped
    push_env.reset(seed=3, options={"object": obj_index})
    views = raw.render_views(camera_ids=list(range(30)))
    mesh = object_mesh_world(raw)
    query = trimesh.proximity.ProximityQuery(mesh)
    medians = []
    for v in views:
        assert v.segmentation is not None and v.segmentation.sum() > 20, v.name
        pts = geometry.unproject_depth(v.depth, v.K, v.world_T_cam, v.segmentation)
        _, dist, _ = query.on_surface(pts)
        medians.append(np.median(dist))
    assert len(medians) == 30
    assert max(medians) < 0.005, f"worst view median error {max(medians) * 1000:.2f} mm"


def test_unprojected_table_pixels_lie_on_the_table_top(push_env):
    raw = push_env.unwrapped
    push_env.reset(seed=4)
    table_z = raw.config.scene.table_height
    for v in raw.render_views(camera_ids=[0, 13, 27]):
        pts = geometry.unproject_depth(v.depth, v.K, v.world_T_cam, ~v.segmentation)
        center = raw.config.scene.table_top_center
        on_top = (np.abs(pts[:, 0] - center[0]) < 0.2) & (np.abs(pts[:, 1] - center[1]) < 0.3) & (pts[:, 2] > 0.3)
        assert on_top.sum() > 500
        assert np.median(np.abs(pts[on_top, 2] - table_z)) < 0.002


def test_projected_box_covers_the_object_pixels(push_env):
    raw = push_env.unwrapped
    checked = 0
    for seed in range(3):
        push_env.reset(seed=seed)
        s = raw.abstract_state()
        for v in raw.render_views(camera_ids=list(range(0, 30, 3))):
            rect = geometry.project_box(v.K, v.world_T_cam, s.box_center, s.box_half_extents)
            rows, cols = np.nonzero(v.segmentation)
            assert len(rows) > 0
            # Pixel centres are at +0.5; allow one pixel of rasterisation slack.
            assert cols.min() + 0.5 >= rect[0] - 1 and cols.max() + 0.5 <= rect[2] + 1
            assert rows.min() + 0.5 >= rect[1] - 1 and rows.max() + 0.5 <= rect[3] + 1
            # The box is tight: where it is inside the image, the mask spans most of it.
            h, w = v.segmentation.shape
            if rect[0] >= 0 and rect[1] >= 0 and rect[2] <= w and rect[3] <= h:
                checked += 1
                assert cols.max() - cols.min() + 1 > 0.45 * (rect[2] - rect[0])
                assert rows.max() - rows.min() + 1 > 0.45 * (rect[3] - rect[1])
    assert checked >= 15


def test_recorded_extrinsics_match_mujoco_cameras(push_env):
    raw = push_env.unwrapped
    push_env.reset(seed=0)
    d, scene = raw.data, raw.scene
    for i, cam in enumerate(raw.rig.cameras):
        mid = scene.rig_cameras[i]
        np.testing.assert_allclose(
            geometry.mujoco_cam_to_opencv(d.cam_xmat[mid], d.cam_xpos[mid]), cam.world_T_cam, atol=1e-6
        )
        # Nominal rig: 0.5 m from the table-top centre, looking at it.
        np.testing.assert_allclose(np.linalg.norm(cam.world_T_cam[:3, 3] - raw.config.scene.table_top_center), 0.5)
    els = sorted({round(math.degrees(math.asin((c.world_T_cam[2, 3] - 0.4) / 0.5))) for c in raw.rig.cameras})
    assert els == [20, 40, 60]


def test_views_carry_calibrated_images():
    env = gym.make(ENV_IDS["grasp"], include_views=True)
    obs, info = env.reset(seed=5)
    views = obs["views"]
    assert views["rgb"].shape == (3, 128, 128, 3) and views["rgb"].dtype == np.uint8
    assert views["depth"].shape == (3, 128, 128) and views["depth"].dtype == np.float32
    assert np.all(views["depth"] > 0.02)
    assert views["intrinsics"][0, 0, 0] == pytest.approx(154.51, abs=0.01)
    for T in views["world_T_cam"]:
        assert geometry.is_rigid(T.astype(np.float64), tol=1e-5)
    assert len(set(info["views"])) == 3
    assert views["rgb"].std() > 10  # not a blank image
    env.close()


def test_camera_jitter_moves_views_and_keeps_them_calibrated():
    env = gym.make(ENV_IDS["push"], cameras={"jitter_azimuth_deg": 10.0, "jitter_distance": 0.05})
    raw = env.unwrapped
    env.reset(seed=1)
    nominal = {c.name: c.world_T_cam for c in raw.rig.cameras}
    moved = [c for c in raw.episode_cameras if not np.allclose(c.world_T_cam, nominal[c.name])]
    assert len(moved) == 3
    for v, cam in zip(raw.render_views(segmentation=True), raw.episode_cameras, strict=True):
        np.testing.assert_allclose(v.world_T_cam, cam.world_T_cam)
        pts = geometry.unproject_depth(v.depth, v.K, v.world_T_cam, v.segmentation)
        _, dist, _ = trimesh.proximity.ProximityQuery(object_mesh_world(raw)).on_surface(pts)
        assert np.median(dist) < 0.005
    env.close()


def rollout(env_id, seed, steps=15):
    env = gym.make(env_id, include_views=True)
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [obs]
    for _ in range(steps):
        obs, *_ = env.step(env.action_space.sample())
        trace.append(obs)
    env.close()
    return trace


def flat(trace):
    return [
        np.concatenate([o["observation"].ravel(), o["desired_goal"], o["views"]["rgb"].ravel() / 255.0]) for o in trace
    ]


@pytest.mark.parametrize("task", ["push", "grasp"])
def test_same_seed_same_trajectory_different_seed_differs(task):
    a, b, c = (flat(rollout(ENV_IDS[task], s)) for s in (7, 7, 8))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a[0], c[0])
    assert not np.allclose(a[-1], c[-1])


def test_scripted_poses_are_reached_in_both_envs():
    cases = {
        "grasp": [
            ((1.35, 0.80, 0.60), 0.5, math.pi / 2),
            ((1.25, 0.70, 0.55), -1.0, math.pi / 4),
            ((1.3, 0.8, 0.65), 2.5, 1.2),
        ],
        "push": [((1.40, 0.70, 0.50), 0.0, math.pi / 2), ((1.20, 0.85, 0.58), 0.0, math.pi / 2)],
    }
    for task, targets in cases.items():
        env = gym.make(ENV_IDS[task], task={"max_episode_steps": 500})
        raw = env.unwrapped
        env.reset(seed=2)
        for pos, yaw, elevation in targets:
            for _ in range(30):
                env.step(servo_action(raw, raw.abstract_state(), np.array(pos), yaw, elevation))
            s = raw.abstract_state()
            assert np.linalg.norm(s.grip_pos - pos) < 0.01, (task, pos, s.grip_pos)
            y, e, _ = geometry.gripper_angles(s.grip_rot)
            assert abs(geometry.wrap_angle(y - yaw)) < math.radians(3), (task, yaw, y)
            assert abs(e - elevation) < math.radians(3)
            # The gripper tracks the commanded target itself (the mocap weld), not only
            # through the servo's feedback.
            cmd_pos, cmd_rot = raw.commanded_pose
            assert np.linalg.norm(s.grip_pos - cmd_pos) < 0.002
            assert geometry.angle_between_rotations(s.grip_rot, cmd_rot) < math.radians(1)
        env.close()


def test_observation_layout_and_reward():
    env = gym.make(ENV_IDS["push"])
    obs, _ = env.reset(seed=0, options={"object": 0, "object_yaw": 0.3})
    assert obs["observation"].shape == (OBS_DIM,) == (sum(n for _, n in OBS_LAYOUT),)
    raw = env.unwrapped
    parts = unpack_observation(obs["observation"])
    s = raw.abstract_state()
    np.testing.assert_allclose(parts["grip_pos"], s.grip_pos, atol=1e-6)
    np.testing.assert_allclose(parts["object_centroid"], obs["achieved_goal"])
    np.testing.assert_allclose(parts["object_rel_pos"], s.object_centroid - s.grip_pos, atol=1e-6)
    # The 5 cm block turned by 0.3 rad about z: its world box grows by |cos| + |sin| in x-y.
    grown = 0.025 * (math.cos(0.3) + math.sin(0.3))
    np.testing.assert_allclose(parts["box_half_extents"], [grown, grown, 0.025], atol=2e-4)
    for _ in range(5):
        obs, reward, *_, info = env.step(env.action_space.sample())
        assert reward == raw.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    ag = np.zeros((4, 3))
    dg = np.array([[0, 0, 0.01], [0, 0, 0.049], [0, 0, 0.05], [0.1, 0, 0]])
    np.testing.assert_array_equal(raw.compute_reward(ag, dg, None), [0, 0, -1, -1])
    env.close()


def test_goal_sampling_follows_the_task_definition():
    env = gym.make(ENV_IDS["grasp"])
    raw = env.unwrapped
    for seed in range(20):
        env.reset(seed=seed)
        s = raw.abstract_state()
        height = s.goal[2] - raw.config.scene.table_height
        assert 0.1 <= height <= 0.3
        assert 0.1 <= np.linalg.norm(s.goal - raw._home) <= 0.3
        assert abs(s.object_centroid[0] - 1.3) <= 0.08 + 0.01 and abs(s.object_centroid[1] - 0.75) <= 0.15 + 0.01
    env.close()
    env = gym.make(ENV_IDS["push"])
    raw = env.unwrapped
    for seed in range(20):
        env.reset(seed=seed)
        s = raw.abstract_state()
        assert np.all(np.abs(s.goal[:2] - [1.3, 0.75]) <= 0.15)
        assert np.linalg.norm(s.goal - s.object_centroid) >= 0.05
    env.close()


def test_blowup_is_reported_and_never_a_success():
    env = gym.make(ENV_IDS["push"])
    raw = env.unwrapped
    env.reset(seed=0)
    raw._goal = raw.abstract_state().object_centroid.copy()  # the object sits at its goal
    raw.data.qvel[raw.scene.object_qvel : raw.scene.object_qvel + 3] = [1e9, 0, 0]
    _, reward, terminated, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["blowup"] and "blowup_reason" in info
    assert info["is_success"] == 0.0 and terminated and reward == -1.0
    # NaN state: MuJoCo flags it (and resets); the env reports it.
    env.reset(seed=0)
    raw.data.qacc_warmstart[:] = np.nan
    raw.data.qvel[0] = np.nan
    _, _, terminated, _, info = env.step(np.zeros(4, dtype=np.float32))
    assert info["blowup"] and terminated and info["is_success"] == 0.0
    env.close()


@pytest.mark.parametrize("task", ["push", "grasp"])
@pytest.mark.parametrize("views", [False, True])
def test_envs_pass_the_gymnasium_checker(task, views):
    env = gym.make(ENV_IDS[task], include_views=views)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_render_mode_gives_an_overview_frame():
    env = gym.make(ENV_IDS["push"], render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.std() > 10
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"speed": 3}, "speed: unknown option"),
        ({"task": {"max_steps": 3}}, "task.max_steps: unknown option"),
        ({"cameras": {"views": []}}, "cameras.views: expected at least one camera"),
        ({"cameras": {"width": -5}}, "cameras.views[0].width: expected an image size"),
        ({"cameras": {"height": 2048}}, "cameras.views[0].height: expected an image size in 1..1024"),
        (
            {"cameras": {"views": [{"azimuth_deg": 0, "lookat": [1.3, 0.75, 3.0]}]}},
            "cameras.views[0]: camera looks away",
        ),
        (
            {"cameras": {"views": [{"world_T_cam": np.diag([1.0, 1.0, 1.0, 1.0]).tolist()}]}},
            "cameras.views[0]: camera looks away",
        ),
        ({"cameras": {"views": [{"world_T_cam": np.diag([2.0, 1, 1, 1]).tolist()}]}}, "cameras.views[0].world_T_cam"),
        ({"cameras": {"views_per_episode": 31}}, "cameras.views_per_episode"),
        ({"control": {"orientation": "sideways"}}, "control.orientation: expected one of"),
        ({"control": {"substeps": 0}}, "control.substeps"),
        ({"scene": {"table_height": -1.0}}, "scene.table_height"),
    ],
)
def test_bad_options_fail_at_construction_naming_the_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        gym.make(ENV_IDS["push"], **kwargs)
    assert str(err.value).startswith(field), str(err.value)
    assert "\n" not in str(err.value)


def test_user_views_and_sizes():
    views = [
        {"azimuth_deg": 90.0, "elevation_deg": 30.0, "distance": 0.7, "width": 64, "height": 48, "fovy_deg": 60.0},
        {
            "world_T_cam": geometry.look_at([1.3, 0.2, 0.9], [1.3, 0.75, 0.4]).tolist(),
            "width": 64,
            "height": 48,
        },
    ]
    env = gym.make(ENV_IDS["push"], cameras={"views": views, "views_per_episode": 2, "segmentation": True})
    raw = env.unwrapped
    env.reset(seed=0)
    out = raw.render_views()
    assert [v.rgb.shape for v in out] == [(48, 64, 3), (48, 64, 3)]
    np.testing.assert_allclose(out[1].world_T_cam, views[1]["world_T_cam"])
    for v in out:
        pts = geometry.unproject_depth(v.depth, v.K, v.world_T_cam, v.segmentation)
        _, dist, _ = trimesh.proximity.ProximityQuery(object_mesh_world(raw)).on_surface(pts)
        assert np.median(dist) < 0.005
    env.close()


def test_objects_have_equal_mass_and_rest_on_the_table():
    env = gym.make(ENV_IDS["push"])
    raw = env.unwrapped
    for i, obj in enumerate(default_objects()):
        env.reset(seed=i, options={"object": i})
        m = raw.scene.model
        assert m.body_mass[raw.scene.object_body] == pytest.approx(obj.mass)
        s = raw.abstract_state()
        bottom = s.box_center[2] - s.box_half_extents[2]
        assert abs(bottom - raw.config.scene.table_height) < 0.003
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal") == raw.scene.goal_site
    env.close()


def test_push_env_blocks_the_fingers_closed():
    env = gym.make(ENV_IDS["push"])
    raw = env.unwrapped
    assert raw.config.control.block_fingers
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32))  # "open" is ignored
    assert np.all(raw.abstract_state().finger_pos < 0.005)
    free = gym.make(ENV_IDS["push"], control={"block_fingers": False})
    free.reset(seed=0)
    for _ in range(5):
        free.step(np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32))
    assert np.all(free.unwrapped.abstract_state().finger_pos > 0.04)
    env.close()
    free.close()


def test_abstract_state_carries_the_observation_only_when_asked():
    env = gym.make(ENV_IDS["push"])
    obs, _ = env.reset(seed=0)
    raw = env.unwrapped
    assert raw.abstract_state().observation is None
    obs, *_ = env.step(np.zeros(4, dtype=np.float32))
    assert np.array_equal(raw.abstract_state(observation=True).observation, obs["observation"])
    env.close()


def reference_outputs(raw, goal):
    """Observation, distance and off-table flag of the state just stepped to, by the plain
    NumPy formulas of the observation layout (the env builds them on a scalar fast path)."""
    s, d = raw.scene, raw.data
    ob = s.object_body
    pts = d.xmat[ob].reshape(3, 3) @ np.ascontiguousarray(s.obj.hull_vertices.T)
    lo, hi = pts.min(axis=1), pts.max(axis=1)
    grip_vel = np.empty(6)
    mujoco.mj_objectVelocity(s.model, d, mujoco.mjtObj.mjOBJ_SITE, s.grip_site, grip_vel, 0)
    gp, c, quat = d.site_xpos[s.grip_site], d.xipos[ob], d.xquat[ob]
    qv = d.qvel[s.object_qvel : s.object_qvel + 6]
    vec = np.concatenate(
        [
            gp,
            d.xmat[s.gripper_body].reshape(3, 3)[:, :2].T.ravel(),
            d.qpos[np.sort(s.finger_qpos)],  # the two finger joints in model order
            c,
            c - gp,
            d.xpos[ob] + (lo + hi) / 2,
            (hi - lo) / 2,
            quat if quat[0] >= 0 else -quat,
            qv,
            grip_vel[3:],
            d.qvel[np.sort(s.finger_qvel)],
        ]
    ).astype(np.float32)
    ag = c.astype(np.float32)
    gx, gy, gz = ag - goal
    dist = math.sqrt(gx * gx + gy * gy + gz * gz)
    return {"observation": vec, "achieved_goal": ag, "desired_goal": goal.astype(np.float32)}, dist, ag[2] < 0.37


def assert_same_bits(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), (a, b)


@pytest.mark.parametrize(
    ("task", "options"),
    [
        ("push", {}),
        ("grasp", {}),
        ("push", {"control": {"orientation": "delta", "block_fingers": False}, "reward": "dense"}),
    ],
)
def test_steps_match_the_numpy_reference_bit_for_bit(task, options):
    """Every step's observation, reward, info and the commands written to MuJoCo equal,
    bit for bit, what the NumPy formulas give, for actions held, repeated, zero (both
    signs), out of range, float32, float64 and lists."""
    env = gym.make(ENV_IDS[task], task={"max_episode_steps": 40}, **options)
    raw = env.unwrapped
    ctl = raw.config.control
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=4)
    s, d = raw.scene, raw.data
    target, rot, fingers = raw._home.copy(), raw._home_rot.copy(), raw._start_fingers
    success_ever, n = False, env.action_space.shape[0]
    for t in range(40):
        if t % 6 == 0:  # held for two more steps
            a = rng.uniform(-1.4, 1.4, n)
        elif t % 6 == 3:
            a = np.zeros(n)
        elif t % 6 == 4:  # then -0.0, held once
            a = -np.zeros(n)
        action = [a.astype(np.float32), a, a.tolist()][t % 3]
        obs, reward, terminated, truncated, info = env.step(action)
        # the commands, from the action alone
        ac = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        target = (target + ac[:3] * ctl.max_dpos).clip(raw._workspace_lo, raw._workspace_hi)
        if ctl.orientation == "absolute":
            rot = geometry.gripper_rotation(ac[3] * math.pi, (ac[4] + 1.0) * math.pi / 4, ac[5] * math.pi)
        elif ctl.orientation == "delta":
            yaw, el, roll = geometry.gripper_angles(rot)
            dr = ac[3:6] * ctl.max_drot
            rot = geometry.gripper_rotation(yaw + dr[0], float(np.clip(el + dr[1], 0.0, math.pi / 2)), roll + dr[2])
        if not ctl.block_fingers:
            fingers = (ac[-1] + 1.0) / 2.0
        assert_same_bits(d.mocap_pos[s.mocap], target - rot @ GRIP_OFFSET)
        assert_same_bits(d.mocap_quat[s.mocap], geometry.matrix_to_quat(rot))
        assert_same_bits(d.ctrl[s.finger_actuators], np.full(2, fingers * FINGER_RANGE))
        cmd_pos, cmd_rot = raw.commanded_pose
        assert_same_bits(cmd_pos, target)
        assert_same_bits(cmd_rot, rot)
        # the outputs, from the state
        ref, dist, off_table = reference_outputs(raw, raw._goal)
        assert list(obs) == list(ref)
        for key in ref:
            assert_same_bits(obs[key], ref[key])
        at_goal = dist < raw.config.task.distance_threshold
        success_ever |= at_goal
        expected = {
            "is_success": float(success_ever if raw.config.task.success_at == "any_step" else at_goal),
            "at_goal": at_goal,
            "distance": dist,
            "off_table": bool(off_table),
            "blowup": False,
        }
        assert info == expected and [type(v) for v in info.values()] == [type(v) for v in expected.values()]
        threshold = raw.config.task.distance_threshold
        expected_reward = -dist if raw.config.reward == "dense" else -float(dist >= threshold)
        assert reward == expected_reward and type(reward) is float
        assert (terminated, truncated) == (bool(off_table), t == 39)
        if terminated:
            break
    env.close()


def test_object_box_is_the_exact_hull_box_for_any_rotation():
    env = gym.make(ENV_IDS["push"])
    raw = env.unwrapped
    rng = np.random.default_rng(0)
    for i in range(len(raw.objects)):
        env.reset(seed=0, options={"object": i})
        s, d = raw.scene, raw.data
        hull = np.ascontiguousarray(s.obj.hull_vertices.T)
        quarter = [
            geometry.rot_z(k * math.pi / 2) @ geometry.rot_x(j * math.pi / 2) for k in range(4) for j in range(4)
        ]
        random = [np.linalg.qr(rng.standard_normal((3, 3)))[0] for _ in range(200)]
        for rot in [np.eye(3), *quarter, *random]:
            d.xmat[s.object_body] = rot.ravel()
            pts = rot @ hull
            lo, hi = pts.min(axis=1), pts.max(axis=1)
            state = raw.abstract_state()
            assert_same_bits(state.box_center, d.xpos[s.object_body] + (lo + hi) / 2)
            assert_same_bits(state.box_half_extents, (hi - lo) / 2)
    env.close()


def test_fast_rotation_helpers_equal_the_geometry_functions_bit_for_bit():
    rng = np.random.default_rng(1)
    special = [0.0, -0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, math.pi / 4, 1e-300]
    angles = [tuple(rng.uniform(-4.0, 4.0, 3)) for _ in range(3000)]
    angles += [(a, b, c) for a in special for b in special for c in special]
    for yaw, elevation, roll in angles:
        rot = geometry.gripper_rotation(yaw, elevation, roll)
        assert_same_bits(_gripper_rotation(yaw, elevation, roll), rot)
        assert_same_bits(_matrix_to_quat(rot), geometry.matrix_to_quat(rot))
    for _ in range(1000):  # any matrix, all four branches of Shepperd's method
        mat = rng.standard_normal((3, 3))
        assert_same_bits(_matrix_to_quat(mat), geometry.matrix_to_quat(mat))
