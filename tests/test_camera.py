"""Tests for the pinhole-camera helpers (mv_bench.robots.camera) and the depth images (mv_bench.sim.depth)."""
import math

import numpy as np
import pytest

from mv_bench.robots.camera import (
    MUJOCO_TO_OPTICAL,
    camera_intrinsics,
    check_rigid_transform,
    optical_pose_from_mujoco,
    project_points,
    reproject_pixels,
)
from mv_bench.sim.depth import denormalize_depth, depth_images_from_zbuffer, normalize_depth, zbuffer_to_metric


def random_pose(rng):
    """A random rigid transform (rotation from QR with det +1, translation in a 2 m box)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.uniform(-1.0, 1.0, size=3)
    return T


def test_intrinsics_by_hand():
    K = camera_intrinsics()
    f = 24.0 / math.tan(math.radians(35.0))  # (48/2) / tan(70/2 deg)
    assert f == pytest.approx(34.2755521618, abs=1e-9)
    np.testing.assert_allclose(K, [[f, 0.0, 32.0], [0.0, f, 24.0], [0.0, 0.0, 1.0]], rtol=0, atol=1e-12)
    # fovy = 90 deg: f = half the height.
    K90 = camera_intrinsics(100, 80, 90.0)
    np.testing.assert_allclose(K90, [[40.0, 0, 50.0], [0, 40.0, 40.0], [0, 0, 1]], atol=1e-12)


def test_intrinsics_reject_bad_arguments():
    for kwargs in (dict(width=0), dict(height=-4), dict(width=6.5), dict(fovy_deg=0.0), dict(fovy_deg=180.0)):
        with pytest.raises(ValueError):
            camera_intrinsics(**kwargs)


def test_vertical_fov_spans_the_full_height():
    # A point at the top edge of the vertical field of view lands on v = 0 (row 0's top edge).
    K = camera_intrinsics(64, 48, 70.0)
    z = 2.0
    top = np.array([[0.0, -z * math.tan(math.radians(35.0)), z]])  # optical y is down, so -y is up
    uv, _ = project_points(top, np.eye(4), K)
    np.testing.assert_allclose(uv, [[32.0, 0.0]], atol=1e-12)


def test_point_on_optical_axis_projects_to_image_centre():
    rng = np.random.default_rng(0)
    K = camera_intrinsics()
    for _ in range(10):
        T_WC = random_pose(rng)
        depths = np.array([0.1, 1.0, 3.7])
        points = T_WC[:3, 3] + depths[:, None] * T_WC[:3, 2]
        uv, z = project_points(points, T_WC, K)
        np.testing.assert_allclose(uv, [[32.0, 24.0]] * 3, atol=1e-9)
        np.testing.assert_allclose(z, depths, atol=1e-12)


def test_projection_directions_through_mujoco_camera():
    # MuJoCo camera at the origin looking along world +x with world z up:
    # its -z is +x, its +y is +z, so its +x (right) is -y.
    xmat = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
    T_WC = optical_pose_from_mujoco(np.zeros(3), xmat.ravel())
    np.testing.assert_allclose(T_WC[:3, 2], [1.0, 0.0, 0.0])  # optical axis = viewing direction
    K = camera_intrinsics()
    f = K[0, 0]
    uv, z = project_points(np.array([[2.0, 0.0, 0.5], [2.0, -0.5, 0.0], [-2.0, 0.0, 0.0]]), T_WC, K)
    np.testing.assert_allclose(uv[0], [32.0, 24.0 - f * 0.25], atol=1e-12)  # above -> smaller v (towards row 0)
    np.testing.assert_allclose(uv[1], [32.0 + f * 0.25, 24.0], atol=1e-12)  # to the right -> larger u
    np.testing.assert_allclose(z, [2.0, 2.0, -2.0])  # the last point is behind the camera


def test_project_reproject_round_trip():
    rng = np.random.default_rng(1)
    K = camera_intrinsics(64, 48, 70.0)
    for _ in range(20):
        T_WC = random_pose(rng)
        points_cam = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0.05, 4.0, 50)])
        points_world = points_cam @ T_WC[:3, :3].T + T_WC[:3, 3]
        uv, z = project_points(points_world, T_WC, K)
        np.testing.assert_allclose(z, points_cam[:, 2], atol=1e-12)
        np.testing.assert_allclose(reproject_pixels(uv, z, T_WC, K), points_world, atol=1e-9)


def test_reproject_uses_axis_depth_not_ray_length():
    K = camera_intrinsics()
    # The top-left corner of the image at depth 1 lies at camera z = 1, not at ray length 1.
    p = reproject_pixels(np.array([[0.0, 0.0]]), np.array([1.0]), np.eye(4), K)[0]
    np.testing.assert_allclose(p, [-32.0 / K[0, 0], -24.0 / K[1, 1], 1.0], atol=1e-12)


def test_projection_shape_errors():
    K = camera_intrinsics()
    with pytest.raises(ValueError, match="points_world"):
        project_points(np.zeros(3), np.eye(4), K)
    with pytest.raises(ValueError, match="depth"):
        reproject_pixels(np.zeros((2, 2)), np.ones(3), np.eye(4), K)
    with pytest.raises(ValueError, match="K"):
        project_points(np.zeros((1, 3)), np.eye(4), np.eye(4))
    with pytest.raises(ValueError, match="rotation"):
        project_points(np.zeros((1, 3)), np.diag([2.0, 1.0, 1.0, 1.0]), K)


def test_normalize_denormalize():
    z = np.array([0.1, 0.5, 1.0, 2.0, 3.0])
    d = normalize_depth(z, 0.5, 2.0)
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, [0.0, 0.0, 1.0 / 3.0, 1.0, 1.0], atol=1e-7)  # clipped at both ends
    inside = np.linspace(0.5, 2.0, 31)
    np.testing.assert_allclose(denormalize_depth(normalize_depth(inside, 0.5, 2.0), 0.5, 2.0), inside, atol=2e-7)
    np.testing.assert_allclose(denormalize_depth([0.0, 0.5, 1.0], 0.5, 2.0), [0.5, 1.25, 2.0])
    with pytest.raises(ValueError):
        normalize_depth(z, 2.0, 2.0)
    with pytest.raises(ValueError):
        denormalize_depth(d, 1.0, 0.5)


def opengl_zbuffer(z, n, f):
    """Window depth of eye depth z through the standard OpenGL projection matrix."""
    P = np.array([
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, -(f + n) / (f - n), -2.0 * f * n / (f - n)],
        [0.0, 0.0, -1.0, 0.0],
    ])  # fmt: skip
    eye = np.stack([np.zeros_like(z), np.zeros_like(z), -z, np.ones_like(z)])  # OpenGL looks along -z
    clip = P @ eye
    return (clip[2] / clip[3] + 1.0) / 2.0


@pytest.mark.parametrize("n, f", [(0.01, 10.0), (0.05, 2.5), (0.5, 100.0)])
def test_zbuffer_to_metric_inverts_opengl_depth(n, f):
    z = np.geomspace(n, f, 40)
    zbuf = opengl_zbuffer(z, n, f)
    assert zbuf[0] == pytest.approx(0.0, abs=1e-12) and zbuf[-1] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(zbuffer_to_metric(zbuf, n, f), z, rtol=1e-9)
    assert zbuffer_to_metric(0.0, n, f) == pytest.approx(n) and zbuffer_to_metric(1.0, n, f) == pytest.approx(f)
    with pytest.raises(ValueError):
        zbuffer_to_metric(zbuf, f, n)



@pytest.mark.parametrize(
    "znear, zfar, near, far", [(0.0102, 51.0, 0.1, 2.0), (0.05, 10.0, 0.0, 1.5), (0.3, 3.0, 0.3, 2.9)]
)
def test_depth_images_are_the_numpy_conversions_bit_for_bit(znear, zfar, near, far):
    """The one-pass images are zbuffer_to_metric (flipped to top row first) as float32 and
    normalize_depth of that, to the bit, NaN, clipped values and the buffer's ends included."""
    rng = np.random.default_rng(0)
    for trial in range(30):
        zbuf = rng.uniform(0.0, 1.0, size=(48, 64)).astype(np.float32)
        if trial % 2:  # most of a real buffer lies close to 1
            zbuf = np.clip(1.0 - rng.exponential(1e-3, size=(48, 64)), 0.0, 1.0).astype(np.float32)
        zbuf[0, :5] = [0.0, 1.0, np.nan, 0.5, np.nextafter(np.float32(1.0), np.float32(0.0))]
        metric, normalised = depth_images_from_zbuffer(zbuf, znear, zfar, near, far)
        expected_metric = zbuffer_to_metric(zbuf[::-1], znear, zfar).astype(np.float32)
        expected_normalised = normalize_depth(expected_metric, near, far)[..., None]
        for got, expected in ((metric, expected_metric), (normalised, expected_normalised)):
            assert got.dtype == expected.dtype and got.shape == expected.shape
            assert got.tobytes() == expected.tobytes()
    # row 0 of the result is the buffer's last row (the image's top)
    zbuf = np.zeros((2, 3), np.float32)
    zbuf[1] = 1.0
    metric, _ = depth_images_from_zbuffer(zbuf, 0.1, 10.0, 0.0, 1.0)
    assert metric[0] == pytest.approx(10.0) and metric[1] == pytest.approx(0.1)
    with pytest.raises(ValueError):
        depth_images_from_zbuffer(zbuf, 10.0, 0.1, 0.0, 1.0)
    with pytest.raises(ValueError):
        depth_images_from_zbuffer(zbuf, 0.1, 10.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        depth_images_from_zbuffer(zbuf[0], 0.1, 10.0, 0.0, 1.0)


def test_mujoco_to_optical():
    np.testing.assert_array_equal(MUJOCO_TO_OPTICAL, np.diag([1.0, -1.0, -1.0]))
    assert not MUJOCO_TO_OPTICAL.flags.writeable
    # A MuJoCo camera with identity orientation looks down world -z with +y up.
    T_WC = optical_pose_from_mujoco([0.1, 0.2, 1.5], np.eye(3).ravel())
    np.testing.assert_array_equal(T_WC[:3, 2], [0.0, 0.0, -1.0])  # optical +z = MuJoCo viewing direction
    np.testing.assert_array_equal(T_WC[:3, 1], [0.0, -1.0, 0.0])  # optical down = MuJoCo -y
    np.testing.assert_array_equal(T_WC[:3, 3], [0.1, 0.2, 1.5])
    # The point straight below it projects to the image centre at depth 1.5.
    uv, z = project_points(np.array([[0.1, 0.2, 0.0]]), T_WC, camera_intrinsics())
    np.testing.assert_allclose(uv, [[32.0, 24.0]])
    np.testing.assert_allclose(z, [1.5])
    # For any MuJoCo orientation the optical axis is minus the MuJoCo z axis.
    R = random_pose(np.random.default_rng(2))[:3, :3]
    np.testing.assert_allclose(optical_pose_from_mujoco(np.zeros(3), R)[:3, 2], -R[:, 2], atol=1e-15)
    with pytest.raises(ValueError, match="xmat"):
        optical_pose_from_mujoco(np.zeros(3), np.eye(2))


def test_check_rigid_transform():
    T = check_rigid_transform(np.eye(4).tolist())
    assert T.dtype == np.float64 and T.shape == (4, 4)
    bad_row = np.eye(4)
    bad_row[3, 0] = 1.0
    with pytest.raises(ValueError, match="bottom row"):
        check_rigid_transform(bad_row)
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        check_rigid_transform(nan)
