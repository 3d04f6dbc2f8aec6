"""The fused substep loop (``mv_bench.sim.fused_step``) gives robosuite's trajectory bit for
bit: same MuJoCo state, same observations (images included), same rewards, every task and
view, over a seeded expert episode; and it steps aside where it must."""
from __future__ import annotations

import contextlib

import numpy as np
import pytest

from mv_bench.experts import make_expert
from mv_bench.tasks import TASKS, VIEWS, make_env, task_class

# the sensors and the acceleration stage that force-torque sensors compute (the loop skips
# them at every substep but the last)
STATE_FIELDS = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "time", "sensordata", "cacc", "cfrc_int", "cfrc_ext")


def _pair(task, view, **kw):
    """(reference env on robosuite's per-substep path, fused env), same seed."""
    return tuple(make_env(task, view=view, seed=3, fused_substeps=f, **kw) for f in (False, True))


def _assert_same(ref, fused, obs_ref, obs_fused, where):
    for f in STATE_FIELDS:
        a, b = getattr(ref.sim.data, f), getattr(fused.sim.data, f)
        assert np.array_equal(a, b), f"{where}: {f} differs by {np.abs(np.asarray(a) - np.asarray(b)).max()}"
    assert obs_ref.keys() == obs_fused.keys()
    for k in obs_ref:
        a, b = np.asarray(obs_ref[k]), np.asarray(obs_fused[k])
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {k}"
        assert a.tobytes() == b.tobytes(), f"{where}: observation {k} differs"


def _arm(env):
    return env.robots[0].part_controllers["right"]


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("task", sorted(TASKS))
def test_expert_episode_is_bit_identical(task, view):
    ref, fused = _pair(task, view)
    try:
        assert ref.fused_step_reason() == "fused_substeps=False"
        assert fused.fused_step_reason() is None
        expert = make_expert(ref, np.random.default_rng(11))
        obs_ref, obs_fused = ref.reset(seed=5), fused.reset(seed=5)
        _assert_same(ref, fused, obs_ref, obs_fused, "reset")
        expert.reset(obs_ref)
        done, t, success = False, 0, False
        while not done:
            action, _ = expert.act(obs_ref)
            obs_ref, r_ref, done, info_ref = ref.step(action)
            obs_fused, r_fused, done_fused, info_fused = fused.step(action)
            assert fused.fused_step_reason() is None
            _assert_same(ref, fused, obs_ref, obs_fused, f"{task}/{view} step {t}")
            assert (r_ref, done, info_ref) == (r_fused, done_fused, info_fused)
            success = success or info_ref["success"]
            t += 1
        assert success, "the expert's episode should succeed, so that every phase of the task is compared"
        # the controller state robosuite's code reads at the next policy step
        a, b = _arm(ref), _arm(fused)
        for name in ("ref_pos", "ref_ori_mat", "J_full", "joint_pos", "joint_vel", "mass_matrix", "torques",
                     "origin_pos", "origin_ori", "goal_pos", "goal_ori"):  # fmt: skip
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert a.new_update and b.new_update
        _assert_same_robot_bookkeeping(ref, fused)
    finally:
        ref.close()
        fused.close()


def _assert_same_robot_bookkeeping(ref, fused):
    """robosuite's proprioceptive buffers (the fused env's deferred pushes applied on
    reading) and the gripper's controller state are the reference's, bit for bit."""
    a, b = ref.robots[0], fused.robots[0]
    for name in ("recent_qpos", "recent_actions", "recent_ee_forcetorques", "recent_ee_pose", "recent_ee_vel",
                 "recent_ee_vel_buffer", "recent_ee_acc"):  # fmt: skip
        buf_a, buf_b = getattr(a, name), getattr(b, name)
        if isinstance(buf_a, dict):
            buf_a, buf_b = buf_a["right"], buf_b["right"]
        for field in ("current", "last", "buf", "ptr"):
            if hasattr(buf_a, field):
                x, y = np.asarray(getattr(buf_a, field)), np.asarray(getattr(buf_b, field))
                assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f"{name}.{field}"
    assert b._deferred_pushes == []
    ga, gb = a.part_controllers["right_gripper"], b.part_controllers["right_gripper"]
    for name in ("goal_qvel", "vels", "joint_pos", "joint_vel"):
        assert np.asarray(getattr(ga, name)).tobytes() == np.asarray(getattr(gb, name)).tobytes(), name
    assert ga.new_update == gb.new_update
    assert a.gripper["right"].current_action.tobytes() == b.gripper["right"].current_action.tobytes()


def test_a_reset_drops_the_pending_buffer_pushes_and_the_next_episode_stays_identical(monkeypatch):
    """robosuite's reset makes the buffers anew, so the pushes deferred in an episode are
    dropped, not replayed into buffers about to be replaced (that replay costs what the
    deferral saved); the buffers of the next episode are still robosuite's."""
    ref, fused = _pair("door", "multiview")
    try:
        rng = np.random.default_rng(0)
        applied = []
        apply = fused.robots[0]._apply_deferred_pushes
        monkeypatch.setattr(fused.robots[0], "_apply_deferred_pushes", lambda: applied.append(1) or apply())
        for episode in range(2):
            ref.reset(seed=episode)
            fused.reset(seed=episode)
            assert fused.robots[0]._deferred_pushes == [] and applied == []
            for _ in range(15):
                action = rng.uniform(-1, 1, ref.action_dim)
                obs_ref, obs_fused = ref.step(action)[0], fused.step(action)[0]
            assert len(fused.robots[0]._deferred_pushes) == 15
        _assert_same(ref, fused, obs_ref, obs_fused, "after the second episode")
        _assert_same_robot_bookkeeping(ref, fused)
        assert applied == [1]  # once, when the bookkeeping above read the buffers
    finally:
        ref.close()
        fused.close()


@pytest.mark.parametrize("ref_frame", ("base", "world"))
@pytest.mark.parametrize("task", ("door", "lift"))  # pose (OSC_POSE) and position (OSC_POSITION) control
def test_random_actions_out_of_range_are_bit_identical(task, ref_frame):
    """Actions beyond [-1, 1] (clipped by the controllers) with the gripper switching, the
    goal in the base or the world frame, position and pose control: the fused step's
    policy substep gives robosuite's trajectory and bookkeeping."""
    from robosuite.controllers import load_composite_controller_config

    config = load_composite_controller_config(controller=task_class(task).controller_config_path)
    config["body_parts"]["right"]["input_ref_frame"] = ref_frame
    ref, fused = _pair(task, "fixed", has_offscreen_renderer=False, controller_configs=config)
    try:
        assert fused.fused_step_reason() is None
        obs_ref, obs_fused = ref.reset(seed=4), fused.reset(seed=4)
        assert _arm(fused).input_ref_frame == ref_frame
        rng = np.random.default_rng(7)
        for t in range(25):
            action = rng.uniform(-2.0, 2.0, ref.action_dim)
            obs_ref, r_ref, done, info_ref = ref.step(action)
            obs_fused, r_fused, done_fused, info_fused = fused.step(action)
            _assert_same(ref, fused, obs_ref, obs_fused, f"{task}/{ref_frame} step {t}")
            assert (r_ref, done, info_ref) == (r_fused, done_fused, info_fused)
        _assert_same_robot_bookkeeping(ref, fused)
    finally:
        ref.close()
        fused.close()


def test_gripper_commands_are_robosuites_for_zero_and_out_of_range_actions():
    """The lean gripper command of the fused policy step (``mv_bench.sim.fast_grip.grip_command``) is
    robosuite's: a zero and a negative-zero action (sign 0), actions beyond [-1, 1], and runs
    of one sign that saturate the command, with the state it leaves compared at every step."""
    ref, fused = _pair("lift", "fixed", has_offscreen_renderer=False)
    try:
        assert fused.robots[0]._grip_lean is not None
        obs_ref, obs_fused = ref.reset(seed=1), fused.reset(seed=1)
        rng = np.random.default_rng(3)
        grips = [0.0, -0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, -3.0, 0.5, -0.0, -1.0, 0.0, 2.5, -0.2, 1e-300]
        for t, grip in enumerate(grips):
            action = np.append(rng.uniform(-1, 1, ref.action_dim - 1), grip)
            obs_ref, r_ref, done, info_ref = ref.step(action)
            obs_fused, r_fused, done_fused, info_fused = fused.step(action)
            _assert_same(ref, fused, obs_ref, obs_fused, f"step {t}")
            _assert_same_robot_bookkeeping(ref, fused)
    finally:
        ref.close()
        fused.close()


@pytest.mark.parametrize("use_ori", (True, False))
@pytest.mark.parametrize("mode", ("achieved", "desired"))
@pytest.mark.parametrize("ref_frame", ("base", "world"))
def test_set_goal_lean_is_set_goal(ref_frame, mode, use_ori):
    """FastOSC.set_goal_lean sets robosuite's goal bit for bit, in each frame, goal update
    mode and with or without orientation control, actions clipped or not."""
    env = make_env("door", view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        env.reset(seed=1)
        env.step(np.full(env.action_dim, 0.4))
        arm = _arm(env)
        arm.input_ref_frame, arm.use_ori = ref_frame, use_ori
        arm.set_goal_update_mode(mode)
        assert arm.lean_goal_reason() is None
        rng = np.random.default_rng(0)
        for scale in (0.7, 3.0):
            action = rng.uniform(-scale, scale, 6)
            before = arm.goal_pos, arm.goal_ori
            arm.set_goal(action)
            stock = arm.goal_pos, arm.goal_ori
            arm.goal_pos, arm.goal_ori = before
            arm.new_update = True
            arm.set_goal_lean(action)
            for x, y in zip(stock, (arm.goal_pos, arm.goal_ori)):
                assert x.dtype == y.dtype and x.flags.c_contiguous == y.flags.c_contiguous
                assert x.tobytes() == y.tobytes()
        arm.impedance_mode = "variable"
        assert arm.lean_goal_reason() is not None
    finally:
        env.close()


@contextlib.contextmanager
def _reset_pair(task, seed=2):
    """A reference and a fused env without the offscreen renderer, both reset with ``seed``;
    closed on leaving."""
    ref, fused = _pair(task, "fixed", has_offscreen_renderer=False)
    try:
        for env in (ref, fused):
            env.reset(seed=seed)
        yield ref, fused
    finally:
        ref.close()
        fused.close()


def _assert_steps_on_robosuites_path(ref, fused, reason, value, steps=2):
    """``fused`` names ``reason`` for leaving its fused loop, before and after ``steps`` steps
    of the constant action ``value``, and its steps match the reference's bit for bit."""
    assert reason in fused.fused_step_reason()
    action = np.full(ref.action_dim, value)
    for t in range(steps):
        obs_ref, obs_fused = ref.step(action)[0], fused.step(action)[0]
        _assert_same(ref, fused, obs_ref, obs_fused, f"step {t}")
    assert reason in fused.fused_step_reason()


def test_a_disabled_gripper_turns_the_fused_step_off():
    """Outside what fused_policy_step covers (here a disabled gripper) the whole step runs
    on robosuite's code."""
    with _reset_pair("lift") as (ref, fused):
        for env in (ref, fused):
            env.robots[0]._enabled_parts["right_gripper"] = False
        _assert_steps_on_robosuites_path(ref, fused, "disabled", 0.5)


def test_singular_arm_substeps_fall_back_to_the_stock_controller():
    """At the Panda's straight-up pose (all arm joints 0) the task-space inertia is singular:
    FastOSC gives those substeps to robosuite's pinv-based code, inside the fused loop too."""
    ref, fused = _pair("lift", "fixed", has_offscreen_renderer=False)
    try:
        for env in (ref, fused):
            env.reset(seed=1)
            robot = env.robots[0]
            env.sim.data.qpos[robot._ref_joint_pos_indexes] = 0.0
            env.sim.data.qvel[:] = 0.0
            env.sim.forward()
            robot.part_controllers["right"].update(force=True)
        action = np.zeros(ref.action_dim)
        for t in range(3):
            obs_ref, obs_fused = ref.step(action)[0], fused.step(action)[0]
            _assert_same(ref, fused, obs_ref, obs_fused, f"step {t}")
        assert getattr(_arm(fused), "fast_fallbacks", 0) == getattr(_arm(ref), "fast_fallbacks", 0) > 0
    finally:
        ref.close()
        fused.close()


def test_steps_run_through_the_bindings_when_memory_use_is_high():
    """Past half of MjData's arena in peak use, a MuJoCo error could happen inside the
    compiled loop, where the bindings cannot turn it into ``mujoco.FatalError``: such steps
    run on robosuite's path."""
    with _reset_pair("door") as (ref, fused):
        fused.sim.data._data.maxuse_arena = fused.sim.data._data.narena
        _assert_steps_on_robosuites_path(ref, fused, "arena", 0.3)


def test_steps_run_through_the_bindings_without_mujocos_c_library(monkeypatch):
    """Where the C library is not the file the Linux wheel ships, every step runs on
    robosuite's path, with the same results."""
    from mv_bench.sim import fused_step

    monkeypatch.setattr(fused_step, "_C_FUNCTIONS", None)
    with _reset_pair("lift") as (ref, fused):
        _assert_steps_on_robosuites_path(ref, fused, "C library", 0.3)


def test_a_pre_action_set_on_the_instance_runs_at_every_substep():
    """A hook assigned to one env's ``_pre_action`` (as the peg-in-hole contact tests do, to
    apply forces at each substep) turns the fused loop off for that env, so the hook runs
    at all 50 substeps."""
    env = make_env("lift", view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        env.reset(seed=2)
        calls, original = [], env._pre_action

        def hook(action, policy_step=False):
            calls.append(policy_step)
            original(action, policy_step)

        env._pre_action = hook
        assert "_pre_action" in env.fused_step_reason()
        env.step(np.zeros(env.action_dim))
        assert calls == [True] + [False] * 49
    finally:
        env.close()


def test_an_update_observables_of_its_own_turns_the_fused_step_off():
    """The loop does not poll observables between substeps, as MVEnv's
    ``_update_observables`` does not; an env with another one runs on robosuite's code."""
    env = make_env("lift", view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        env.reset(seed=2)
        assert env.fused_step_reason() is None
        calls, original = [], env._update_observables

        def poll(force=False):
            calls.append(force)
            original(force)

        env._update_observables = poll
        assert "_update_observables" in env.fused_step_reason()
        env.step(np.zeros(env.action_dim))
        assert calls == [False] * 50 + [True]  # each substep's poll, then the observations' forced one
    finally:
        env.close()


def _record_kernel_calls(monkeypatch, env, fail=False):
    """Wrap the compiled substep loop: each call appends (first substep, end, the sensors'
    disable bit at the call); with ``fail``, the call raises RuntimeError instead."""
    import mujoco

    from mv_bench.sim import fused_step

    calls, kernel = [], fused_step._substep_loop
    off = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)

    def recording(*args):
        calls.append((args[5], args[6], bool(env.sim.model._model.opt.disableflags & off)))
        if fail:
            raise RuntimeError("kernel stopped")
        return kernel(*args)

    monkeypatch.setattr(fused_step, "_substep_loop", recording)
    return calls


def test_sensors_are_evaluated_at_the_last_substep_only(monkeypatch):
    """Substeps 0-48 run with MuJoCo's sensors disabled and substep 49 with the model's own
    flags, which every step leaves as they were (the equality tests above compare
    ``sensordata`` at every step)."""
    with _reset_pair("stack") as (_, fused):
        flags = fused.sim.model._model.opt.disableflags
        calls = _record_kernel_calls(monkeypatch, fused)
        fused.step(np.full(fused.action_dim, 0.2))
        assert calls == [(0, 49, True), (49, 50, False)]
        assert fused.sim.model._model.opt.disableflags == flags


def test_a_step_that_fails_in_its_substeps_restores_the_sensor_flags(monkeypatch):
    with _reset_pair("lift") as (_, fused):
        flags = fused.sim.model._model.opt.disableflags
        calls = _record_kernel_calls(monkeypatch, fused, fail=True)
        with pytest.raises(RuntimeError, match="kernel stopped"):
            fused.step(np.zeros(fused.action_dim))
        assert calls == [(0, 49, True)]
        assert fused.sim.model._model.opt.disableflags == flags


def test_sensors_stay_on_at_every_substep_where_code_may_count_on_them(monkeypatch):
    """MuJoCo's sensor callback set, or the sensors disabled by the model itself: one kernel
    call for all 50 substeps, with the model's flags."""
    import mujoco

    from mv_bench.sim.fused_step import sensor_skip_reason

    with _reset_pair("lift") as (ref, fused):
        model = fused.sim.model._model
        assert sensor_skip_reason(model) is None
        mujoco.set_mjcb_sensor(lambda m, d, stage: None)
        try:
            assert "callback" in sensor_skip_reason(model)
            calls = _record_kernel_calls(monkeypatch, fused)
            action = np.full(ref.action_dim, 0.3)
            obs_ref, obs_fused = ref.step(action)[0], fused.step(action)[0]
            _assert_same(ref, fused, obs_ref, obs_fused, "callback set")
            assert calls == [(0, 50, False)]
        finally:
            mujoco.set_mjcb_sensor(None)
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
        assert "disabled by the model" in sensor_skip_reason(model)


def test_terminated_episode_raises_as_robosuite():
    env = make_env("lift", view="fixed", seed=0, has_offscreen_renderer=False, horizon=1)
    try:
        env.reset(seed=0)
        _, _, done, _ = env.step(np.zeros(env.action_dim))
        assert done
        with pytest.raises(ValueError, match="terminated episode"):
            env.step(np.zeros(env.action_dim))
    finally:
        env.close()


def test_rgbd_is_one_render_and_one_readback_into_an_image_sized_buffer(monkeypatch):
    """A policy image is one ``mjr_render`` and one ``mjr_readPixels`` that reads RGB and
    depth together, from an offscreen buffer the size of the image (no second pass, no
    larger buffer to read from)."""
    import mujoco

    env = make_env("door", view="multiview", seed=0)
    try:
        env.reset(seed=0)
        calls = []

        def counting(name, real):
            def call(*args, **kwargs):
                calls.append((name, kwargs))
                return real(*args, **kwargs)

            return call

        for name in ("mjr_render", "mjr_readPixels"):
            monkeypatch.setattr(mujoco, name, counting(name, getattr(mujoco, name)))
        obs = env.step(np.zeros(env.action_dim))[0]
        assert [c[0] for c in calls] == ["mjr_render", "mjr_readPixels"]
        read = calls[1][1]
        assert read["rgb"].shape == (48, 64, 3) and read["depth"].shape == (48, 64)
        con = env.sim._render_context_offscreen.con
        assert (con.offWidth, con.offHeight) == (64, 48)
        assert obs["basecam_image"].shape == (48, 64, 3) and obs["basecam_depth"].shape == (48, 64, 1)
    finally:
        env.close()
