"""Pinhole-camera helpers: intrinsics, projection, depth conversion, MuJoCo frames.

Frames and conventions used throughout ``mv_bench``:

* World frame W: z up, metres.
* Camera OPTICAL frame C (OpenCV convention): origin at the camera centre,
  +z along the optical axis into the scene, +x to the right of the image,
  +y DOWN the image. ``T_WC`` is the 4x4 homogeneous pose of C in W, so
  ``T_WC[:3, 3]`` is the camera centre in W and ``T_WC[:3, 2]`` the optical axis.
* MuJoCo camera frame: +x right, +y UP, and the camera looks along its -z.
  :data:`MUJOCO_TO_OPTICAL` converts between the two.
* Pixels: ``u`` grows to the right (image column), ``v`` grows DOWN (image row),
  and row 0 is the TOP of the image. Pixel ``(i, j)`` (column ``i``, row ``j``)
  covers the continuous square ``[i, i+1) x [j, j+1)``, so its centre is at
  ``(i + 0.5, j + 0.5)``. The principal point of :func:`camera_intrinsics` is the
  image centre ``(width/2, height/2)``, which is where MuJoCo puts it. Images
  read raw from MuJoCo's OpenGL buffer (and robosuite's default
  ``IMAGE_CONVENTION = "opengl"``) are stored bottom row first and must be
  flipped vertically (robosuite's ``"opencv"`` convention) to match.
* Depth ``z``: metric distance along the optical axis (the camera-frame z
  coordinate) in metres, not the Euclidean length of the ray.
"""
import numba
import numpy as np

# R_optical = R_mujoco_cam @ MUJOCO_TO_OPTICAL: x is shared, y flips (up -> down),
# z flips (MuJoCo looks along -z, the optical frame looks along +z).
MUJOCO_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])
MUJOCO_TO_OPTICAL.setflags(write=False)


def check_rigid_transform(T, name="T", atol=1e-6):
    """Validate a 4x4 homogeneous rigid transform and return it as a float array.

    Args:
        T: array-like, shape (4, 4); rotation block ``T[:3, :3]`` (unitless),
            translation ``T[:3, 3]`` in metres, bottom row ``[0, 0, 0, 1]``.
        name: the argument's name, used in error messages.
        atol: tolerance on ``R^T R = I``, ``det R = 1`` and the bottom row.

    Returns:
        ``np.ndarray`` of shape (4, 4), dtype float64 (a copy).

    Raises:
        ValueError: wrong shape, non-finite entries, a rotation block that is not
            orthonormal with determinant +1, or a bottom row other than [0, 0, 0, 1].
    """
    T = np.array(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} has non-finite entries")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=atol) or abs(np.linalg.det(R) - 1.0) > atol:
        raise ValueError(f"{name}[:3, :3] is not a rotation (orthonormal, det +1): {R.tolist()}")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=atol):
        raise ValueError(f"{name} bottom row must be [0, 0, 0, 1], got {T[3].tolist()}")
    return T


def camera_intrinsics(width=64, height=48, fovy_deg=70.0):
    """Pinhole intrinsic matrix K for a MuJoCo-style camera with square pixels.

    MuJoCo's ``fovy`` is the vertical field of view across the full image height,
    so ``fy = fx = (height / 2) / tan(fovy / 2)`` and the principal point is the
    image centre ``cx = width / 2``, ``cy = height / 2`` (see the module docstring
    for the pixel convention: u right, v down, row 0 at the top).

    Args:
        width: image width in pixels (positive int).
        height: image height in pixels (positive int).
        fovy_deg: vertical field of view in degrees, in (0, 180).

    Returns:
        ``np.ndarray`` (3, 3): ``[[f, 0, cx], [0, f, cy], [0, 0, 1]]``, f in pixels.
    """
    for label, value in (("width", width), ("height", height)):
        if int(value) != value or value <= 0:
            raise ValueError(f"{label} must be a positive integer, got {value!r}")
    if not 0.0 < fovy_deg < 180.0:
        raise ValueError(f"fovy_deg must lie in (0, 180), got {fovy_deg!r}")
    f = (height / 2.0) / np.tan(np.deg2rad(fovy_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def _check_K(K):
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"K must have shape (3, 3), got {K.shape}")
    return K


def project_points(points_world, T_WC, K):
    """Project world points into the image.

    Args:
        points_world: (N, 3) points in the world frame W, metres.
        T_WC: (4, 4) pose of the camera OPTICAL frame in W.
        K: (3, 3) intrinsics, e.g. from :func:`camera_intrinsics`.

    Returns:
        ``(uv, z)``: ``uv`` (N, 2) continuous pixel coordinates (u right, v down,
        pixels), and ``z`` (N,) depth along the optical axis in metres. Points with
        ``z <= 0`` lie on or behind the camera plane; their ``uv`` is meaningless
        (inf or nan at ``z == 0``) and callers should mask them with ``z > 0``.
    """
    T_WC = check_rigid_transform(T_WC, "T_WC")
    K = _check_K(K)
    points_world = np.asarray(points_world, dtype=float)
    if points_world.ndim != 2 or points_world.shape[1] != 3:
        raise ValueError(f"points_world must have shape (N, 3), got {points_world.shape}")
    R, t = T_WC[:3, :3], T_WC[:3, 3]
    points_cam = (points_world - t) @ R  # row-vector form of R^T (p - t)
    z = points_cam[:, 2]
    pix = points_cam @ K.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = pix[:, :2] / z[:, None]
    return uv, z


def reproject_pixels(uv, depth, T_WC, K):
    """Lift pixels with metric depth back to world points (inverse of :func:`project_points`).

    Args:
        uv: (N, 2) continuous pixel coordinates (u right, v down), pixels.
        depth: (N,) depth along the optical axis (camera-frame z, not ray
            length), metres.
        T_WC: (4, 4) pose of the camera OPTICAL frame in W.
        K: (3, 3) intrinsics.

    Returns:
        (N, 3) points in the world frame W, metres.
    """
    T_WC = check_rigid_transform(T_WC, "T_WC")
    K = _check_K(K)
    uv = np.asarray(uv, dtype=float)
    depth = np.asarray(depth, dtype=float)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv must have shape (N, 2), got {uv.shape}")
    if depth.shape != (uv.shape[0],):
        raise ValueError(f"depth must have shape ({uv.shape[0]},), got {depth.shape}")
    homogeneous = np.column_stack([uv, np.ones(len(uv))])
    points_cam = np.linalg.solve(K, homogeneous.T).T * depth[:, None]
    return points_cam @ T_WC[:3, :3].T + T_WC[:3, 3]


def _check_near_far(near, far, what):
    if not (np.isfinite(near) and np.isfinite(far) and 0.0 <= near < far):
        raise ValueError(f"need finite 0 <= {what[0]} < {what[1]}, got {near!r}, {far!r}")


def _check_clip_planes(znear, zfar):
    """The renderer's near and far clipping distances (metres): finite, 0 < znear < zfar."""
    if not (np.isfinite(znear) and np.isfinite(zfar) and 0.0 < znear < zfar):
        raise ValueError(f"need finite 0 < znear < zfar, got {znear!r}, {zfar!r}")


def normalize_depth(z, near, far):
    """Map metric depth to [0, 1]: ``clip((z - near) / (far - near), 0, 1)``.

    Args:
        z: array-like of depths along the optical axis, metres.
        near, far: depths (metres, ``0 <= near < far``) mapped to 0 and 1.

    Returns:
        ``np.ndarray`` of dtype float32, same shape as ``z``, unitless in [0, 1].
    """
    _check_near_far(near, far, ("near", "far"))
    z = np.asarray(z, dtype=float)
    return np.clip((z - near) / (far - near), 0.0, 1.0).astype(np.float32)


def denormalize_depth(d, near, far):
    """Inverse of :func:`normalize_depth` for unclipped values: ``near + d * (far - near)``.

    Args:
        d: array-like of normalised depths (unitless, nominally in [0, 1]).
        near, far: the metres that 0 and 1 stand for (``0 <= near < far``).

    Returns:
        ``np.ndarray`` float64 depths along the optical axis, metres.
    """
    _check_near_far(near, far, ("near", "far"))
    return near + np.asarray(d, dtype=float) * (far - near)


def zbuffer_to_metric(zbuf, znear, zfar):
    """Convert an OpenGL depth-buffer reading in [0, 1] to metric depth along the optical axis.

    With the standard OpenGL perspective projection, a point at eye depth ``z``
    (``znear <= z <= zfar``) gets normalised-device depth
    ``z_ndc = (f + n) / (f - n) - 2 f n / ((f - n) z)`` and window depth
    ``zbuf = (z_ndc + 1) / 2 = f (z - n) / ((f - n) z)``. Solving for ``z``:
    ``z = f n / (f - zbuf (f - n)) = n / (1 - zbuf (1 - n / f))``, which is what
    robosuite's ``get_real_depth_map`` computes. This assumes the buffer reads 0
    at the near plane and 1 at the far plane (MuJoCo's default depth mapping).

    Args:
        zbuf: array-like depth-buffer values in [0, 1] (unitless).
        znear, zfar: the near and far clipping distances in metres. In MuJoCo
            these are ``model.vis.map.znear * model.stat.extent`` and
            ``model.vis.map.zfar * model.stat.extent``.

    Returns:
        ``np.ndarray`` float64 depth along the optical axis, metres.
    """
    _check_clip_planes(znear, zfar)
    zbuf = np.asarray(zbuf, dtype=float)
    return znear / (1.0 - zbuf * (1.0 - znear / zfar))


def depth_images_from_zbuffer(zbuf, znear, zfar, near, far):
    """Metric and normalised depth images from a raw OpenGL depth buffer, in one pass.

    Args:
        zbuf: (H, W) depth-buffer values in [0, 1] (unitless), bottom row first, as
            MuJoCo's readback gives them.
        znear, zfar: the near and far clipping distances in metres (see
            :func:`zbuffer_to_metric`).
        near, far: the depths (metres) that :func:`normalize_depth` maps to 0 and 1.

    Returns:
        ``(metric, normalised)``, top row first: ``metric`` (H, W) float32 metres along the
        optical axis, ``normalised`` (H, W, 1) float32 in [0, 1]. They are, bit for bit,
        ``zbuffer_to_metric(zbuf[::-1], znear, zfar).astype(np.float32)`` and
        ``normalize_depth(metric, near, far)[..., None]``: the same IEEE operations on
        the same values, element by element (tests/test_camera.py compares them).
    """
    _check_clip_planes(znear, zfar)
    _check_near_far(near, far, ("near", "far"))
    zbuf = np.asarray(zbuf)
    if zbuf.ndim != 2:
        raise ValueError(f"zbuf must be (H, W), got shape {zbuf.shape}")
    return _depth_images(zbuf, float(znear), float(1.0 - znear / zfar), float(near), float(far - near))


@numba.njit(cache=True, nogil=True)
def _depth_images(zbuf, znear, keep, near, span):
    """``depth_images_from_zbuffer``'s loop; ``keep = 1 - znear / zfar``, ``span = far - near``."""
    h, w = zbuf.shape
    metric = np.empty((h, w), np.float32)
    normalised = np.empty((h, w, 1), np.float32)
    for i in range(h):
        row = h - 1 - i
        for j in range(w):
            z = np.float32(znear / (1.0 - np.float64(zbuf[row, j]) * keep))
            d = (np.float64(z) - near) / span
            # numpy's clip, NaN and signed zeros included: max(d, 0) then min(., 1), each
            # keeping a NaN first operand and otherwise taking (a > b ? a : b) / (a < b ? a : b)
            if not np.isnan(d):
                d = d if d > 0.0 else 0.0
                d = d if d < 1.0 else 1.0
            metric[i, j] = z
            normalised[i, j, 0] = np.float32(d)
    return metric, normalised


def optical_pose_from_mujoco(pos, xmat):
    """Pose of a MuJoCo camera's OPTICAL frame in the world.

    Args:
        pos: (3,) camera position in W, metres (MuJoCo ``data.cam_xpos[i]``).
        xmat: (9,) row-major or (3, 3) rotation of the MuJoCo camera frame in W
            (MuJoCo ``data.cam_xmat[i]``; columns are the camera's x right, y up,
            z backwards).

    Returns:
        ``T_WC`` (4, 4): rotation ``xmat @ MUJOCO_TO_OPTICAL``, translation ``pos``.
    """
    pos = np.asarray(pos, dtype=float)
    if pos.shape != (3,):
        raise ValueError(f"pos must have shape (3,), got {pos.shape}")
    R = np.asarray(xmat, dtype=float)
    if R.size != 9:
        raise ValueError(f"xmat must have 9 entries, got shape {R.shape}")
    T_WC = np.eye(4)
    T_WC[:3, :3] = R.reshape(3, 3) @ MUJOCO_TO_OPTICAL
    T_WC[:3, 3] = pos
    return check_rigid_transform(T_WC, "camera pose from MuJoCo")
