"""The arm's inverse kinematics for start poses, and the orientation error it (and the
experts' rotation commands) steer by."""
from __future__ import annotations

import mujoco
import numpy as np


def orientation_error(R, target_R) -> np.ndarray:
    """The small-angle rotation (axis times angle, in the frame both matrices are given
    in) that turns ``R`` towards ``target_R``: half the sum of the cross products of their
    columns (exact in direction, sin of the angle in length)."""
    return 0.5 * sum(np.cross(R[:, i], target_R[:, i]) for i in range(3))


def solve_arm_qpos(robot, sim, pos_B, R_B=None, q_start=None, iters=100, tol=1e-5) -> np.ndarray:
    """Arm joint positions that put ``robot``'s grip site at ``pos_B`` (metres, base frame
    B) and, if given, at orientation ``R_B`` (3x3, in B): damped least squares from
    ``q_start`` (default: the robot's rest pose) on a scratch copy of ``sim``'s data, with
    the base at the world origin (B = W), so that the answer is the same, to the last bit,
    whatever base pose the sim holds. RuntimeError if the target is not reached within
    ``tol`` (m, and rad for orientation) in ``iters`` iterations."""
    model = sim.model._model
    data = mujoco.MjData(model)
    data.qpos[:] = sim.data.qpos
    data.qpos[robot.base_qpos_indexes] = 0.0
    qidx, vidx = np.array(robot._ref_joint_pos_indexes), np.array(robot._ref_joint_vel_indexes)
    q = np.array(robot.robot_model.init_qpos if q_start is None else q_start, dtype=float)
    lo, hi = model.jnt_range[robot._ref_joint_indexes].T
    target_pos = np.asarray(pos_B, float)
    target_R = None if R_B is None else np.asarray(R_B, float)
    site = robot.eef_site_id["right"]
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for _ in range(iters):
        data.qpos[qidx] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        err = target_pos - data.site_xpos[site]
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        J = jacp[:, vidx]
        if target_R is not None:
            err = np.concatenate([err, orientation_error(data.site_xmat[site].reshape(3, 3), target_R)])
            J = np.vstack([J, jacr[:, vidx]])
        if np.abs(err).max() < tol:
            return q
        q = np.clip(q + J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(len(err)), err), lo, hi)
    raise RuntimeError(f"arm IK did not reach the gripper target {pos_B} (residual {np.abs(err).max():.2e})")


__all__ = ["orientation_error", "solve_arm_qpos"]
