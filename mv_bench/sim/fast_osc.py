"""FastOSC: robosuite's operational-space arm controller at a fraction of the Python cost.

robosuite runs the arm controller at every physics substep (50 per action at
``control_freq=10`` and a 2 ms timestep). Its ``OperationalSpaceController`` spends that
time in Python/numpy glue: two full-width Jacobians allocated per call through
``MjData.get_site_jacp/jacr`` (called twice more to get the velocities), ``mj_fullM`` into
a fresh nv x nv matrix then fancy-indexed, an explicit ``inv`` of the arm mass matrix, three
SVD ``pinv``\\ s, an explicit 7x7 nullspace matrix, and a dozen small ``np.array`` copies.

``FastOSC`` computes the same torques with:

* one ``mujoco.mj_jacSite`` call into a preallocated 6 x nv buffer per substep (plus one
  for the arm's base site only when that site can move, e.g. a base on planar joints);
* one compiled (numba) kernel that gathers the arm's Jacobian columns, velocities, joint
  state and the arm block of the mass matrix straight from ``qM`` (index map built once);
* one compiled kernel for the control law, using Cholesky solves instead of inverses and
  the identity ``N^T M u = M u - J^T Lambda (J u)`` (because ``M^-1 M u = u``) instead of
  forming ``Jbar`` and the nullspace matrix.

The maths is robosuite's, term for term (see ``run_controller``); results agree with the
stock controller to rounding (tests/test_fast_osc.py bounds the difference). Where
the stock controller's ``pinv`` could differ from an inverse -- a numerically singular
mass matrix or task-space inertia -- FastOSC hands that substep to the stock code.

Supported fast path: one reference site, no interpolators, any ``input_type`` /
``input_ref_frame`` / ``impedance_mode`` / ``uncouple_pos_ori`` / ``control_ori`` (the goal
setting, i.e. ``set_goal``/``reset_goal``, is the parent's code unchanged). Anything else
runs the parent's implementation explicitly (``FastOSC.fast_path_reason`` says why).

The base frame. With ``input_ref_frame="base"`` the goal is stored in the arm's base frame
(the site ``{naming_prefix}{arm}_center``) and mapped to the world at every substep with
``origin_pos``/``origin_ori``. Those are *not* cached at construction: robosuite's composite
controller reads the site's ``site_xpos``/``site_xmat`` from ``sim.data`` and calls
``update_origin`` at every substep (``CompositeController.update_state``, from
``Robot.control`` and again from ``CompositeController.run_controller``). FastOSC uses them
exactly as the stock controller does (and the base-site velocity, read each substep, is
subtracted from the end-effector velocity as in the stock code). ``use_fast_osc`` also
replaces that composite's ``update_state`` on the same robot with an equivalent that caches
the site ids instead of looking names up twice per substep.

Installing: ``use_fast_osc(robot)`` converts one robot's loaded stock OSC arm controllers
(never globally: a stock robot in the same process keeps stock controllers).
``MVPandaRobot`` calls it from its ``_load_controller``, so every controller (re)load, e.g.
in ``Robot.reset``, gets FastOSC again. In mv_bench's envs the substeps after a policy step
call the kernels (``mv_bench.sim.osc_kernels``) from ``mv_bench.sim.fused_step``'s compiled loop instead of
``update``/``run_controller``, and the policy step sets the goal with ``set_goal_lean``
(robosuite's arithmetic, less what it discards); the state they leave is the same.
"""
from __future__ import annotations

import logging

from typing import NamedTuple

import mujoco
import numpy as np
from robosuite.controllers.composite.composite_controller import CompositeController
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.utils import transform_utils as T

from mv_bench.sim.osc_kernels import (NULLSPACE_KP, NULLSPACE_KV, body_has_dofs_above, gather_state, mass_index_map,
                                      osc_torques)

__all__ = ["FastOSC", "OSCKernelState", "use_fast_osc", "is_fast_osc"]

logger = logging.getLogger(__name__)

class OSCKernelState(NamedTuple):
    """What the compiled kernels take from a :class:`FastOSC` besides its robosuite
    attributes (``ref_pos``, ``J_full``, ``goal_pos``, gains, ...): the MuJoCo handles, index
    maps and buffers built by its fast-path setup (see :meth:`FastOSC.kernel_state`)."""

    #: the ``mujoco.MjModel`` and ``mujoco.MjData`` the arrays below belong to
    model: mujoco.MjModel
    data: mujoco.MjData
    #: the arm's degrees of freedom
    n: int
    #: (n, n) address in ``qM`` of each entry of the arm block of the mass matrix, -1 for zero
    m_src: np.ndarray
    #: the arm joints' ``qpos`` and ``qvel`` addresses, (n,) int64
    qpos_idx: np.ndarray
    qvel_idx: np.ndarray
    #: site ids of the reference (end-effector) site and of the arm's base site
    sid: int
    base_sid: int
    #: whether a joint lies between the base site and the world (its velocity is then read)
    base_moving: bool
    #: (6, nv) Jacobian buffers of the reference site and of the base site (rows: linear, angular)
    jac6: np.ndarray
    jacb: np.ndarray
    #: (6,) the reference site's velocity (see :attr:`FastOSC.ref_vel6`)
    ref_vel6: np.ndarray


def _f64(x):
    """``x`` as a C-contiguous float64 array (no copy if it already is one)."""
    return np.ascontiguousarray(x, dtype=np.float64)


# --------------------------------------------------------------------------------------
# The controller
# --------------------------------------------------------------------------------------
class FastOSC(OperationalSpaceController):
    """Drop-in ``OperationalSpaceController`` with the same torques and less overhead.

    Construct it like the parent, or convert a loaded stock controller with
    ``FastOSC.from_controller(ctrl)`` (keeps all its state: goals, gains, initial joints).
    The per-substep work (``update`` and ``run_controller``) is replaced; goal handling
    (``set_goal``, ``reset_goal``, ``compute_goal_*``) is the parent's.
    """

    # Until _fast_setup() succeeds every call goes to the parent (this is also what
    # happens inside the parent's __init__, which calls update()).
    _fast_ok = False
    fast_path_reason = "not set up"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._fast_setup()

    @classmethod
    def from_controller(cls, ctrl: OperationalSpaceController) -> "FastOSC":
        """A FastOSC carrying ``ctrl``'s complete state (no sim calls, no re-init)."""
        if not isinstance(ctrl, OperationalSpaceController):
            raise TypeError(f"expected an OperationalSpaceController, got {type(ctrl).__name__}")
        new = cls.__new__(cls)
        new.__dict__.update(ctrl.__dict__)
        new._fast_setup()
        return new

    # ---- copy / pickle: views and raw MjData handles are rebuilt, never copied ----------
    _VIEW_ATTRS = ("_jacp", "_jacr", "_jacbp", "_jacbr", "J_pos", "J_ori", "ref_pos_vel", "ref_ori_vel")
    _DATA_ATTRS = ("_m", "_d", "_qpos", "_qvel", "_qM", "_site_xpos", "_site_xmat", "_qfrc_bias")

    def __getstate__(self):
        state = self.__dict__.copy()
        if state.get("_fast_ok", False):
            for name in self._VIEW_ATTRS + self._DATA_ATTRS:
                state.pop(name, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.__dict__.get("_fast_ok", False):
            self._make_views()
            self._d = None
            try:
                self._bind_data()
            except AttributeError:  # sim not restored yet; update() binds on first use
                pass

    def _make_views(self):
        self._jacp, self._jacr = self._jac6[:3], self._jac6[3:]
        self._jacbp, self._jacbr = self._jacb[:3], self._jacb[3:]
        self.J_pos, self.J_ori = self.J_full[:3], self.J_full[3:]
        self.ref_pos_vel, self.ref_ori_vel = self._ref_vel6[:3], self._ref_vel6[3:]

    # ---- setup ------------------------------------------------------------------------
    def _fast_setup(self):
        self._fast_ok = False
        reason = self._fast_unsupported_reason()
        if reason is not None:
            self.fast_path_reason = reason
            logger.info("FastOSC: using robosuite's OSC code for %s: %s", self.ref_name, reason)
            return
        m = self.sim.model._model
        self._n = n = len(self.qvel_index)
        self._qpos_idx = np.asarray(self.qpos_index, dtype=np.int64).reshape(n)
        self._qvel_idx = np.asarray(self.qvel_index, dtype=np.int64).reshape(n)
        self._sid = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, self.ref_name))
        base_site = f"{self.naming_prefix}{self.part_name}_center"
        self._base_sid = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, base_site))
        if self._sid < 0 or self._base_sid < 0:
            self.fast_path_reason = f"site {self.ref_name!r} or {base_site!r} not in the model"
            logger.info("FastOSC: %s; using robosuite's OSC code", self.fast_path_reason)
            return
        # The base site can only move if a joint lies between it and the world.
        self._base_moving = body_has_dofs_above(m, int(m.site_bodyid[self._base_sid]))
        # qM (MuJoCo's legacy sparse inertia) index for each arm-block entry; -1 = zero.
        self._m_src = mass_index_map(m, self._qvel_idx)

        nv = m.nv
        self._jac6 = np.zeros((6, nv))
        self._jacb = np.zeros((6, nv))
        # Persistent state arrays are updated in place as in the parent; the Jacobian and
        # velocity halves become views of one buffer each. Current values are kept (the
        # first substep after a reset runs on the state taken at construction, as stock).
        J_full = np.zeros((6, n))
        J_full[:3] = self.J_pos
        J_full[3:] = self.J_ori
        self.J_full = J_full
        self._ref_vel6 = np.zeros(6)
        self._ref_vel6[:3] = self.ref_pos_vel
        self._ref_vel6[3:] = self.ref_ori_vel
        self._make_views()
        if not (self.ref_pos.dtype == np.float64 and self.ref_pos.flags.c_contiguous):
            self.ref_pos = _f64(self.ref_pos)
        if not (self.ref_ori_mat.dtype == np.float64 and self.ref_ori_mat.flags.c_contiguous):
            self.ref_ori_mat = _f64(self.ref_ori_mat)
        self._coerce_inputs()
        if self.mass_matrix is not None:
            self.mass_matrix = np.ascontiguousarray(self.mass_matrix)  # one kernel signature
        self._d = None
        self._bind_data()

        # Self-check of the qM index map against mj_fullM (guards MuJoCo format changes).
        d = self._d
        full = np.zeros((nv, nv))
        mujoco.mj_fullM(m, full, d.qM)
        mine = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                s = self._m_src[i, j]
                mine[i, j] = d.qM[s] if s >= 0 else 0.0
        if not np.array_equal(mine, full[np.ix_(self._qvel_idx, self._qvel_idx)]):
            self.fast_path_reason = "qM layout check failed"
            logger.warning("FastOSC: qM layout check failed; using robosuite's OSC code")
            return
        self._fast_ok = True
        self.fast_path_reason = None

    def _fast_unsupported_reason(self):
        if self.num_ref_sites != 1 or not isinstance(self.ref_name, str):
            return "more than one reference site"
        if self.interpolator_pos is not None or self.interpolator_ori is not None:
            return "interpolators"
        if self.input_ref_frame not in ("base", "world"):
            return f"input_ref_frame={self.input_ref_frame!r}"
        if len(self.qvel_index) != len(self.qpos_index):
            return "qpos/qvel index length mismatch"
        return None

    def _bind_data(self):
        """Cache the MjModel/MjData handles and the numpy views used every substep."""
        self._m = self.sim.model._model
        d = self._d = self.sim.data._data
        self._qpos, self._qvel, self._qM = d.qpos, d.qvel, d.qM
        self._site_xpos, self._site_xmat, self._qfrc_bias = d.site_xpos, d.site_xmat, d.qfrc_bias

    def kernel_state(self) -> OSCKernelState:
        """The handles and buffers the compiled kernels take, bound to the sim's MjData now
        (bound anew first if the sim has a new MjData). Only on the fast path
        (:func:`is_fast_osc`)."""
        if self._d is not self.sim.data._data:
            self._bind_data()
        return OSCKernelState(self._m, self._d, self._n, self._m_src, self._qpos_idx, self._qvel_idx, self._sid,
                              self._base_sid, self._base_moving, self._jac6, self._jacb, self._ref_vel6)

    @property
    def ref_vel6(self) -> np.ndarray:
        """The reference site's velocity, (6,): linear (m/s) then angular (rad/s), in the
        world frame; ``ref_pos_vel`` and ``ref_ori_vel`` are views of its halves. Fast path only."""
        return self._ref_vel6

    def _coerce_inputs(self):
        # The kernels take float64 C arrays; numpy would promote to float64 anyway, so the
        # values the control law sees are unchanged.
        for name in ("goal_pos", "goal_ori", "origin_pos", "origin_ori", "kp", "kd", "initial_joint"):
            v = getattr(self, name, None)
            if v is not None:
                setattr(self, name, _f64(v))

    # ---- per-action (parent's code, inputs normalised for the kernels) ------------------
    def set_goal(self, action):
        super().set_goal(action)
        if self._fast_ok:
            self.goal_pos = _f64(self.goal_pos)
            self.goal_ori = _f64(self.goal_ori)
            self.kp = _f64(self.kp)
            self.kd = _f64(self.kd)

    def lean_goal_reason(self):
        """None if :meth:`set_goal_lean` computes the goal itself, else why it hands it to
        ``set_goal`` (robosuite's code)."""
        if not self._fast_ok:
            return "off the fast path"
        if self.impedance_mode != "fixed" or self.input_type != "delta":
            return f"impedance_mode={self.impedance_mode!r}, input_type={self.input_type!r}"
        if self.position_limits is not None or self.orientation_limits is not None:
            return "position or orientation limits"
        if self._goal_update_mode not in ("achieved", "desired"):
            return f"goal_update_mode={self._goal_update_mode!r}"
        if self.goal_pos is None or self.goal_ori is None or (self.input_ref_frame == "base" and self.origin_pos is None):
            return "no goal or origin yet"
        return None

    def set_goal_lean(self, action):
        """The goal that ``set_goal(action)`` sets, with the same numpy operations on the same
        values (so the same bits), less the work whose results robosuite discards (the
        quaternion of ``mat2pose``, a second inverse of the same origin pose) or repeats (a
        second product with it, for the position). Runs in the
        fused policy step (``MVPandaRobot.fused_policy_step``); ``set_goal`` where
        ``lean_goal_reason`` is not None.

        ``action``: the arm's part of the policy action (``control_dim``, in [input_min,
        input_max] after clipping): a position delta (metres after scaling) and, with
        ``control_ori``, an axis-angle delta (radians), in the ``input_ref_frame``. Sets
        ``goal_pos`` (metres) and ``goal_ori`` (3x3) in that frame."""
        if self.lean_goal_reason() is not None:
            return self.set_goal(action)
        self.update()
        scaled = self.scale_action(action)
        rotation = T.quat2mat(T.axisangle2quat(scaled[3:6] if self.use_ori is True else np.zeros(3)))
        if self._goal_update_mode == "desired":
            pos, ori = self.goal_pos, self.goal_ori
        elif self.input_ref_frame == "base":
            # the reference site's pose in the base frame, inv(T_W_base) @ T_W_site. robosuite's
            # world_to_origin_frame takes the position from a second product, whose right
            # factor (the identity, the position in its last column) differs from this one's
            # in columns 0-2 only; column 3 of a product depends on column 3 of its right
            # factor alone, so this product gives both, bit for bit.
            origin_inv = T.pose_inv(T.make_pose(self.origin_pos, self.origin_ori))
            site_B = origin_inv.dot(T.make_pose(self.ref_pos, self.ref_ori_mat))
            pos, ori = site_B[:3, 3], site_B[:3, :3]
        else:
            pos, ori = self.ref_pos, self.ref_ori_mat
        self.goal_pos = _f64(pos + scaled[0:3])
        self.goal_ori = _f64(np.dot(rotation, ori))

    def reset_goal(self, goal_update_mode="achieved"):
        super().reset_goal(goal_update_mode)
        if self._fast_ok:
            self.goal_pos = _f64(self.goal_pos)
            self.goal_ori = _f64(self.goal_ori)

    def update_initial_joints(self, initial_joints):
        super().update_initial_joints(initial_joints)
        if self._fast_ok:
            self.initial_joint = _f64(self.initial_joint)

    def update_origin(self, origin_pos, origin_ori):
        if self._fast_ok:
            origin_pos = _f64(origin_pos)
            origin_ori = _f64(origin_ori)
        self.origin_pos = origin_pos
        self.origin_ori = origin_ori

    # ---- per-substep ----------------------------------------------------------------------
    def update(self, force=False):
        """Same state as ``Controller.update`` (same attributes, same aliasing: ``ref_*`` and
        ``J_*`` updated in place, ``joint_pos``/``joint_vel``/``mass_matrix`` new arrays)."""
        if not self._fast_ok:
            return super().update(force)
        if not (self.new_update or force):
            return
        if force or not self.lite_physics:
            self.sim.forward()
        d = self.sim.data._data
        if d is not self._d:
            self._bind_data()
        mujoco.mj_jacSite(self._m, d, self._jacp, self._jacr, self._sid)
        n = self._n
        self.joint_pos = np.empty(n)
        self.joint_vel = np.empty(n)
        self.mass_matrix = np.empty((n, n))
        gather_state(
            self._jac6, self._qvel, self._qpos, self._qM, self._m_src, self._qpos_idx, self._qvel_idx,
            self._site_xpos, self._site_xmat, self._sid,
            self.ref_pos, self.ref_ori_mat, self._ref_vel6, self.J_full,
            self.joint_pos, self.joint_vel, self.mass_matrix,
        )  # fmt: skip
        self.new_update = False

    def run_controller(self):
        if not self._fast_ok:
            return super().run_controller()
        self.update()
        base_frame = self.input_ref_frame == "base"
        if base_frame and self.origin_pos is None:
            return super().run_controller()  # stock behaviour (it fails the same way)
        if self._base_moving:
            mujoco.mj_jacSite(self._m, self._d, self._jacbp, self._jacbr, self._base_sid)
        torques = np.empty(self._n)
        ok = osc_torques(
            self.mass_matrix, self.J_full, self.ref_pos, self.ref_ori_mat, self._ref_vel6,
            self._jacb, self._qvel, self._base_moving,
            self.origin_pos, self.origin_ori, self.goal_pos, self.goal_ori, base_frame,
            self.kp, self.kd, self.initial_joint, self.joint_pos, self.joint_vel,
            self._qfrc_bias, self._qvel_idx, bool(self.uncoupling), NULLSPACE_KP, NULLSPACE_KV, torques,
        )  # fmt: skip
        if not ok:
            # Numerically singular M or Lambda^-1: let the stock pinv-based code decide.
            self.fast_fallbacks = getattr(self, "fast_fallbacks", 0) + 1
            return super().run_controller()
        self.torques = torques
        # Controller.run_controller's only job: mark the state stale for the next substep.
        self.new_update = True
        return torques


def is_fast_osc(ctrl) -> bool:
    """True if ``ctrl`` is a FastOSC whose fast path is active."""
    return isinstance(ctrl, FastOSC) and ctrl._fast_ok


# --------------------------------------------------------------------------------------
# Composite controller: base pose from cached site ids
# --------------------------------------------------------------------------------------
class _FastBasePoseUpdate:
    """Replacement for one ``CompositeController`` instance's ``update_state``: for each arm,
    ``update_origin(site_xpos, site_xmat)`` of the arm's ``_center`` site, read from the sim
    at every call like the stock method, with the site ids looked up once."""

    def __init__(self, composite):
        self._composite = composite
        self._d = None

    def __getstate__(self):
        return {"_composite": self._composite, "_d": None}

    def _bind(self):
        c = self._composite
        self._d = d = c.sim.data._data
        self._xpos, self._xmat = d.site_xpos, d.site_xmat
        self._sids = []
        for arm in c.arms:
            ctrl = c.part_controllers[arm]
            name = f"{ctrl.naming_prefix}{ctrl.part_name}_center"
            self._sids.append((arm, c.sim.model.site_name2id(name)))

    def __call__(self):
        c = self._composite
        if c.sim.data._data is not self._d:
            self._bind()
        xpos, xmat, pcs = self._xpos, self._xmat, c.part_controllers
        for arm, sid in self._sids:
            ctrl = pcs[arm]
            pos = xpos[sid].copy()
            ori = xmat[sid].reshape(3, 3).copy()
            if type(ctrl) is FastOSC:
                # What FastOSC.update_origin does, minus the dtype check (float64 C already).
                ctrl.origin_pos = pos
                ctrl.origin_ori = ori
            else:
                ctrl.update_origin(pos, ori)


def _patch_composite(composite) -> bool:
    cls = type(composite)
    if not isinstance(composite, CompositeController):
        return False
    if cls.update_state is not CompositeController.update_state or (
        cls.get_controller_base_pose is not CompositeController.get_controller_base_pose
    ):
        return False  # a subclass with its own notion of the base pose: leave it alone
    if not isinstance(composite.__dict__.get("update_state"), _FastBasePoseUpdate):
        composite.update_state = _FastBasePoseUpdate(composite)
    return True


# --------------------------------------------------------------------------------------
# Installing
# --------------------------------------------------------------------------------------
def use_fast_osc(robot):
    """Replace ``robot``'s currently loaded stock OSC arm controllers by FastOSC (same
    state) and give its composite controller the cached base-pose update. Other controller
    types, and subclasses of the OSC, are left as they are. Idempotent. Robots whose
    ``_load_controller`` calls it after ``super()`` (``MVPandaRobot``) use FastOSC after every
    controller (re)load. Returns ``robot``."""
    composite = getattr(robot, "composite_controller", None)
    if composite is None:
        return robot
    converted = False
    for arm in robot.arms:
        ctrl = composite.part_controllers.get(arm)
        if type(ctrl) is OperationalSpaceController:
            composite.part_controllers[arm] = FastOSC.from_controller(ctrl)
            converted = True
        elif isinstance(ctrl, FastOSC):
            converted = True
    if converted:
        _patch_composite(composite)
    return robot
