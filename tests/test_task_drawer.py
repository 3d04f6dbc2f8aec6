"""MVDrawer: its action and observation specifics; the cabinet and the drawer
(at every opening) stay clear of the base at the extreme yaws; the "within 2 cm of full
extension" threshold and its 0.5 s hold; the privileged scripted expert pulls the drawer
open (grasping or hooking); reset randomisation and seeded determinism; the drawer does
not slide freely."""
import numpy as np
import pytest
import robosuite

from cabinet_helpers import (check_initial_gripper_pose_in_box_and_front_closed, check_reward_terms,
                             check_seeded_determinism, check_success_threshold_and_hold, check_task_specifics,
                             run_handle_expert)
from geometry_helpers import overlap_with_base_moved_forward
from mv_bench.tasks import clearance
from mv_bench.experts.drawer import DrawerExpert
from mv_bench.tasks.drawer import DRAWER, MVDrawer

EXTREME_YAWS = (-0.8, 0.4)


def make(view="fixed", **kw):
    return robosuite.make("MVDrawer", robots="MVPanda", view=view, **kw)


@pytest.fixture(scope="module")
def env():
    e = make(seed=11)
    e.reset()
    yield e
    e.close()


def run_expert(env, mode="grasp", expert_seed=0):
    return run_handle_expert(env, DrawerExpert, "drawer_opening", mode, expert_seed)


# --- building and spaces ----------------------------------------------------------------------
def test_action_dim_horizon_and_drawer_observations():
    e = make("multiview", seed=0)
    check_task_specifics(e, MVDrawer, "drawer_opening")
    e.close()


# --- scene geometry -----------------------------------------------------------------------------
def test_cabinet_and_drawer_clear_of_base_footprint_at_extreme_yaws(env):
    """Every cabinet/drawer geom (visual and collision) is disjoint from the base's boxes
    for base yaw offsets over [-0.8, 0.4] (the extremes included) with the view noise, at
    every opening of the drawer."""
    yaws = np.linspace(EXTREME_YAWS[0], EXTREME_YAWS[1], 25)
    openings = np.linspace(0.0, DRAWER.travel, 6)
    gap = clearance.min_clearance_to_base(env, ("cabinet", "drawer"), env.set_drawer_opening, openings, yaws)
    env.set_drawer_opening(0.0)
    assert gap > 0.05, gap
    # the check does see an overlap: the nominal base moved 0.7 m forward meets the cabinet
    assert overlap_with_base_moved_forward(env, ("cabinet", "drawer"), dx=0.7) < 0


def test_drawer_travel_and_no_contact_with_carcass_or_robot():
    """The slide stops at 25 cm; fully open, at the extreme yaws, the drawer touches
    neither the carcass nor the arm at its start pose."""
    for yaw in EXTREME_YAWS:
        e = make(base_yaw_range=(yaw, yaw), seed=1)
        e.reset()
        e.set_drawer_opening(DRAWER.travel)
        m, d = e.sim.model, e.sim.data
        bodies = {e.front_body_id, e.handle_body_id}
        touching = [(m.geom_id2name(c.geom1), m.geom_id2name(c.geom2)) for c in d.contact[:d.ncon]
                    if m.geom_bodyid[c.geom1] in bodies or m.geom_bodyid[c.geom2] in bodies]
        assert touching == []
        e.sim.data.qvel[e.front_qvel_addr] = 1.0  # flung outwards: the end stop holds it
        for _ in range(5):
            e.step(np.zeros(7))
        assert e.drawer_opening() <= DRAWER.travel + 0.005
        e.close()


def test_handle_pose_sensor_matches_drawer_geometry(env):
    env.reset()
    for opening in (0.0, 0.1, DRAWER.travel):
        env.set_drawer_opening(opening)
        obs = env._get_observations(force_update=True)
        np.testing.assert_allclose(obs["handle_pos"], DRAWER.handle_pos(opening), atol=1e-9)
        assert float(np.ravel(obs["drawer_opening"])[0]) == pytest.approx(opening)
    env.set_drawer_opening(0.0)
    T_WC = env.robots[0].camera_pose_world()
    p = np.linalg.inv(T_WC) @ np.append(env.handle_pos(), 1.0)
    u, v, w = env.camera_K @ p[:3]
    assert 4 < u / w < 60 and 4 < v / w < 44


# --- success ------------------------------------------------------------------------------------
def test_success_threshold_within_2cm_of_full_extension_and_hold(env):
    assert env.success_opening == pytest.approx(DRAWER.travel - 0.02) and DRAWER.travel == pytest.approx(0.25)
    check_success_threshold_and_hold(env, 0.229, 0.231, tol=1e-4)


def test_reward_shaping_terms(env):
    check_reward_terms(env, make(seed=0, reward_shaping=False), 0.115, 0.24)  # half the success opening; open


@pytest.mark.parametrize("view,seed", [("fixed", 0), ("fixed", 1), ("multiview", 2), ("multiview", 3)])
def test_scripted_expert_opens_drawer(view, seed):
    e = make(view=view, seed=seed)
    info, openings, expert = run_expert(e)
    assert info["success"], (expert.phase, openings[-1])
    assert openings[-1] >= DRAWER.travel - 0.02 and len(openings) < e.horizon
    e.close()


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
def test_scripted_expert_opens_drawer_at_extreme_yaws(yaw):
    e = make(view="multiview", base_yaw_range=(yaw, yaw), seed=5)
    info, openings, _ = run_expert(e)
    assert info["success"], openings[-1]
    e.close()


def test_drawer_can_be_hooked_open():
    """The paper's DrawerReal hooks the handle: closed fingers in the gap behind the bar."""
    e = make(view="multiview", seed=4)
    info, openings, _ = run_expert(e, mode="hook")
    assert info["success"], openings[-1]
    e.close()


# --- randomisation and determinism -----------------------------------------------------------------
def test_initial_gripper_pose_in_box_and_drawer_closed():
    check_initial_gripper_pose_in_box_and_front_closed(make(view="multiview", seed=21), "drawer_opening")


def test_seeded_determinism():
    check_seeded_determinism(make, "drawer_opening")


def test_drawer_does_not_slide_freely(env):
    """A drawer flicked out at 0.5 m/s stops within a few centimetres and stays put."""
    env.reset()
    env.set_drawer_opening(0.05)
    env.sim.data.qvel[env.front_qvel_addr] = 0.5
    for _ in range(5):
        env.step(np.zeros(7))
    stopped = env.drawer_opening()
    assert abs(env.sim.data.qvel[env.front_qvel_addr]) < 1e-3
    assert 0.05 < stopped < 0.05 + 0.06
    for _ in range(10):
        env.step(np.zeros(7))
    assert env.drawer_opening() == pytest.approx(stopped, abs=1e-4)
