"""The selector's batched 3D geometry, GRNN, heads and detector against plain numpy references
(vbes.geometry where it has one, loops and analytic scenes otherwise)."""

import math

import numpy as np
import pytest
import torch

from vbes import geometry
from vbes.perception import geometry as tg
from vbes.perception.detector import (
    Boxes,
    DetectorConfig,
    box_from_depth,
    box_iou,
    decode,
    detector_loss,
    detector_targets,
    nms,
    refine_with_depth,
)
from vbes.perception.grnn import GRNN, GRNNConfig
from vbes.perception.heads import balanced_bce

torch.set_num_threads(1)

TABLE_Z = 0.4


def t(a) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a), dtype=torch.float32)


def cameras(n: int, seed: int = 0, size: tuple[int, int] = (48, 64)):
    """n cameras around the point (0, 0, TABLE_Z), 0.6-0.9 m away."""
    rng = np.random.default_rng(seed)
    h, w = size
    out = []
    for _ in range(n):
        eye = geometry.orbit_eye([0, 0, TABLE_Z], rng.uniform(0, 360), rng.uniform(25, 70), rng.uniform(0.6, 0.9))
        out.append((geometry.intrinsics_from_fovy(rng.uniform(40, 60), w, h), geometry.look_at(eye, [0, 0, TABLE_Z])))
    return out


def raycast(K, pose, size, box_lo, box_hi, table_z=TABLE_Z):
    """Independent renderer: z-depth and colour of an axis-aligned box on an infinite table
    plane (slab-method ray/box intersection); table white, box faces coloured by axis."""
    h, w = size
    u, v = geometry.pixel_grid(h, w)
    dirs_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)  # z = 1
    dirs = dirs_cam @ pose[:3, :3].T
    origin = pose[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        s_table = (table_z - origin[2]) / dirs[..., 2]
        t1 = (np.asarray(box_lo) - origin) / dirs
        t2 = (np.asarray(box_hi) - origin) / dirs
    t_near = np.minimum(t1, t2).max(-1)
    t_far = np.maximum(t1, t2).min(-1)
    hit_box = (t_near <= t_far) & (t_near > 0)
    s_table = np.where(s_table > 0, s_table, np.inf)
    s = np.where(hit_box & (t_near < s_table), t_near, s_table)
    depth = np.where(np.isfinite(s), s, 50.0).astype(np.float32)  # s is z-depth: the ray has z = 1
    rgb = np.full((h, w, 3), 230, dtype=np.uint8)
    on_box = hit_box & (t_near < s_table)
    axis = np.argmax(np.stack([t1, t2]).min(0) == t_near[..., None], -1)
    rgb[on_box] = np.array([[200, 40, 40], [40, 200, 40], [40, 40, 200]], dtype=np.uint8)[axis[on_box]]
    return depth, rgb


def scene_views(n: int, seed: int = 0, size=(48, 64), box=((-0.05, -0.03, TABLE_Z), (0.045, 0.055, TABLE_Z + 0.085))):
    cams = cameras(n, seed, size)
    depth, rgb = zip(*(raycast(K, pose, size, *box) for K, pose in cams), strict=True)
    K = np.stack([c[0] for c in cams])
    pose = np.stack([c[1] for c in cams])
    return np.stack(rgb), np.stack(depth), K, pose


GRID = tg.VoxelGrid.around((0.0, 0.0, TABLE_Z + 0.07), (0.32, 0.32, 0.16), (8, 16, 16))


def test_transforms_and_projection_match_numpy():
    (K, pose), *_ = cameras(3, seed=1)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 0.2, size=(40, 3)) + [0, 0, TABLE_Z]
    np.testing.assert_allclose(tg.invert_transform(t(pose)).numpy(), geometry.invert_transform(pose), atol=1e-6)
    np.testing.assert_allclose(
        tg.project(t(K), t(pose), t(pts)).numpy(), geometry.project(K, pose, pts), rtol=1e-5, atol=1e-4
    )
    # batched over leading dimensions: two cameras at once
    (K2, pose2) = cameras(2, seed=5)[1]
    both = tg.project(t(np.stack([K, K2])), t(np.stack([pose, pose2])), t(np.stack([pts, pts])))
    np.testing.assert_allclose(both[1].numpy(), geometry.project(K2, pose2, pts), rtol=1e-5, atol=1e-4)


def test_unprojected_pixels_project_back_onto_their_pixels():
    (K, pose), *_ = cameras(1, seed=2)
    depth = np.random.default_rng(0).uniform(0.3, 1.2, size=(48, 64)).astype(np.float32)
    depth[5, 7] = np.nan
    depth[6, 7] = 0.0
    points, valid = tg.unproject_depth(t(depth), t(K), t(pose))
    ref = geometry.unproject_depth(depth, K, pose)
    assert int(valid.sum()) == len(ref) == 48 * 64 - 2
    np.testing.assert_allclose(points[valid].numpy(), ref, atol=1e-5)
    uvz = tg.project(t(K), t(pose), points[valid])
    u, v = geometry.pixel_grid(48, 64)
    keep = valid.numpy()
    np.testing.assert_allclose(uvz[:, 0].numpy(), u.reshape(-1)[keep], atol=1e-3)
    np.testing.assert_allclose(uvz[:, 1].numpy(), v.reshape(-1)[keep], atol=1e-3)
    np.testing.assert_allclose(uvz[:, 2].numpy(), depth.reshape(-1)[keep], rtol=1e-5)


def test_is_rigid_refuses_scaled_sheared_and_non_finite_transforms():
    _, pose = cameras(1)[0]
    bad = [pose.copy() for _ in range(4)]
    bad[0][:3, :3] *= 1.01
    bad[1][3, 0] = 0.1
    bad[2][0, 3] = np.nan
    bad[3][:3, 0] *= -1  # a reflection: orthonormal, det -1
    flags = tg.is_rigid(t(np.stack([pose, *bad]))).tolist()
    assert flags == [True, False, False, False, False]
    assert flags == [geometry.is_rigid(p) for p in (pose, *bad)]


def test_voxelize_counts_and_sums_match_numpy():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.2, 0.2, size=(2, 500, 3)) + [0, 0, TABLE_Z + 0.08]
    vals = rng.normal(size=(2, 500, 2))
    valid = rng.random((2, 500)) < 0.9
    counts, sums = tg.voxelize(t(pts), torch.as_tensor(valid), GRID, t(vals))
    for b in range(2):
        ijk = np.floor((pts[b] - GRID.lo) / GRID.voxel_size).astype(int)
        ok = valid[b] & np.all((ijk >= 0) & (ijk < GRID.counts_xyz), axis=1)
        ref_c = np.zeros(GRID.shape)
        ref_s = np.zeros((2, *GRID.shape))
        np.add.at(ref_c, (ijk[ok, 2], ijk[ok, 1], ijk[ok, 0]), 1)
        for c in range(2):
            np.add.at(ref_s[c], (ijk[ok, 2], ijk[ok, 1], ijk[ok, 0]), vals[b, ok, c])
        np.testing.assert_array_equal(counts[b, 0].numpy(), ref_c)
        np.testing.assert_allclose(sums[b].numpy(), ref_s, atol=1e-5)
    assert 0 < counts.sum() < 1000  # some points fall outside the grid


def lift_reference(rgb, depth, K, pose, grid, tol):
    """Per-cell loop: occupied = holds a surface point; free = centre in front of the surface
    seen at its pixel; colour = mean colour of the cell's surface points."""
    h, w = depth.shape
    pts = geometry.unproject_depth(depth, K, pose)
    colours = rgb.reshape(-1, 3)[(np.isfinite(depth) & (depth > 0)).reshape(-1)] / 255.0
    ijk = np.floor((pts - grid.lo) / grid.voxel_size).astype(int)
    inside = np.all((ijk >= 0) & (ijk < grid.counts_xyz), axis=1)
    occ = np.zeros(grid.shape, bool)
    col_sum = np.zeros((*grid.shape, 3))
    col_n = np.zeros(grid.shape)
    for (i, j, k), c in zip(ijk[inside], colours[inside], strict=True):
        occ[k, j, i] = True
        col_sum[k, j, i] += c
        col_n[k, j, i] += 1
    free = np.zeros(grid.shape, bool)
    centres = grid.centers().numpy().reshape(-1, 3)
    for n, (u, v, z) in enumerate(geometry.project(K, pose, centres)):
        if 0 <= u < w and 0 <= v < h and z > 0:
            free.reshape(-1)[n] = z < depth[int(v), int(u)] - tol
    free &= ~occ
    return occ, free, col_sum / np.maximum(col_n, 1)[..., None]


def test_lift_matches_a_per_cell_reference_on_a_box_on_a_table():
    rgb, depth, K, pose = scene_views(2, seed=4)
    lifted = tg.lift_views(t(depth)[None], t(K)[None], t(pose)[None], GRID, t(rgb).permute(0, 3, 1, 2)[None] / 255.0)
    tol = tg.surface_tolerance(GRID)
    for s in range(2):
        occ, free, colour = lift_reference(rgb[s], depth[s], K[s], pose[s], GRID, tol)
        np.testing.assert_array_equal(lifted.occupied[0, s, 0].numpy() > 0, occ)
        np.testing.assert_array_equal(lifted.free[0, s, 0].numpy() > 0, free)
        np.testing.assert_allclose(lifted.features[0, s].permute(1, 2, 3, 0).numpy(), colour, atol=1e-5)
        assert occ.sum() > 20 and free.sum() > 100 and (~occ & ~free).sum() > 100
    # the network input: [occupancy, occupancy * rgb, free]
    stacked = lifted.stacked()
    assert stacked.shape == (1, 2, 5, *GRID.shape)
    occupied, free = tg.occupancy_target(t(depth)[None], t(K)[None], t(pose)[None], GRID)
    np.testing.assert_array_equal(occupied[0, 0].numpy(), lifted.occupied[0].amax(0)[0].numpy())
    assert not (occupied * free).any()


def test_lift_of_a_plane_seen_from_above():
    """A camera 1 m above a plane at the middle of a cell layer: that layer occupied where the
    image covers it, the layers above free, those below unseen, cells outside the image unseen."""
    grid = tg.VoxelGrid.around((0.0, 0.0, 0.0), (0.8, 0.8, 0.4), (8, 16, 16))  # 5 cm cells, layer 4 is [0, 5] cm
    K = geometry.intrinsics_from_fovy(20.0, 32, 32)  # footprint +-0.17 m: the grid's edges are outside the image
    pose = geometry.look_at([0, 0, 1.0], [0, 0, 0])
    depth = np.full((1, 1, 32, 32), 1.0 - 0.025, dtype=np.float32)
    lifted = tg.lift_views(t(depth), t(K)[None, None], t(pose)[None, None], grid)
    occ, free = lifted.occupied[0, 0, 0].numpy(), lifted.free[0, 0, 0].numpy()
    half_fov = math.tan(math.radians(10.0))
    centres = grid.centers().numpy()
    in_image = np.all(np.abs(centres[..., :2]) < half_fov * (1.0 - centres[..., 2:3]), axis=-1)
    assert occ[4].any() and not occ[:4].any() and not occ[5:].any()
    np.testing.assert_array_equal(free[5:] > 0, in_image[5:])
    assert not free[:5].any()
    assert not in_image[:, 0, 0].any() and not occ[:, 0, 0].any() and not free[:, 0, 0].any()


def test_fusion_is_the_valid_weighted_mean():
    rng = np.random.default_rng(5)
    values = rng.normal(size=(2, 3, 4, 2, 3, 3))
    weights = (rng.random((2, 3, 1, 2, 3, 3)) < 0.5) * rng.uniform(0.5, 2.0, (2, 3, 1, 2, 3, 3))
    weights[:, :, :, 0, 0, 0] = 0.0  # a cell no view sees
    mask = np.array([[1, 1, 0], [1, 1, 1]], dtype=np.float32)
    fused, total = tg.fuse_views(t(values), t(weights), t(mask))
    w = weights * mask[:, :, None, None, None, None]
    ref = (values * w).sum(1) / np.maximum(w.sum(1), 1e-6)
    np.testing.assert_allclose(fused.numpy(), ref, atol=1e-5)
    np.testing.assert_allclose(total.numpy(), w.sum(1), atol=1e-6)
    assert np.all(fused[:, :, 0, 0, 0].numpy() == 0)


def linear_field(grid, coeff, offset):
    """``[1, 1, Z, Y, X]`` grid holding coeff . p + offset at every cell centre."""
    return (grid.centers() @ t(coeff) + offset)[None, None]


def test_crop_of_a_linear_field_is_exact_and_zero_outside():
    coeff, offset = np.array([1.5, -2.0, 3.0]), 0.25
    volume = linear_field(GRID, coeff, offset)
    center = np.array([0.01, -0.02, TABLE_Z + 0.07])
    size, out = (0.1, 0.08, 0.06), (3, 4, 5)
    crop = tg.crop(volume, GRID, t(center)[None], size, out)[0, 0].numpy()
    # cell centres of the crop box, computed here: centre + ((i + 0.5) / n - 0.5) * size
    ax = [center[a] + ((np.arange(n) + 0.5) / n - 0.5) * size[a] for a, n in enumerate((5, 4, 3))]
    z, y, x = np.meshgrid(ax[2], ax[1], ax[0], indexing="ij")
    np.testing.assert_allclose(crop, coeff[0] * x + coeff[1] * y + coeff[2] * z + offset, atol=1e-5)
    far = tg.crop(volume, GRID, t([[1.0, 1.0, 1.0]]), size, out)
    assert float(far.abs().max()) == 0.0


def test_project_grid_samples_the_field_along_the_query_rays():
    coeff, offset = np.array([0.5, 1.0, -2.0]), 1.0
    volume = linear_field(GRID, coeff, offset)
    K, pose = cameras(1, seed=6, size=(64, 64))[0]
    near, far, planes, (h, w) = 0.55, 0.75, 5, (8, 8)
    out = tg.project_grid(volume, GRID, t(K)[None], t(pose)[None], (64, 64), (h, w), planes, t([near]), t([far]))
    assert out.shape == (1, 1, planes, h, w)
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    u, v = (cols + 0.5) * 64 / w, (rows + 0.5) * 64 / h
    lo = np.array(GRID.lo) + np.array(GRID.voxel_size) / 2
    hi = np.array(GRID.hi) - np.array(GRID.voxel_size) / 2
    checked = 0
    for d, z in enumerate(np.linspace(near, far, planes)):
        cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, np.full_like(u, z)], -1)
        world = geometry.transform_points(pose, cam.reshape(-1, 3)).reshape(h, w, 3)
        interior = np.all((world > lo) & (world < hi), axis=-1)
        np.testing.assert_allclose(out[0, 0, d].numpy()[interior], (world @ coeff + offset)[interior], atol=1e-4)
        checked += interior.sum()
    assert checked > 20
    # default planes span the grid: its corners' nearest and farthest z-depth in the camera
    n0, f0 = tg.grid_depth_range(GRID, t(pose)[None])
    corners = geometry.box_corners(np.add(GRID.lo, GRID.hi) / 2, np.subtract(GRID.hi, GRID.lo) / 2)
    zs = geometry.project(K, pose, corners)[:, 2]
    assert float(n0) == pytest.approx(zs.min(), abs=1e-5) and float(f0) == pytest.approx(zs.max(), abs=1e-5)


@pytest.mark.parametrize("fusion", ["input", "features"])
def test_grnn_gives_unit_features_on_the_grid_and_is_differentiable(fusion):
    rgb, depth, K, pose = scene_views(2, seed=7)
    config = GRNNConfig(channels=(4, 8, 8), feature_dim=6, up_levels=2, fusion=fusion)
    net = GRNN(GRID, config)
    image = (t(rgb).permute(0, 3, 1, 2)[None] / 255.0).requires_grad_(True)
    scene = net(image, t(depth)[None], t(K)[None], t(pose)[None])
    assert scene.features.shape == (1, 6, 4, 8, 8) and scene.grid.shape == (4, 8, 8)
    norms = scene.features.norm(dim=1)
    assert torch.allclose(norms[norms > 0], torch.ones(()), atol=1e-5) and (norms > 0).float().mean() > 0.5
    scene.features[:, 0].sum().backward()
    assert net.encoder.down[0][0].weight.grad.abs().sum() > 0
    assert image.grad.abs().sum() > 0  # colour (or a 2D encoder's features) is trained through the lift


def test_box_iou_and_nms():
    c = t([[0, 0, 0], [0.5, 0, 0], [3, 0, 0]])
    h = t([[0.5, 0.5, 0.5]] * 3)
    iou = box_iou(c, h, c, h).numpy()
    np.testing.assert_allclose(np.diag(iou), 1.0)
    assert iou[0, 1] == pytest.approx(0.5 / 1.5)  # overlap of 0.5 x 1 x 1 over a union of 1.5
    assert iou[0, 2] == 0.0
    kept = nms(c, h, t([0.9, 0.95, 0.1]), iou=0.25).tolist()
    assert kept == [1, 2]


def test_detector_decodes_its_own_targets_to_the_true_box():
    config = DetectorConfig()
    center = t([[0.013, -0.021, TABLE_Z + 0.05]])
    half = t([[0.04, 0.06, 0.05]])
    positive, offset = detector_targets(GRID, center, half, config.positive_radius)
    assert 1 <= int(positive.sum()) <= 27
    out = torch.cat(
        [
            torch.where(positive > 0, 10.0, -10.0),
            offset,
            torch.log(half / config.size_ref)[:, :, None, None, None].expand(-1, -1, *GRID.shape),
        ],
        dim=1,
    )
    (boxes,) = decode(out, GRID, config)
    np.testing.assert_allclose(boxes.center[0], center[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(boxes.half_extents[0], half[0].numpy(), atol=1e-5)
    assert len(boxes.center) == 1  # the other positives are suppressed
    perfect = detector_loss(out, GRID, center, half, config)
    worse = detector_loss(out.roll(3, dims=-1), GRID, center, half, config)
    assert float(perfect) < 0.01 < float(worse)


def test_balanced_bce_weighs_both_classes_equally():
    logits = t([[2.0, -1.0, 0.5, 3.0]])
    pos, neg = t([[1, 0, 0, 0]]), t([[0, 1, 1, 0]])
    sp = lambda x: math.log1p(math.exp(-x))  # noqa: E731  -log sigmoid
    expected = sp(2.0) + (sp(1.0) + sp(-0.5)) / 2
    assert float(balanced_bce(logits, pos, neg)) == pytest.approx(expected, rel=1e-5)


def test_classical_box_from_depth_recovers_a_box_on_the_table():
    lo, hi = (-0.05, -0.03, TABLE_Z), (0.04, 0.06, TABLE_Z + 0.08)
    _, depth, K, pose = scene_views(3, seed=8, size=(96, 96), box=(lo, hi))
    # a few stray points floating elsewhere (first in raster order): the larger cluster wins
    u, v, z = geometry.project(K[0], pose[0], np.array([[0.1, -0.12, TABLE_Z + 0.015]]))[0]
    depth[0, int(v) : int(v) + 2, int(u) : int(u) + 2] = z
    found = box_from_depth(t(depth), t(K), t(pose), GRID, TABLE_Z)
    true_c, true_h = (np.add(lo, hi) / 2)[None], (np.subtract(hi, lo) / 2)[None]
    iou = float(box_iou(t(found.center), t(found.half_extents), t(true_c), t(true_h))[0, 0])
    assert iou > 0.8
    empty = box_from_depth(t(np.full_like(depth, 50.0)), t(K), t(pose), GRID, TABLE_Z)
    assert empty is None
    # refining detections: a box 1.5 cm off and too small (grown, it still covers the object) snaps
    # onto the points; the stray cluster
    # is outside every grown box but its own; a box over empty table stays as it was
    guesses = Boxes(
        np.array([true_c[0] + [0.015, -0.015, 0.01], [0.1, -0.12, TABLE_Z + 0.015], [-0.2, 0.2, TABLE_Z + 0.05]]),
        np.array([true_h[0] * 0.8, [0.01, 0.01, 0.01], [0.02, 0.02, 0.02]]),
        np.array([0.9, 0.5, 0.2]),
    )
    refined = refine_with_depth(guesses, t(depth), t(K), t(pose), GRID, TABLE_Z)
    iou = box_iou(t(refined.center), t(refined.half_extents), t(true_c), t(true_h))[:, 0]
    before = box_iou(t(guesses.center[:1]), t(guesses.half_extents[:1]), t(true_c), t(true_h))[0, 0]
    assert float(iou[0]) > 0.8 > float(before) and float(iou[1]) == 0.0
    np.testing.assert_allclose(refined.center[0], found.center[0], atol=1e-6)
    np.testing.assert_array_equal(refined.center[2], guesses.center[2])
    np.testing.assert_array_equal(refined.score, guesses.score)
    # a long thin object (a knife, 0.24 m) whose detection covers only one end gets its whole
    # extent, which the grown box alone (0.03 m per side) could not reach
    lo, hi = (-0.12, -0.015, TABLE_Z), (0.12, 0.015, TABLE_Z + 0.03)
    _, depth, K, pose = scene_views(4, seed=3, size=(96, 96), box=(lo, hi))
    true_c, true_h = (np.add(lo, hi) / 2)[None], (np.subtract(hi, lo) / 2)[None]
    end = Boxes(np.array([[-0.09, 0.0, TABLE_Z + 0.015]]), np.array([[0.03, 0.015, 0.015]]), np.ones(1))
    whole = refine_with_depth(end, t(depth), t(K), t(pose), GRID, TABLE_Z)
    iou = float(box_iou(t(whole.center), t(whole.half_extents), t(true_c), t(true_h))[0, 0])
    assert iou > 0.8 and whole.half_extents[0, 0] > 0.11


@pytest.mark.parametrize("batch", [1, 2])
def test_conv3d_matches_torch_conv3d_values_and_gradients(batch):
    from vbes.perception.grnn import Conv3d

    torch.manual_seed(0)
    for kernel, stride, padding in ((3, 1, 1), (4, 2, 1), (1, 1, 0), (3, 2, (1, 0, 2))):
        conv = Conv3d(5, 7, kernel, stride=stride, padding=padding)
        x = torch.randn(batch, 5, 8, 12, 10, requires_grad=True)
        ours = conv(x)
        ref = torch.nn.functional.conv3d(x, conv.weight, conv.bias, stride, padding)
        torch.testing.assert_close(ours, ref, rtol=1e-4, atol=1e-5)
        g_ours = torch.autograd.grad(ours.square().sum(), (x, conv.weight))
        g_ref = torch.autograd.grad(ref.square().sum(), (x, conv.weight))
        for a, b in zip(g_ours, g_ref, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
