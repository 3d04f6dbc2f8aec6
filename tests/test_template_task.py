"""The template task of docs/adding_a_task.md, MVPush (``mv_bench.tasks.template_push``)
and its expert (``mv_bench.experts.template_push``): registered for this module's tests
only (``task_helpers.registered_task_module``; the package does not import it), it passes
the checks every task must pass (they are the every-task tests' own functions, run on
it here so that the default run of those tests keeps its tasks; the costlier four are
``slow``), and its own: its declared numbers, success and reward, the closed gripper's
extent, and an expert that succeeds in both views."""
import numpy as np
import pytest

from mv_bench.experts import expert_class, make_expert, run_episode
from mv_bench.experts.base import closed_gripper_extent
from mv_bench.tasks import TASKS, VIEWS, make_env, registry

import test_contacts
import test_framing
import test_fused_substeps
import test_observations
import test_tasks_common
from task_helpers import registered_task_module

TEMPLATE = "mv_bench.tasks.template_push"
EXPERT = "mv_bench.experts.template_push"
#: seeds of the expert's check, per view (it succeeds on about nine in ten; see docs/adding_a_task.md)
EXPERT_SEEDS = (2, 3)


@pytest.fixture(scope="module", autouse=True)
def push():
    """``push`` registered while this module's tests run."""
    with registered_task_module(TEMPLATE, "MVPush", also_imported=(EXPERT,)) as cls:
        yield cls


@pytest.fixture(scope="module")
def env(push):
    """A fixed-view MVPush env without the renderer, shared by the module's own tests."""
    e = make_env("push", view="fixed", seed=0, has_offscreen_renderer=False)
    yield e
    e.close()


def test_the_package_does_not_import_the_template():
    import mv_bench.tasks

    with open(mv_bench.tasks.__file__, encoding="utf-8") as f:
        assert "template_push" not in f.read()


def test_declared_names_and_numbers(push, env):
    assert TASKS["push"] == "MVPush" and expert_class("push").__name__ == "PushExpert"
    assert registry.gym_id(push, "multiview") == "mv_bench/Push-multiview-v0"
    obs = env.reset(seed=0)
    assert env.action_dim == 4 and env.demo_horizon == 100 and env.horizon == 150 and env.success_hold_steps == 5
    assert obs["block_pos"].shape == (3,) and obs["block_quat"].shape == (4,)


def test_success_and_rewards_by_hand(env):
    from mv_bench.tasks.scene import set_block_pose
    from mv_bench.tasks.template_push import PUCK_REST_Z, TARGET_RADIUS, TARGET_XY

    env.reset(seed=0)
    assert not env._check_success() and 0.0 < env.reward() < 1.5 / env.success_reward
    for offset, lifted, success in ((0.0, 0.0, True), (0.9 * TARGET_RADIUS, 0.0, True),
                                    (1.1 * TARGET_RADIUS, 0.0, False), (0.0, 0.02, False)):
        set_block_pose(env.sim, env.block, TARGET_XY + [offset, 0.0], 0.3, z=PUCK_REST_Z + lifted)
        env.sim.forward()
        assert env._check_success() is success, (offset, lifted)
        assert (env.reward() == 1.0) is success
    env.reward_shaping = False
    set_block_pose(env.sim, env.block, TARGET_XY + [0.1, 0.0], 0.0, z=PUCK_REST_Z)
    env.sim.forward()
    assert env.reward() == 0.0
    env.reward_shaping = True


def test_closed_gripper_extent(env):
    """The closed fingers reach about 9 mm below the grip site, 1 cm along B's x and 2.6 cm
    along its y (the closing axis) at the start pose, fingers open; the env's state is
    untouched."""
    env.reset(seed=1)
    before = env.sim.get_state().flatten()
    lo, hi = closed_gripper_extent(env)
    np.testing.assert_allclose(lo, [-0.0105, -0.0264, -0.0092], atol=1e-3)
    np.testing.assert_allclose(hi[:2], [0.0105, 0.0264], atol=1e-3)
    assert np.array_equal(env.sim.get_state().flatten(), before)


@pytest.mark.parametrize("view", VIEWS)
def test_expert_succeeds(view):
    env = make_env("push", view=view, seed=0, has_offscreen_renderer=False, horizon=100)
    for seed in EXPERT_SEEDS:
        success, steps, _ = run_episode(env, make_expert(env, np.random.default_rng([seed, 0])), seed=seed)
        assert success, (view, seed, steps)
    env.close()


# --- the checks every task must pass (tests/test_tasks_common.py and the other every-task tests)
def test_specs_identical_across_views():
    test_tasks_common.test_observation_and_action_specs_identical_across_views("push")


def test_reward_scale_and_success_reward():
    test_tasks_common.test_reward_scale_none_gives_the_unnormalised_reward("push")


def test_object_and_gripper_are_large_at_reset_at_five_yaws():
    test_framing.test_object_and_gripper_are_large_at_reset("push")


def test_one_pass_observations_equal_robosuites():
    test_observations.test_one_pass_observations_equal_robosuites("push")


@pytest.mark.slow
def test_the_render_leaves_out_only_robosuites_markers():
    test_observations.test_base_camera_images_are_those_with_robosuites_mjgui_markers_drawn("push")


def test_contacts_match_robosuite():
    test_contacts.check_contacts_match_robosuite("push")


@pytest.mark.slow
@pytest.mark.parametrize("view", VIEWS)
def test_fused_substeps_are_bit_identical(view):
    test_fused_substeps.test_expert_episode_is_bit_identical("push", view)


@pytest.mark.slow
def test_seeded_initial_states_and_images_match_across_fresh_processes():
    a, b = test_tasks_common.fingerprints_in_two_processes(TEMPLATE)
    assert a == b and len(set(a.values())) == len(a) == len(VIEWS)


@pytest.mark.slow
def test_collected_demo_replays(tmp_path):
    """Collection and our replay (robomimic's playback, in a process of its own, would not
    know the template's task)."""
    test_tasks_common.collected_demo("push", tmp_path)
