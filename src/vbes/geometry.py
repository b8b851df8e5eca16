"""All camera and rigid-transform math of vbes, written once.

Conventions (used everywhere in vbes):

* Units are metres and radians unless a name says ``_deg``.
* A transform ``a_T_b`` is a 4 x 4 homogeneous matrix that maps points expressed in frame
  ``b`` into frame ``a``: ``p_a = a_T_b @ p_b``. So ``world_T_cam`` is the camera pose.
* Camera frames follow OpenCV: x right, y down, z forward (along the optical axis). MuJoCo's
  cameras look along their -z with y up; :func:`mujoco_cam_to_opencv` converts.
* Pixel ``(u, v)`` = (column, row); the centre of the top-left pixel is at ``(0.5, 0.5)``,
  so a camera with ``cx = W / 2`` has its optical axis through the image centre.
* Depth images hold z-depth (distance along the optical axis), not ray length.

Every function accepts NumPy arrays with arbitrary leading batch dimensions where that
makes sense; the PyTorch versions for the selector are built on the same definitions.
"""

from __future__ import annotations

import math

import numpy as np

#: Rotation that turns a MuJoCo camera frame (x right, y up, -z forward) into OpenCV's.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole matrix K of a camera with vertical field of view ``fovy_deg`` (square pixels).

    This is the camera MuJoCo renders for a ``fovy`` camera: ``fy = (H / 2) / tan(fovy / 2)``
    and the principal point at the image centre.
    """
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4 x 4 rigid transform from a 3 x 3 rotation and a translation (batched)."""
    rotation = np.asarray(rotation, dtype=np.float64)
    translation = np.asarray(translation, dtype=np.float64)
    out = np.zeros(rotation.shape[:-2] + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def invert_transform(a_T_b: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform without a general matrix inverse (batched)."""
    rot = a_T_b[..., :3, :3]
    rot_t = np.swapaxes(rot, -1, -2)
    return make_transform(rot_t, -np.einsum("...ij,...j->...i", rot_t, a_T_b[..., :3, 3]))


def transform_points(a_T_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map ``N x 3`` points from frame b to frame a."""
    points_b = np.asarray(points_b, dtype=np.float64)
    return points_b @ a_T_b[:3, :3].T + a_T_b[:3, 3]


def is_rigid(a_T_b: np.ndarray, tol: float = 1e-5) -> bool:
    """True when ``a_T_b`` is a proper rigid transform (orthonormal, det +1, last row 0001)."""
    a_T_b = np.asarray(a_T_b, dtype=np.float64)
    if a_T_b.shape != (4, 4) or not np.all(np.isfinite(a_T_b)):
        return False
    rot = a_T_b[:3, :3]
    return bool(
        np.allclose(rot @ rot.T, np.eye(3), atol=tol)
        and abs(np.linalg.det(rot) - 1.0) < tol
        and np.allclose(a_T_b[3], [0.0, 0.0, 0.0, 1.0], atol=tol)
    )


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """``world_T_cam`` (OpenCV frame) of a camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that should appear up in the image (default +z; when the
    camera looks straight down, +x of the world is used so the result stays defined).
    """
    eye = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - eye
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    if abs(float(np.dot(forward, up))) > 1.0 - 1e-9:
        up = np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return make_transform(np.stack([right, down, forward], axis=1), eye)


def orbit_eye(lookat: np.ndarray, azimuth_deg: float, elevation_deg: float, distance: float) -> np.ndarray:
    """Position of a camera on a sphere around ``lookat``.

    Azimuth is measured in the world x-y plane from +x towards +y; elevation is the angle
    above the horizontal plane through ``lookat``.
    """
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    offset = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return np.asarray(lookat, dtype=np.float64) + distance * offset


def mujoco_cam_to_opencv(cam_xmat: np.ndarray, cam_xpos: np.ndarray) -> np.ndarray:
    """``world_T_cam`` (OpenCV) from MuJoCo's camera orientation matrix and position."""
    return make_transform(np.asarray(cam_xmat).reshape(3, 3) @ MJ_TO_CV, cam_xpos)


def opencv_to_mujoco_quat(world_T_cam: np.ndarray) -> np.ndarray:
    """MuJoCo camera quaternion (w, x, y, z) for an OpenCV ``world_T_cam``."""
    return matrix_to_quat(world_T_cam[:3, :3] @ MJ_TO_CV)


def project(K: np.ndarray, world_T_cam: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Project ``N x 3`` world points; returns ``N x 3`` of (u, v, z-depth)."""
    cam = transform_points(invert_transform(world_T_cam), points_world)
    z = cam[:, 2:3]
    safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
    uv = (cam @ np.asarray(K).T)[:, :2] / safe
    return np.concatenate([uv, z], axis=1)


def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) coordinates of every pixel centre, each ``H x W``."""
    v, u = np.meshgrid(np.arange(height) + 0.5, np.arange(width) + 0.5, indexing="ij")
    return u, v


def unproject_depth(
    depth: np.ndarray, K: np.ndarray, world_T_cam: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """World points (``N x 3``) of the pixels of a z-depth image (those in ``mask`` if given)."""
    u, v = pixel_grid(*depth.shape)
    sel = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        sel &= mask
    z = depth[sel].astype(np.float64)
    x = (u[sel] - K[0, 2]) / K[0, 0] * z
    y = (v[sel] - K[1, 2]) / K[1, 1] * z
    return transform_points(world_T_cam, np.stack([x, y, z], axis=1))


def mirror_y_transform(y0: float) -> np.ndarray:
    """The reflection ``y -> 2 y0 - y`` through the vertical x-z plane at ``y = y0`` (4 x 4;
    not rigid: its determinant is -1)."""
    m = np.diag([1.0, -1.0, 1.0, 1.0])
    m[1, 3] = 2.0 * y0
    return m


def mirror_views_y(
    rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, world_T_cam: np.ndarray, y0: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Posed views ``S x H x W (x 3)`` of the scene mirrored through the plane ``y = y0``, exactly:
    each image flipped left-right, ``cx -> W - cx``, and the pose ``M @ world_T_cam @ F`` with
    ``M`` the world reflection and ``F`` the flip of the camera's x axis (so the pose stays a
    rotation). A world point ``p`` seen at ``(u, v, z)`` is seen at ``(W - u, v, z)`` as ``M p``."""
    width = depth.shape[-1]
    flip_x = np.diag([-1.0, 1.0, 1.0, 1.0])
    poses = mirror_y_transform(y0) @ np.asarray(world_T_cam, dtype=np.float64) @ flip_x
    k = np.array(K, dtype=np.float64, copy=True)
    k[..., 0, 2] = width - k[..., 0, 2]
    rgb_m = np.ascontiguousarray(np.asarray(rgb)[..., ::-1, :])
    depth_m = np.ascontiguousarray(np.asarray(depth)[..., ::-1])
    return rgb_m, depth_m, k.astype(np.asarray(K).dtype), poses.astype(np.asarray(world_T_cam).dtype)


def quarter_turn_z(center: np.ndarray, quarter_turns: int) -> np.ndarray:
    """The rigid turn by ``quarter_turns`` x 90 degrees (counter-clockwise seen from above)
    about the vertical axis through ``center`` (4 x 4; exact: entries 0, +-1)."""
    c, s = ((1, 0), (0, 1), (-1, 0), (0, -1))[quarter_turns % 4]
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = np.asarray(center, dtype=np.float64) * [1.0, 1.0, 0.0]
    return make_transform(rotation, p - rotation @ p)


def turn_views_z(world_T_cam: np.ndarray, center: np.ndarray, quarter_turns: int) -> np.ndarray:
    """Poses ``S x 4 x 4`` of the same images as views of the world turned by ``quarter_turns``
    x 90 degrees about the vertical through ``center``: ``T @ world_T_cam`` (a world point ``p``
    seen at ``(u, v, z)`` is seen there as ``T p``; intrinsics and images stay)."""
    turn = quarter_turn_z(center, quarter_turns)
    return (turn @ np.asarray(world_T_cam, dtype=np.float64)).astype(np.asarray(world_T_cam).dtype)


def box_corners(center: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """The 8 corners (``8 x 3``) of an axis-aligned box."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return np.asarray(center, dtype=np.float64) + signs * np.asarray(half_extents)


def project_box(K: np.ndarray, world_T_cam: np.ndarray, center: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """Image rectangle ``[u_min, v_min, u_max, v_max]`` covering a projected 3D box."""
    uvz = project(K, world_T_cam, box_corners(center, half_extents))
    return np.concatenate([uvz[:, :2].min(axis=0), uvz[:, :2].max(axis=0)])


def matrix_to_quat(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(rot, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); the quaternion need not be unit."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def gripper_rotation(yaw: float, elevation: float, roll: float = 0.0) -> np.ndarray:
    """World orientation of a gripper whose approach axis (its local +x) points along
    ``yaw`` in the x-y plane and ``elevation`` below the horizontal, rolled by ``roll``
    about that axis. ``elevation = pi/2`` is a top-down grasp; the fingers close along
    the gripper's local y.
    """
    return rot_z(yaw) @ rot_y(elevation) @ rot_x(roll)


def gripper_angles(rotation: np.ndarray) -> tuple[float, float, float]:
    """(yaw, elevation, roll) of a gripper rotation; inverse of :func:`gripper_rotation`.

    Near ``elevation = pi/2`` yaw and roll turn about (almost) the same axis; there yaw is
    read from the finger axis and roll is what remains.
    """
    r = np.asarray(rotation, dtype=np.float64)
    approach = r[:, 0]
    elevation = math.asin(float(np.clip(-approach[2], -1.0, 1.0)))
    if math.cos(elevation) > 0.05:  # below ~87 deg the approach axis defines yaw robustly
        yaw = math.atan2(approach[1], approach[0])
    else:
        y_axis = r[:, 1]
        yaw = math.atan2(-y_axis[0], y_axis[1])
    local = (rot_z(yaw) @ rot_y(elevation)).T @ r
    roll = math.atan2(local[2, 1], local[1, 1])
    return yaw, elevation, roll


def angle_between_rotations(r1: np.ndarray, r2: np.ndarray) -> float:
    """Geodesic angle (radians) between two rotation matrices."""
    cos = (np.trace(np.asarray(r1).T @ np.asarray(r2)) - 1.0) / 2.0
    return math.acos(float(np.clip(cos, -1.0, 1.0)))


def rotation_vector(rot: np.ndarray) -> np.ndarray:
    """Axis times angle (radians, 0..pi) of a rotation matrix: the rotation error an IK step
    turns by."""
    quat = matrix_to_quat(rot)
    if quat[0] < 0:
        quat = -quat
    sin_half = float(np.linalg.norm(quat[1:]))
    if sin_half < 1e-12:
        return np.zeros(3)
    return quat[1:] / sin_half * (2.0 * math.atan2(sin_half, float(quat[0])))


def point_on_segment(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Where ``point``'s nearest point on the segment ``a``-``b`` lies (0 at ``a``, 1 at ``b``)
    and how far ``point`` is from it (metres)."""
    ab, ap = np.asarray(b, float) - a, np.asarray(point, float) - a
    t = float(np.clip(ap @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return t, float(np.linalg.norm(ap - t * ab))


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def resize_intrinsics(K: np.ndarray, size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """Intrinsics of the same camera after resizing its image from ``size`` to ``new_size``
    (both ``(width, height)``): focal lengths and principal point scale with each axis, so a
    point's pixel ``(u, v)`` maps to ``(u * sx, v * sy)`` (pixel centres at half-integers)."""
    sx, sy = new_size[0] / size[0], new_size[1] / size[1]
    out = np.array(K, dtype=np.float64, copy=True)
    out[..., 0, :] *= sx
    out[..., 1, :] *= sy
    return out


def distort_normalized(x: np.ndarray, y: np.ndarray, coeffs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brown-Conrady distortion (OpenCV's order k1, k2, p1, p2[, k3]) of normalized image
    coordinates ``x = X / Z``, ``y = Y / Z``: where a lens puts the ray of an ideal pinhole."""
    c = np.zeros(5)
    c[: len(coeffs)] = coeffs
    k1, k2, p1, p2, k3 = c
    r2 = x * x + y * y
    radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort_map(K: np.ndarray, coeffs: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """For each pixel of the undistorted (pinhole ``K``) image, the integer (row, column) of the
    distorted image that holds its ray (nearest pixel, clipped to the image), each ``H x W``.
    Nearest sampling keeps depth values real (no averaging across an edge)."""
    u, v = pixel_grid(height, width)
    xd, yd = distort_normalized((u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.asarray(coeffs, float))
    col = np.clip(np.floor(xd * K[0, 0] + K[0, 2]), 0, width - 1).astype(np.int64)
    row = np.clip(np.floor(yd * K[1, 1] + K[1, 2]), 0, height - 1).astype(np.int64)
    return row, col


def fit_plane_ransac(
    points: np.ndarray, threshold: float = 0.005, iterations: int = 200, seed: int = 0
) -> tuple[np.ndarray, float, np.ndarray]:
    """The dominant plane of ``N x 3`` points: unit normal ``n`` and offset ``d`` with
    ``n . p = d`` on the plane, and the inlier mask (points within ``threshold`` metres),
    refined by a least-squares fit to the inliers. Raises ValueError with fewer than 3 points."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise ValueError(f"expected at least 3 points to fit a plane, got {len(pts)}")
    rng = np.random.default_rng(seed)
    best = np.zeros(len(pts), dtype=bool)
    for _ in range(iterations):
        a, b, c = pts[rng.choice(len(pts), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            continue
        n /= norm
        inliers = np.abs((pts - a) @ n) < threshold
        if inliers.sum() > best.sum():
            best = inliers
    if best.sum() < 3:
        raise ValueError("no plane: the points are (nearly) collinear")
    centroid = pts[best].mean(axis=0)
    normal = np.linalg.svd(pts[best] - centroid, full_matrices=False)[2][-1]
    inliers = np.abs((pts - centroid) @ normal) < threshold
    return normal, float(normal @ centroid), inliers


def table_frame(center: np.ndarray, normal: np.ndarray, x_axis: np.ndarray | None = None) -> np.ndarray:
    """``world_T_table``: origin at the table-top ``center``, z along the table's ``normal``
    (up), x along ``x_axis`` projected onto the table (default: the world's x, or its y when the
    normal is nearly along x). Raises ValueError for a zero normal or an x axis along it."""
    z = np.asarray(normal, dtype=np.float64)
    if not np.isfinite(z).all() or np.linalg.norm(z) < 1e-9:
        raise ValueError(f"expected a non-zero table normal, got {z.tolist()}")
    z = z / np.linalg.norm(z)
    hint = np.array([1.0, 0.0, 0.0]) if x_axis is None else np.asarray(x_axis, dtype=np.float64)
    if x_axis is None and abs(z[0]) > 0.9:
        hint = np.array([0.0, 1.0, 0.0])
    x = hint - (hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        raise ValueError(f"expected an x axis not along the table normal, got {hint.tolist()}")
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), center)
