"""Tests for MVLift (mv_bench.tasks.lift): views, fixture clearance, reach and visibility,
success (scripted lift) and failure, randomisation ranges, seeded determinism."""
from functools import partial

import numpy as np
import pytest

from mv_bench.robots import camera as cam
from mv_bench.tasks import scene as S
from mv_bench.tasks.lift import MVLift

from geometry_helpers import check_fixtures_clear_of_the_base, to_base
from task_helpers import EXTREME_YAWS, check_seeded_determinism, make_task, module_env

make = partial(make_task, "MVLift")
env = module_env(make, "multiview", seed=11)


# --- helpers --------------------------------------------------------------------------------
def scripted_lift(env, obs, lift_to=0.14, hold_low_steps=0, low_gain=0.05):
    """Privileged top-down pick: above the block, down, close, up to ``lift_to`` above the
    resting height; optionally first hold at ``low_gain`` for ``hold_low_steps`` steps.
    Returns the per-step (check_success, info success) and the last obs."""
    phase, n, log = "above", 0, []
    for _ in range(env.horizon):
        blk = to_base(obs, obs["block_pos"])
        eef = obs["robot0_base_to_eef_pos"]
        rest_B = to_base(obs, [0, 0, S.BLOCK_REST_Z])[2]
        grip = -1.0
        if phase == "above":
            tgt = blk + [0, 0, 0.08]
            if np.linalg.norm((tgt - eef)[:2]) < 0.01 and abs(tgt[2] - eef[2]) < 0.02:
                phase = "down"
        if phase == "down":
            tgt = blk + [0, 0, -0.005]
            if abs(tgt[2] - eef[2]) < 0.01:
                phase = "close"
        if phase == "close":
            tgt, grip, n = blk + [0, 0, -0.005], 1.0, n + 1
            if n >= 4:
                phase, n = ("low" if hold_low_steps else "up"), 0
        if phase == "low":
            tgt, grip = np.array([eef[0], eef[1], rest_B + low_gain]), 1.0
            if abs(tgt[2] - eef[2]) < 0.005:
                n += 1
                if n >= hold_low_steps:
                    phase = "up"
        if phase == "up":
            tgt, grip = np.array([eef[0], eef[1], rest_B + lift_to]), 1.0
        action = np.concatenate([np.clip((tgt - eef) / 0.03, -1, 1), [grip]])
        obs, reward, done, info = env.step(action)
        log.append((env._check_success(), info["success"], phase, reward))
        if done:
            break
    return log, obs


# --- specs ------------------------------------------------------------------------------------
def test_action_dim_horizon_and_block_observations():
    # (identical spaces across the views: tests/test_tasks_common.py)
    envs = {v: make(v) for v in ("fixed", "multiview")}
    for e in envs.values():
        obs = e.reset()
        assert isinstance(e, MVLift) and e.action_dim == 4
        assert obs["block_pos"].shape == (3,) and obs["block_quat"].shape == (4,)
        assert e.demo_horizon == 60 and e.horizon == 90
        assert e.success_hold_steps == 5
    # the fixed view is the nominal pose; the multiview pose differs
    np.testing.assert_allclose(envs["fixed"]._get_observations()["base_pose"], 0.0, atol=1e-9)
    assert abs(envs["multiview"]._get_observations()["base_pose"][3]) > 1e-3
    for e in envs.values():
        e.close()


# --- scene geometry -----------------------------------------------------------------------------
def test_table_clear_of_the_base_and_its_camera_mount(env):
    """The table (top and legs) stays over 1 cm clear of the base and its camera mount over the arc."""
    check_fixtures_clear_of_the_base(env, ("table",), 0.01)


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
def test_block_box_reachable_and_visible_at_extreme_yaws(env, yaw):
    """Every corner of the block's placement box: the arm reaches a top-down grasp there and
    7.5 cm higher, and the block shows in the 64x48 image (not hidden by the start pose)."""
    half = env.block_box_size / 2
    env.base_yaw_range, env.view = (yaw, yaw), "fixed"  # the extreme pose, no noise
    try:
        env.reset()
        T_WB = env.robots[0].get_base_pose().as_matrix()
        assert abs(env.robots[0].get_base_pose().yaw - yaw) < 1e-9
        for sx in (-1, 1):
            for sy in (-1, 1):
                xy = S.BLOCK_BOX_CENTRE + half * np.array([sx, sy])
                p_B = T_WB[:3, :3].T @ (np.array([*xy, S.BLOCK_REST_Z]) - T_WB[:3, 3])
                for dz in (0.0, 0.09):
                    env.arm_qpos_for_eef(p_B + [0, 0, dz], S.START_EEF_R_B, iters=300)
                S.set_block_pose(env.sim, env.block, xy, 0.3)
                env.sim.forward()
                rgb, _ = env.render_basecam()
                red = (rgb[..., 0] > 150) & (rgb[..., 1] < 90) & (rgb[..., 2] < 90)
                assert red.sum() >= 3, (xy, red.sum())
                lifted = np.array([[*xy, S.BLOCK_REST_Z + 0.1]])
                uv, z = cam.project_points(lifted, env.robots[0].camera_pose_world(), env.camera_K)
                assert z[0] > 0 and 2 <= uv[0, 0] <= 62 and 2 <= uv[0, 1] <= 46
    finally:
        env.base_yaw_range, env.view = None, "multiview"


# --- randomisation --------------------------------------------------------------------------------
def test_initial_block_pose_distribution(env):
    xy, yaws = [], []
    for _ in range(30):
        obs = env.reset()
        p, q = obs["block_pos"], obs["block_quat"]
        assert abs(p[2] - S.BLOCK_REST_Z) < 1e-9
        assert abs(q[0]) < 1e-9 and abs(q[1]) < 1e-9  # upright, only yawed
        xy.append(p[:2])
        yaws.append(2 * np.arctan2(q[2], q[3]))
    xy = np.array(xy) - S.BLOCK_BOX_CENTRE
    assert np.all(np.abs(xy) <= 0.125 + 1e-9)
    assert np.all(xy.max(0) > 0.07) and np.all(xy.min(0) < -0.07)  # spread over the box
    assert np.ptp(np.mod(yaws, np.pi / 2)) > 0.8


def test_block_settles_at_rest(env):
    env.reset()
    for _ in range(15):
        obs, *_ = env.step(np.zeros(4))
    assert abs(obs["block_pos"][2] - S.BLOCK_REST_Z) < 2e-3
    assert not env._check_success()


def test_seeded_determinism():
    same = ("block_pos", "block_quat", "base_pose", "basecam_image", "basecam_depth", "robot0_base_to_eef_pos")
    check_seeded_determinism(make, (5, 6), same, moved=("block_pos", "base_pose"), changed=("basecam_image",))


# --- success, failure, reward --------------------------------------------------------------------
def test_scripted_lift_succeeds_after_hold_and_low_lift_fails():
    env = make("multiview", seed=3, horizon=120)
    obs = env.reset()
    r0 = env.reward()
    log, obs = scripted_lift(env, obs, hold_low_steps=12, low_gain=0.05)
    checks = [c for c, *_ in log]
    successes = [s for _, s, *_ in log]
    phases = [p for *_, p, _ in log]
    rewards = [r for *_, r in log]
    # held 5 cm up (below 7.5 cm) for 12 steps: never a success
    low = [i for i, p in enumerate(phases) if p == "low"]
    assert len(low) >= 12 and not any(checks[i] for i in low)
    # then lifted: the instantaneous test turns true, and the episode succeeds after 0.5 s
    first = checks.index(True)
    assert successes.index(True) == first + env.success_hold_steps
    assert all(checks[first:]) and successes[-1] and env.done
    assert obs["block_pos"][2] - S.BLOCK_REST_Z > 0.075
    # shaped reward: reaching < grasping and partially lifted < lifted (completion)
    assert r0 < rewards[low[-1]] < rewards[-1]
    assert rewards[-1] == pytest.approx(1.0)
    env.close()


def test_gripper_closed_in_the_air_is_no_success(env):
    env.reset()
    for _ in range(20):
        _, r, _, info = env.step(np.array([0.0, 0.0, 0.5, 1.0]))
        assert not info["success"] and not env._check_success()
    assert r < 0.2


def test_sparse_reward():
    env = make("fixed", seed=1, reward_shaping=False)
    env.reset()
    assert env.reward() == 0.0
    S.set_block_pose(env.sim, env.block, S.BLOCK_BOX_CENTRE, 0.0, z=S.BLOCK_REST_Z + 0.1)
    env.sim.forward()
    assert env._check_success() and env.reward() == pytest.approx(1.0)
    env.close()


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
@pytest.mark.parametrize("corner", [(-1, -1), (1, 1), (1, -1), (-1, 1)])
def test_scripted_lift_at_extreme_yaws_and_box_corners(yaw, corner):
    """The task is feasible at the OOD extremes with the block at the box's corners."""
    env = make("fixed", seed=0, base_yaw_range=(yaw, yaw))
    env.reset()
    S.set_block_pose(env.sim, env.block, S.BLOCK_BOX_CENTRE + 0.12 * np.array(corner), 0.2)
    env.sim.forward()
    log, _ = scripted_lift(env, env._get_observations(force_update=True))
    assert log[-1][1], (yaw, corner)
    env.close()
