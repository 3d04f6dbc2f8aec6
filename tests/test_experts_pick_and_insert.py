"""Tests for the MVPickAndInsert scripted expert (mv_bench.experts.pick_and_insert):
seeded episodes succeed in both views within the horizon, actions are valid policy actions,
the expert is deterministic given its generator, its style varies with the generator, and
DART noise perturbs the executed actions but not the recorded clean ones."""
import numpy as np
import pytest

from mv_bench.experts import DARTNoise, make_expert, run_episode
from mv_bench.experts.pick_and_insert import PickAndInsertExpert
from mv_bench.tasks import make_env
from mv_bench.tasks.pick_and_insert import PEG_HALF_LENGTH


@pytest.fixture(scope="module", params=["fixed", "multiview"])
def env(request):
    e = make_env("pick_and_insert", view=request.param, seed=0)
    yield e
    e.close()


def expert_for(env, seed, noise=None):
    return make_expert(env, np.random.default_rng(10_000 + seed), noise)


def test_registry_gives_the_pick_and_insert_expert(env):
    assert isinstance(expert_for(env, 0), PickAndInsertExpert)


@pytest.mark.parametrize("seed", range(5))
def test_seeded_episodes_succeed(env, seed):
    expert = expert_for(env, seed)
    success, steps, episode = run_episode(env, expert, seed=seed, record=True)
    assert success, f"{env.view} seed {seed}: failed after {steps} steps (last phase {expert.phase})"
    assert steps < env.horizon
    assert env._check_success()
    actions = np.array(episode["actions"])
    assert actions.shape == (steps, env.action_dim)
    assert np.all(np.abs(actions) <= 1.0)
    assert set(np.unique(actions[:, -1])) <= {-1.0, 1.0}  # gripper: open or closed
    # without noise the executed actions are the clean ones
    assert np.array_equal(actions, np.array(episode["executed_actions"]))
    # the peg, now fully in, is held 1-3.5 cm below its top, so the fingers stay clear of
    # the fixture (the pads reach about 5 mm below the grip site)
    grip = env.sim.data.site_xpos[env.robots[0].eef_site_id["right"]]
    R = env.sim.data.body_xmat[env.peg_body_id].reshape(3, 3)
    peg_top = env.sim.data.body_xpos[env.peg_body_id] + PEG_HALF_LENGTH * R[:, 2]
    assert 0.01 < peg_top[2] - grip[2] < 0.035
    assert grip[2] - env.hole_top_z > 0.015


def test_identical_seeds_give_identical_actions(env):
    runs = []
    for _ in range(2):
        _, _, episode = run_episode(env, expert_for(env, 7), seed=3, record=True)
        runs.append(np.array(episode["actions"]))
    assert runs[0].shape == runs[1].shape
    assert np.array_equal(runs[0], runs[1])


def test_style_varies_with_the_expert_seed(env):
    """Same scene, different expert generators: different speed, timing and grasp."""
    experts = [expert_for(env, s) for s in (0, 1)]
    lengths, actions = [], []
    for expert in experts:
        _, steps, episode = run_episode(env, expert, seed=3, record=True)
        lengths.append(steps)
        actions.append(np.array(episode["actions"]))
    assert experts[0].speed != experts[1].speed
    assert experts[0].grasp_depth != experts[1].grasp_depth
    n = min(lengths)
    assert not np.allclose(actions[0][:n], actions[1][:n])


def test_dart_noise_perturbs_executed_not_clean_actions(env):
    expert = expert_for(env, 1, DARTNoise(sigma=0.1))
    _, steps, episode = run_episode(env, expert, seed=1, record=True)
    clean, executed = np.array(episode["actions"]), np.array(episode["executed_actions"])
    assert clean.shape == executed.shape == (steps, env.action_dim)
    assert np.all(np.abs(clean) <= 1.0) and np.all(np.abs(executed) <= 1.0)
    diff = executed[:, :-1] - clean[:, :-1]
    assert np.all(np.abs(diff).max(axis=1) > 0)  # every step perturbed (prob = 1)
    assert 0.05 < diff.std() < 0.15  # about sigma (less where clipping at +-1 bites)
    assert np.array_equal(executed[:, -1], clean[:, -1])  # the gripper is not perturbed
