"""Plane geometry shared by the table tasks' tests (Lift, Stack): base-frame transforms and
a separating-axis test of table boxes against the base's footprint."""
import numpy as np


def rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_base(obs, p_world):
    x, y, z, yaw = obs["base_pose"]
    return rot_z(yaw).T @ (np.asarray(p_world) - np.array([x, y, z]))


def box_corners_xy(centre, half, yaw=0.0):
    R = rot_z(yaw)[:2, :2]
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(half)
    return local @ R.T + np.asarray(centre)


def rects_separated(A, B):
    """Separating-axis test for two convex quadrilaterals (4x2 corner arrays)."""
    for P in (A, B):
        for i in range(4):
            edge = P[(i + 1) % 4] - P[i]
            n = np.array([-edge[1], edge[0]])
            a, b = A @ n, B @ n
            if a.max() < b.min() or b.max() < a.min():
                return True
    return False


def geom_rect_world(env, geom_name):
    """World xy corners of a box geom (from the simulator)."""
    gid = env.sim.model.geom_name2id(geom_name)
    R = env.sim.data.geom_xmat[gid].reshape(3, 3)
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return box_corners_xy(env.sim.data.geom_xpos[gid][:2], env.sim.model.geom_size[gid][:2], yaw)


def footprint_in_base(env):
    """The chassis box (the base's widest part; the column and the mast stand inside its
    outline) in B, from the simulator: centre xy, half sizes xy."""
    gid = env.sim.model.geom_name2id("mobilebase0_chassis_vis")
    T_WB = env.base_to_world()
    centre = T_WB[:3, :3].T @ (env.sim.data.geom_xpos[gid] - T_WB[:3, 3])
    return centre[:2], env.sim.model.geom_size[gid][:2]
