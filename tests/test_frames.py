"""Frames from files: the format's reader and writer, camera math it needs (resizing,
undistortion, the table plane), the shipped selectors, and the round trip simulator -> files ->
selector against predicting in the simulator."""

import json
import math

import numpy as np
import pytest
import torch

from vbes import cli, geometry
from vbes.config import ConfigError
from vbes.data.frames import Frames, Workspace, read_frames, write_frames
from vbes.selector.checkpoint import VERSION, checkpoint_path, load_checkpoint
from vbes.selector.inference import Selector
from vbes.workflows.scenes import simulated_frames
from vbes.workflows.zoo import add_selector

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def exported():
    """A grasp-small test scene of the simulator (3 drawn views) and the env at its start."""
    scene = simulated_frames("grasp-small", "test", 3, "grasp")
    yield scene
    scene.worker.env.close()


@pytest.fixture(scope="module")
def grasp_selector():
    return Selector.load("zoo:selector/grasp", library="grasp-30")


def rigid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    return geometry.make_transform(geometry.quat_to_matrix(q / np.linalg.norm(q)), rng.uniform(-2, 2, 3))


def test_resize_intrinsics_moves_pixels_with_the_image():
    K = geometry.intrinsics_from_fovy(50.0, 160, 120)
    K2 = geometry.resize_intrinsics(K, (160, 120), (64, 96))
    pose = geometry.look_at([0.6, -0.4, 0.8], [0.0, 0.0, 0.1])
    points = np.random.default_rng(0).uniform(-0.2, 0.2, (20, 3))
    uv, uv2 = geometry.project(K, pose, points), geometry.project(K2, pose, points)
    np.testing.assert_allclose(uv2[:, 0], uv[:, 0] * 64 / 160, atol=1e-9)
    np.testing.assert_allclose(uv2[:, 1], uv[:, 1] * 96 / 120, atol=1e-9)
    np.testing.assert_allclose(uv2[:, 2], uv[:, 2])  # depth stays


def test_undistortion_inverts_radial_distortion_in_closed_form():
    K = np.array([[100.0, 0, 64.0], [0, 100.0, 48.0], [0, 0, 1]])
    rows, cols = geometry.undistort_map(K, np.zeros(5), 96, 128)
    np.testing.assert_array_equal(rows, np.arange(96)[:, None].repeat(128, 1))
    np.testing.assert_array_equal(cols, np.arange(128)[None].repeat(96, 0))
    k1 = -0.2  # barrel: a ray at radius r lands at r (1 + k1 r^2)
    rows, cols = geometry.undistort_map(K, np.array([k1, 0, 0, 0]), 96, 128)
    for v, u in ((10, 5), (90, 120), (48, 64), (30, 100)):
        x, y = (u + 0.5 - 64.0) / 100.0, (v + 0.5 - 48.0) / 100.0
        scale = 1 + k1 * (x * x + y * y)
        assert (rows[v, u], cols[v, u]) == (math.floor(y * scale * 100 + 48), math.floor(x * scale * 100 + 64))


def test_plane_fit_finds_the_table_among_outliers():
    rng = np.random.default_rng(1)
    normal = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    frame = geometry.table_frame(np.array([0.3, 0.2, 0.7]), normal)
    table = geometry.transform_points(frame, np.c_[rng.uniform(-0.5, 0.5, (800, 2)), rng.normal(0, 0.001, 800)])
    clutter = rng.uniform(-0.5, 1.5, (300, 3))
    n, d, inliers = geometry.fit_plane_ransac(np.r_[table, clutter])
    assert abs(abs(float(n @ normal)) - 1) < 1e-4 and abs(abs(d) - float(normal @ [0.3, 0.2, 0.7])) < 1e-3
    assert inliers[:800].mean() > 0.97 and inliers[800:].mean() < 0.05
    with pytest.raises(ValueError, match="at least 3 points"):
        geometry.fit_plane_ransac(np.zeros((2, 3)))


def test_table_frame_is_rigid_with_z_up_and_x_along_the_hint():
    frame = geometry.table_frame(np.array([1.0, 2.0, 3.0]), np.array([0, 0, 2.0]), np.array([1.0, 1.0, 0.5]))
    assert geometry.is_rigid(frame)
    np.testing.assert_allclose(frame[:3, 2], [0, 0, 1])
    np.testing.assert_allclose(frame[:3, 0], np.array([1, 1, 0]) / math.sqrt(2))
    with pytest.raises(ValueError, match="non-zero table normal"):
        geometry.table_frame(np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="not along the table normal"):
        geometry.table_frame(np.zeros(3), np.array([0, 0, 1.0]), np.array([0, 0, 3.0]))


def test_round_trip_files_rank_as_the_simulator(exported, grasp_selector, tmp_path):
    frames = exported.frames
    in_sim = grasp_selector.predict(exported.worker.env.unwrapped.render_views(camera_ids=None))
    assert in_sim.ranking == grasp_selector.predict(frames.item()).ranking
    exact = grasp_selector.predict_frames(read_frames(write_frames(tmp_path / "npy", frames, "npy")))
    assert [n for n, _ in exact.ranking] == [n for n, _ in in_sim.ranking] and exact.best == in_sim.best
    np.testing.assert_allclose([p for _, p in exact.ranking], [p for _, p in in_sim.ranking], atol=1e-5)
    np.testing.assert_allclose(exact.box_center, in_sim.box_center, atol=1e-5)
    # 16-bit PNG depth in 0.1 mm units: quantised, the same choice and box within a millimetre
    png = grasp_selector.predict_frames(read_frames(write_frames(tmp_path / "png", frames, "png16")))
    assert png.best == in_sim.best
    assert max(abs(a - dict(in_sim.ranking)[n]) for n, a in png.ranking) < 0.05
    assert np.linalg.norm(png.box_center - in_sim.box_center) < 1e-3
    assert np.linalg.norm(in_sim.box_center - frames.truth["box_center"]) < 0.01  # and it found the can


def test_frames_in_another_world_frame_give_the_same_choice_and_the_box_moved(exported, grasp_selector):
    frames, world_T_sim = exported.frames, rigid(3)
    ws = frames.workspace
    moved = Frames(
        frames.names,
        frames.rgb,
        frames.depth,
        frames.intrinsics,
        world_T_sim @ frames.world_T_cam,
        Workspace(
            geometry.transform_points(world_T_sim, ws.table_center[None])[0],
            world_T_sim[:3, :3] @ ws.table_normal,
            world_T_sim[:3, :3] @ ws.x_axis,
        ),
    )
    here, there = grasp_selector.predict_frames(frames), grasp_selector.predict_frames(moved)
    assert [n for n, _ in there.ranking] == [n for n, _ in here.ranking]
    np.testing.assert_allclose([p for _, p in there.ranking], [p for _, p in here.ranking], atol=1e-4)
    np.testing.assert_allclose(
        there.box_center, geometry.transform_points(world_T_sim, here.box_center[None])[0], atol=1e-4
    )
    np.testing.assert_allclose(there.world_T_box[:3, :3], world_T_sim[:3, :3] @ here.world_T_box[:3, :3], atol=1e-6)


def test_table_plane_fitted_from_depth_when_not_given(exported, tmp_path):
    folder = write_frames(tmp_path / "f", exported.frames, "npy")
    manifest = json.loads((folder / "frames.json").read_text())
    table = np.array(manifest["workspace"]["table_center"])
    manifest["workspace"] = {"table_center": (table + [0.0, 0.0, 0.05]).tolist()}  # 5 cm off, no normal
    (folder / "frames.json").write_text(json.dumps(manifest))
    fitted = read_frames(folder)
    assert fitted.workspace.plane_source == "ransac"
    assert np.degrees(np.arccos(fitted.workspace.table_normal @ [0, 0, 1])) < 1.0
    assert abs(fitted.workspace.table_center[2] - table[2]) < 0.003  # moved back onto the table


def test_views_of_other_sizes_are_resized_with_their_intrinsics(exported, tmp_path):
    folder = write_frames(tmp_path / "f", exported.frames, "npy")
    small = read_frames(folder, size=(64, 48))
    assert small.rgb.shape == (3, 48, 64, 3) and small.depth.shape == (3, 48, 64)
    np.testing.assert_allclose(small.intrinsics[0, 0], exported.frames.intrinsics[0, 0] * 0.5)
    np.testing.assert_allclose(small.intrinsics[0, 1], exported.frames.intrinsics[0, 1] * 48 / 128)
    # nearest sampling: every depth value is one of the original image's
    assert np.isin(small.depth[0], exported.frames.depth[0]).all()


def _break(folder, change):
    manifest = json.loads((folder / "frames.json").read_text())
    change(manifest)
    (folder / "frames.json").write_text(json.dumps(manifest))


def test_bad_frames_are_one_line_errors_naming_the_file(exported, tmp_path):
    good = write_frames(tmp_path / "good", exported.frames, "png16")
    cases = []

    def case(name, change, pattern):
        folder = write_frames(tmp_path / name, exported.frames, "png16")
        change(folder)
        cases.append((folder, pattern))

    case("gone", lambda f: (f / "frames.json").unlink(), r"frames\.json: no such file")
    case(
        "nocolor",
        lambda f: (f / "view0-rig-16-color.png").unlink(),
        r"view0-rig-16-color\.png \(views\[0\]\.color\): no such file",
    )
    zero = np.zeros((128, 128), np.uint16)
    case(
        "zero",
        lambda f: __import__("PIL.Image").Image.fromarray(zero).save(f / "view1-rig-20-depth.png"),
        r"view1-rig-20-depth\.png: depth has no readings",
    )
    case(
        "size",
        lambda f: _break(f, lambda m: m["views"][0]["intrinsics"].update(width=640)),
        r"view0-rig-16-color\.png: the image is 128 x 128 but views\[0\]\.intrinsics says width x height 640 x 128",
    )
    shear = np.eye(4)
    shear[0, 1] = 0.3
    case(
        "pose",
        lambda f: _break(f, lambda m: m["views"][2].update(world_T_cam=shear.tolist())),
        r"views\[2\]\.world_T_cam: expected a rigid 4 x 4 transform",
    )
    case(
        "unseen",
        lambda f: _break(f, lambda m: m["workspace"].update(table_center=[9.0, 9.0, 0.4])),
        r"workspace\.table_center: \[9\.0, 9\.0, 0\.4\] is in no camera's view",
    )
    case(
        "scale",
        lambda f: _break(f, lambda m: m["views"][0].pop("depth_scale")),
        r"views\[0\]\.depth_scale: expected metres per unit",
    )
    case("newer", lambda f: _break(f, lambda m: m.update(version=VERSION + 5)), r"version: expected 1")
    case(
        "focal",
        lambda f: _break(f, lambda m: m["views"][1]["intrinsics"].update(fx=0)),
        r"views\[1\]\.intrinsics\.fx: expected a focal length > 0",
    )
    for folder, pattern in cases:
        with pytest.raises(ConfigError, match=pattern) as err:
            read_frames(folder)
        assert "\n" not in str(err.value) and str(folder) in str(err.value), folder.name
    assert read_frames(good).names == exported.frames.names
    with pytest.raises(ConfigError, match="already exists"):
        write_frames(good, exported.frames)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]  # nothing half-written


def test_shipped_selectors_load_by_zoo_name_and_refuse_another_library(tmp_path):
    path = checkpoint_path("zoo:selector/grasp")
    assert path.name == "selector.pt" and path.is_file()
    card = json.loads((path.parent / "card.json").read_text())
    assert card["library"] == "grasp-30" and card["behaviors"] == 30 and len(card["vbes_commit"]) == 40
    assert 0.5 < card["validation"]["selection"] <= card["validation"]["oracle"] <= 1.0
    push = json.loads((checkpoint_path("zoo:selector/push").parent / "card.json").read_text())
    assert push["library"] == "push-zoo" and push["library_digest"]["digest"]
    with pytest.raises(ConfigError, match="not of 'push-scripted'"):
        Selector.load("zoo:selector/grasp", library="push-scripted")
    payload = load_checkpoint(path)
    payload["version"] = VERSION + 1
    newer = tmp_path / "newer.pt"
    torch.save(payload, newer)
    with pytest.raises(
        ConfigError, match=r"written by a newer vbes \(checkpoint format version 2; this vbes reads 1\)"
    ):
        load_checkpoint(newer)


def test_add_selector_writes_an_entry_with_its_card(tmp_path):
    run = checkpoint_path("zoo:selector/grasp").parent
    (tmp_path / "run").mkdir()
    for src, dst in (("selector.pt", "best.pt"), ("config.json", "config.json"), ("summary.json", "summary.json")):
        (tmp_path / "run" / dst).write_bytes((run / src).read_bytes())
    dest = add_selector(
        tmp_path / "run", "mine", "vbes train selector ...", "some stores", "a" * 40, zoo=tmp_path / "zoo"
    )
    card = json.loads((dest / "card.json").read_text())
    assert card["command"] == "vbes train selector ..." and card["vbes_commit"] == "a" * 40
    assert (dest / "selector.pt").read_bytes() == (run / "selector.pt").read_bytes()
    (tmp_path / "run" / "summary.json").unlink()
    with pytest.raises(ConfigError, match=r"not a finished vbes train selector run \(missing summary\.json\)"):
        add_selector(tmp_path / "run", "mine", "c", "d", zoo=tmp_path / "zoo")


def test_commands_export_and_predict_from_frames(tmp_path, capsys):
    out = tmp_path / "frames"
    assert cli.main(["scenes", "export", "--out", str(out), "--scene", "3", "--depth-format", "npy"]) == 0
    assert "3 views of can-s0-000" in capsys.readouterr().out
    picture = tmp_path / "p.png"
    argv = ["selector", "predict", "zoo:selector/grasp", "--frames", str(out), "--top", "4", "--picture", str(picture)]
    assert cli.main([*argv, "--json"]) == 0
    printed = capsys.readouterr().out.splitlines()
    record = json.loads(printed[-1])
    assert printed[0].startswith("box (detector+depth)") and len(record["ranking"]) == 30
    truth = json.loads((out / "frames.json").read_text())["truth"]["box_center"]
    assert np.linalg.norm(np.array(record["box_center"]) - truth) < 0.01
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["scenes", "export", "--out", str(out)]) == 2  # exists: refused, left whole
    assert "already exists" in capsys.readouterr().err and (out / "frames.json").is_file()
    assert cli.main(["selector", "predict", "zoo:selector/grasp", "--frames", str(tmp_path / "none")]) == 2
    assert "frames.json: no such file" in capsys.readouterr().err
