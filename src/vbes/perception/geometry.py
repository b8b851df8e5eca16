"""All batched camera and voxel-grid math of the selector, in PyTorch, written once.

The conventions are those of :mod:`vbes.geometry` (metres; ``a_T_b`` maps frame b into a;
OpenCV cameras: x right, y down, z forward; pixel centres at ``+0.5``; z-depth images), so
a point goes through the numpy and the torch functions alike. Tensors are named
``B x S x C x Z x Y x X`` (batch, views, channels, then the grid's z, y, x axes): a grid's
last three axes index world z, y and x, so the ``(x, y, z)`` sample coordinates of
``torch.nn.functional.grid_sample`` address them directly.

The ops the selector is built from:

* :func:`unproject_depth`, :func:`project`: pixels <-> world points.
* :func:`voxelize`: scatter points (and per-point values) into a :class:`VoxelGrid`.
* :func:`lift_views`: per view a visibility-aware grid: occupied (a surface point of that view
  falls in the voxel), free (the voxel centre lies in front of the depth surface along its
  pixel's ray) or unseen (neither), with the mean colour of the voxel's surface points.
* :func:`fuse_views`: valid-mask weighted mean over any number of views.
* :func:`project_grid`: sample a 3D grid along a query camera's rays at D depth planes.
* :func:`crop`: trilinear resampling of a fixed-size box around a 3D centre.
* :func:`image_crops`: per view, the square image window that a fixed-size ball around a 3D
  centre covers, resampled to a fixed pixel size (the 2D-feature ablation's input).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import Tensor
from torch.profiler import record_function

from vbes.perception import kernels


def invert_transform(a_T_b: Tensor) -> Tensor:
    """Inverse of rigid transforms ``[..., 4, 4]`` without a general matrix inverse."""
    rot_t = a_T_b[..., :3, :3].transpose(-1, -2)
    out = torch.zeros_like(a_T_b)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -(rot_t @ a_T_b[..., :3, 3:4])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def transform_points(a_T_b: Tensor, points_b: Tensor) -> Tensor:
    """Map points ``[..., N, 3]`` from frame b to frame a with transforms ``[..., 4, 4]``."""
    return points_b @ a_T_b[..., :3, :3].transpose(-1, -2) + a_T_b[..., None, :3, 3]


def project(K: Tensor, world_T_cam: Tensor, points_world: Tensor) -> Tensor:
    """Project world points ``[..., N, 3]``; returns ``[..., N, 3]`` of (u, v, z-depth)."""
    cam = transform_points(invert_transform(world_T_cam), points_world)
    z = cam[..., 2:3]
    safe = torch.where(z.abs() < 1e-12, torch.full_like(z, 1e-12), z)
    uv = (cam @ K.transpose(-1, -2))[..., :2] / safe
    return torch.cat([uv, z], dim=-1)


def pixel_grid(height: int, width: int, device: torch.device | None = None) -> tuple[Tensor, Tensor]:
    """(u, v) coordinates of every pixel centre, each ``H x W``."""
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=torch.float32) + 0.5,
        torch.arange(width, device=device, dtype=torch.float32) + 0.5,
        indexing="ij",
    )
    return u, v


def camera_rays(K: Tensor, height: int, width: int) -> Tensor:
    """Camera-frame points at z = 1 through every pixel centre: ``[..., H*W, 3]``."""
    u, v = pixel_grid(height, width, K.device)
    fx, fy = K[..., 0, 0, None], K[..., 1, 1, None]
    cx, cy = K[..., 0, 2, None], K[..., 1, 2, None]
    x = (u.reshape(-1) - cx) / fx
    y = (v.reshape(-1) - cy) / fy
    return torch.stack([x, y, torch.ones_like(x)], dim=-1)


def unproject_depth(depth: Tensor, K: Tensor, world_T_cam: Tensor) -> tuple[Tensor, Tensor]:
    """World points of every pixel of z-depth images ``[..., H, W]``.

    Returns points ``[..., H*W, 3]`` (row-major pixel order, as :func:`vbes.geometry.unproject_depth`)
    and a mask ``[..., H*W]`` of the pixels with a finite, positive depth.
    """
    h, w = depth.shape[-2:]
    cached = K.device.type == "cpu" and depth.device.type == "cpu" and kernels.current().camera_cache
    key = None
    if cached and depth.is_contiguous() and not depth.requires_grad:
        # The same tensor's images unprojected again (inference's depth fit after its lift,
        # on a view of the lift's tensor): the last result, keyed by the tensor it views (held,
        # so its id cannot be reused), the part of it and its version (an in-place change misses).
        base = depth if depth._base is None else depth._base
        raw = torch.cat([K.reshape(-1, 9), world_T_cam.reshape(-1, 16)], dim=1).numpy().tobytes()
        key = (id(base), depth.storage_offset(), depth.numel(), h, w, depth._version, raw)
        last = _LAST_UNPROJECTION[:]  # one read: another thread may replace it meanwhile
        if last and last[0] == key:
            points, valid = last[2:]
            return points.reshape(*depth.shape[:-2], h * w, 3), valid.reshape(*depth.shape[:-2], h * w)
    z = depth.reshape(*depth.shape[:-2], h * w)
    valid = torch.isfinite(z) & (z > 0)
    z = torch.where(valid, z, torch.zeros_like(z))
    if cached:
        (rays,) = _per_camera(K, world_T_cam, ("rays", h, w), lambda k, t: (camera_rays(k, h, w),))
    else:
        rays = camera_rays(K, h, w)
    points = transform_points(world_T_cam, rays * z[..., None])
    if key is not None:
        _LAST_UNPROJECTION[:] = [key, base, points, valid]
    return points, valid


#: ``[key, the tensor keyed, points, valid]`` of the last cached unprojection (empty before the first).
_LAST_UNPROJECTION: list = []


def is_rigid(a_T_b: Tensor, tol: float = 1e-4) -> Tensor:
    """Per transform ``[..., 4, 4]``: orthonormal rotation with det +1, last row 0 0 0 1, finite."""
    rot = a_T_b[..., :3, :3].double()
    eye = torch.eye(3, dtype=torch.float64, device=a_T_b.device)
    finite = torch.isfinite(a_T_b).flatten(-2).all(-1)
    ortho = ((rot @ rot.transpose(-1, -2) - eye).abs() <= tol).flatten(-2).all(-1)
    det = (torch.linalg.det(torch.nan_to_num(rot)) - 1.0).abs() <= tol
    last = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=a_T_b.dtype, device=a_T_b.device)
    bottom = ((a_T_b[..., 3, :] - last).abs() <= tol).all(-1)
    return finite & ortho & det & bottom


def scale_intrinsics(K: Tensor, sx: float, sy: float) -> Tensor:
    """Intrinsics of the same camera after resizing its image by ``sx`` x ``sy``."""
    scale = torch.tensor([sx, sy, 1.0], dtype=K.dtype, device=K.device)
    return K * scale[:, None]


@dataclass(frozen=True)
class VoxelGrid:
    """A world-aligned box cut into ``shape = (Z, Y, X)`` cells (the tensor layout).

    ``lo`` and ``hi`` are the world (x, y, z) corners of the box. Cell ``(k, j, i)`` spans
    ``lo + (i, j, k) * voxel_size`` to the next multiple; its centre is half a cell further.
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    shape: tuple[int, int, int]

    @staticmethod
    def around(center: tuple[float, ...], extent: tuple[float, ...], shape: tuple[int, int, int]) -> VoxelGrid:
        """Grid of ``extent`` metres (x, y, z) centred at ``center``."""
        lo = tuple(float(c - e / 2) for c, e in zip(center, extent, strict=True))
        hi = tuple(float(c + e / 2) for c, e in zip(center, extent, strict=True))
        return VoxelGrid(lo, hi, tuple(int(s) for s in shape))  # type: ignore[arg-type]

    @property
    def counts_xyz(self) -> tuple[int, int, int]:
        return self.shape[2], self.shape[1], self.shape[0]

    @property
    def voxel_size(self) -> tuple[float, float, float]:
        """Cell size along x, y, z (metres)."""
        return tuple((h - lo) / n for lo, h, n in zip(self.lo, self.hi, self.counts_xyz, strict=True))  # type: ignore[return-value]

    @property
    def num_voxels(self) -> int:
        return self.shape[0] * self.shape[1] * self.shape[2]

    def coarsen(self, factor: int) -> VoxelGrid:
        """The same box with ``factor`` times fewer cells per axis."""
        if any(s % factor for s in self.shape):
            raise ValueError(f"grid shape {self.shape} is not divisible by {factor}")
        return VoxelGrid(self.lo, self.hi, tuple(s // factor for s in self.shape))  # type: ignore[arg-type]

    def _lo_size(self, ref: Tensor) -> tuple[Tensor, Tensor]:
        lo = torch.tensor(self.lo, dtype=ref.dtype, device=ref.device)
        size = torch.tensor(self.voxel_size, dtype=ref.dtype, device=ref.device)
        return lo, size

    def centers(self, device: torch.device | None = None) -> Tensor:
        """World (x, y, z) of every cell centre: ``[Z, Y, X, 3]``."""
        axes = [
            lo + (torch.arange(n, device=device, dtype=torch.float32) + 0.5) * s
            for lo, n, s in zip(self.lo, self.counts_xyz, self.voxel_size, strict=True)
        ]
        z, y, x = torch.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
        return torch.stack([x, y, z], dim=-1)

    def normalize(self, points: Tensor) -> Tensor:
        """World points ``[..., 3]`` -> grid_sample coordinates (align_corners=False): -1 and +1
        are the box faces, cell centres are at ``(2 i + 1) / n - 1``."""
        lo = torch.tensor(self.lo, dtype=points.dtype, device=points.device)
        hi = torch.tensor(self.hi, dtype=points.dtype, device=points.device)
        return (points - lo) / (hi - lo) * 2.0 - 1.0

    def linear_index(self, points: Tensor) -> tuple[Tensor, Tensor]:
        """Flat cell index ``k * Y * X + j * X + i`` of points ``[..., 3]`` (0 outside) and an
        inside mask."""
        lo, size = self._lo_size(points)
        if kernels.current().lean_voxelize and self.num_voxels < 2**24:  # float32 counts the cells exactly
            f = torch.floor((points - lo) / size)
            fx, fy, fz = f.unbind(-1)
            nx, ny, nz = self.counts_xyz
            inside = (fx >= 0) & (fx < nx) & (fy >= 0) & (fy < ny) & (fz >= 0) & (fz < nz)
            return torch.where(inside, (fz * ny + fy) * nx + fx, 0.0).long(), inside
        ijk = torch.floor((points - lo) / size).long()
        n = torch.tensor(self.counts_xyz, device=points.device)
        inside = ((ijk >= 0) & (ijk < n)).all(-1)
        ijk = torch.where(inside[..., None], ijk, torch.zeros_like(ijk))
        return (ijk[..., 2] * self.shape[1] + ijk[..., 1]) * self.shape[2] + ijk[..., 0], inside

    def sample(self, grid: Tensor, points: Tensor) -> Tensor:
        """Trilinear samples of ``grid [B, C, Z, Y, X]`` at world points ``[B, ..., 3]`` (zeros outside):
        ``[B, C, ...]``."""
        b, shape = points.shape[0], points.shape[1:-1]
        coords = self.normalize(points).reshape(b, 1, 1, -1, 3)
        out = nnf.grid_sample(grid, coords, mode="bilinear", padding_mode="zeros", align_corners=False)
        return out.reshape(b, grid.shape[1], *shape)


def voxelize(
    points: Tensor, valid: Tensor, grid: VoxelGrid, values: Tensor | None = None
) -> tuple[Tensor, Tensor | None]:
    """Scatter points ``[..., N, 3]`` (those in ``valid [..., N]``) into ``grid``.

    Returns the point count per cell ``[..., 1, Z, Y, X]`` and, with ``values [..., N, C]``,
    their per-cell sum ``[..., C, Z, Y, X]`` (differentiable with respect to ``values``).
    """
    if not kernels.current().lean_voxelize:
        return _voxelize_masked(points, valid, grid, values)
    lead = points.shape[:-2]
    n_items = math.prod(lead)
    cells = n_items * grid.num_voxels
    index, inside = grid.linear_index(points)
    offset = torch.arange(n_items, device=points.device)[:, None] * grid.num_voxels
    # Points left out go to one spare cell past the end (no boolean indexing: no copies).
    flat = torch.where((inside & valid).reshape(n_items, -1), index.reshape(n_items, -1) + offset, cells)
    flat = flat.reshape(-1)
    counts = torch.zeros(cells + 1, device=points.device)
    counts = counts.index_add_(0, flat, torch.ones_like(flat, dtype=counts.dtype))
    counts = counts[:cells].reshape(*lead, 1, *grid.shape)
    if values is None:
        return counts, None
    c = values.shape[-1]
    sums = torch.zeros(cells + 1, c, dtype=values.dtype, device=values.device).index_add(0, flat, values.reshape(-1, c))
    sums = sums[:cells].reshape(*lead, *grid.shape, c).movedim(-1, len(lead))
    return counts, sums


def _voxelize_masked(
    points: Tensor, valid: Tensor, grid: VoxelGrid, values: Tensor | None
) -> tuple[Tensor, Tensor | None]:
    """:func:`voxelize` as it ran before ``lean_voxelize``: the kept points copied out first."""
    lead = points.shape[:-2]
    n_items = math.prod(lead)
    index, inside = grid.linear_index(points)
    keep = (inside & valid).reshape(n_items, -1)
    offset = torch.arange(n_items, device=points.device)[:, None] * grid.num_voxels
    flat = (index.reshape(n_items, -1) + offset)[keep]
    counts = torch.zeros(n_items * grid.num_voxels, device=points.device)
    counts = counts.index_add(0, flat, torch.ones_like(flat, dtype=counts.dtype))
    counts = counts.reshape(*lead, 1, *grid.shape)
    if values is None:
        return counts, None
    c = values.shape[-1]
    src = values.reshape(n_items, -1, c)[keep]
    sums = torch.zeros(n_items * grid.num_voxels, c, dtype=values.dtype, device=values.device).index_add(0, flat, src)
    sums = sums.reshape(*lead, *grid.shape, c).movedim(-1, len(lead))
    return counts, sums


@dataclass
class Lifted:
    """Per-view grids from :func:`lift_views`, ``B x S x . x Z x Y x X``."""

    occupied: Tensor
    """1 where a surface point of the view falls in the cell."""
    free: Tensor
    """1 where the cell centre lies in front of the view's depth surface (and is not occupied)."""
    features: Tensor
    """Mean per-pixel features (colour) of the surface points in the cell, 0 elsewhere."""

    @property
    def observed(self) -> Tensor:
        """1 where the view says something about the cell (occupied or free)."""
        return torch.clamp(self.occupied + self.free, max=1.0)

    def stacked(self) -> Tensor:
        """The network input per view: ``[occupancy, occupancy * features, free]``."""
        return torch.cat([self.occupied, self.features, self.free], dim=2)


def surface_tolerance(grid: VoxelGrid) -> float:
    """Band around the depth surface that is neither free nor (by the depth test) occupied:
    half a cell diagonal, so a cell the surface cuts is never called free."""
    return 0.5 * math.sqrt(sum(s * s for s in grid.voxel_size))


class CameraCache:
    """What a view's lift computes from its camera alone, kept per camera (least recently used
    out first, past ``max_bytes``): the ray of every pixel and, per grid, the pixel and z-depth
    of every cell centre. A fixed rig (the simulator's, a calibrated real one) pays for it once
    per camera; the depth images, which change with every scene, are all the lift reads after."""

    def __init__(self, max_bytes: int = 256 * 2**20):
        self.max_bytes = max_bytes
        self.bytes = 0
        self._entries: OrderedDict[tuple, tuple[Tensor, ...]] = OrderedDict()
        self._lock = threading.Lock()  # threads of one process (e.g. a server's) share it

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self.bytes = 0

    def get(self, key: tuple, build: Callable[[], tuple[Tensor, ...]]) -> tuple[Tensor, ...]:
        """The entry of ``key``, built by ``build()`` where it is not kept."""
        with self._lock:
            found = self._entries.get(key)
            if found is not None:
                self._entries.move_to_end(key)
                return found
        built = build()
        with self._lock:
            if key not in self._entries:
                self._entries[key] = built
                self.bytes += sum(t.numel() * t.element_size() for t in built)
            while self.bytes > self.max_bytes and len(self._entries) > 1:
                _, dropped = self._entries.popitem(last=False)
                self.bytes -= sum(t.numel() * t.element_size() for t in dropped)
        return built


#: The camera geometry of the lifts of this process.
CAMERAS = CameraCache()


def _per_camera(
    K: Tensor, world_T_cam: Tensor, tag: tuple, build: Callable[[Tensor, Tensor], tuple[Tensor, ...]]
) -> tuple[Tensor, ...]:
    """``build(K [3, 3], world_T_cam [4, 4])`` of each camera of ``K [..., 3, 3]``, from
    :data:`CAMERAS` where it is there, stacked back to the cameras' leading shape."""
    lead = K.shape[:-2]
    ks, ts = K.reshape(-1, 3, 3), world_T_cam.reshape(-1, 4, 4)
    raw = torch.cat([ks.flatten(1), ts.flatten(1)], dim=1).numpy()
    parts = [
        CAMERAS.get((tag, raw[i].tobytes(), str(K.dtype)), lambda i=i: build(ks[i], ts[i])) for i in range(ks.shape[0])
    ]
    return tuple(torch.stack(column).reshape(*lead, *column[0].shape) for column in zip(*parts, strict=True))


def _cell_pixels(K: Tensor, world_T_cam: Tensor, grid: VoxelGrid, h: int, w: int) -> tuple[Tensor, Tensor, Tensor]:
    """Per cell centre of ``grid``: the flat index of the pixel it projects into (0 outside the
    image), its z-depth and whether it projects inside the image and in front of the camera;
    each ``[..., Z*Y*X]``."""

    def pixels(k: Tensor, t: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        centers = grid.centers(k.device).reshape(*([1] * (k.dim() - 2)), -1, 3).to(k.dtype)
        u, v, z = project(k, t, centers.expand(*k.shape[:-2], -1, -1)).unbind(-1)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (z > 1e-6)
        col = torch.clamp(torch.floor(u), 0, w - 1).long()
        row = torch.clamp(torch.floor(v), 0, h - 1).long()
        return row * w + col, z, inside

    if K.device.type == "cpu" and kernels.current().camera_cache:
        return _per_camera(K, world_T_cam, ("cells", grid, h, w), pixels)  # type: ignore[return-value]
    return pixels(K, world_T_cam)


def lift_views(
    depth: Tensor,
    K: Tensor,
    world_T_cam: Tensor,
    grid: VoxelGrid,
    features: Tensor | None = None,
    tolerance: float | None = None,
) -> Lifted:
    """Visibility-aware lift of each view into ``grid``.

    ``depth [B, S, H, W]``, ``K [B, S, 3, 3]``, ``world_T_cam [B, S, 4, 4]``, optional per-pixel
    ``features [B, S, C, H, W]`` (colour in [0, 1], or 2D CNN features at image resolution).
    A cell is *occupied* when a surface point of the view falls in it, *free* when its centre
    projects inside the image with a z-depth smaller than the depth there minus ``tolerance``
    (it lies between the camera and the surface), *unseen* otherwise.
    """
    with record_function("vbes/lift"):
        b, s, h, w = depth.shape
        points, valid = unproject_depth(depth, K, world_T_cam)
        values = None if features is None else features.flatten(-2).transpose(-1, -2)
        counts, sums = voxelize(points, valid, grid, values)
        occupied = (counts > 0).to(depth.dtype)
        if sums is None:
            feats = torch.zeros(b, s, 0, *grid.shape, dtype=depth.dtype, device=depth.device)
        else:
            feats = sums / counts.clamp(min=1.0)
        index, z, inside = _cell_pixels(K, world_T_cam, grid, h, w)
        surface = torch.gather(depth.reshape(b, s, h * w), 2, index)
        tol = surface_tolerance(grid) if tolerance is None else tolerance
        surface = torch.where(torch.isfinite(surface) & (surface > 0), surface, torch.full_like(surface, math.inf))
        free = (inside & (z < surface - tol)).to(depth.dtype).reshape(b, s, 1, *grid.shape)
        free = free * (1.0 - occupied)
        return Lifted(occupied=occupied, free=free, features=feats)


def occupancy_target(depth: Tensor, K: Tensor, world_T_cam: Tensor, grid: VoxelGrid) -> tuple[Tensor, Tensor]:
    """Occupancy from all views of each item: ``occupied, free`` each ``[B, 1, Z, Y, X]``.

    Occupied: a surface point of any view falls in the cell (the voxelised point clouds); free:
    some view sees through the cell and none puts a surface point in it.
    """
    lifted = lift_views(depth, K, world_T_cam, grid)
    occupied = lifted.occupied.amax(dim=1)
    free = lifted.free.amax(dim=1) * (1.0 - occupied)
    return occupied, free


def fuse_views(values: Tensor, weights: Tensor, view_mask: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """Weighted mean over views: ``values [B, S, C, ...]``, ``weights [B, S, 1, ...]``, optional
    ``view_mask [B, S]`` (0 drops a padded view). Returns ``[B, C, ...]`` (0 where no view
    has weight) and the summed weight ``[B, 1, ...]``."""
    if view_mask is not None:
        weights = weights * view_mask.reshape(*view_mask.shape, *([1] * (weights.dim() - 2)))
    total = weights.sum(dim=1)
    fused = (values * weights).sum(dim=1) / total.clamp(min=1e-6)
    return fused, total


def grid_depth_range(grid: VoxelGrid, world_T_cam: Tensor, min_depth: float = 0.05) -> tuple[Tensor, Tensor]:
    """Nearest and farthest z-depth of the grid's corners seen from cameras ``[B, 4, 4]``."""
    corners = torch.tensor(
        [
            [x, y, z]
            for x in (grid.lo[0], grid.hi[0])
            for y in (grid.lo[1], grid.hi[1])
            for z in (grid.lo[2], grid.hi[2])
        ],
        dtype=world_T_cam.dtype,
        device=world_T_cam.device,
    )
    z = transform_points(invert_transform(world_T_cam), corners.expand(world_T_cam.shape[0], -1, -1))[..., 2]
    near = z.amin(-1).clamp(min=min_depth)
    return near, torch.maximum(z.amax(-1), near + 1e-3)


def ray_points(
    K: Tensor,
    world_T_cam: Tensor,
    image_size: tuple[int, int],
    out_size: tuple[int, int],
    near: Tensor,
    far: Tensor,
    planes: int,
) -> Tensor:
    """World points of ``planes`` z-depth planes (evenly from ``near`` to ``far``, per camera)
    through the pixel centres of an ``out_size`` (h, w) image of cameras ``K [B, 3, 3]`` whose
    native images are ``image_size`` (H, W): ``[B, D, h, w, 3]``."""
    (big_h, big_w), (h, w) = image_size, out_size
    k_small = scale_intrinsics(K, w / big_w, h / big_h)
    rays = camera_rays(k_small, h, w)  # B x hw x 3
    frac = torch.linspace(0.0, 1.0, planes, device=K.device, dtype=K.dtype)
    depths = near[:, None] + (far - near)[:, None] * frac  # B x D
    cam = rays[:, None] * depths[:, :, None, None]  # B x D x hw x 3
    world = transform_points(world_T_cam[:, None], cam)
    return world.reshape(K.shape[0], planes, h, w, 3)


def project_grid(
    volume: Tensor,
    grid: VoxelGrid,
    K: Tensor,
    world_T_cam: Tensor,
    image_size: tuple[int, int],
    out_size: tuple[int, int],
    planes: int,
    near: Tensor | None = None,
    far: Tensor | None = None,
) -> Tensor:
    """Sample ``volume [B, C, Z, Y, X]`` along the rays of query cameras: ``[B, C, D, h, w]``.

    Depth planes run from ``near`` to ``far`` (default: the grid's depth range in each camera).
    """
    if near is None or far is None:
        near, far = grid_depth_range(grid, world_T_cam)
    pts = ray_points(K, world_T_cam, image_size, out_size, near, far, planes)
    return grid.sample(volume, pts)


def crop_points(centers: Tensor, size: tuple[float, float, float], out: tuple[int, int, int]) -> Tensor:
    """World sample points of an axis-aligned box of ``size`` (x, y, z metres) around
    ``centers [B, 3]``, cut into ``out = (Z, Y, X)`` cells, at the cell centres: ``[B, Z, Y, X, 3]``."""
    offsets = VoxelGrid.around((0.0, 0.0, 0.0), size, out).centers(centers.device).to(centers.dtype)
    return centers[:, None, None, None, :] + offsets


def crop(
    volume: Tensor, grid: VoxelGrid, centers: Tensor, size: tuple[float, float, float], out: tuple[int, int, int]
) -> Tensor:
    """Trilinear crop of ``volume [B, C, Z, Y, X]`` (on ``grid``) to a fixed-size box around each
    of ``centers [B, 3]``: ``[B, C, *out]`` (zeros where the box leaves the grid)."""
    with record_function("vbes/crop"):
        return grid.sample(volume, crop_points(centers, size, out))


def image_crops(
    images: Tensor, K: Tensor, world_T_cam: Tensor, centers: Tensor, size: float, out: int
) -> tuple[Tensor, Tensor]:
    """Bilinear crops ``[B, S, C, out, out]`` of ``images [B, S, C, H, W]``: in each view the
    square window centred on the projection of ``centers [B, 3]`` whose side is what ``size``
    metres span at the centre's depth (``fx * size / z`` pixels wide), so a crop shows the same
    stretch of the scene from every distance. Also returns the centres' depths ``[B, S]``
    (zeros outside the image)."""
    with record_function("vbes/crop"):
        b, s, c, h, w = images.shape
        uvz = project(K, world_T_cam, centers[:, None, None, :].expand(b, s, 1, 3))[:, :, 0]  # B x S x 3
        z = uvz[..., 2].clamp(min=1e-3)
        half_u = 0.5 * K[..., 0, 0] * size / z  # pixels, B x S
        half_v = 0.5 * K[..., 1, 1] * size / z
        steps = (torch.arange(out, device=images.device, dtype=images.dtype) + 0.5) / out * 2.0 - 1.0  # -1..1
        u = uvz[..., 0, None] + steps * half_u[..., None]  # B x S x out
        v = uvz[..., 1, None] + steps * half_v[..., None]
        gx = (u / w * 2.0 - 1.0)[:, :, None, :].expand(b, s, out, out)  # align_corners=False pixel frame
        gy = (v / h * 2.0 - 1.0)[:, :, :, None].expand(b, s, out, out)
        grid = torch.stack([gx, gy], dim=-1).reshape(b * s, out, out, 2)
        crops = nnf.grid_sample(images.reshape(b * s, c, h, w), grid, mode="bilinear", align_corners=False)
        return crops.reshape(b, s, c, out, out), uvz[..., 2]
