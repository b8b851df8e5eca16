"""Camera and rotation math against independent references (MuJoCo's own functions)."""

import math

import mujoco
import numpy as np
import pytest

from vbes import geometry


def test_intrinsics_match_the_paper_camera():
    K = geometry.intrinsics_from_fovy(45.0, 128, 128)
    assert K[0, 0] == pytest.approx(154.51, abs=0.01)
    assert K[1, 1] == K[0, 0]
    assert (K[0, 2], K[1, 2]) == (64.0, 64.0)


def test_project_unproject_round_trip():
    rng = np.random.default_rng(0)
    K = geometry.intrinsics_from_fovy(60.0, 96, 64)
    pose = geometry.look_at([1.0, -0.5, 0.8], [0.0, 0.1, 0.2])
    pts = rng.uniform(-0.2, 0.2, size=(50, 3)) + [0.0, 0.1, 0.2]
    uvz = geometry.project(K, pose, pts)
    # Build a sparse depth image holding exactly those projections, then lift it back.
    u = uvz[:, 0]
    v = uvz[:, 1]
    cam = geometry.transform_points(geometry.invert_transform(pose), pts)
    x = (u - K[0, 2]) / K[0, 0] * cam[:, 2]
    y = (v - K[1, 2]) / K[1, 1] * cam[:, 2]
    back = geometry.transform_points(pose, np.stack([x, y, cam[:, 2]], axis=1))
    np.testing.assert_allclose(back, pts, atol=1e-9)
    # The camera looks at its target: the target projects to the principal point.
    c = geometry.project(K, pose, np.array([[0.0, 0.1, 0.2]]))[0]
    np.testing.assert_allclose(c[:2], [48.0, 32.0], atol=1e-9)


def test_unproject_depth_uses_pixel_centres():
    K = geometry.intrinsics_from_fovy(45.0, 4, 4)
    depth = np.full((4, 4), 2.0, dtype=np.float32)
    pts = geometry.unproject_depth(depth, K, np.eye(4))
    assert pts.shape == (16, 3)
    # Pixel (0, 0) has its centre at (0.5, 0.5): x = (0.5 - 2) / f * z.
    assert pts[0, 0] == pytest.approx((0.5 - 2.0) / K[0, 0] * 2.0)
    assert np.allclose(pts[:, 2], 2.0)


def test_look_at_is_rigid_and_looks_forward():
    for eye in ([1, 2, 3], [0, 0, 1.0], [0.3, -0.2, 0.1]):
        pose = geometry.look_at(eye, [0, 0, 0])
        assert geometry.is_rigid(pose)
        forward = pose[:3, 2]
        expected = -np.asarray(eye, float) / np.linalg.norm(eye)
        np.testing.assert_allclose(forward, expected, atol=1e-12)
        if abs(expected[2]) < 0.99:  # image "down" points towards world -z
            assert pose[2, 1] < 0


def test_quaternions_match_mujoco():
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, q)
        np.testing.assert_allclose(geometry.quat_to_matrix(q), mat.reshape(3, 3), atol=1e-12)
        ours = geometry.matrix_to_quat(mat.reshape(3, 3))
        assert min(np.abs(ours - q).max(), np.abs(ours + q).max()) < 1e-9


def test_gripper_angles_invert_gripper_rotation():
    rng = np.random.default_rng(2)
    for _ in range(200):
        yaw, el, roll = rng.uniform(-math.pi, math.pi), rng.uniform(0.0, 1.45), rng.uniform(-math.pi, math.pi)
        r = geometry.gripper_rotation(yaw, el, roll)
        y2, e2, r2 = geometry.gripper_angles(r)
        np.testing.assert_allclose(geometry.gripper_rotation(y2, e2, r2), r, atol=1e-9)
        assert e2 == pytest.approx(el, abs=1e-9)
    top = geometry.gripper_rotation(0.7, math.pi / 2)
    assert top[:, 0] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)  # approach axis points down
    assert geometry.gripper_angles(top)[0] == pytest.approx(0.7, abs=1e-9)


def test_is_rigid_rejects_bad_transforms():
    assert geometry.is_rigid(np.eye(4))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    assert not geometry.is_rigid(bad)
    reflect = np.diag([1.0, 1.0, -1.0, 1.0])
    assert not geometry.is_rigid(reflect)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    assert not geometry.is_rigid(nan)


def test_box_projection_contains_corners():
    K = geometry.intrinsics_from_fovy(45.0, 128, 128)
    pose = geometry.look_at([0.5, 0.0, 0.5], [0.0, 0.0, 0.0])
    rect = geometry.project_box(K, pose, np.zeros(3), np.array([0.05, 0.05, 0.05]))
    uvz = geometry.project(K, pose, geometry.box_corners(np.zeros(3), np.full(3, 0.05)))
    assert np.all(uvz[:, 0] >= rect[0] - 1e-9) and np.all(uvz[:, 0] <= rect[2] + 1e-9)
    assert rect[0] < 64 < rect[2] and rect[1] < 64 < rect[3]


def test_point_on_segment_against_hand_values():
    a, b = np.array([0.0, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
    assert geometry.point_on_segment(np.array([0.5, 1.0, 0.0]), a, b) == pytest.approx((0.25, 1.0))
    assert geometry.point_on_segment(np.array([-1.0, 0.0, 1.0]), a, b) == pytest.approx((0.0, 2**0.5))
    assert geometry.point_on_segment(np.array([3.0, 0.0, 0.0]), a, b) == pytest.approx((1.0, 1.0))
    assert geometry.point_on_segment(np.array([1.0, 2.0, 0.0]), a, a) == pytest.approx((0.0, 5**0.5))


def test_turned_views_see_the_turned_world_at_the_same_pixels():
    rng = np.random.default_rng(4)
    K = geometry.intrinsics_from_fovy(45.0, 64, 64)
    pose = geometry.look_at(np.array([0.5, -0.7, 1.1]), np.array([1.3, 0.75, 0.4]))
    center = np.array([1.25, 0.8, 0.45])
    pts = center + rng.uniform(-0.1, 0.1, size=(20, 3))
    for k in range(4):
        turn = geometry.quarter_turn_z(center, k)
        assert geometry.is_rigid(turn)
        theta = k * np.pi / 2  # an independent reference: rot_z about the axis through center
        expected = (pts - center * [1, 1, 0]) @ geometry.rot_z(theta).T + center * [1, 1, 0]
        np.testing.assert_allclose(geometry.transform_points(turn, pts), expected, atol=1e-12)
        turned_pose = geometry.turn_views_z(pose[None], center, k)[0]
        np.testing.assert_allclose(
            geometry.project(K, turned_pose, expected), geometry.project(K, pose, pts), atol=1e-9
        )
    np.testing.assert_allclose(np.linalg.matrix_power(geometry.quarter_turn_z(center, 1), 4), np.eye(4), atol=1e-12)


def test_mirrored_views_see_the_mirrored_world_at_flipped_pixels():
    rng = np.random.default_rng(1)
    h, w, y0 = 6, 8, 0.15
    K = geometry.intrinsics_from_fovy(50.0, w, h)
    K[0, 2] = 3.7  # off-centre, so the principal point must move too
    pose = geometry.look_at([0.9, -0.6, 0.7], [0.0, 0.1, 0.1])
    rgb = rng.integers(0, 255, size=(1, h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 1.5, size=(1, h, w)).astype(np.float32)
    rgb_m, depth_m, k_m, pose_m = geometry.mirror_views_y(rgb, depth, K[None], pose[None], y0)
    assert geometry.is_rigid(pose_m[0]) and k_m[0, 0, 2] == pytest.approx(w - 3.7)
    assert rgb_m[0, 2, 0].tolist() == rgb[0, 2, w - 1].tolist() and depth_m[0, 4, 1] == depth[0, 4, w - 2]
    # a world point and its reflection: pixel (u, v, z) -> (W - u, v, z)
    pts = rng.uniform(-0.2, 0.2, size=(20, 3)) + [0.0, 0.1, 0.1]
    mirrored = pts * [1, -1, 1] + [0, 2 * y0, 0]
    np.testing.assert_allclose(geometry.transform_points(geometry.mirror_y_transform(y0), pts), mirrored)
    uvz, uvz_m = geometry.project(K, pose, pts), geometry.project(k_m[0], pose_m[0], mirrored)
    np.testing.assert_allclose(uvz_m, np.stack([w - uvz[:, 0], uvz[:, 1], uvz[:, 2]], 1), atol=1e-9)
    # every pixel of the mirrored depth lifts to the reflection of the original pixel's point
    back = geometry.unproject_depth(depth[0], K, pose).reshape(h, w, 3)[:, ::-1]
    back_m = geometry.unproject_depth(depth_m[0], k_m[0], pose_m[0]).reshape(h, w, 3)
    np.testing.assert_allclose(back_m, back * [1, -1, 1] + [0, 2 * y0, 0], atol=1e-5)
