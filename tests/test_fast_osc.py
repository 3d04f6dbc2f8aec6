"""FastOSC computes the stock OSC's torques, in mv_bench's envs (MVPandaRobot loads it) and
on its own; robots it is not installed on keep robosuite's controller."""
from __future__ import annotations

import numpy as np
import pytest
import robosuite
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.utils.traj_utils import LinearInterpolator

from mv_bench.robots import mv_panda
from mv_bench.sim import fast_osc
from mv_bench.sim.fast_osc import FastOSC, is_fast_osc, use_fast_osc
from mv_bench.sim.osc_kernels import chol
from mv_bench.tasks import make_env

RTOL = 1e-9  # torque agreement, relative to the largest stock torque component
QPOS_TOL = 1e-8  # closed-loop trajectory agreement


def _make(task="lift", seed=7):
    return make_env(task, view="multiview", seed=seed, has_offscreen_renderer=False)


def _arm(env, i=0):
    return env.robots[i].composite_controller.part_controllers["right"]


def _reset_stock(env, monkeypatch, **kw):
    """``env.reset`` with MVPandaRobot's controller reload left stock (no FastOSC)."""
    with monkeypatch.context() as m:
        m.setattr(mv_panda, "use_fast_osc", lambda robot: robot)
        return env.reset(**kw)


@pytest.fixture(scope="module")
def lift_pair():
    """(MVLift whose arm runs robosuite's OSC, MVLift as shipped), same seed -> same state.
    The arm's base frame rides on MVPanda's planar base joints."""
    stock, fast = _make(), _make()
    with pytest.MonkeyPatch.context() as m:
        _reset_stock(stock, m)
    fast.reset()
    assert type(_arm(stock)) is OperationalSpaceController and is_fast_osc(_arm(fast))
    return stock, fast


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
    assert fast._base_moving  # MVPanda's arm rides on planar base joints: the base-velocity term is live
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


def test_singular_fallback_uses_stock_code(lift_pair, monkeypatch):
    assert not chol(np.diag([1.0, 1.0, 0.0]).copy(), 3, 1e-12)
    assert not chol(np.array([[1.0, 2.0], [2.0, 4.0]]), 2, 1e-12)
    assert chol(np.array([[4.0, 2.0], [2.0, 3.0]]), 2, 1e-12)
    env = lift_pair[0]
    stock, fast = _controller_pair(env)
    monkeypatch.setattr(fast_osc, "osc_torques", lambda *a: False)  # "singular" every time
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

    params = dict(robot.part_controller_config["right"])
    params["control_ori"] = params.get("type", "OSC_POSE") == "OSC_POSE"
    stock = OperationalSpaceController(**params, **interps())
    fast = FastOSC(**params, **interps())
    assert not is_fast_osc(fast) and fast.fast_path_reason == "interpolators"
    _set_origin(env, (stock, fast))
    for c in (stock, fast):
        c.reset_goal()
        c.set_goal(np.full(stock.control_dim, 0.3))
    np.testing.assert_array_equal(fast.run_controller(), stock.run_controller())


# --------------------------------------------------------------------------------------
# (b) closed loop: same trajectory
# --------------------------------------------------------------------------------------
def _rollout_compare(stock_env, fast_env, n_actions, rng):
    np.testing.assert_array_equal(fast_env.sim.get_state().flatten(), stock_env.sim.get_state().flatten())
    low, high = stock_env.action_spec
    worst = 0.0
    for _ in range(n_actions):
        a = rng.uniform(low, high)
        stock_env.step(a)
        fast_env.step(a)
        d = np.abs(fast_env.sim.data.qpos - stock_env.sim.data.qpos).max()
        worst = max(worst, d)
        assert d < QPOS_TOL, d
    np.testing.assert_allclose(fast_env.sim.data.qvel, stock_env.sim.data.qvel, rtol=0, atol=1e-6)
    return worst


@pytest.mark.parametrize("fused", [True, False], ids=["fused_substeps", "robosuite_substeps"])
def test_closed_loop_trajectory_matches_and_survives_resets(lift_pair, monkeypatch, fused):
    """MVPandaRobot reloads its controllers at every reset (mv_bench's soft reset) and gets
    FastOSC again each time; the env steps with the fused substep loop or robosuite's."""
    stock_env, fast_env = lift_pair
    fast_env.fused_substeps = fused
    rng = np.random.default_rng(4)
    try:
        for seed in (1, 2):
            old_ctrl = _arm(fast_env)
            _reset_stock(stock_env, monkeypatch, seed=seed)
            fast_env.reset(seed=seed)
            assert _arm(fast_env) is not old_ctrl
            assert is_fast_osc(_arm(fast_env)) and type(_arm(stock_env)) is OperationalSpaceController
            assert stock_env.fused_step_reason() is not None  # a stock arm runs robosuite's substeps
            assert (fast_env.fused_step_reason() is None) == fused
            _rollout_compare(stock_env, fast_env, 15, rng)
    finally:
        fast_env.fused_substeps = True


# --------------------------------------------------------------------------------------
# (c) installing is per robot
# --------------------------------------------------------------------------------------
def test_stock_robots_keep_stock_controllers(lift_pair):
    stock_env, fast_env = lift_pair
    # a robosuite env made in the same process as mv_bench's envs is stock
    env = robosuite.make("TwoArmLift", robots=["Panda", "Panda"], env_configuration="parallel", seed=0,
                         has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)
    try:
        assert all(type(_arm(env, i)) is OperationalSpaceController for i in (0, 1))
        assert "update_state" not in env.robots[0].composite_controller.__dict__
        use_fast_osc(env.robots[0])
        use_fast_osc(env.robots[0])  # idempotent
        assert is_fast_osc(_arm(env, 0)) and type(_arm(env, 1)) is OperationalSpaceController
        assert "update_state" not in env.robots[1].composite_controller.__dict__
        env.step(np.zeros(env.action_dim))
    finally:
        env.close()
    assert type(_arm(stock_env)) is OperationalSpaceController and is_fast_osc(_arm(fast_env))


def test_deepcopy_of_fast_env_keeps_working(lift_pair, monkeypatch):
    """copy.deepcopy(env) (robosuite supports it) must not detach FastOSC's buffer views or
    leave it reading the original env's MjData."""
    import copy

    stock_env, fast_env = lift_pair
    _reset_stock(stock_env, monkeypatch, seed=3)
    fast_env.reset(seed=3)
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
    clone.reset()  # the copy's controllers are reloaded on the copy
    assert is_fast_osc(_arm(clone)) and _arm(fast_env) is not _arm(clone)
    assert np.abs(fast_env.sim.data.qpos - stock_env.sim.data.qpos).max() > 0  # original untouched
    clone.close()
