"""MVEnv's contact tests (``mv_bench.sim.contacts``) and grip-site distance give
robosuite's answers: at every step of an expert episode, for every geom group a task's
reward asks about, and both answers occur (touching and not, grasped and not), so a wrong
mask shows."""
from __future__ import annotations

import numpy as np
import pytest
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.utils import sim_utils

from mv_bench.experts import make_expert
from mv_bench.tasks import TASKS, make_env
from mv_bench.sim.contacts import ContactIndex


def _groups(env):
    """The geom groups of the task's objects (robosuite models), the handle's geom names
    where the task has a handle, and one name the model lacks."""
    groups = list(env.model.mujoco_objects)
    if hasattr(env, "handle_geoms"):
        groups.append(list(env.handle_geoms))
    return groups + ["no_such_geom"]


# the first three registered tasks (position and pose control, blocks and a handle), for time
@pytest.mark.parametrize("task", list(TASKS)[:3])
def test_contacts_and_grasps_match_robosuite_over_an_expert_episode(task):
    check_contacts_match_robosuite(task)


def check_contacts_match_robosuite(task):
    """The contact and grasp answers over a seeded expert episode of ``task`` are
    robosuite's, and each is true at some step and false at another."""
    env = make_env(task, view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        obs = env.reset(seed=4)
        expert = make_expert(env, np.random.default_rng(7))
        expert.reset(obs)
        gripper = env.robots[0].gripper["right"]
        groups = _groups(env)
        seen = {"contact": set(), "grasp": set()}
        done = False
        while not done:
            obs, _, done, _ = env.step(expert.act(obs)[0])
            queries = [(gripper, None), (gripper, "no_such_geom")]
            queries += [(gripper, g) for g in groups] + [(g, None) for g in groups]
            queries += [(a, b) for a in groups for b in groups if a is not b]
            for g1, g2 in queries:
                ours = env.check_contact(g1, g2)
                assert ours == sim_utils.check_contact(env.sim, g1, g2), (g1, g2)
                seen["contact"].add(ours)
            for g in groups:
                ours = env._check_grasp(gripper=gripper, object_geoms=g)
                assert ours == ManipulationEnv._check_grasp(env, gripper=gripper, object_geoms=g), g
                seen["grasp"].add(ours)
            assert env._check_grasp(env.robots[0].gripper, groups[0]) == env._check_grasp(gripper, groups[0])
            for obj in env.model.mujoco_objects:
                body = env.sim.data.body_xpos[env.sim.model.body_name2id(obj.root_body)]
                robosuites = env._gripper_to_target(gripper, obj.root_body, target_type="body", return_distance=True)
                assert env.grip_site_distance(body) == robosuites
        assert seen["contact"] == {True, False}
        assert seen["grasp"] == {True, False}
    finally:
        env.close()


def test_a_group_this_index_does_not_take_goes_to_robosuite():
    """A list of lists (robosuite compares its entries with names: never a match) is not a
    group the index takes; robosuite's code answers it."""
    assert not ContactIndex.covers([["a", "b"]])
    assert ContactIndex.covers("a") and ContactIndex.covers(["a", "b"]) and ContactIndex.covers(("a",))
    env = make_env("lift", view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        env.reset(seed=4)
        assert env.check_contact([["a"]]) is False
    finally:
        env.close()


def test_a_changed_list_of_names_is_looked_up_anew():
    env = make_env("lift", view="fixed", seed=3, has_offscreen_renderer=False)
    try:
        env.reset(seed=4)
        index = env._contact_index()
        names = [env.sim.model.geom_id2name(0)]
        first = index.mask(names).copy()
        names.append(env.block.contact_geoms[0])
        second = index.mask(names)
        assert first.sum() == 1 and second.sum() == 2
    finally:
        env.close()
