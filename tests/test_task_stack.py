"""Tests for MVStack (mv_bench.tasks.stack): views, fixture clearance, reach and visibility,
success (scripted stack and set states) and failures, randomisation, seeded determinism."""
from functools import partial

import numpy as np
import pytest
from robosuite.utils.transform_utils import quat2mat

from mv_bench.robots.placement import SEED_YAW_NOISE, STACK_YAW_BOUNDS
from mv_bench.tasks import scene as S
from mv_bench.tasks.stack import MVStack

from geometry_helpers import check_fixtures_clear_of_the_base, rot_z, to_base
from task_helpers import EXTREME_YAWS, check_seeded_determinism, make_task, module_env

H = S.BLOCK_HALF


make = partial(make_task, "MVStack")
env = module_env(make, "multiview", seed=21)


# --- helpers --------------------------------------------------------------------------------
def yaw_in_base(obs, quat_xyzw):
    R = rot_z(obs["base_pose"][3]).T @ quat2mat(quat_xyzw)
    return np.arctan2(R[1, 0], R[0, 0])


def wrap_quarter(a):
    """An angle modulo a quarter turn, in [-pi/4, pi/4) (a cube's yaw symmetry)."""
    return (a + np.pi / 4) % (np.pi / 2) - np.pi / 4


def settle(env, steps, action=None):
    action = np.zeros(7) if action is None else action
    log = []
    for _ in range(steps):
        obs, reward, done, info = env.step(action)
        log.append((env._check_success(), info["success"]))
        if done:
            break
    return log, obs


def scripted_stack(env, obs):
    """Privileged pick-and-place: align the fingers with blue's faces, grasp it, carry it
    over green, set it down on green (still holding it for 3 steps), open, retreat upwards. Returns per-step
    (check_success, info success, phase, blue-on-green ignoring the gripper, reward)."""
    phase, n, hold, log = "above", 0, None, []
    for _ in range(env.horizon):
        blue, green = to_base(obs, obs["blue_block_pos"]), to_base(obs, obs["green_block_pos"])
        eef = obs["robot0_base_to_eef_pos"]
        R_e = quat2mat(obs["robot0_base_to_eef_quat"])
        yaw_err = wrap_quarter(yaw_in_base(obs, obs["blue_block_quat"]) - np.arctan2(R_e[1, 0], R_e[0, 0]))
        grip, rot = -1.0, 0.0
        if phase == "above":
            tgt, rot = blue + [0, 0, 0.08], yaw_err
            if np.linalg.norm((tgt - eef)[:2]) < 0.008 and abs(tgt[2] - eef[2]) < 0.02 and abs(yaw_err) < 0.05:
                phase = "down"
        if phase == "down":
            tgt, rot = blue + [0, 0, -0.005], yaw_err
            if abs(tgt[2] - eef[2]) < 0.008:
                phase = "close"
        if phase == "close":
            tgt, grip, n = blue + [0, 0, -0.005], 1.0, n + 1
            if n >= 4:
                phase, n = "lift", 0
        if phase == "lift":
            tgt, grip = np.array([eef[0], eef[1], green[2] + 0.12]), 1.0
            if abs(tgt[2] - eef[2]) < 0.03:
                phase = "carry"
        if phase == "carry":
            tgt, grip = green + [0, 0, 0.12], 1.0
            if np.linalg.norm((green - blue)[:2]) < 0.006:
                phase = "lower"
        if phase == "lower":  # press blue down onto green until it has rested there for 3 steps
            tgt, grip = eef + (green + [0, 0, 2 * H - 0.003] - blue), 1.0
            n = n + 1 if env._blue_on_green() else 0
            if n >= 3:
                phase, hold, n = "release", eef.copy(), 0
        if phase == "release":
            tgt, grip, n = hold, -1.0, n + 1
            if n >= 5:
                phase = "retreat"
        if phase == "retreat":
            tgt, grip = hold + [0, 0, 0.1], -1.0
        action = np.concatenate([np.clip((tgt - eef) / 0.03, -1, 1), [0, 0, np.clip(rot / 0.25, -1, 1)], [grip]])
        obs, reward, done, info = env.step(action)
        log.append((env._check_success(), info["success"], phase, env._blue_on_green(), reward))
        if done:
            break
    return log, obs


# --- specs ------------------------------------------------------------------------------------
def test_action_dim_horizon_and_block_observations():
    # (identical spaces across the views: tests/test_tasks_common.py)
    e = make("fixed", seed=0)
    obs = e.reset()
    assert e.action_dim == 7
    assert (e.demo_horizon, e.horizon) == (100, 150) and e.success_hold_steps == 5
    for name in ("blue_block", "green_block"):
        assert obs[f"{name}_pos"].shape == (3,) and obs[f"{name}_quat"].shape == (4,)
    assert MVStack.multiview_yaw_bounds == STACK_YAW_BOUNDS
    e.close()


def test_multiview_base_yaw_within_stack_bounds(env):
    yaws = np.array([env.reset()["base_pose"][3] for _ in range(30)])
    lo, hi = STACK_YAW_BOUNDS
    assert np.all(yaws >= lo - SEED_YAW_NOISE - 1e-9) and np.all(yaws <= hi + SEED_YAW_NOISE + 1e-9)
    assert yaws.min() < -0.2 and yaws.max() > 0.2  # symmetric, wider than the lift's upper bound


# --- scene geometry -----------------------------------------------------------------------------
def test_table_clear_of_the_base_and_its_camera_mount(env):
    """The table (top and legs) stays over 1 cm clear of the base and its camera mount over the arc."""
    check_fixtures_clear_of_the_base(env, ("table",), 0.01)


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
def test_blocks_reachable_and_visible_at_extreme_yaws(env, yaw):
    """At the box's corners both blocks show in the 64x48 image, and the arm reaches a
    top-down grasp at each corner, and 10 cm above a block stacked there."""
    half = env.block_box_size / 2
    env.base_yaw_range, env.view = (yaw, yaw), "fixed"
    try:
        env.reset()
        T_WB = env.robots[0].get_base_pose().as_matrix()
        corners = [S.BLOCK_BOX_CENTRE + half * np.array(c) for c in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        for i, xy in enumerate(corners):
            p_B = T_WB[:3, :3].T @ (np.array([*xy, S.BLOCK_REST_Z]) - T_WB[:3, 3])
            for dz in (0.0, 2 * H + 0.1):
                env.arm_qpos_for_eef(p_B + [0, 0, dz], S.START_EEF_R_B, iters=300)
            S.set_block_pose(env.sim, env.blue, xy, 0.4)
            S.set_block_pose(env.sim, env.green, corners[(i + 2) % 4], -0.2)
            env.sim.forward()
            rgb = env.render_basecam()[0].astype(int)
            r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
            assert ((b > 150) & (r < 100) & (g < 130)).sum() >= 3, ("blue", xy)
            assert ((g > 150) & (r < 100) & (b < 100)).sum() >= 3, ("green", corners[(i + 2) % 4])
    finally:
        env.base_yaw_range, env.view = None, "multiview"


# --- randomisation --------------------------------------------------------------------------------
def test_initial_block_poses(env):
    blues, greens, yaws = [], [], []
    for _ in range(40):
        obs = env.reset()
        b, g = obs["blue_block_pos"], obs["green_block_pos"]
        for p, q in ((b, obs["blue_block_quat"]), (g, obs["green_block_quat"])):
            assert abs(p[2] - S.BLOCK_REST_Z) < 1e-9
            assert np.all(np.abs(p[:2] - S.BLOCK_BOX_CENTRE) <= 0.075 + 1e-9)
            assert abs(q[0]) < 1e-9 and abs(q[1]) < 1e-9
            yaws.append(2 * np.arctan2(q[2], q[3]))
        assert np.linalg.norm(b[:2] - g[:2]) >= env.min_block_separation - 1e-9
        assert not env.check_contact(env.blue, env.green)
        blues.append(b[:2])
        greens.append(g[:2])
    for xy in (np.array(blues), np.array(greens)):
        d = xy - S.BLOCK_BOX_CENTRE
        assert np.all(d.max(0) > 0.035) and np.all(d.min(0) < -0.035)
    assert np.ptp(np.mod(yaws, np.pi / 2)) > 1.0


def test_placement_gives_up_after_bounded_tries():
    e = make("fixed", seed=0)
    e.min_block_separation = 1.0  # impossible in a 15 cm box
    with pytest.raises(RuntimeError, match="tries"):
        e.reset()
    e.close()


def test_seeded_determinism():
    same = ("blue_block_pos", "blue_block_quat", "green_block_pos", "green_block_quat", "base_pose", "basecam_image",
            "basecam_depth")
    check_seeded_determinism(make, (8, 9), same, moved=("blue_block_pos", "base_pose"), changed=("basecam_image",))


# --- success, failure, reward --------------------------------------------------------------------
@pytest.mark.parametrize("seed", [2, 4])
def test_scripted_stack_succeeds_only_after_release_and_hold(seed):
    env = make("multiview", seed=seed)
    obs = env.reset()
    r0 = env.reward()
    log, obs = scripted_stack(env, obs)
    checks, successes, phases, on_green, rewards = (list(x) for x in zip(*log))
    # lowered onto green but still in the hand: stacked geometry, but no success
    held_on_green = [i for i, p in enumerate(phases) if p in ("lower", "release") and on_green[i] and not checks[i]]
    assert held_on_green, "the scripted stack never rested blue on green while holding it"
    assert not any(checks[: held_on_green[0] + 1])
    first = checks.index(True)
    assert successes.index(True) == first + env.success_hold_steps
    assert all(checks[first:]) and successes[-1] and env.done
    b, g = obs["blue_block_pos"], obs["green_block_pos"]
    assert abs((b[2] - g[2]) - 2 * H) < 0.004 and np.linalg.norm(b[:2] - g[:2]) < 2 * H
    # staged reward: reach < lift-and-align < stacked (the maximum, scaled to 1)
    carry = [r for r, p in zip(rewards, phases) if p == "carry"]
    assert r0 < 0.25 / 2 < max(carry) and max(carry) < rewards[-1] == pytest.approx(1.0)
    env.close()


def test_blue_set_on_green_succeeds_after_hold():
    env = make("fixed", seed=1)
    env.reset()
    g = env._get_observations(force_update=True)["green_block_pos"]
    S.set_block_pose(env.sim, env.blue, g[:2] + [0.015, -0.01], 0.3, z=S.BLOCK_REST_Z + 2 * H + 0.001)
    env.sim.forward()
    log, obs = settle(env, 20)
    checks, successes = zip(*log)
    assert checks[0] or checks[1]
    assert successes.index(True) == checks.index(True) + env.success_hold_steps and env.done
    env.close()


@pytest.mark.parametrize("case", ["beside", "overhang", "green_on_blue"])
def test_non_stacks_stay_unsuccessful(case):
    env = make("fixed", seed=1)
    env.reset()
    obs = env._get_observations(force_update=True)
    g = obs["green_block_pos"]
    if case == "beside":  # touching green's side, on the table
        yaw = 2 * np.arctan2(obs["green_block_quat"][2], obs["green_block_quat"][3])
        S.set_block_pose(env.sim, env.blue, g[:2] + (2 * H + 0.0005) * np.array([np.cos(yaw), np.sin(yaw)]), yaw)
    elif case == "overhang":  # on green's top but centred past green's edge: tips off
        yaw = 2 * np.arctan2(obs["green_block_quat"][2], obs["green_block_quat"][3])
        S.set_block_pose(env.sim, env.blue, g[:2] + 0.04 * np.array([np.cos(yaw), np.sin(yaw)]), yaw,
                         z=S.BLOCK_REST_Z + 2 * H + 0.001)
    elif case == "green_on_blue":  # the wrong order
        b = obs["blue_block_pos"]
        S.set_block_pose(env.sim, env.green, b[:2], 0.1, z=S.BLOCK_REST_Z + 2 * H + 0.001)
    env.sim.forward()
    log, obs = settle(env, 20)
    assert not any(s for _, s in log), case
    if case == "overhang":  # it rests on green at first, then falls off within the hold time
        assert obs["blue_block_pos"][2] < S.BLOCK_REST_Z + 0.02
    else:
        assert not any(c for c, _ in log), case
    env.close()


def test_sparse_reward():
    env = make("fixed", seed=1, reward_shaping=False)
    env.reset()
    assert env.reward() == 0.0
    g = env._get_observations(force_update=True)["green_block_pos"]
    S.set_block_pose(env.sim, env.blue, g[:2], 0.0, z=S.BLOCK_REST_Z + 2 * H + 0.001)
    env.sim.forward()
    settle(env, 3)
    assert env._check_success() and env.reward() == pytest.approx(1.0)
    env.close()
