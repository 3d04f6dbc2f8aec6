"""Shared by the tasks' tests: world points in the base frame, and the fixtures' clearance
from the base over the arc."""
import numpy as np

import clearance_helpers as clearance
from mv_bench.robots.placement import BasePose


def rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_base(obs, p_world):
    x, y, z, yaw = obs["base_pose"]
    return rot_z(yaw).T @ (np.asarray(p_world) - np.array([x, y, z]))


def fixture_clearance_over_the_arc(env, prefixes):
    """Smallest 3D gap (metres) between the geoms named with ``prefixes`` and every box of
    the base (chassis, column, the camera's mast, boom and housing), at yaw offsets from
    -0.8 to 0.4 rad, at each corner of the view noise."""
    return clearance.min_clearance_to_base(env, prefixes, lambda _: None, [None], [*np.linspace(-0.8, 0.4, 13)])


def overlap_with_base_moved_forward(env, prefixes, dx=0.30):
    """The same check with the nominal base moved ``dx`` metres forward, towards the
    fixtures: the smallest separation (negative: they overlap)."""
    bp = env.base_pose_for_yaw(0.0)
    local = clearance.base_footprint_local(env.sim, env.robots[0].base_body_id)
    feet = clearance.upright_boxes(clearance.footprint_boxes_world(local, BasePose(bp.x + dx, bp.y, 0.0, bp.yaw)))
    fixtures = clearance.upright_boxes(clearance.sim_box_geoms(env.sim, prefixes))
    return clearance.separation(fixtures, feet).min()


def check_fixtures_clear_of_the_base(env, prefixes, min_gap):
    """The geoms named with ``prefixes`` stay more than ``min_gap`` metres clear, in 3D, of
    the base and its camera mount over the arc, and the check is live: the base 30 cm
    nearer the fixtures overlaps them."""
    gap = fixture_clearance_over_the_arc(env, prefixes)
    assert gap > min_gap, gap
    assert overlap_with_base_moved_forward(env, prefixes) < 0
