"""Depth images: MuJoCo's OpenGL depth buffer to metric depth, and metric depth to the
normalised depth of the observations.

Conventions (those of ``mv_bench.robots.camera``): depth ``z`` is the metric distance
along the optical axis (the camera-frame z coordinate) in metres, not the Euclidean length
of the ray; images read raw from MuJoCo's OpenGL buffer are stored bottom row first, and
the images these functions return are top row first where they say so.
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["normalize_depth", "denormalize_depth", "zbuffer_to_metric", "depth_images_from_zbuffer"]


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
