"""Tests for the arc base-pose sampler (mv_bench.robots.placement)."""
import math

import numpy as np
import pytest

from mv_bench.robots.placement import (
    FIXED_VIEW,
    MULTIVIEW_YAW_BOUNDS,
    OOD_YAW_RANGES,
    SEED_POS_NOISE,
    SEED_YAW_NOISE,
    STACK_YAW_BOUNDS,
    BasePose,
    optical_axis_miss,
    sample_base_pose,
    solve_base_pose,
)

S = math.sqrt(0.5)  # sin 45 = cos 45


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """Optical-frame pose (z to the target, x right, y down) at ``eye`` in the base frame."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    T[:3, 3] = eye
    return T


# Camera 0.5 m behind and 1.0 m above the base origin, pitched down 45 degrees.
T_PITCHED = look_at((-0.5, 0.0, 1.0), (0.5, 0.0, 0.0))
CENTRE = np.array([1.0, 0.0, 0.5])
# A camera with a lateral offset, an oblique axis and some roll, so p has x, y, z parts.
T_GENERIC = look_at((0.12, -0.2, 1.3), (0.9, 0.35, 0.6), up=(0.1, 0.05, 1.0))


def test_look_at_helper_builds_the_intended_frame():
    np.testing.assert_allclose(T_PITCHED[:3, 0], [0.0, -1.0, 0.0], atol=1e-15)  # right = -y_B
    np.testing.assert_allclose(T_PITCHED[:3, 1], [-S, 0.0, -S], atol=1e-15)  # down-ish
    np.testing.assert_allclose(T_PITCHED[:3, 2], [S, 0.0, -S], atol=1e-15)  # 45 deg down
    assert np.linalg.det(T_PITCHED[:3, :3]) == pytest.approx(1.0)


def test_solve_by_hand():
    # d = sqrt(2): p = (-0.5, 0, 1) + sqrt(2) * (S, 0, -S) = (0.5, 0, 0).
    d = math.sqrt(2.0)
    # yaw 0: b = centre - p = (0.5, 0, 0.5).
    np.testing.assert_allclose(solve_base_pose(T_PITCHED, CENTRE, d, 0.0).as_array(), [0.5, 0.0, 0.5, 0.0], atol=1e-12)
    # yaw pi/2: R_z p = (0, 0.5, 0), b = (1, -0.5, 0.5).
    np.testing.assert_allclose(
        solve_base_pose(T_PITCHED, CENTRE, d, math.pi / 2).as_array(), [1.0, -0.5, 0.5, math.pi / 2], atol=1e-12
    )
    # yaw pi: R_z p = (-0.5, 0, 0), b = (1.5, 0, 0.5).
    pose = solve_base_pose(T_PITCHED, CENTRE, d, math.pi)
    np.testing.assert_allclose(pose.as_array()[:3], [1.5, 0.0, 0.5], atol=1e-12)


@pytest.mark.parametrize("T_BC", [T_PITCHED, T_GENERIC], ids=["pitched", "generic"])
def test_axis_meets_centre_for_any_yaw_without_noise(T_BC):
    rng = np.random.default_rng(0)
    centre = np.array([0.3, -0.4, 0.75])
    for _ in range(200):
        yaw = rng.uniform(-4 * math.pi, 4 * math.pi)
        d = rng.uniform(0.2, 2.5)
        pose = solve_base_pose(T_BC, centre, d, yaw)
        miss, along = optical_axis_miss(pose.as_matrix(), T_BC, centre, d)
        assert miss < 1e-9 and abs(along) < 1e-9
        sampled = sample_base_pose(T_BC, centre, d, rng, nominal_yaw=yaw, **FIXED_VIEW)
        np.testing.assert_allclose(sampled.as_array(), pose.as_array(), atol=1e-12)


def test_optical_axis_miss_measures_offsets():
    d = math.sqrt(2.0)
    pose = solve_base_pose(T_PITCHED, CENTRE, d, 0.0)
    # Shift the base 0.1 m sideways: the axis misses the centre by 0.1 m, no along error.
    shifted = BasePose(pose.x, pose.y + 0.1, pose.z, pose.yaw)
    miss, along = optical_axis_miss(shifted.as_matrix(), T_PITCHED, CENTRE, d)
    assert miss == pytest.approx(0.1, abs=1e-12) and along == pytest.approx(0.0, abs=1e-12)
    # Move the base 0.1 m back along the axis direction: miss 0, centre 0.1 m farther.
    back = BasePose(pose.x - 0.1 * S, pose.y, pose.z + 0.1 * S, pose.yaw)
    miss, along = optical_axis_miss(back.as_matrix(), T_PITCHED, CENTRE, d)
    assert miss == pytest.approx(0.0, abs=1e-12) and along == pytest.approx(0.1, abs=1e-12)


@pytest.mark.parametrize("T_BC", [T_PITCHED, T_GENERIC], ids=["pitched", "generic"])
def test_noise_moves_the_axis_by_at_most_its_bound(T_BC):
    """Bound: the point q' at distance d along the noisy axis is
    R_z(yaw + e) p + b + delta, and the noiseless one is R_z(yaw) p + b = centre, so
    |q' - centre| <= |delta| + |R_z(yaw + e) p - R_z(yaw) p| = |delta| + 2 |sin(e/2)| r
    <= |pos_noise| + yaw_noise * r, with r the horizontal norm of p. q' lies on the
    axis, so both the perpendicular miss and the along-axis error are within it."""
    d, centre = 1.1, np.array([0.8, 0.1, 0.6])
    p = T_BC[:3, 3] + d * T_BC[:3, 2]
    bound = np.linalg.norm(SEED_POS_NOISE) + SEED_YAW_NOISE * np.hypot(p[0], p[1])
    rng = np.random.default_rng(1)
    misses = []
    for _ in range(500):
        pose = sample_base_pose(T_BC, centre, d, rng)
        miss, along = optical_axis_miss(pose.as_matrix(), T_BC, centre, d)
        assert miss <= bound + 1e-12 and abs(along) <= bound + 1e-12
        # Position noise is per axis: the z noise is the offset from the noiseless b_z.
        assert abs(pose.z - (centre[2] - p[2])) <= SEED_POS_NOISE[2] + 1e-12
        misses.append(miss)
    assert max(misses) > 0.25 * bound  # the noise is really applied
    assert min(misses) > 0.0


def test_yaw_noise_alone_respects_its_bound():
    d, centre = 1.1, np.array([0.8, 0.1, 0.6])
    p = T_GENERIC[:3, 3] + d * T_GENERIC[:3, 2]
    bound = 2 * math.sin(0.1 / 2) * np.hypot(p[0], p[1])
    rng = np.random.default_rng(2)
    misses = []
    for _ in range(300):
        pose = sample_base_pose(T_GENERIC, centre, d, rng, pos_noise=(0, 0, 0), yaw_noise=0.1)
        misses.append(optical_axis_miss(pose.as_matrix(), T_GENERIC, centre, d)[0])
    assert max(misses) <= bound + 1e-12 and max(misses) > 0.5 * bound


@pytest.mark.parametrize("bounds", [MULTIVIEW_YAW_BOUNDS, STACK_YAW_BOUNDS, (-0.8, -0.7)])
def test_yaws_lie_within_bounds(bounds):
    rng = np.random.default_rng(3)
    nominal = 0.4
    kwargs = dict(yaw_bounds=bounds, nominal_yaw=nominal)
    clean = [sample_base_pose(T_PITCHED, CENTRE, 1.0, rng, yaw_noise=0.0, **kwargs).yaw for _ in range(400)]
    rel = np.array(clean) - nominal
    assert np.all(rel >= bounds[0] - 1e-12) and np.all(rel <= bounds[1] + 1e-12)
    width = bounds[1] - bounds[0]
    assert rel.min() < bounds[0] + 0.05 * width and rel.max() > bounds[1] - 0.05 * width  # spread over the range
    noisy = np.array([sample_base_pose(T_PITCHED, CENTRE, 1.0, rng, **kwargs).yaw for _ in range(400)])
    rel = noisy - nominal
    assert np.all(rel >= bounds[0] - SEED_YAW_NOISE) and np.all(rel <= bounds[1] + SEED_YAW_NOISE)


def test_fixed_yaw_is_honoured():
    rng = np.random.default_rng(4)
    pose = sample_base_pose(
        T_GENERIC, CENTRE, 1.0, rng, nominal_yaw=0.5, fixed_yaw=-0.9, pos_noise=(0, 0, 0), yaw_noise=0.0
    )
    assert pose.yaw == pytest.approx(-0.4, abs=1e-15)  # outside yaw_bounds is allowed
    np.testing.assert_allclose(pose.as_array(), solve_base_pose(T_GENERIC, CENTRE, 1.0, -0.4).as_array(), atol=1e-15)
    noisy = [sample_base_pose(T_GENERIC, CENTRE, 1.0, rng, fixed_yaw=0.1).yaw for _ in range(100)]
    assert all(abs(y - 0.1) <= SEED_YAW_NOISE for y in noisy)


def test_seed_reproduces_pose_and_draw_order_is_as_documented():
    seeded = [sample_base_pose(T_GENERIC, CENTRE, 1.2, np.random.default_rng(7)) for _ in range(2)]
    assert seeded[0] == seeded[1]
    other = sample_base_pose(T_GENERIC, CENTRE, 1.2, np.random.default_rng(8))
    assert other != seeded[0]
    # Documented order: b_phi, then (x, y, z) position noise, then yaw noise.
    rng = np.random.default_rng(7)
    b_phi = rng.uniform(*MULTIVIEW_YAW_BOUNDS)
    d_pos = rng.uniform(-np.array(SEED_POS_NOISE), SEED_POS_NOISE)
    d_yaw = rng.uniform(-SEED_YAW_NOISE, SEED_YAW_NOISE)
    clean = solve_base_pose(T_GENERIC, CENTRE, 1.2, b_phi)
    np.testing.assert_array_equal(seeded[0].as_array(), clean.as_array() + np.append(d_pos, d_yaw))
    # With fixed_yaw the b_phi draw is skipped; zero-width noise still consumes draws.
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    sample_base_pose(T_GENERIC, CENTRE, 1.2, a, fixed_yaw=0.0, pos_noise=(0, 0, 0), yaw_noise=0.0)
    b.uniform(size=4)
    assert a.uniform() == b.uniform()


def test_constants():
    assert MULTIVIEW_YAW_BOUNDS == (-3 * math.pi / 16, math.pi / 16)
    assert MULTIVIEW_YAW_BOUNDS[1] - MULTIVIEW_YAW_BOUNDS[0] == pytest.approx(math.radians(45))
    assert MULTIVIEW_YAW_BOUNDS[0] == pytest.approx(-0.6, abs=0.02)
    assert MULTIVIEW_YAW_BOUNDS[1] == pytest.approx(0.2, abs=0.01)
    assert STACK_YAW_BOUNDS == (-math.pi / 8, math.pi / 8)
    assert SEED_POS_NOISE == (0.02, 0.02, 0.002) and SEED_YAW_NOISE == 0.02
    assert dict(FIXED_VIEW) == dict(yaw_bounds=(0.0, 0.0), pos_noise=(0.0, 0.0, 0.0), yaw_noise=0.0)
    with pytest.raises(TypeError):
        FIXED_VIEW["yaw_noise"] = 1.0  # read-only


def test_ood_ranges_exact():
    expected = (
        (-0.8, -0.7), (-0.7, -0.6), (-0.6, -0.5), (-0.5, -0.4), (-0.4, -0.3), (-0.3, -0.2),
        (-0.2, -0.1), (-0.1, 0.0), (0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, 0.4),
    )  # fmt: skip
    assert OOD_YAW_RANGES == expected  # exact float equality: no accumulated drift
    assert len(OOD_YAW_RANGES) == 12
    for lo, hi in OOD_YAW_RANGES:
        assert hi - lo == pytest.approx(0.1)


def test_base_pose_matrix_and_array():
    pose = BasePose(1.0, -2.0, 0.25, math.pi / 2)
    T = pose.as_matrix()
    np.testing.assert_allclose(T @ [1.0, 0.0, 0.0, 1.0], [1.0, -1.0, 0.25, 1.0], atol=1e-15)  # base x -> world y
    np.testing.assert_array_equal(pose.as_array(), [1.0, -2.0, 0.25, math.pi / 2])
    assert isinstance(BasePose(np.float32(1), 2, 3, 4).x, float)
    with pytest.raises(ValueError, match="finite"):
        BasePose(0.0, float("nan"), 0.0, 0.0)


def test_bad_inputs_raise():
    rng = np.random.default_rng(0)
    reflected = T_PITCHED.copy()
    reflected[:3, 0] *= -1
    scaled = T_PITCHED.copy()
    scaled[:3, :3] *= 1.1
    for bad_T, message in [(np.eye(3), "shape"), (scaled, "rotation"), (reflected, "rotation")]:
        with pytest.raises(ValueError, match=message):
            solve_base_pose(bad_T, CENTRE, 1.0, 0.0)
        with pytest.raises(ValueError, match=message):
            sample_base_pose(bad_T, CENTRE, 1.0, rng)
    for bad_d in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="distance"):
            sample_base_pose(T_PITCHED, CENTRE, bad_d, rng)
    with pytest.raises(ValueError, match="centre"):
        solve_base_pose(T_PITCHED, (1.0, 0.0), 1.0, 0.0)
    with pytest.raises(ValueError, match="lo <= hi"):
        sample_base_pose(T_PITCHED, CENTRE, 1.0, rng, yaw_bounds=(0.2, -0.2))
    for bad_noise in [(0.01, -0.01, 0.0), (0.01, 0.01)]:
        with pytest.raises(ValueError, match="pos_noise"):
            sample_base_pose(T_PITCHED, CENTRE, 1.0, rng, pos_noise=bad_noise)
    with pytest.raises(ValueError, match="yaw_noise"):
        sample_base_pose(T_PITCHED, CENTRE, 1.0, rng, yaw_noise=-0.01)
    with pytest.raises(TypeError, match="Generator"):
        sample_base_pose(T_PITCHED, CENTRE, 1.0, np.random.RandomState(0))
