"""The compiled (numba) kernels of the operational-space controller's fast path.

Shared by :class:`mv_bench.sim.fast_osc.FastOSC` (one substep at a time, from Python) and
:func:`mv_bench.sim.fused_step.substep_loop` (every substep of a control step in one
compiled loop). Units are MuJoCo's: metres, radians, seconds, newtons and newton-metres;
positions and orientations in the world frame unless named otherwise.

* :func:`gather_state`: the arm state ``Controller.update`` computes (site pose and
  velocity, arm Jacobian, joint state, the arm block of the mass matrix) from MjData.
* :func:`osc_torques`: robosuite's OSC law (``osc.py`` ``run_controller``, no
  interpolators), with Cholesky solves instead of inverses and pseudo-inverses.
* :func:`chol`, :func:`chol_solve`: the in-place Cholesky factor and solve they use.
* :func:`mass_index_map`, :func:`body_has_dofs_above`: the index map and the flag they
  take, built once per model (plain Python).
"""
from __future__ import annotations

import numba
import numpy as np

__all__ = ["NULLSPACE_KP", "NULLSPACE_KV", "PIVOT_RTOL", "gather_state", "chol", "chol_solve", "osc_torques",
           "mass_index_map", "body_has_dofs_above"]

# Gains of robosuite's nullspace posture term (control_utils.nullspace_torques defaults).
NULLSPACE_KP = 10.0
NULLSPACE_KV = np.sqrt(NULLSPACE_KP) * 2
# A Cholesky pivot below this fraction of the matrix's largest diagonal entry means the
# matrix is numerically singular (condition number >~ 1e12); the stock controller's pinv
# may then differ from an inverse, so that substep is computed by the stock code instead.
PIVOT_RTOL = 1e-12

_njit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_njit
def gather_state(
    jac6, qvel, qpos, qM, m_src, qpos_idx, qvel_idx, site_xpos, site_xmat, sid,
    ref_pos, ref_ori_mat, ref_vel6, J_full, joint_pos, joint_vel, mass_matrix,
):  # fmt: skip
    """Fill the controller state from MjData (what Controller.update computes)."""
    nv = qvel.shape[0]
    n = qvel_idx.shape[0]
    for r in range(6):
        s = 0.0
        for k in range(nv):
            s += jac6[r, k] * qvel[k]
        ref_vel6[r] = s
        for c in range(n):
            J_full[r, c] = jac6[r, qvel_idx[c]]
    for i in range(3):
        ref_pos[i] = site_xpos[sid, i]
        for j in range(3):
            ref_ori_mat[i, j] = site_xmat[sid, 3 * i + j]
    for i in range(n):
        joint_pos[i] = qpos[qpos_idx[i]]
        joint_vel[i] = qvel[qvel_idx[i]]
        for j in range(n):
            src = m_src[i, j]
            mass_matrix[i, j] = qM[src] if src >= 0 else 0.0


@_njit
def chol(A, n, rtol):
    """In-place lower Cholesky factor of the leading n x n block of A. False if the
    matrix is not (numerically) positive definite."""
    dmax = 0.0
    for i in range(n):
        if A[i, i] > dmax:
            dmax = A[i, i]
    tol = rtol * dmax
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= A[j, k] * A[j, k]
        if not s > tol:  # also catches NaN
            return False
        ljj = np.sqrt(s)
        A[j, j] = ljj
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= A[i, k] * A[j, k]
            A[i, j] = t / ljj
    return True


@_njit
def chol_solve(L, n, b):
    """Solve (L L^T) x = b in place (b has length n)."""
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * b[k]
        b[i] = t / L[i, i]
    for i in range(n - 1, -1, -1):
        t = b[i]
        for k in range(i + 1, n):
            t -= L[k, i] * b[k]
        b[i] = t / L[i, i]


@_njit
def osc_torques(
    M, J, ref_pos, R, ref_vel6, jac_base, qvel, base_moving,
    origin_pos, origin_ori, goal_pos, goal_ori, base_frame,
    kp, kd, q0, q, qd, qfrc_bias, qvel_idx, uncouple, null_kp, null_kv, out,
):  # fmt: skip
    """robosuite's OSC law (osc.py run_controller, no interpolators) into ``out``.

    One function of more than 80 lines: a single compiled call per substep, its steps in
    the order of robosuite's ``run_controller``, so that the two read side by side.

    Returns False (``out`` undefined) if a matrix that the stock code inverts/pinvs is
    numerically singular."""
    n = M.shape[0]
    nv = qvel.shape[0]

    # Velocity of the arm's base site (get_site_xvelp/xvelr of "<prefix><arm>_center").
    bv = np.zeros(6)
    if base_moving:
        for r in range(6):
            s = 0.0
            for k in range(nv):
                s += jac_base[r, k] * qvel[k]
            bv[r] = s

    # Desired pose in the world.
    dp = np.empty(3)
    Rd = np.empty((3, 3))
    if base_frame:
        for i in range(3):
            s = 0.0
            for k in range(3):
                s += origin_ori[i, k] * goal_pos[k]
            dp[i] = origin_pos[i] + s
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += origin_ori[i, k] * goal_ori[k, j]
                Rd[i, j] = s
    else:
        for i in range(3):
            dp[i] = goal_pos[i]
            for j in range(3):
                Rd[i, j] = goal_ori[i, j]

    # orientation_error(desired, current) = 0.5 * sum_c current[:, c] x desired[:, c]
    e0 = 0.0
    e1 = 0.0
    e2 = 0.0
    for c in range(3):
        a0, a1, a2 = R[0, c], R[1, c], R[2, c]
        b0, b1, b2 = Rd[0, c], Rd[1, c], Rd[2, c]
        e0 += a1 * b2 - a2 * b1
        e1 += a2 * b0 - a0 * b2
        e2 += a0 * b1 - a1 * b0
    ori_err = np.empty(3)
    ori_err[0] = 0.5 * e0
    ori_err[1] = 0.5 * e1
    ori_err[2] = 0.5 * e2

    # Desired force (pos) and torque (ori): kp * err + kd * vel_err.
    wrench = np.empty(6)
    for i in range(3):
        wrench[i] = (dp[i] - ref_pos[i]) * kp[i] + (-(ref_vel6[i] - bv[i])) * kd[i]
        wrench[3 + i] = ori_err[i] * kp[3 + i] + (-(ref_vel6[3 + i] - bv[3 + i])) * kd[3 + i]

    # X = M^-1 J^T (n x 6) through a Cholesky factor of the arm mass matrix.
    L = M.copy()
    if not chol(L, n, PIVOT_RTOL):
        return False
    X = np.empty((n, 6))
    col = np.empty(n)
    for r in range(6):
        for i in range(n):
            col[i] = J[r, i]
        chol_solve(L, n, col)
        for i in range(n):
            X[i, r] = col[i]

    # Lambda^-1 = J M^-1 J^T (6 x 6); its diagonal blocks are the pos/ori Lambda^-1.
    Li = np.empty((6, 6))
    for a in range(6):
        for b in range(6):
            s = 0.0
            for i in range(n):
                s += J[a, i] * X[i, b]
            Li[a, b] = s
    Lf = Li.copy()
    if not chol(Lf, 6, PIVOT_RTOL):
        return False

    # Nullspace posture term: N^T (M u) with u = kp (q0 - q) - kv qd and
    # N = I - M^-1 J^T Lambda J, i.e. M u - J^T Lambda (J u).
    u = np.empty(n)
    for i in range(n):
        u[i] = null_kp * (q0[i] - q[i]) - null_kv * qd[i]
    z = np.empty(6)
    for r in range(6):
        s = 0.0
        for i in range(n):
            s += J[r, i] * u[i]
        z[r] = s
    chol_solve(Lf, 6, z)

    # Decoupled wrench.
    dw = wrench.copy()
    if uncouple:
        P = np.empty((3, 3))
        O = np.empty((3, 3))
        for i in range(3):
            for j in range(3):
                P[i, j] = Li[i, j]
                O[i, j] = Li[3 + i, 3 + j]
        if not chol(P, 3, PIVOT_RTOL):
            return False
        if not chol(O, 3, PIVOT_RTOL):
            return False
        f = dw[:3]
        t = dw[3:]
        chol_solve(P, 3, f)
        chol_solve(O, 3, t)
    else:
        chol_solve(Lf, 6, dw)

    # tau = J^T dw + gravity/bias compensation + N^T M u
    for i in range(n):
        s_task = 0.0
        s_null = 0.0
        for r in range(6):
            s_task += J[r, i] * dw[r]
            s_null += J[r, i] * z[r]
        mu = 0.0
        for k in range(n):
            mu += M[i, k] * u[k]
        out[i] = s_task + qfrc_bias[qvel_idx[i]] + (mu - s_null)
    return True


def body_has_dofs_above(m, body_id) -> bool:
    """Whether a joint lies between body ``body_id`` of ``mujoco.MjModel`` ``m`` and the world."""
    b = body_id
    while b > 0:
        if m.body_dofnum[b] > 0:
            return True
        b = int(m.body_parentid[b])
    return False


def mass_index_map(m, dofs) -> np.ndarray:
    """Map (i, j) of the dofs x dofs block of M to its address in ``qM``.

    Legacy qM layout: row i starts at dof_Madr[i] with the diagonal, followed by the
    entries of i's ancestor dofs, nearest first; pairs that are not ancestor and
    descendant are zero."""
    pos = {int(g): a for a, g in enumerate(dofs)}
    n = len(dofs)
    src = -np.ones((n, n), dtype=np.int64)
    for a, g in enumerate(dofs):
        adr = int(m.dof_Madr[g])
        j = int(g)
        while j >= 0:
            if j in pos:
                b = pos[j]
                src[a, b] = src[b, a] = adr
            adr += 1
            j = int(m.dof_parentid[j])
    return src
