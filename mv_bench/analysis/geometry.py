"""Pure geometry of the feature analysis: soft-argmax keypoints to pixels, pixels with the
observation's depth image to world points, and the spread of a cloud of points.

Everything here is a function of arrays and of the camera metadata that the env reports
(``MVEnv.camera_metadata()``) and that datasets record (``data.attrs["mv_bench"]`` JSON,
key ``"camera"``, plus each demo's ``base_pose`` attribute; see :func:`dataset_camera`), so
the same code reprojects keypoints during a rollout and offline from a dataset.

Frames and units follow ``mv_bench.robots.camera``: world W (z up, metres), base B (the
recorded ``base_pose`` = (x, y, z, yaw) of B in W, metres and radians), camera optical
frame C (``T_base_camera`` = T_BC), pixels (u right, v down, pixel k spanning [k, k + 1)),
depth = distance along the optical axis.
"""
from __future__ import annotations

import json

import numpy as np

from mv_bench.robots import camera as cam
from mv_bench.robots.placement import BasePose
from mv_bench.sim.depth import denormalize_depth

#: largest second difference of inverse depth between neighbouring pixels, relative to the
#: inverse depth, that :func:`depth_at` still treats as one smooth surface (a plane has
#: none; a 1 cm step at 1 m is 1 %)
DEPTH_EDGE_TOL = 0.01


def keypoints_to_pixels(keypoints, feature_hw, offset: float, stride: float) -> np.ndarray:
    """Image pixel coordinates of spatial soft-argmax keypoints.

    Args:
        keypoints: (..., 2) soft-argmax outputs (x, y) in [-1, 1]: -1 and 1 are the centres
            of the first and last feature-map cells along the width (x) and height (y)
            (``mv_bench.training.encoder.MVSpatialSoftArgmax``).
        feature_hw: (H_f, W_f), the feature map's height and width (cells).
        offset, stride: the backbone's receptive field (``MVPaperConv.receptive_field``):
            cell (column j, row i) is centred on input pixel coordinates
            (offset + stride * j, offset + stride * i).

    Returns:
        (..., 2) continuous pixel coordinates (u, v) of the input image, pixels.
    """
    kp = np.asarray(keypoints, dtype=float)
    h, w = feature_hw
    cells = (kp + 1.0) / 2.0 * (np.array([w, h], dtype=float) - 1.0)
    return offset + stride * cells


def camera_pose_world(camera: dict, base_pose) -> np.ndarray:
    """T_WC (4, 4), the camera's optical frame in the world: T_WB(base_pose) @ T_BC.

    Args:
        camera: camera metadata with ``T_base_camera`` (4x4 nested list or array).
        base_pose: a ``BasePose`` or (x, y, z, yaw) in metres and radians.
    """
    if not isinstance(base_pose, BasePose):
        base_pose = BasePose(*np.asarray(base_pose, dtype=float).reshape(4))
    T_BC = cam.check_rigid_transform(camera["T_base_camera"], "T_base_camera")
    return base_pose.as_matrix() @ T_BC


def depth_at(depth_m, uv, edge_tol: float = DEPTH_EDGE_TOL) -> np.ndarray:
    """Metric depth at continuous pixel coordinates.

    Bilinear interpolation of the INVERSE depth between the four pixel centres around
    each point: exact on a plane (1/z is affine in (u, v) there), whatever its slant, and
    a close fit on a smooth surface. Interpolating across a depth edge would put the
    point in the air between two surfaces, so each of the quad's two rows and two columns
    is checked against its continuation: the step of 1/z inside the quad must match the
    step just before it or the one just after it (a second difference) within
    ``edge_tol`` times the mean 1/z. A plane passes on both sides; a step or a crease
    inside the quad fails on both, while one on a far neighbour leaves the other side.
    Where the check fails (or a depth is missing) the depth of the pixel that contains
    the point is used. Pixel indices are clamped to the image.

    Args:
        depth_m: (H, W) depth along the optical axis, metres; NaN marks no depth.
        uv: (N, 2) continuous pixel coordinates (u right, v down).
        edge_tol: see above (unitless).

    Returns:
        (N,) depths in metres (NaN where the chosen depth is NaN).
    """
    depth_m = np.asarray(depth_m, dtype=float)
    h, w = depth_m.shape
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    nearest = label_at(depth_m, uv)  # the depth of the pixel that contains each point
    # pixel centres sit at index + 0.5: (c0, r0) is the top-left of the four around the point
    x, y = uv[:, 0] - 0.5, uv[:, 1] - 0.5
    c0, r0 = np.floor(x).astype(int), np.floor(y).astype(int)
    a, b = np.clip(x - c0, 0.0, 1.0), np.clip(y - r0, 0.0, 1.0)
    offsets = np.arange(-1, 3)
    cols = np.clip(c0[:, None] + offsets, 0, w - 1)
    rows = np.clip(r0[:, None] + offsets, 0, h - 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = 1.0 / depth_m[rows[:, :, None], cols[:, None, :]]  # (N, 4, 4): [row, col]
        quad = inv[:, 1:3, 1:3]
        scale = edge_tol * np.mean(quad, axis=(1, 2))
        smooth = np.all(np.isfinite(quad) & (quad > 0), axis=(1, 2))
        for lines in (inv[:, 1:3, :], np.swapaxes(inv, 1, 2)[:, 1:3, :]):  # the quad's rows, then columns
            steps = np.diff(lines, axis=2)  # (N, 2, 3): before, inside, after the quad
            mismatch = np.fmin(np.abs(steps[..., 1] - steps[..., 0]), np.abs(steps[..., 1] - steps[..., 2]))
            smooth &= np.all(mismatch <= scale[:, None], axis=1)
        inv_interp = ((1 - a) * (1 - b) * quad[:, 0, 0] + a * (1 - b) * quad[:, 0, 1]
                      + (1 - a) * b * quad[:, 1, 0] + a * b * quad[:, 1, 1])
        return np.where(smooth, 1.0 / inv_interp, nearest)


def metric_depth(depth_norm, camera: dict) -> np.ndarray:
    """The observation's normalised depth image back in metres along the optical axis.

    Args:
        depth_norm: (H, W) or (H, W, 1) ``basecam_depth`` in [0, 1] (``(z - near) /
            (far - near)``, clipped).
        camera: metadata with ``depth_near``, ``depth_far`` (metres).

    Returns:
        (H, W) float64 metres; NaN where the value was clipped (<= 0 or >= 1: nearer
        than ``depth_near`` or beyond ``depth_far``, true depth unknown).
    """
    d = np.asarray(depth_norm, dtype=float)
    if d.ndim == 3:
        d = d[..., 0]
    z = denormalize_depth(d, float(camera["depth_near"]), float(camera["depth_far"]))
    return np.where((d > 0.0) & (d < 1.0), z, np.nan)


def reproject_keypoints(uv, depth_norm, camera: dict, base_pose) -> np.ndarray:
    """World points of image pixels, from the observation's depth image.

    Args:
        uv: (N, 2) continuous pixel coordinates (u right, v down), pixels.
        depth_norm: (H, W) or (H, W, 1) normalised depth image as the observation stores
            it (``basecam_depth``; see :func:`metric_depth`).
        camera: camera metadata (``intrinsics`` 3x3, ``T_base_camera`` 4x4,
            ``depth_near``, ``depth_far``), from ``env.camera_metadata()`` or a dataset
            (:func:`dataset_camera`).
        base_pose: the base pose of that image, ``BasePose`` or (x, y, z, yaw).

    Returns:
        (N, 3) points in the world frame W, metres; rows are NaN where the depth image has
        no valid depth (clipped) at the point. Depth is read with :func:`depth_at`.
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    z = depth_at(metric_depth(depth_norm, camera), uv)
    T_WC = camera_pose_world(camera, base_pose)
    K = np.asarray(camera["intrinsics"], dtype=float)
    points = cam.reproject_pixels(uv, np.nan_to_num(z, nan=1.0), T_WC, K)
    points[~np.isfinite(z)] = np.nan
    return points


def dataset_camera(h5, demo: str) -> tuple:
    """(camera metadata dict, base pose (4,)) of one demo of an mv_bench dataset.

    Args:
        h5: an open ``h5py.File`` of a dataset written by ``mv_bench.data.dataset``.
        demo: a demo name, e.g. ``"demo_0"``.
    """
    camera = json.loads(h5["data"].attrs["mv_bench"])["camera"]
    return camera, np.asarray(h5["data"][demo].attrs["base_pose"], dtype=float)


def label_at(labels, uv) -> np.ndarray:
    """The per-pixel label image's value at the pixel containing each point.

    Args:
        labels: (H, W) integer image (``MVEnv.basecam_labels``).
        uv: (N, 2) continuous pixel coordinates; points outside are clamped to the border.

    Returns:
        (N,) labels.
    """
    labels = np.asarray(labels)
    h, w = labels.shape
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    col = np.clip(np.floor(uv[:, 0]).astype(int), 0, w - 1)
    row = np.clip(np.floor(uv[:, 1]).astype(int), 0, h - 1)
    return labels[row, col]


def to_frame(points_w, T_WF) -> np.ndarray:
    """Points expressed in a moving frame F: ``R_WF^T (p - t_WF)``, one pose per point.

    Args:
        points_w: (N, 3) world points, metres.
        T_WF: (N, 4, 4) pose of F in W for each point (or (4, 4) for all).

    Returns:
        (N, 3) coordinates in F, metres.
    """
    p = np.asarray(points_w, dtype=float).reshape(-1, 3)
    T = np.broadcast_to(np.asarray(T_WF, dtype=float), (len(p), 4, 4))
    return np.einsum("nji,nj->ni", T[:, :3, :3], p - T[:, :3, 3])


def ellipsoid_volume(cov, k: float = 2.0) -> float:
    """Volume of the k-sigma ellipsoid of a 3x3 covariance: 4/3 pi prod(k sqrt(eig)).

    Args:
        cov: (3, 3) covariance, m^2 (or any squared unit).
        k: the number of standard deviations of the semi-axes.

    Returns:
        the volume in the cubed unit (m^3 for m^2).
    """
    eig = np.clip(np.linalg.eigvalsh(np.asarray(cov, dtype=float)), 0.0, None)
    return float(4.0 / 3.0 * np.pi * np.prod(k * np.sqrt(eig)))


def spread(points) -> dict:
    """Spread of a cloud of 3D points.

    Args:
        points: (N, 3), N >= 2, metres.

    Returns:
        dict: ``mean`` (3,) m; ``cov`` (3, 3) m^2, the unbiased sample covariance (divisor
        N - 1); ``eigenvalues`` (3,) m^2 ascending, ``axes`` (3, 3) the matching unit
        eigenvectors as columns; ``volume_2sigma`` m^3, :func:`ellipsoid_volume` with k = 2.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        raise ValueError(f"spread needs at least 2 points, got {len(p)}")
    cov = np.cov(p, rowvar=False)
    eig, axes = np.linalg.eigh(cov)
    return {"mean": p.mean(axis=0), "cov": cov, "eigenvalues": np.clip(eig, 0.0, None), "axes": axes,
            "volume_2sigma": ellipsoid_volume(cov, 2.0)}


def ellipsoid_surface(mean, cov, k: float = 2.0, n: int = 16) -> np.ndarray:
    """Points on the k-sigma ellipsoid's surface (for drawing): (n, n, 3), same units."""
    eig, axes = np.linalg.eigh(np.asarray(cov, dtype=float))
    radii = k * np.sqrt(np.clip(eig, 0.0, None))
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, n), indexing="ij")
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    return np.asarray(mean, dtype=float) + (unit * radii) @ axes.T


__all__ = ["DEPTH_EDGE_TOL", "keypoints_to_pixels", "camera_pose_world", "depth_at", "metric_depth",
           "reproject_keypoints", "dataset_camera", "label_at", "to_frame", "ellipsoid_volume", "spread",
           "ellipsoid_surface"]
