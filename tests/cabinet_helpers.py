"""Checks for the tests MVDoor and MVDrawer share (tests/test_cabinet_tasks.py): both are
``CabinetEnv`` s, one front joint each, set and read through ``set_front_position`` /
``front_position``."""
import numpy as np
import pytest
from robosuite.utils.transform_utils import quat2mat

from mv_bench.tasks.cabinet_env import START_BOX_CENTRE_B, START_BOX_HALF_B
from mv_bench.tasks.scene import START_EEF_R_B


def run_handle_expert(env, expert_cls, joint_key, mode="grasp", expert_seed=0):
    """One episode of ``expert_cls`` (a ``HandleExpert``) from ``env.reset()``. Returns
    (the last info, the front joint's value ``obs[joint_key]`` after every step, the expert)."""
    obs = env.reset()
    expert = expert_cls(env, np.random.default_rng(expert_seed), mode=mode)
    expert.reset(obs)
    info, values = {"success": False}, []
    for _ in range(env.horizon):
        action, _ = expert.act(obs)
        obs, _, done, info = env.step(action)
        values.append(float(np.ravel(obs[joint_key])[0]))
        if done:
            break
    return info, np.array(values), expert


def check_task_specifics(env, env_cls, joint_key):
    """What a fresh cabinet task ``env``'s spaces hold beyond every task's
    (tests/test_tasks_common.py checks that they are the same in both views): 7-dim
    actions, 180 steps (demos: 120), the handle's pose and the front's joint among the privileged
    observations."""
    assert isinstance(env, env_cls)
    obs = env.reset()
    assert env.action_dim == 7 and env.demo_horizon == 120 and env.horizon == 180
    for key in ("handle_pos", "handle_quat", joint_key, "base_pose"):
        assert key in obs


def check_success_threshold_and_hold(env, below, above, tol):
    """Held just ``below`` the threshold (zero actions) for 2 s: never a success, and the
    front stays there (within ``tol``); just ``above`` it, success is reported at the 6th
    step (the 0.5 s hold: 5 steps after the first success), with the full reward."""
    env.reset()
    env.set_front_position(below)
    assert not env._check_success()
    for _ in range(20):
        _, _, done, info = env.step(np.zeros(7))
        assert not info["success"] and not done
    assert env.front_position() == pytest.approx(below, abs=tol)
    env.set_front_position(above)
    assert env._check_success()
    results = []
    for _ in range(6):
        _, reward, done, info = env.step(np.zeros(7))
        results.append((info["success"], done))
        assert reward == pytest.approx(env.reward_scale)
    assert results[:5] == [(False, False)] * 5
    assert results[5] == (True, True)


def check_reward_terms(env, sparse, half_open, open_enough):
    """Shaped: reaching only at the start (the gripper starts away from the handle), plus
    half the opening term at ``half_open``. Sparse (``sparse``, a fresh env without
    shaping): 0, then 1 at ``open_enough``."""
    env.reset()
    r0 = env.reward()
    assert 0.0 < r0 < 1.0 / 2.5
    env.set_front_position(half_open)
    assert env.reward() == pytest.approx(r0 + 0.5 / 2.5, abs=0.05)  # (and the reach changes)
    sparse.reset()
    assert sparse.reward() == 0.0
    sparse.set_front_position(open_enough)
    assert sparse.reward() == 1.0
    sparse.close()


def check_initial_gripper_pose_in_box_and_front_closed(env, joint_key):
    """Over 6 resets the grip site starts in the start box, the hand pointing down, the front
    closed, and the start really varies."""
    positions = []
    for _ in range(6):
        obs = env.reset()
        p = obs["robot0_base_to_eef_pos"]
        assert np.all(np.abs(p - START_BOX_CENTRE_B) <= START_BOX_HALF_B + 2e-3), p
        assert np.abs(quat2mat(obs["robot0_base_to_eef_quat"]) - START_EEF_R_B).max() < 0.02
        assert float(np.ravel(obs[joint_key])[0]) == 0.0
        positions.append(p)
    assert np.all(np.ptp(np.array(positions), axis=0) > 0.2 * START_BOX_HALF_B)
    env.close()

