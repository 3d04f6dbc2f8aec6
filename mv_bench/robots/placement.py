"""Arc base-pose sampler (Ablett et al., IROS 2021, "Methodology").

A mobile base is placed so that its camera's optical axis passes (very nearly)
through a chosen centre point at a chosen distance. For each base yaw there is
exactly one such base position, so the feasible poses lie on a circle around the
centre; a training episode draws the yaw ``b_phi ~ U(b_phi_min, b_phi_max)``,
solves for the position, and then adds a little uniform noise.

Frames (all distances in metres, angles in radians):

* World W: z up.
* Base B: origin on the floor under the robot, x forward, z up. A base pose is
  ``(x, y, z, yaw)``: the origin of B in W and the rotation of B about world z.
* Camera C: the camera's OPTICAL frame (OpenCV: z along the optical axis into the
  scene, x right, y down), see :mod:`mv_bench.robots.camera`. ``T_BC`` is the
  4x4 pose of C in B: ``T_BC[:3, 3]`` is the camera centre and ``T_BC[:3, 2]``
  the optical axis, both in B.
"""
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from mv_bench.robots.camera import check_rigid_transform

# Training range of b_phi for the multiview tasks (relative to the nominal yaw):
# 45 degrees, about U(-0.6, 0.2) as in the paper's OOD section.
MULTIVIEW_YAW_BOUNDS = (-3.0 * np.pi / 16.0, np.pi / 16.0)
# Training range of b_phi for stacking: 45 degrees, symmetric.
STACK_YAW_BOUNDS = (-np.pi / 8.0, np.pi / 8.0)
# Half-widths of the uniform noise added after solving: (x, y, z) in metres.
SEED_POS_NOISE = (0.02, 0.02, 0.002)
# Half-width of the uniform yaw noise added after solving, radians.
SEED_YAW_NOISE = 0.02
# Keyword arguments of sample_base_pose for the fixed-view setting (b_phi = 0,
# no noise): ``sample_base_pose(T_BC, centre, d, rng, **FIXED_VIEW)``. Read-only.
FIXED_VIEW = MappingProxyType(dict(yaw_bounds=(0.0, 0.0), pos_noise=(0.0, 0.0, 0.0), yaw_noise=0.0))
# The paper's 12 out-of-distribution b_phi ranges (radians, relative to the
# nominal yaw): [-0.8, -0.7], [-0.7, -0.6], ..., [0.3, 0.4]. k / 10 is the double
# nearest each decimal, so the bounds equal the literals exactly.
OOD_YAW_RANGES = tuple(((k - 8) / 10, (k - 7) / 10) for k in range(12))


@dataclass(frozen=True)
class BasePose:
    """Pose of the base frame B in the world frame W (z up).

    Attributes:
        x, y, z: position of B's origin (the floor point under the robot) in W, metres.
        yaw: rotation of B about world z, radians (not wrapped to (-pi, pi]).
    """

    x: float
    y: float
    z: float
    yaw: float

    def __post_init__(self):
        for name in ("x", "y", "z", "yaw"):
            value = float(getattr(self, name))
            if not np.isfinite(value):
                raise ValueError(f"BasePose.{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)

    def as_matrix(self):
        """4x4 homogeneous ``T_WB`` (rotation about world z by ``yaw``, translation in metres)."""
        T = np.eye(4)
        T[:3, :3] = _rot_z(self.yaw)
        T[:3, 3] = (self.x, self.y, self.z)
        return T

    def as_array(self):
        """``np.array([x, y, z, yaw])``: metres, metres, metres, radians."""
        return np.array([self.x, self.y, self.z, self.yaw])


def _rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _check_point(point, name):
    point = np.asarray(point, dtype=float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"{name} must be a finite 3-vector, got {point!r}")
    return point


def _check_distance(distance):
    distance = float(distance)
    if not (np.isfinite(distance) and distance > 0.0):
        raise ValueError(f"distance must be finite and > 0 (metres), got {distance!r}")
    return distance


def solve_base_pose(T_BC, centre, distance, yaw):
    """Base pose with the given yaw whose optical axis meets ``centre`` at ``distance``.

    With ``p = T_BC[:3, 3] + distance * T_BC[:3, 2]`` (the point ``distance``
    metres along the optical axis, in B), solves ``R_z(yaw) @ p + b = centre``
    for the base position ``b`` (all three components, so ``b_z = centre_z - p_z``: a
    camera whose axis is at ``centre_z`` after ``distance`` keeps the base on the floor).

    Args:
        T_BC: (4, 4) pose of the camera optical frame in B.
        centre: (3,) target point in W, metres.
        distance: distance from the camera centre to ``centre`` along the optical
            axis, metres (> 0).
        yaw: absolute base yaw about world z, radians.

    Returns:
        :class:`BasePose` of B in W.
    """
    T_BC = check_rigid_transform(T_BC, "T_BC")
    centre = _check_point(centre, "centre")
    distance = _check_distance(distance)
    yaw = float(yaw)
    if not np.isfinite(yaw):
        raise ValueError(f"yaw must be finite, got {yaw!r}")
    p = T_BC[:3, 3] + distance * T_BC[:3, 2]
    b = centre - _rot_z(yaw) @ p
    return BasePose(b[0], b[1], b[2], yaw)


def sample_base_pose(
    T_BC,
    centre,
    distance,
    rng,
    yaw_bounds=MULTIVIEW_YAW_BOUNDS,
    nominal_yaw=0.0,
    pos_noise=SEED_POS_NOISE,
    yaw_noise=SEED_YAW_NOISE,
    fixed_yaw=None,
):
    """Sample a base pose on the arc around ``centre``, then perturb it with uniform noise.

    Steps, with this fixed draw order from ``rng`` (so a seed reproduces a pose):

    1. ``b_phi = rng.uniform(lo, hi)`` with ``(lo, hi) = yaw_bounds`` -- drawn
       only when ``fixed_yaw is None``; otherwise ``b_phi = fixed_yaw`` and
       nothing is drawn (``fixed_yaw`` need not lie inside ``yaw_bounds``).
    2. Solve :func:`solve_base_pose` at ``yaw = nominal_yaw + b_phi``.
    3. ``rng.uniform(-pos_noise, pos_noise)``: one call drawing x, y, z noise in
       that order, added to the position.
    4. ``rng.uniform(-yaw_noise, yaw_noise)``: one draw added to the yaw.

    Steps 3 and 4 always draw, even with zero noise, so the number of values
    consumed (5, or 4 with ``fixed_yaw``) does not depend on the noise settings.
    The noise moves the optical axis off ``centre`` by at most
    ``|pos noise| + |yaw noise| * r``, where r is the horizontal distance from
    B's origin to the point ``distance`` along the axis.

    Args:
        T_BC: (4, 4) pose of the camera optical frame in B.
        centre: (3,) target point in W, metres.
        distance: camera-to-centre distance along the optical axis, metres (> 0).
        rng: ``np.random.Generator``.
        yaw_bounds: ``(lo, hi)`` of b_phi, radians relative to ``nominal_yaw``, lo <= hi.
        nominal_yaw: yaw about world z that b_phi is measured from, radians.
        pos_noise: (3,) half-widths of the x, y, z position noise, metres (>= 0).
        yaw_noise: half-width of the yaw noise, radians (>= 0).
        fixed_yaw: if given, b_phi in radians relative to ``nominal_yaw``,
            replacing the draw of step 1.

    Returns:
        :class:`BasePose` of B in W.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    lo, hi = (float(v) for v in yaw_bounds)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise ValueError(f"yaw_bounds must be finite with lo <= hi, got {tuple(yaw_bounds)!r}")
    pos_noise = np.asarray(pos_noise, dtype=float)
    if pos_noise.shape != (3,) or not np.all(np.isfinite(pos_noise)) or np.any(pos_noise < 0.0):
        raise ValueError(f"pos_noise must be 3 finite half-widths >= 0 (metres), got {pos_noise!r}")
    yaw_noise = float(yaw_noise)
    if not (np.isfinite(yaw_noise) and yaw_noise >= 0.0):
        raise ValueError(f"yaw_noise must be a finite half-width >= 0 (radians), got {yaw_noise!r}")
    nominal_yaw = float(nominal_yaw)
    if not np.isfinite(nominal_yaw):
        raise ValueError(f"nominal_yaw must be finite, got {nominal_yaw!r}")

    if fixed_yaw is None:
        b_phi = rng.uniform(lo, hi)
    else:
        b_phi = float(fixed_yaw)
    pose = solve_base_pose(T_BC, centre, distance, nominal_yaw + b_phi)
    d_pos = rng.uniform(-pos_noise, pos_noise)
    d_yaw = rng.uniform(-yaw_noise, yaw_noise)
    return BasePose(pose.x + d_pos[0], pose.y + d_pos[1], pose.z + d_pos[2], pose.yaw + d_yaw)


def optical_axis_miss(T_WB, T_BC, centre, distance):
    """How far the camera's optical axis misses ``centre``.

    Args:
        T_WB: (4, 4) base pose in W (e.g. ``BasePose.as_matrix()``).
        T_BC: (4, 4) pose of the camera optical frame in B.
        centre: (3,) target point in W, metres.
        distance: intended camera-to-centre distance along the axis, metres.

    Returns:
        ``(miss_m, along_m)``, both metres: ``miss_m`` is the perpendicular
        distance from ``centre`` to the optical axis (line through the camera
        centre); ``along_m`` is the signed along-axis position of the foot of that
        perpendicular minus ``distance`` (0 when the axis meets ``centre`` exactly
        ``distance`` in front of the camera, > 0 when ``centre`` lies farther).
    """
    T_WC = check_rigid_transform(T_WB, "T_WB") @ check_rigid_transform(T_BC, "T_BC")
    centre = _check_point(centre, "centre")
    offset = centre - T_WC[:3, 3]
    axis = T_WC[:3, 2]
    along = float(offset @ axis)
    miss = float(np.linalg.norm(offset - along * axis))
    return miss, along - float(distance)


def sample_base_pose_from_yaws(
    T_BC,
    centre,
    distance,
    rng,
    yaws,
    nominal_yaw=0.0,
    pos_noise=SEED_POS_NOISE,
    yaw_noise=SEED_YAW_NOISE,
):
    """Sample a base pose at one of a discrete set of yaw offsets, then perturb it.

    The training-view sets of held-out-view studies (``MVEnv(base_yaws=...)``). Draw
    order from ``rng``:

    1. ``k = rng.integers(len(yaws))``: which member, uniformly (a member listed twice
       is drawn twice as often);
    2. then exactly :func:`sample_base_pose` with ``fixed_yaw=yaws[k]``: the arc solve,
       one ``rng.uniform`` call for the x, y, z noise, one for the yaw noise.

    So a pose consumes one integer and four uniform values, whatever the noise.

    Args:
        yaws: non-empty sequence of finite b_phi values, radians relative to ``nominal_yaw``.
        The other arguments are :func:`sample_base_pose`'s.

    Returns:
        :class:`BasePose` of B in W.
    """
    yaws = check_yaw_set(yaws)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    b_phi = yaws[int(rng.integers(len(yaws)))]
    return sample_base_pose(T_BC, centre, distance, rng, yaw_bounds=(b_phi, b_phi), nominal_yaw=nominal_yaw,
                            pos_noise=pos_noise, yaw_noise=yaw_noise, fixed_yaw=b_phi)


def check_yaw_set(yaws) -> tuple:
    """``yaws`` as a tuple of floats; ValueError unless it is a non-empty sequence of
    finite numbers (radians)."""
    if isinstance(yaws, (str, bytes)) or not hasattr(yaws, "__len__") or len(yaws) == 0:
        raise ValueError(f"base yaws must be a non-empty sequence of yaw offsets (radians), got {yaws!r}")
    try:
        out = tuple(float(y) for y in yaws)
    except (TypeError, ValueError):
        raise ValueError(f"base yaws must be numbers (radians), got {yaws!r}") from None
    if not all(np.isfinite(out)):
        raise ValueError(f"base yaws must be finite, got {yaws!r}")
    return out
