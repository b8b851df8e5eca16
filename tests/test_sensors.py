"""The RGB-D sensor model: depth noise and quantisation against their z^2 laws, holes where a
structured-light camera has them, exact calibration errors, the env's noisy cameras, and the
selector's validation and training with noisy inputs."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from vbes import geometry
from vbes.config import ConfigError
from vbes.selector.batches import collate, corrupt_inputs, to_batch
from vbes.sim.sensors import (
    PRESETS,
    SensorNoiseConfig,
    corrupt_colour,
    corrupt_depth,
    corrupt_views,
    pose_error,
    sensor_noise,
)

GREY = np.full((64, 64, 3), 0.5)


def test_axial_noise_grows_as_z_squared():
    config = SensorNoiseConfig(sigma_at_1m_m=0.002)
    for z in (0.5, 1.0, 2.0):
        noisy = corrupt_depth(
            np.full((200, 200), z, np.float32), np.full((200, 200, 3), 0.5), config, np.random.default_rng(0)
        )
        assert np.std(noisy - z) == pytest.approx(0.002 * z * z, rel=0.05)
        assert abs(np.mean(noisy - z)) < 0.0002 * z * z


def test_depth_comes_in_steps_that_grow_as_z_squared():
    config = SensorNoiseConfig(step_at_1m_m=0.004)
    depth = np.linspace(0.9, 1.1, 64 * 64).reshape(64, 64).astype(np.float32)
    out = corrupt_depth(depth, GREY, config, np.random.default_rng(0)).astype(np.float64)
    levels = np.unique(out)
    middle = 0.5 * (levels[1:] + levels[:-1])
    np.testing.assert_allclose(np.diff(levels), 0.004 * middle**2, rtol=0.01)  # 3.2 mm at 0.9 m, 4.8 at 1.1
    assert np.max(np.abs(out - depth)) <= 0.5 * 0.004 * 1.1**2 * 1.01


def test_range_edges_flying_pixels_and_dark_holes():
    depth = np.full((60, 60), 0.6, np.float32)
    depth[:, 30:] = 1.0  # a step of 40 cm at column 30
    depth[:5] = 4.0  # beyond the range
    config = SensorNoiseConfig(max_range_m=3.0, edge_hole_prob=0.5, flying_pixel_prob=1.0)
    out = corrupt_depth(depth, GREY[:60, :60], config, np.random.default_rng(1))
    assert np.all(out[:5] == 0)
    body = out[6:]
    edge_cols = body[:, 29:31]
    assert 0.3 < (edge_cols == 0).mean() < 0.7  # holes at about half the edge pixels
    flying = edge_cols[edge_cols > 0]
    assert np.all((flying >= 0.6 - 1e-6) & (flying <= 1.0 + 1e-6)) and np.any((flying > 0.61) & (flying < 0.99))
    np.testing.assert_array_equal(body[:, :28], np.float32(0.6))  # away from the edge: untouched
    np.testing.assert_array_equal(body[:, 32:], np.float32(1.0))
    rgb = np.full((60, 60, 3), 0.5)
    rgb[:, :20] = 0.0  # black
    dark = corrupt_depth(
        np.full((60, 60), 0.7, np.float32),
        rgb,
        SensorNoiseConfig(dark_threshold=0.1, dark_hole_prob=0.8),
        np.random.default_rng(2),
    )
    assert (dark[:, :20] == 0).mean() == pytest.approx(0.8, abs=0.06) and np.all(dark[:, 20:] == np.float32(0.7))


def test_calibration_error_is_exactly_the_asked_shift_and_turn():
    config = SensorNoiseConfig(calib_translation_m=0.02, calib_rotation_deg=2.0)
    rng = np.random.default_rng(3)
    world_T_cam = geometry.look_at([0.5, 0.5, 0.6], [0, 0, 0])
    for _ in range(20):
        wrong = world_T_cam @ pose_error(config, rng)
        assert geometry.is_rigid(wrong)
        assert np.linalg.norm(wrong[:3, 3] - world_T_cam[:3, 3]) == pytest.approx(0.02, abs=1e-9)
        assert math.degrees(geometry.angle_between_rotations(wrong[:3, :3], world_T_cam[:3, :3])) == pytest.approx(
            2.0, abs=1e-6
        )


def test_colour_jitter_and_an_off_model_changes_nothing():
    rng = np.random.default_rng(4)
    rgb = np.random.default_rng(5).random((32, 32, 3))
    out = corrupt_colour(rgb, SensorNoiseConfig(brightness=0.1, rgb_sigma=0.01), rng)
    assert abs(float((out - rgb).mean())) <= 0.1 + 0.003 and out.min() >= 0.0 and out.max() <= 1.0
    views = (np.full((2, 8, 8, 3), 77, np.uint8), np.full((2, 8, 8), 0.5, np.float32), np.stack([np.eye(4)] * 2))
    same = corrupt_views(*views, SensorNoiseConfig(), rng)
    for a, b in zip(same, views, strict=True):
        np.testing.assert_array_equal(a, b)
    assert same[0].dtype == np.uint8


def test_noise_specs_and_their_errors(tmp_path):
    assert sensor_noise("none") is None and sensor_noise(None) is None
    assert sensor_noise("calib1") == SensorNoiseConfig(calib_translation_m=0.01, calib_rotation_deg=1.0)
    assert sensor_noise('{"dropout_prob": 0.1}').dropout_prob == 0.1
    path = tmp_path / "n.json"
    path.write_text(json.dumps({"sigma_at_1m_m": 0.003}))
    assert sensor_noise(str(path)).sigma_at_1m_m == 0.003
    assert PRESETS["all2"].calib_rotation_deg == 2.0 and PRESETS["all2"].sigma_at_1m_m == PRESETS["depth"].sigma_at_1m_m
    for spec, pattern in (
        ("loud", r"--sensor-noise: expected a preset \(none, depth"),
        ('{"dropout_prob": 2}', r"--sensor-noise\.dropout_prob: expected a probability in \[0, 1\]"),
        ('{"blur": 1}', r"--sensor-noise\.blur: unknown option for SensorNoiseConfig"),
        ("{oops", r"--sensor-noise: not valid JSON"),
    ):
        with pytest.raises(ConfigError, match=pattern) as err:
            sensor_noise(spec)
        assert "\n" not in str(err.value)


def test_env_cameras_with_noise_see_the_same_scene_differently_and_repeatably():
    noisy = {"cameras": {"noise": {"sigma_at_1m_m": 0.002, "dropout_prob": 0.05, "calib_translation_m": 0.01}}}
    views = {}
    for name, config in (("clean", {}), ("noisy", noisy), ("again", noisy)):
        env = gym.make("vbes/Grasp-v0", config=config, disable_env_checker=True)
        env.reset(seed=7)
        views[name] = (env.unwrapped.render_views(), env.unwrapped.abstract_state().box_center)
        env.close()
    clean, noisy_views, again = views["clean"][0], views["noisy"][0], views["again"][0]
    np.testing.assert_array_equal(views["clean"][1], views["noisy"][1])  # the noise draws nothing of the scene's
    for c, n, a in zip(clean, noisy_views, again, strict=True):
        assert 0.03 < (n.depth == 0).mean() - (c.depth == 0).mean() < 0.08
        assert np.linalg.norm(n.world_T_cam[:3, 3] - c.world_T_cam[:3, 3]) == pytest.approx(0.01)
        np.testing.assert_array_equal(n.depth, a.depth)  # same seed, same noise
        np.testing.assert_array_equal(n.K, c.K)


def test_noisy_inputs_leave_the_targets_as_rendered():
    rng = np.random.default_rng(0)
    s = 6
    item = {
        "rgb": np.random.default_rng(1).integers(0, 255, (s, 32, 32, 3), dtype=np.uint8),
        "depth": np.full((s, 32, 32), 0.6, np.float32),
        "intrinsics": np.stack([geometry.intrinsics_from_fovy(45, 32, 32)] * s).astype(np.float32),
        "world_T_cam": np.stack([geometry.look_at([0.5, 0.1 * i, 0.5], [0, 0, 0]) for i in range(s)]).astype(
            np.float32
        ),
        "box_center": np.zeros(3, np.float32),
        "box_half_extents": np.full(3, 0.05, np.float32),
    }
    batch = to_batch(collate([item, item]), 3, 6, rng, labels=False)
    noisy = corrupt_inputs(batch, PRESETS["all2"], np.random.default_rng(2))
    assert not torch.equal(noisy.inputs.depth, batch.inputs.depth)
    assert not torch.equal(noisy.inputs.world_T_cam, batch.inputs.world_T_cam)
    assert noisy.inputs.rgb.dtype == batch.inputs.rgb.dtype and noisy.inputs.rgb.shape == batch.inputs.rgb.shape
    assert torch.equal(noisy.targets.depth, batch.targets.depth) and torch.equal(noisy.query.rgb, batch.query.rgb)
    assert corrupt_inputs(batch, None, rng) is batch


def test_bench_sensor_noise_prints_each_preset_against_none(tmp_path, capsys):
    from vbes import cli

    out = tmp_path / "run"
    train = ["train", "selector", "--data", "sim:grasp-tiny:4", "--preset", "tiny", "--steps", "2", "--out", str(out)]
    assert cli.main([*train, "--sensor-noise", "calib1", "--no-progress"]) == 0
    assert json.loads((out / "config.json").read_text())["sensor_noise"]["calib_translation_m"] == 0.01
    ckpt = str(out / "best.pt")
    bench = ["bench", "sensor-noise", ckpt, ckpt, "--data", "sim:grasp-tiny:4", "--presets", "calib2", "--threads", "1"]
    assert cli.main([*bench, "--json", str(tmp_path / "n.json")]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| run")]
    assert [line.split(" | ")[1] for line in lines] == ["none", "calib2", "none", "calib2"]
    assert lines[2].split(" | ")[6] == "+0.000 [+0.000, +0.000]"  # the same checkpoint against itself
    rows = json.loads((tmp_path / "n.json").read_text())["rows"]
    clean, miscalibrated = (r["metrics"]["depth_box_iou"] for r in rows[:2])
    assert clean > miscalibrated + 0.2  # calibration error spoils the box from depth
    assert cli.main([*bench[:-4], "--presets", "fog"]) == 2
    assert "--presets: expected names from none, depth" in capsys.readouterr().err
