"""Pinhole-camera helpers: intrinsics, projection, MuJoCo frames (depth images are in
``mv_bench.sim.depth``).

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
