"""The speed-ups of vbes.perception.kernels change speed, not results: every one of them
against the code it replaced (the REFERENCE kernels), and the camera cache's bookkeeping."""

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from test_perception import GRID, TABLE_Z, scene_views, t
from vbes.bench.selector import compare_kernels, format_kernels
from vbes.config import ConfigError
from vbes.perception import geometry as tg
from vbes.perception import kernels
from vbes.perception.detector import Boxes, nms, refine_with_depth
from vbes.perception.grnn import GRNN, GRNNConfig

TODAY = kernels.Kernels()
FIELDS = list(TODAY.__dataclass_fields__)


@pytest.fixture(autouse=True)
def _empty_cache():
    tg.CAMERAS.clear()
    yield
    tg.CAMERAS.clear()


def test_reference_turns_every_speed_up_off_and_using_restores():
    assert all(getattr(TODAY, f) for f in TODAY.__dataclass_fields__)
    assert not any(getattr(kernels.REFERENCE, f) for f in TODAY.__dataclass_fields__)
    with pytest.raises(RuntimeError), kernels.using(kernels.REFERENCE):
        assert kernels.current() == kernels.REFERENCE
        raise RuntimeError("leaves the block")
    assert kernels.current() == TODAY


def test_lift_is_bitwise_the_reference_and_fills_the_camera_cache():
    rgb, depth, K, pose = scene_views(4, seed=5)
    depth[1, :5] = np.inf  # pixels without depth
    depth[2, :, :3] = 0.0
    args = (t(depth)[None], t(K)[None], t(pose)[None], GRID)
    feats = t(rgb).permute(0, 3, 1, 2)[None] / 255.0
    with kernels.using(kernels.REFERENCE):
        ref = tg.lift_views(*args, features=feats)
    assert len(tg.CAMERAS) == 0  # the reference caches nothing
    for _ in range(2):  # a miss, then a hit
        new = tg.lift_views(*args, features=feats)
        for a, b in zip(ref.stacked().unbind(2), new.stacked().unbind(2), strict=True):
            assert torch.equal(a, b)
    assert len(tg.CAMERAS) == 8  # 4 cameras x (pixel rays, cell pixels)
    assert ref.occupied.sum() > 50 and ref.free.sum() > 50  # the scene is in the grid


def test_lean_voxelize_matches_the_masked_voxelize():
    rng = np.random.default_rng(3)
    pts = t(rng.uniform(-0.3, 0.3, size=(2, 3, 400, 3)) + [0, 0, TABLE_Z + 0.08])  # some outside
    valid = torch.as_tensor(rng.random((2, 3, 400)) < 0.8)
    vals = t(rng.normal(size=(2, 3, 400, 4)))
    new = tg.voxelize(pts, valid, GRID, vals)
    with kernels.using(kernels.REFERENCE):
        ref = tg.voxelize(pts, valid, GRID, vals)
    assert torch.equal(new[0], ref[0])
    torch.testing.assert_close(new[1], ref[1], rtol=0, atol=1e-6)
    assert 0 < float(new[0].sum()) < float(valid.sum())  # points outside the grid are left out


def test_camera_cache_drops_the_least_recently_used_past_its_bytes():
    cache = tg.CameraCache(max_bytes=3 * 400)  # three entries of 100 float32
    built = []

    def build(name: str):
        def make():
            built.append(name)
            return (torch.zeros(100),)

        return make

    a = cache.get(("a",), build("a"))
    cache.get(("b",), build("b"))
    cache.get(("c",), build("c"))
    assert cache.get(("a",), build("a")) is a  # a hit: built once, now the most recent
    cache.get(("d",), build("d"))  # over the bytes: b, the least recently used, goes
    assert built == ["a", "b", "c", "d"] and len(cache) == 3 and cache.bytes == 1200
    cache.get(("b",), build("b"))
    assert built[-1] == "b"
    cache.clear()
    assert len(cache) == 0 and cache.bytes == 0


def test_cached_cameras_are_told_apart_by_every_number():
    _, depth, K, pose = scene_views(2, seed=1)
    moved = pose.copy()
    moved[:, 0, 3] += 1e-6  # one coordinate of the position, in the last digits
    d = t(depth)[None]
    a = tg.lift_views(d, t(K)[None], t(pose)[None], GRID)
    b = tg.lift_views(d, t(K)[None], t(moved)[None], GRID)
    with kernels.using(kernels.REFERENCE):
        ref = tg.lift_views(d, t(K)[None], t(moved)[None], GRID)
    assert len(tg.CAMERAS) == 8
    assert torch.equal(b.free, ref.free) and torch.equal(b.occupied, ref.occupied)
    assert a.occupied.shape == b.occupied.shape


def test_array_nms_keeps_the_reference_boxes():
    rng = np.random.default_rng(0)
    for _ in range(20):
        n = int(rng.integers(1, 40))
        c = t(rng.uniform(-0.2, 0.2, size=(n, 3)))
        h = t(rng.uniform(0.02, 0.15, size=(n, 3)))
        s = t(rng.random(n))
        with kernels.using(kernels.REFERENCE):
            ref = nms(c, h, s, 0.3)
        assert torch.equal(nms(c, h, s, 0.3), ref)


def test_depth_refinement_with_array_boxes_is_the_reference():
    _, depth, K, pose = scene_views(3, seed=2)
    region = tg.VoxelGrid.around((0.0, 0.0, TABLE_Z + 0.1), (0.5, 0.5, 0.3), (8, 16, 16))
    boxes = Boxes(
        np.array([[0.0, 0.01, TABLE_Z + 0.04], [0.2, 0.2, TABLE_Z + 0.05], [-0.01, 0.0, TABLE_Z + 0.05]], np.float32),
        np.full((3, 3), 0.03, np.float32),
        np.array([0.9, 0.5, 0.4], np.float32),
    )
    args = (boxes, t(depth), t(K), t(pose), region, TABLE_Z)
    new = refine_with_depth(*args)
    with kernels.using(kernels.REFERENCE):
        ref = refine_with_depth(*args)
    np.testing.assert_array_equal(new.center, ref.center)
    np.testing.assert_array_equal(new.half_extents, ref.half_extents)
    assert not np.array_equal(new.center[0], boxes.center[0])  # the box on the object was refitted
    np.testing.assert_array_equal(new.center[1], boxes.center[1])  # the one off it was kept


def test_channels_last_encoder_gives_the_reference_features_and_gradients():
    torch.manual_seed(0)
    grnn = GRNN(GRID, GRNNConfig(channels=(8, 16, 16), feature_dim=8))
    rgb, depth, K, pose = scene_views(3, seed=4)
    x = grnn.lift(t(rgb).permute(0, 3, 1, 2)[None] / 255.0, t(depth)[None], t(K)[None], t(pose)[None])[0][:, 0]
    outs = []
    for k in (kernels.REFERENCE, TODAY):
        grnn.zero_grad()
        with kernels.using(k):
            y = grnn.encoder(x)
        (y * torch.linspace(-1, 1, y.numel()).reshape(y.shape)).sum().backward()
        outs.append((y.detach().contiguous(), grnn.encoder.out.weight.grad.clone()))
    torch.testing.assert_close(outs[1][0], outs[0][0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(outs[1][1], outs[0][1], rtol=1e-4, atol=1e-6)


def test_the_environment_picks_the_kernels_and_refuses_unknown_names():
    assert kernels.from_environment("") == TODAY and kernels.from_environment("all") == TODAY
    assert kernels.from_environment("reference") == kernels.REFERENCE
    only = kernels.from_environment("channels_last, fused_adam")
    assert only.channels_last and only.fused_adam and not (only.camera_cache or only.lean_voxelize)
    with pytest.raises(ConfigError, match=r"VBES_KERNELS: expected .* got \['fast'\]"):
        kernels.from_environment("channels_last,fast")


def test_bad_kernels_in_the_environment_is_a_one_line_error(tmp_path):
    env = {**os.environ, "VBES_KERNELS": "nonsense", "MUJOCO_GL": "egl"}
    cmd = [sys.executable, "-m", "vbes", "bench", "selector", "--preset", "tiny", "--compare"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert done.returncode != 0
    lines = [ln for ln in done.stderr.splitlines() if ln.strip() and not ln.startswith("USDT")]
    assert lines == [
        "vbes: error: VBES_KERNELS: expected all, reference or speed-ups of " + str(FIELDS) + ", got ['nonsense']"
    ]


def test_compare_bench_reports_both_kernels_and_equal_results():
    result = compare_kernels("tiny", steps=1, rounds=1, scenes=1)
    names = [r["name"] for r in result["rows"]]
    assert names[0].startswith("training step") and all(n.startswith("inference, 3 views") for n in names[1:])
    for r in result["rows"]:
        assert r["reference"] > 0 and r["today"] > 0 and r["flops"] > 0
    assert result["loss_diff"] < 1e-4 and result["prob_diff"] < 1e-4 and result["box_diff"] < 1e-5
    text = format_kernels(result)
    assert "training samples/s:" in text and text.count("% ->") == 3


def test_unprojecting_the_same_images_again_reuses_the_result_until_they_change():
    _, depth, K, pose = scene_views(2, seed=6)
    d, k, p = t(depth)[None], t(K)[None], t(pose)[None]
    first = tg.unproject_depth(d, k, p)
    again = tg.unproject_depth(d[0], k[0], p[0])  # a view of the same tensor: reused
    assert again[0].data_ptr() == first[0].data_ptr() and again[0].shape == (2, depth[0].size, 3)
    copy = tg.unproject_depth(d.clone(), k, p)  # another tensor: computed
    assert copy[0].data_ptr() != first[0].data_ptr() and torch.equal(copy[0], first[0])
    d[0, 0, 0, 0] = 0.0  # in place: the version changes, so does the result
    changed = tg.unproject_depth(d, k, p)
    assert not changed[1][0, 0, 0] and first[1][0, 0, 0]
    with kernels.using(kernels.REFERENCE):
        ref = tg.unproject_depth(d, k, p)
    assert torch.equal(ref[0], changed[0]) and torch.equal(ref[1], changed[1])


def test_camera_cache_keeps_one_right_entry_per_key_under_threads():
    from concurrent.futures import ThreadPoolExecutor

    cache = tg.CameraCache(max_bytes=50 * 400)
    with ThreadPoolExecutor(8) as pool:
        got = list(pool.map(lambda i: cache.get((i % 40,), lambda: (torch.full((100,), float(i % 40)),)), range(400)))
    assert all(float(g[0][0]) == i % 40 for i, g in enumerate(got))  # each key its own entry
    assert len(cache) == 40 and cache.bytes == 40 * 400
