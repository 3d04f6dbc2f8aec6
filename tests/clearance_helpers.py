"""Shared by the tasks' tests: do the fixtures of a task stay clear of the robot's base,
wherever the arc puts it?

The base's boxes (chassis, arm column, the camera's mast, boom and housing) are visual
only: a contact between the base and a fixture would push the base however stiff its
joints, so every task keeps its fixtures clear of them instead, at every base pose the
benchmark uses. These functions measure that clearance in 3D for boxes with one vertical
axis (cylinders by their bounding boxes); the task tests call
:func:`min_clearance_to_base` over the extreme yaws with the view noise.
"""
from __future__ import annotations

import numpy as np

from mv_bench.robots.placement import BasePose


def upright_boxes(boxes) -> dict:
    """Stack (centre, R, half) boxes that have one axis vertical into arrays for
    ``separation``: xy centres (N, 2), horizontal unit axes (N, 2, 2), their half sizes
    (N, 2) and z intervals (N, 2). Raises ValueError for a box with no vertical axis."""
    cs, us, hs, zs = [], [], [], []
    for c, R, h in boxes:
        R, h = np.asarray(R, float), np.asarray(h, float)
        k = int(np.argmax(np.abs(R[2])))
        if abs(R[2, k]) < 0.999:
            raise ValueError("box is not upright (no axis within 2.6 deg of vertical)")
        others = [i for i in range(3) if i != k]
        cs.append(np.asarray(c, float)[:2])
        us.append(np.stack([R[:2, i] / np.linalg.norm(R[:2, i]) for i in others]))
        hs.append(h[others])
        zs.append((c[2] - h[k], c[2] + h[k]))
    return dict(c=np.array(cs), u=np.array(us), h=np.array(hs), z=np.array(zs))


def separation(a: dict, b: dict) -> np.ndarray:
    """(Na, Nb) lower bounds on the distance between upright boxes (``upright_boxes``):
    the largest gap along z or along any of the four separating axes of the two
    footprints. Positive: disjoint; <= 0: they overlap."""
    d = b["c"][None, :, :] - a["c"][:, None, :]  # (Na, Nb, 2)
    ua = [np.broadcast_to(a["u"][:, None, i, :], d.shape) for i in range(2)]  # a's axes, (Na, Nb, 2) each
    ub = [np.broadcast_to(b["u"][None, :, i, :], d.shape) for i in range(2)]
    dot = lambda p, q: np.einsum("abk,abk->ab", p, q)  # noqa: E731
    gaps = [np.maximum(a["z"][:, None, 0] - b["z"][None, :, 1], b["z"][None, :, 0] - a["z"][:, None, 1])]
    for n in ua + ub:
        ra = sum(a["h"][:, None, i] * np.abs(dot(ua[i], n)) for i in range(2))
        rb = sum(b["h"][None, :, i] * np.abs(dot(ub[i], n)) for i in range(2))
        gaps.append(np.abs(dot(d, n)) - ra - rb)
    return np.max(gaps, axis=0)


def base_footprint_local(sim, base_body_id) -> list:
    """The base's box geoms (chassis, arm column, mast, boom, camera housing) as
    (centre, R, half) in the base body's frame, read from the model."""
    import mujoco

    m, d = sim.model._model, sim.data._data
    R_WB, p_WB = d.xmat[base_body_id].reshape(3, 3), d.xpos[base_body_id]
    out = []
    for g in range(m.ngeom):
        b = m.geom_bodyid[g]
        if (b == base_body_id or m.body_parentid[b] == base_body_id) and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            out.append((R_WB.T @ (d.geom_xpos[g] - p_WB), R_WB.T @ d.geom_xmat[g].reshape(3, 3), m.geom_size[g].copy()))
    return out


def footprint_boxes_world(local_boxes, base_pose) -> list:
    """``local_boxes`` (from ``base_footprint_local``) in the world at ``base_pose`` (a
    BasePose): list of (centre, R, half)."""
    T = base_pose.as_matrix()
    return [(T[:3, :3] @ c + T[:3, 3], T[:3, :3] @ R, h) for c, R, h in local_boxes]


def sim_box_geoms(sim, prefixes) -> list:
    """(centre, R, half) of every box and cylinder geom (visual or collision) whose name
    starts with one of ``prefixes``, in the current simulator state; a cylinder as its
    bounding box."""
    import mujoco

    m, d = sim.model._model, sim.data._data
    out = []
    for g in range(m.ngeom):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if not name.startswith(tuple(prefixes)):
            continue
        size = m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            half = size.copy()
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            half = np.array([size[0], size[0], size[1]])
        else:
            continue
        out.append((d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy(), half))
    return out


def min_clearance_to_base(env, prefixes, set_joint, joint_values, yaw_offsets, pos_noise=0.02, yaw_noise=0.02):
    """Smallest ``separation`` (metres; > 0 means clear) between the geoms named with
    ``prefixes`` and the base's footprint boxes, over every joint value in
    ``joint_values`` (applied with ``set_joint``) and every base pose on ``env``'s arc at
    the yaw offsets ``yaw_offsets``, moved by each corner and the centre of the view
    noise (+-``pos_noise`` in x and y, +-``yaw_noise`` in yaw)."""
    local = base_footprint_local(env.sim, env.robots[0].base_body_id)
    feet = []
    for phi in yaw_offsets:
        bp = env.base_pose_for_yaw(float(phi))
        for dx in (-pos_noise, 0.0, pos_noise):
            for dy in (-pos_noise, 0.0, pos_noise):
                for dyaw in (-yaw_noise, 0.0, yaw_noise):
                    feet += footprint_boxes_world(local, BasePose(bp.x + dx, bp.y + dy, bp.z, bp.yaw + dyaw))
    feet = upright_boxes(feet)
    worst = np.inf
    for q in joint_values:
        set_joint(q)
        worst = min(worst, float(separation(upright_boxes(sim_box_geoms(env.sim, prefixes)), feet).min()))
    return worst


__all__ = ["upright_boxes", "separation", "base_footprint_local", "footprint_boxes_world", "sim_box_geoms",
           "min_clearance_to_base"]
