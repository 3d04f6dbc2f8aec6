"""FastOSC computes the stock OSC's torques, and its install hooks stay per robot."""
from __future__ import annotations

import numpy as np
import pytest
import robosuite
from robosuite.controllers import load_composite_controller_config
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.models.robots.manipulators.panda_robot import Panda
from robosuite.robots import ROBOT_CLASS_MAPPING
from robosuite.robots.fixed_base_robot import FixedBaseRobot
from robosuite.utils.traj_utils import LinearInterpolator

from mv_bench.robots import fast_osc
from mv_bench.robots.fast_osc import (
    FastOSC,
    FastOSCRobotMixin,
    _chol,
    is_fast_osc,
    use_fast_osc,
    use_fast_osc_env,
)

RTOL = 1e-9  # torque agreement, relative to the largest stock torque component
QPOS_TOL = 1e-8  # closed-loop trajectory agreement


def _make(env_name="Lift", robots="Panda", seed=7, **kw):
    kw.setdefault("has_renderer", False)
    kw.setdefault("has_offscreen_renderer", False)
    kw.setdefault("use_camera_obs", False)
    kw.setdefault("control_freq", 10)
    return robosuite.make(env_name, robots=robots, seed=seed, **kw)


def _arm(env, i=0):
    return env.robots[i].composite_controller.part_controllers["right"]


@pytest.fixture(scope="module")
def lift_pair():
    """(stock env, FastOSC env), same seed -> same initial state."""
    stock = _make()
    fast = use_fast_osc_env(_make())
    stock.reset()
    fast.reset()
    return stock, fast


@pytest.fixture(scope="module")
def base_pair():
    """Stack with the Panda on robosuite's NullMobileBase (x, y slides + yaw hinge with
    velocity servos): the arm's base frame moves under the controller."""
    stock = _make("Stack", base_types="NullMobileBase")
    fast = use_fast_osc_env(_make("Stack", base_types="NullMobileBase"))
    stock.reset()
    fast.reset()
    return stock, fast


def _base_actuators(env):
    m = env.sim.model
    return [i for i in range(m.nu) if "mobile" in m.actuator_id2name(i)]


# --------------------------------------------------------------------------------------
# (a) same torques from the same states and goals
# --------------------------------------------------------------------------------------
def _controller_pair(env, **overrides):
    """Independent stock and fast controllers built from the robot's own arm config."""
    robot = env.robots[0]
    params = dict(robot.part_controller_config["right"])
    params["control_ori"] = params.get("type", "OSC_POSE") == "OSC_POSE"
    params.update(overrides)
    return OperationalSpaceController(**params), FastOSC(**params)


def _set_origin(env, ctrls):
    sid = env.sim.model.site_name2id("robot0_right_center")
    for c in ctrls:
        c.update_origin(np.array(env.sim.data.site_xpos[sid]), np.array(env.sim.data.site_xmat[sid].reshape(3, 3)))


def _randomise(env, rng, q_arm0, arm_qpos, arm_qvel, other_qvel_scale=0.5):
    sim = env.sim
    sim.data.qpos[arm_qpos] = q_arm0 + rng.normal(0.0, 0.35, len(arm_qpos))
    sim.data.qvel[:] = rng.normal(0.0, other_qvel_scale, sim.model.nv)
    sim.data.qvel[arm_qvel] = rng.normal(0.0, 1.0, len(arm_qvel))
    sim.forward()


def _compare_many(env, stock, fast, rng, n_states=40, n_goals=3):
    worst = 0.0
    arm_qpos, arm_qvel = list(stock.qpos_index), list(stock.qvel_index)
    state0 = env.sim.get_state().flatten()
    q_arm0 = env.sim.data.qpos[arm_qpos].copy()
    try:
        for _ in range(n_states):
            _randomise(env, rng, q_arm0, arm_qpos, arm_qvel)
            for c in (stock, fast):
                c.new_update = True
            _set_origin(env, (stock, fast))
            for c in (stock, fast):
                c.update()
                c.reset_goal()
            for g in range(n_goals):
                action = rng.uniform(-1.0, 1.0, stock.control_dim)  # pos and rotation deltas
                if g > 0:  # the arm moved between actions: new state, goal kept
                    _randomise(env, rng, q_arm0, arm_qpos, arm_qvel)
                    for c in (stock, fast):
                        c.new_update = True
                    _set_origin(env, (stock, fast))
                for c in (stock, fast):
                    c.set_goal(action)
                np.testing.assert_allclose(fast.goal_pos, stock.goal_pos, rtol=0, atol=1e-12)
                np.testing.assert_allclose(fast.goal_ori, stock.goal_ori, rtol=0, atol=1e-12)
                tau_s = np.array(stock.run_controller())
                tau_f = np.array(fast.run_controller())
                scale = np.abs(tau_s).max()
                err = np.abs(tau_f - tau_s).max() / scale
                worst = max(worst, err)
                assert err < RTOL, (err, tau_s, tau_f)
                # the state the rest of robosuite reads from the controller
                for name in ("ref_pos", "ref_ori_mat", "ref_pos_vel", "ref_ori_vel", "J_full", "joint_pos",
                             "joint_vel", "mass_matrix"):  # fmt: skip
                    np.testing.assert_allclose(getattr(fast, name), getattr(stock, name), rtol=0, atol=1e-12)
    finally:
        env.sim.set_state_from_flattened(state0)
        env.sim.forward()
    return worst


def test_torques_match_stock_random_states(lift_pair):
    env = lift_pair[0]
    stock, fast = _controller_pair(env)
    assert is_fast_osc(fast) and fast.fast_path_reason is None
    assert not fast._base_moving
    worst = _compare_many(env, stock, fast, np.random.default_rng(0), n_states=60)
    assert worst < RTOL


@pytest.mark.parametrize(
    "overrides",
    [
        {"input_ref_frame": "world"},
        {"uncouple_pos_ori": False},
        {"control_ori": False, "output_max": [0.05] * 3, "output_min": [-0.05] * 3},
        {"impedance_mode": "variable_kp"},
    ],
    ids=["world_frame", "coupled", "position_only", "variable_kp"],
)
def test_torques_match_stock_other_configs(lift_pair, overrides):
    env = lift_pair[0]
    stock, fast = _controller_pair(env, **overrides)
    assert is_fast_osc(fast)
    _compare_many(env, stock, fast, np.random.default_rng(1), n_states=10)


def test_torques_match_stock_moving_base(base_pair):
    env = base_pair[0]
    stock, fast = _controller_pair(env)
    assert is_fast_osc(fast) and fast._base_moving
    # random qvel includes the base joints, so the base-site velocity term is exercised
    _compare_many(env, stock, fast, np.random.default_rng(2), n_states=30)


def test_singular_fallback_uses_stock_code(lift_pair, monkeypatch):
    assert not _chol(np.diag([1.0, 1.0, 0.0]).copy(), 3, 1e-12)
    assert not _chol(np.array([[1.0, 2.0], [2.0, 4.0]]), 2, 1e-12)
    assert _chol(np.array([[4.0, 2.0], [2.0, 3.0]]), 2, 1e-12)
    env = lift_pair[0]
    stock, fast = _controller_pair(env)
    monkeypatch.setattr(fast_osc, "_osc_torques", lambda *a: False)  # "singular" every time
    _compare_many(env, stock, fast, np.random.default_rng(3), n_states=3)
    assert fast.fast_fallbacks > 0


def test_interpolators_fall_back_to_stock(lift_pair):
    env = lift_pair[0]
    robot = env.robots[0]

    def interps():
        ip = LinearInterpolator(ndim=7, controller_freq=500, policy_freq=10, ramp_ratio=0.2)
        ip.set_states(dim=3)
        io = LinearInterpolator(ndim=7, controller_freq=500, policy_freq=10, ramp_ratio=0.2)
        io.set_states(dim=3, ori="euler")
        return {"interpolator_pos": ip, "interpolator_ori": io}

    params = dict(robot.part_controller_config["right"], control_ori=True)
    stock = OperationalSpaceController(**params, **interps())
    fast = FastOSC(**params, **interps())
    assert not is_fast_osc(fast) and fast.fast_path_reason == "interpolators"
    _set_origin(env, (stock, fast))
    for c in (stock, fast):
        c.reset_goal()
        c.set_goal(np.full(6, 0.3))
    np.testing.assert_array_equal(fast.run_controller(), stock.run_controller())


# --------------------------------------------------------------------------------------
# (b) closed loop: same trajectory
# --------------------------------------------------------------------------------------
def _rollout_compare(stock_env, fast_env, n_actions, rng, base_cmd=False):
    np.testing.assert_array_equal(fast_env.sim.get_state().flatten(), stock_env.sim.get_state().flatten())
    low, high = stock_env.action_spec
    base_act = _base_actuators(stock_env) if base_cmd else []
    worst = 0.0
    for _ in range(n_actions):
        a = rng.uniform(low, high)
        if base_act:
            cmd = np.array([0.8, -0.6, 1.0])[: len(base_act)] * rng.uniform(0.5, 1.0, len(base_act))
            stock_env.sim.data.ctrl[base_act] = cmd
            fast_env.sim.data.ctrl[base_act] = cmd
        stock_env.step(a)
        fast_env.step(a)
        d = np.abs(fast_env.sim.data.qpos - stock_env.sim.data.qpos).max()
        worst = max(worst, d)
        assert d < QPOS_TOL, d
    np.testing.assert_allclose(fast_env.sim.data.qvel, stock_env.sim.data.qvel, rtol=0, atol=1e-6)
    return worst


def test_closed_loop_trajectory_matches_and_survives_resets(lift_pair):
    stock_env, fast_env = lift_pair
    rng = np.random.default_rng(4)
    for env in (stock_env, fast_env):  # fresh, identical states (same seeds, same history)
        env.reset()
    assert type(_arm(fast_env)) is FastOSC and type(_arm(stock_env)) is OperationalSpaceController
    _rollout_compare(stock_env, fast_env, 30, rng)

    # hard reset (robosuite's default): Robot objects are re-created, controllers reloaded
    old_robot = fast_env.robots[0]
    stock_env.reset()
    fast_env.reset()
    assert fast_env.robots[0] is not old_robot
    assert is_fast_osc(_arm(fast_env)) and type(_arm(stock_env)) is OperationalSpaceController
    _rollout_compare(stock_env, fast_env, 5, rng)

    # soft reset: same Robot objects, controllers reloaded in Robot.reset -> _load_controller
    for env in (stock_env, fast_env):
        env.hard_reset = False
    try:
        robot = fast_env.robots[0]
        old_ctrl = _arm(fast_env)
        stock_env.reset()
        fast_env.reset()
        assert fast_env.robots[0] is robot and _arm(fast_env) is not old_ctrl
        assert is_fast_osc(_arm(fast_env)) and type(_arm(stock_env)) is OperationalSpaceController
        _rollout_compare(stock_env, fast_env, 5, rng)
    finally:
        for env in (stock_env, fast_env):
            env.hard_reset = True


def test_closed_loop_moving_base(base_pair):
    stock_env, fast_env = base_pair
    rng = np.random.default_rng(5)
    for env in (stock_env, fast_env):
        env.reset()
    m = stock_env.sim.model
    base_qpos = [m.get_joint_qpos_addr(m.joint_id2name(j)) for j in range(m.njnt) if "joint_mobile" in m.joint_id2name(j)]
    assert len(base_qpos) == 3
    q0 = stock_env.sim.data.qpos[base_qpos].copy()
    _rollout_compare(stock_env, fast_env, 30, rng, base_cmd=True)
    assert np.abs(stock_env.sim.data.qpos[base_qpos] - q0).max() > 0.05  # the base did move


# --------------------------------------------------------------------------------------
# (c) hooks are per robot
# --------------------------------------------------------------------------------------
def test_hook_leaves_other_robots_stock(lift_pair):
    stock_env, fast_env = lift_pair
    # the stock env, made in the same process, is untouched
    comp = stock_env.robots[0].composite_controller
    assert type(_arm(stock_env)) is OperationalSpaceController
    assert "update_state" not in comp.__dict__
    assert "_load_controller" not in stock_env.robots[0].__dict__
    assert "_load_robots" not in stock_env.__dict__
    # a new env after hooking another one is stock
    env = _make("TwoArmLift", robots=["Panda", "Panda"], env_configuration="parallel")
    try:
        assert all(type(_arm(env, i)) is OperationalSpaceController for i in (0, 1))
        use_fast_osc_env(env, robots=[0])
        for _ in range(2):  # before and after a (hard) reset
            assert is_fast_osc(_arm(env, 0))
            assert type(_arm(env, 1)) is OperationalSpaceController
            assert "update_state" not in env.robots[1].composite_controller.__dict__
            env.step(np.zeros(env.action_dim))
            env.reset()
        # the instance-level hook alone, on one robot
        use_fast_osc(env.robots[1])
        assert is_fast_osc(_arm(env, 1))
        use_fast_osc(env.robots[1])  # idempotent
        env.robots[1].reset()
        assert is_fast_osc(_arm(env, 1))
    finally:
        env.close()
    assert type(_arm(stock_env)) is OperationalSpaceController


class FastOSCTestPanda(Panda):
    """Same model as robosuite's Panda, registered under another name for the mixin test."""


class _MixinPandaRobot(FastOSCRobotMixin, FixedBaseRobot):
    pass


def test_robot_mixin_survives_resets_and_matches_stock(lift_pair):
    ROBOT_CLASS_MAPPING["FastOSCTestPanda"] = _MixinPandaRobot
    env = _make(robots="FastOSCTestPanda", controller_configs=load_composite_controller_config(robot="Panda"))
    stock = _make()
    try:
        for _ in range(2):
            env.reset()
            stock.reset()
            assert isinstance(env.robots[0], _MixinPandaRobot)
            assert is_fast_osc(_arm(env)) and type(_arm(stock)) is OperationalSpaceController
            _rollout_compare(stock, env, 5, np.random.default_rng(6))
    finally:
        env.close()
        stock.close()
        ROBOT_CLASS_MAPPING.pop("FastOSCTestPanda", None)


def test_deepcopy_of_fast_env_keeps_working(lift_pair):
    """copy.deepcopy(env) (robosuite supports it) must not detach FastOSC's buffer views or
    leave it reading the original env's MjData."""
    import copy

    stock_env, fast_env = lift_pair
    for env in (stock_env, fast_env):
        env.reset()
    clone = copy.deepcopy(fast_env)
    assert clone.sim is not fast_env.sim
    ctrl = _arm(clone)
    assert is_fast_osc(ctrl) and ctrl.J_pos.base is ctrl.J_full and ctrl._jacp.base is ctrl._jac6
    rng = np.random.default_rng(8)
    low, high = stock_env.action_spec
    for _ in range(5):
        a = rng.uniform(low, high)
        stock_env.step(a)
        clone.step(a)
        assert np.abs(clone.sim.data.qpos - stock_env.sim.data.qpos).max() < QPOS_TOL
    assert _arm(clone)._d is clone.sim.data._data
    clone.reset()  # the copied hooks act on the copy
    assert is_fast_osc(_arm(clone)) and _arm(fast_env) is not _arm(clone)
    assert np.abs(fast_env.sim.data.qpos - stock_env.sim.data.qpos).max() > 0  # original untouched
    clone.close()
