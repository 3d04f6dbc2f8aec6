"""MVDoor: its action and observation specifics; the cabinet and the door
(at every angle) stay clear of the base at the extreme yaws; the > 90 deg threshold and
its 0.5 s hold; the privileged scripted expert opens the door; reset randomisation and
seeded determinism; the door does not swing freely."""
import numpy as np
import pytest
import robosuite

from cabinet_helpers import (check_initial_gripper_pose_in_box_and_front_closed, check_reward_terms,
                             check_seeded_determinism, check_success_threshold_and_hold, check_task_specifics,
                             run_handle_expert)
from geometry_helpers import overlap_with_base_moved_forward
from mv_bench.tasks import clearance
from mv_bench.experts.door import DoorExpert
from mv_bench.tasks.door import DOOR, MVDoor

EXTREME_YAWS = (-0.8, 0.4)


def make(view="fixed", **kw):
    return robosuite.make("MVDoor", robots="MVPanda", view=view, **kw)


@pytest.fixture(scope="module")
def env():
    e = make(seed=11)
    e.reset()
    yield e
    e.close()


def run_expert(env, mode="grasp", expert_seed=0):
    return run_handle_expert(env, DoorExpert, "door_angle", mode, expert_seed)


# --- building and spaces ----------------------------------------------------------------------
def test_action_dim_horizon_and_door_observations():
    e = make("multiview", seed=0)
    check_task_specifics(e, MVDoor, "door_angle")
    e.close()


# --- scene geometry -----------------------------------------------------------------------------
def test_separation_of_simple_boxes():
    """The clearance check's box separation, on cases worked by hand."""
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    unit = np.ones(3)
    a = clearance.upright_boxes([(np.zeros(3), np.eye(3), unit)])
    cases = [
        ((3.0, 0.0, 0.0), np.eye(3), 1.0),  # faces 1 m apart along x
        ((0.0, 0.0, 2.5), np.eye(3), 0.5),  # stacked, 0.5 m apart along z
        ((1.5, 0.0, 0.0), np.eye(3), -0.5),  # overlapping by 0.5 m
        ((1.0 + np.sqrt(2) + 0.1, 0.0, 0.0), rz(np.pi / 4), 0.1),  # a diamond's corner 0.1 m from a face
        ((2.0, 2.0, 0.0), rz(np.pi / 4), 2 * np.sqrt(2) - 1 - np.sqrt(2)),  # diagonal: along the diamond's axis
    ]
    for centre, R, want in cases:
        b = clearance.upright_boxes([(np.array(centre), R, unit)])
        assert clearance.separation(a, b)[0, 0] == pytest.approx(want, abs=1e-9), centre
    with pytest.raises(ValueError):
        clearance.upright_boxes([(np.zeros(3), np.array([[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]), unit)])


def test_cabinet_and_door_clear_of_base_footprint_at_extreme_yaws(env):
    """Every cabinet/door geom (visual and collision) is disjoint from the base's boxes for
    base yaw offsets over [-0.8, 0.4] (the extremes included) with the view noise, at every
    door angle in the hinge's range."""
    yaws = np.linspace(EXTREME_YAWS[0], EXTREME_YAWS[1], 25)
    angles = np.linspace(0.0, DOOR.angle_max, 11)
    gap = clearance.min_clearance_to_base(env, ("cabinet", "door"), env.set_door_angle, angles, yaws)
    env.set_door_angle(0.0)
    assert gap > 0.05, gap
    # the check does see an overlap: the nominal base moved 0.7 m forward meets the cabinet
    assert overlap_with_base_moved_forward(env, ("cabinet", "door"), dx=0.7) < 0


def test_door_range_beyond_90_deg_and_open_door_clear_of_robot():
    """The hinge opens to 125 deg; at that angle, at the extreme yaws, the door touches
    neither the arm (at its start pose) nor anything else."""
    assert DOOR.angle_max >= np.deg2rad(120)
    for yaw in EXTREME_YAWS:
        e = make(base_yaw_range=(yaw, yaw), seed=1)
        e.reset()
        e.set_door_angle(DOOR.angle_max)
        m, d = e.sim.model, e.sim.data
        door_bodies = {e.front_body_id, e.handle_body_id}
        touching = [(m.geom_id2name(c.geom1), m.geom_id2name(c.geom2)) for c in d.contact[:d.ncon]
                    if m.geom_bodyid[c.geom1] in door_bodies or m.geom_bodyid[c.geom2] in door_bodies]
        assert touching == []
        # and the hinge stops there: pushing past the limit leaves it at <= the limit
        e.sim.data.qvel[e.front_qvel_addr] = 2.0
        for _ in range(5):
            e.step(np.zeros(7))
        assert e.door_angle() <= DOOR.angle_max + 0.02
        e.close()


def test_handle_pose_sensor_matches_door_geometry(env):
    env.reset()
    for deg in (0.0, 45.0, 100.0):
        env.set_door_angle(np.deg2rad(deg))
        obs = env._get_observations(force_update=True)
        np.testing.assert_allclose(obs["handle_pos"], DOOR.handle_pos(np.deg2rad(deg)), atol=1e-9)
        assert float(np.ravel(obs["door_angle"])[0]) == pytest.approx(np.deg2rad(deg))
    # the handle is in the camera's view and closed: its projection lies well inside the image
    env.set_door_angle(0.0)
    T_WC = env.robots[0].camera_pose_world()
    p = np.linalg.inv(T_WC) @ np.append(env.handle_pos(), 1.0)
    u, v, w = env.camera_K @ p[:3]
    assert 4 < u / w < 60 and 4 < v / w < 44


# --- success ------------------------------------------------------------------------------------
def test_success_threshold_at_90_deg_and_hold(env):
    check_success_threshold_and_hold(env, np.deg2rad(89.0), np.deg2rad(91.0), tol=1e-3)


def test_reward_shaping_terms(env):
    check_reward_terms(env, make(seed=0, reward_shaping=False), np.deg2rad(45.0), np.deg2rad(95.0))


@pytest.mark.parametrize("view,seed", [("fixed", 0), ("fixed", 1), ("multiview", 2), ("multiview", 3)])
def test_scripted_expert_opens_door(view, seed):
    e = make(view=view, seed=seed)
    info, angles, expert = run_expert(e)
    assert info["success"], (expert.phase, np.rad2deg(angles[-1]))
    assert angles[-1] > np.deg2rad(90.0) and len(angles) < e.horizon
    e.close()


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
def test_scripted_expert_opens_door_at_extreme_yaws(yaw):
    """Out-of-distribution base yaws: the handle's whole arc stays reachable."""
    e = make(view="multiview", base_yaw_range=(yaw, yaw), seed=5)
    info, angles, _ = run_expert(e)
    assert info["success"], np.rad2deg(angles[-1])
    e.close()


def test_door_can_be_hooked_open():
    """The handle also works as a hook: closed fingers in the gap behind the bar."""
    e = make(view="multiview", seed=4)
    info, angles, _ = run_expert(e, mode="hook")
    assert info["success"], np.rad2deg(angles[-1])
    e.close()


# --- randomisation and determinism -----------------------------------------------------------------
def test_initial_gripper_pose_in_box_and_door_closed():
    check_initial_gripper_pose_in_box_and_front_closed(make(view="multiview", seed=21), "door_angle")


def test_seeded_determinism():
    check_seeded_determinism(make, "door_angle")


def test_door_does_not_swing_freely(env):
    """A door flicked open at 2 rad/s stops within a few tenths of a second and stays put."""
    env.reset()
    env.set_door_angle(np.deg2rad(40.0))
    env.sim.data.qvel[env.front_qvel_addr] = 2.0
    for _ in range(5):
        env.step(np.zeros(7))
    stopped = env.door_angle()
    assert abs(env.sim.data.qvel[env.front_qvel_addr]) < 1e-3
    assert stopped - np.deg2rad(40.0) < np.deg2rad(45.0)
    for _ in range(10):
        env.step(np.zeros(7))
    assert env.door_angle() == pytest.approx(stopped, abs=1e-4)
