"""One fused loop for the physics substeps of a control step, after a lean policy step.

robosuite's ``step`` runs ``control_timestep / model_timestep`` physics substeps per action
(50 at 10 Hz and a 2 ms timestep), each through Python: ``sim.step1``, ``_pre_action`` ->
``robot.control`` -> the arm controller's ``update``/``run_controller`` -> the clipped
torques into ``ctrl``, ``sim.step2``, ``_update_observables``. In an mv_bench env only the
first substep of a control step (the *policy step*: new goals, the gripper command, the
robot's proprioceptive buffers) does anything but recompute the arm's OSC torques; the
other substeps (``MVPandaRobot.control`` with ``policy_step=False``) read the arm state,
compute the torques and write them, and the env's ``_update_observables``
(``mv_bench.sim.observations.StepEndObservations``) does nothing.

:class:`FusedStepMixin` runs a control step as: ``sim.step1`` of the policy substep (through
the bindings); ``MVPandaRobot.fused_policy_step``, the policy substep's control in Python
less the arm's torques (the arm's origin and goal, and the gripper's command into
``ctrl``, with robosuite's arithmetic; the proprioceptive buffers' pushes recorded and
applied when a buffer is read); then one compiled (numba) loop over all
50 substeps, the first entered after its ``mj_step1``, that calls MuJoCo's C functions
``mj_step1``, ``mj_jacSite`` and ``mj_step2`` itself, with FastOSC's kernels
(``osc_kernels.gather_state``, ``osc_kernels.osc_torques``) on the same MjData arrays, in the same order and with
the same inputs as the Python path. The trajectory is therefore the same bit for bit
(tests/test_fused_substeps.py checks it on every task): nothing is approximated, only the
Python between the calls is gone.

What stays on robosuite's code (``fused_substeps=False`` runs everything there):

* a substep at which FastOSC would hand the torques to the stock controller (a numerically
  singular mass matrix or task-space inertia): the loop stops after that substep's
  ``mj_step1`` and the Python path finishes it, then the loop resumes;
* whole control steps whose preconditions fail (see ``fused_step_reason``): an arm
  controller off FastOSC's fast path, a composite or gripper controller other than
  ``fused_policy_step`` covers (``MVPandaRobot.fused_policy_reason``), ``lite_physics=False``,
  an env or robot class (or instance) with its own ``_pre_action`` or ``control``, an env
  whose ``_update_observables`` is not ``StepEndObservations``' (which polls nothing
  between steps), or
  MjData whose peak arena-and-stack use has passed half of its memory (``narena``).

Sensors. MuJoCo evaluates every sensor at every substep (the position and velocity stages
in ``mj_step1``, the acceleration stage, with ``mj_rnePostConstraint`` for force and torque
sensors, in ``mj_step2``), and nothing feeds them back into the dynamics. Between two
control steps nothing reads them either: robosuite reads ``sensordata`` at the policy step
(the gripper's force-torque sensor, after the policy substep's ``mj_step1``) and after the
step. So the loop runs every substep but the last with ``mjDSBL_SENSOR`` set, and the last
one with the model's own flags: ``sensordata`` (and the acceleration stage's ``cacc``,
``cfrc_int``, ``cfrc_ext``) end each control step as robosuite's step leaves them, and the
policy substep's ``mj_step1`` (in Python, before the loop) evaluates its stages as usual.
The flags are restored however a step ends. Models with a user or plugin sensor, or a
process with MuJoCo's sensor callback set (code that may count on being called at every
substep), keep their sensors at every substep (``sensor_skip_reason``).

The last condition is the guard against MuJoCo fatal errors: the Python bindings turn an
``mju_error`` (in a substep, a stack overflow of ``mj_stackAlloc``) into ``mujoco.FatalError``,
which robomimic's rollouts catch; called from compiled code, the same error would end the
process. Memory that has never been more than half used leaves the substeps of one control
step room to double their contacts and constraints; past that, every step runs through the
bindings, and an overflow raises ``mujoco.FatalError`` as without this mixin.
"""
from __future__ import annotations

import ctypes
import os

import mujoco
import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic
from robosuite.environments.robot_env import RobotEnv

from mv_bench.sim.osc_kernels import NULLSPACE_KP, NULLSPACE_KV, gather_state, osc_torques

__all__ = ["FusedStepMixin", "sensor_skip_reason"]


def _mujoco_c_addresses():
    """Addresses of ``mj_step1``, ``mj_step2`` and ``mj_jacSite`` in the MuJoCo library that
    the ``mujoco`` bindings loaded (the same shared object: same code, same globals), or
    None where that library is not the Linux file the wheel ships (then every step runs on
    robosuite's code; see ``fused_step_reason``)."""
    path = os.path.join(os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}")
    try:
        lib = ctypes.CDLL(path)
    except OSError:
        return None
    return tuple(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value for name in ("mj_step1", "mj_step2", "mj_jacSite"))


_C_FUNCTIONS = _mujoco_c_addresses()

_I64 = ir.IntType(64)


@intrinsic
def _call_step(typingctx, fn, m, d):
    """``fn(m, d)`` for the C function at address ``fn`` (``mj_step1``/``mj_step2``
    signature: ``void (const mjModel*, mjData*)``; pointers as 64-bit integers)."""
    if not all(isinstance(t, types.Integer) and t.bitwidth == 64 for t in (fn, m, d)):
        return None
    sig = types.void(fn, m, d)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I64, _I64])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), args[1:])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_jac_site(typingctx, fn, m, d, jacp, jacr, site):
    """``fn(m, d, jacp, jacr, site)`` for the C function at address ``fn`` (``mj_jacSite``:
    ``void (const mjModel*, const mjData*, mjtNum* jacp, mjtNum* jacr, int site)``; pointers as 64-bit integers, ``site`` an int32)."""
    if not all(isinstance(t, types.Integer) and t.bitwidth == 64 for t in (fn, m, d, jacp, jacr)):
        return None
    if not (isinstance(site, types.Integer) and site.bitwidth == 32):
        return None
    sig = types.void(fn, m, d, jacp, jacr, site)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [_I64, _I64, _I64, _I64, ir.IntType(32)])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), args[1:])
        return context.get_dummy_value()

    return sig, codegen


# The C functions' addresses are arguments, not compiled-in constants: the kernel can be cached.
@numba.njit(cache=True, error_model="numpy")
def _substep_loop(
    fn_step1, fn_step2, fn_jac_site, m, d, k0, n, k0_after_step1,
    qpos, qvel, qM, qfrc_bias, site_xpos, site_xmat, ctrl,
    m_src, qpos_idx, qvel_idx, sid, base_sid, base_moving, jac6, jacb,
    ref_pos, ref_ori_mat, ref_vel6, J_full, joint_pos, joint_vel, mass_matrix,
    origin_pos, origin_ori, goal_pos, goal_ori, base_frame, kp, kd, q0, uncouple,
    act_idx, ctrl_lo, ctrl_hi, torques,
):  # fmt: skip
    """Substeps ``k0 .. n-1`` of a control step, each what robosuite's step does to the
    arm at a substep, with ``MVPandaRobot.control``'s arm update: ``mj_step1``; arm state
    (``FastOSC.update``); base-site pose as the controller origin (``update_origin``); OSC
    torques (``FastOSC.run_controller``); torques clipped to the actuators' ``ctrl`` range
    (N m); ``mj_step2``. ``k0_after_step1``: substep ``k0`` has had its ``mj_step1`` (the
    policy substep, whose goals and gripper command Python has just set) and starts at
    the arm state.

    ``fn_*``: addresses of MuJoCo's C functions (``_mujoco_c_addresses``). ``m``, ``d``:
    addresses of the mjModel and mjData that the arrays belong to. The
    controller-state arrays are written in place with each substep's values.

    Returns ``2 k`` when substeps ``k0 .. k-1`` are done (``k == n``: all of them), or
    ``2 k + 1`` when substep ``k`` stopped after its ``mj_step1`` because the torques need
    the stock controller (``osc_torques`` found a singular matrix)."""
    n_arm = torques.shape[0]
    jac6_p = np.uint64(jac6.ctypes.data)
    jacb_p = np.uint64(jacb.ctypes.data)
    half = np.uint64(3 * jac6.shape[1] * 8)  # bytes from the translational to the rotational rows
    for k in range(k0, n):
        if k > k0 or not k0_after_step1:
            _call_step(fn_step1, m, d)
        _call_jac_site(fn_jac_site, m, d, jac6_p, jac6_p + half, np.int32(sid))
        gather_state(
            jac6, qvel, qpos, qM, m_src, qpos_idx, qvel_idx, site_xpos, site_xmat, sid,
            ref_pos, ref_ori_mat, ref_vel6, J_full, joint_pos, joint_vel, mass_matrix,
        )  # fmt: skip
        for i in range(3):
            origin_pos[i] = site_xpos[base_sid, i]
            for j in range(3):
                origin_ori[i, j] = site_xmat[base_sid, 3 * i + j]
        if base_moving:
            _call_jac_site(fn_jac_site, m, d, jacb_p, jacb_p + half, np.int32(base_sid))
        ok = osc_torques(
            mass_matrix, J_full, ref_pos, ref_ori_mat, ref_vel6, jacb, qvel, base_moving,
            origin_pos, origin_ori, goal_pos, goal_ori, base_frame,
            kp, kd, q0, joint_pos, joint_vel, qfrc_bias, qvel_idx, uncouple, NULLSPACE_KP, NULLSPACE_KV, torques,
        )  # fmt: skip
        if not ok:
            return 2 * k + 1
        for i in range(n_arm):
            t = torques[i]
            # np.clip's result, NaN included (both comparisons are false for NaN)
            if t < ctrl_lo[i]:
                t = ctrl_lo[i]
            if t > ctrl_hi[i]:
                t = ctrl_hi[i]
            ctrl[act_idx[i]] = t
        _call_step(fn_step2, m, d)
    return 2 * n


_SENSORS_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
_CALLBACK_SENSORS = (int(mujoco.mjtSensor.mjSENS_USER), int(mujoco.mjtSensor.mjSENS_PLUGIN))


def sensor_skip_reason(model) -> str | None:
    """None if the substeps of a control step before the last may run with MuJoCo's sensors
    disabled (see the module docstring) for ``model`` (an ``mujoco.MjModel``), else why not."""
    if model.nsensor == 0:
        return "no sensors"
    if model.opt.disableflags & _SENSORS_OFF:
        return "sensors disabled by the model"
    if any(t in _CALLBACK_SENSORS for t in model.sensor_type.tolist()):
        return "a user or plugin sensor"
    if mujoco.get_mjcb_sensor() is not None:
        return "MuJoCo's sensor callback is set"
    return None


class FusedStepMixin:
    """Env mixin (before robosuite's env class in the bases) that sets each control step's
    goals with the robot's ``fused_policy_step`` and runs its substeps in
    :func:`_substep_loop`; see the module docstring.

    What it asks of the env: ``polls_observables_at_step_end_only()``
    (``mv_bench.sim.observations.StepEndObservations``). Of its one robot
    (``MVPandaRobot``): ``fused_policy_reason()`` (None where ``fused_policy_step`` covers
    the policy substep's control, and ``control`` is the one the loop stands in for),
    ``fused_policy_step(action)``, a :class:`~mv_bench.sim.fast_osc.FastOSC` as
    ``part_controllers["right"]``, and the arm's actuation: ``arm_actuators`` (actuator
    ids), ``arm_ctrl_range`` ((2, n) lower and upper ``ctrl`` bounds, N m) and
    ``arm_origin_site`` (site id of the arm's base site, the controller's origin).

    Args:
        fused_substeps: True (default) for the fused loop; False for robosuite's
            per-substep Python path throughout (the reference the fused loop equals).
    """

    def __init__(self, *args, fused_substeps: bool = True, **kwargs):
        self.fused_substeps = bool(fused_substeps)
        super().__init__(*args, **kwargs)

    def fused_step_reason(self):
        """None if the next control step can run fused, else why it runs on robosuite's
        per-substep code."""
        if not self.fused_substeps:
            return "fused_substeps=False"
        if _C_FUNCTIONS is None:
            return "MuJoCo's C library not found beside the bindings"
        if not self.lite_physics:
            return "lite_physics=False"
        # bound methods, so that a class override and one set on the instance both count
        if getattr(self._pre_action, "__func__", None) is not RobotEnv._pre_action:
            return f"{type(self).__name__} overrides _pre_action"
        # the loop skips the per-substep observable polls, which StepEndObservations makes no-ops
        if not self.polls_observables_at_step_end_only():
            return f"{type(self).__name__} overrides _update_observables"
        if len(self.robots) != 1 or not callable(getattr(self.robots[0], "fused_policy_reason", None)):
            return "not one robot with a fused policy step"
        reason = self.robots[0].fused_policy_reason()
        if reason is not None:
            return reason
        d = self.sim.data._data
        if 2 * d.maxuse_arena > d.narena:
            return "MjData peak arena-and-stack use above half of narena"
        return None

    def step(self, action):
        """robosuite's ``step`` (``MujocoEnv.step``) with the policy substep's goals and
        gripper command set by ``MVPandaRobot.fused_policy_step`` and every substep's arm
        torques and physics in the compiled loop; same results, same errors."""
        if self.fused_step_reason() is not None:
            return super().step(action)
        if self.done:
            raise ValueError("executing action in terminated episode")
        self.timestep += 1
        n = int(self.control_timestep / self.model_timestep)
        self.sim.step1()
        self.robots[0].fused_policy_step(action)
        self._fused_substeps(action, 0, n, after_step1=True)
        self.cur_time += self.control_timestep
        reward, done, info = self._post_action(action)
        if self.viewer is not None and self.renderer != "mujoco":
            self.viewer.update()
        elif self.has_renderer and self.renderer == "mjviewer" and self.viewer is None:
            self.initialize_renderer()
            self.viewer.update()
        observations = self.viewer._get_observations() if self.viewer_get_obs else self._get_observations()
        return observations, reward, done, info

    def _fused_substeps(self, action, k, n, after_step1=False):
        """Substeps ``k .. n-1`` of the current control step, from after substep ``k``'s
        ``mj_step1`` where ``after_step1``; the arm's torques as at a substep that is not the
        policy step (the goals are set before)."""
        robot = self.robots[0]
        arm = robot.part_controllers["right"]
        osc = arm.kernel_state()
        m, d, n_arm = osc.model, osc.data, osc.n
        # fresh per control step, as the Python path makes them fresh per substep
        joint_pos, joint_vel = np.empty(n_arm), np.empty(n_arm)
        mass_matrix, torques = np.empty((n_arm, n_arm)), np.empty(n_arm)
        origin_pos, origin_ori = np.empty(3), np.empty((3, 3))
        lo, hi = robot.arm_ctrl_range
        act_idx = np.asarray(robot.arm_actuators, dtype=np.int64)
        kernel_did_last = False
        flags = m.opt.disableflags
        # substeps before sensors_from run without sensors (module docstring)
        sensors_from = n - 1 if sensor_skip_reason(m) is None else k
        try:
            while k < n:
                end = sensors_from if k < sensors_from else n
                m.opt.disableflags = flags | _SENSORS_OFF if k < sensors_from else flags
                code = _substep_loop(
                    *_C_FUNCTIONS, m._address, d._address, k, end, after_step1,
                    d.qpos, d.qvel, d.qM, d.qfrc_bias, d.site_xpos, d.site_xmat, d.ctrl,
                    osc.m_src, osc.qpos_idx, osc.qvel_idx, osc.sid, osc.base_sid, osc.base_moving,
                    osc.jac6, osc.jacb, arm.ref_pos, arm.ref_ori_mat, osc.ref_vel6, arm.J_full,
                    joint_pos, joint_vel, mass_matrix, origin_pos, origin_ori,
                    arm.goal_pos, arm.goal_ori, arm.input_ref_frame == "base", arm.kp, arm.kd, arm.initial_joint,
                    bool(arm.uncoupling), act_idx, lo, hi, torques,
                )  # fmt: skip
                after_step1 = False
                done_to, stopped_in_substep = divmod(code, 2)
                kernel_did_last = done_to > k and not stopped_in_substep
                k = done_to
                if stopped_in_substep:
                    # this substep's torques from the stock controller: robosuite's code from
                    # after its mj_step1, with the arm state read again from this substep's data
                    # (what robosuite's run_controller reads: at substep 0 the state the goal
                    # was set from, later the state after the previous substep's update)
                    arm.new_update = True
                    self._pre_action(action, policy_step=False)
                    self.sim.step2()
                    self._update_observables()
                    k += 1
        finally:
            m.opt.disableflags = flags
        if kernel_did_last:
            # the controller state that the Python path leaves after the last substep
            arm.joint_pos, arm.joint_vel, arm.mass_matrix, arm.torques = joint_pos, joint_vel, mass_matrix, torques
            sid = robot.arm_origin_site
            arm.update_origin(d.site_xpos[sid], d.site_xmat[sid].reshape(3, 3))
            arm.new_update = True
