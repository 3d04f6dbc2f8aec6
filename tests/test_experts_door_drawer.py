"""The cabinet experts (mv_bench.experts.door / .drawer) through the registry: seeded
episodes succeed in both views, actions stay in [-1, 1], the same seeds give the same
actions, and DART noise perturbs the executed actions while the clean ones are recorded."""
import numpy as np
import pytest

from mv_bench.experts import DARTNoise, expert_class, make_expert, run_episode
from mv_bench.experts.door import DoorExpert
from mv_bench.experts.drawer import DrawerExpert
from mv_bench.tasks import make_env

TASKS = {"door": DoorExpert, "drawer": DrawerExpert}


@pytest.fixture(scope="module", params=[(t, v) for t in TASKS for v in ("fixed", "multiview")],
                ids=lambda p: f"{p[0]}-{p[1]}")
def env(request):
    task, view = request.param
    e = make_env(task, view=view, seed=0)
    yield task, e
    e.close()


def test_the_registry_resolves_each_cabinet_task_to_its_expert():
    for task, cls in TASKS.items():
        assert expert_class(task) is cls and expert_class(f"MV{task.capitalize()}") is cls


def test_seeded_episodes_succeed_with_bounded_actions(env):
    task, e = env
    for i in range(5):
        expert = make_expert(e, np.random.default_rng(10_000 + i))
        assert isinstance(expert, TASKS[task])
        ok, steps, ep = run_episode(e, expert, seed=i, record=True)
        assert ok, (task, e.view, i, expert.phase)
        assert steps < e.horizon
        actions = np.array(ep["actions"])
        assert actions.shape == (steps, 7)
        assert np.all(np.abs(actions) <= 1.0)
        assert set(np.unique(actions[:, -1])) <= {-1.0, 1.0}
        np.testing.assert_array_equal(actions, np.array(ep["executed_actions"]))  # no noise: same


def test_same_seeds_same_actions(env):
    task, e = env
    runs = []
    for env_seed, expert_seed in ((3, 7), (4, 8), (3, 7)):
        _, _, ep = run_episode(e, make_expert(e, np.random.default_rng(expert_seed)), seed=env_seed, record=True)
        runs.append(np.array(ep["actions"]))
    np.testing.assert_array_equal(runs[0], runs[2])
    assert runs[0].shape != runs[1].shape or not np.array_equal(runs[0], runs[1])


def test_dart_noise_records_clean_actions(env):
    task, e = env
    expert = make_expert(e, np.random.default_rng(5), DARTNoise(sigma=0.1))
    ok, steps, ep = run_episode(e, expert, seed=5, record=True)
    assert ok, (task, expert.phase)
    clean, executed = np.array(ep["actions"]), np.array(ep["executed_actions"])
    assert np.all(np.abs(clean) <= 1.0) and np.all(np.abs(executed) <= 1.0)
    np.testing.assert_array_equal(clean[:, -1], executed[:, -1])  # the gripper is not perturbed
    diff = executed[:, :-1] - clean[:, :-1]
    assert np.mean(np.any(diff != 0.0, axis=1)) > 0.9
    # unclipped components carry the noise: about sigma, zero mean
    inner = diff[np.abs(executed[:, :-1]) < 1.0]
    assert 0.06 < inner.std() < 0.14 and abs(inner.mean()) < 0.03
