"""What MVDoor and MVDrawer share, each test run for both (one ``Cabinet`` spec a task): their
action and observation specifics; the cabinet and the front (at every position of its joint)
stay clear of the base at the extreme yaws, and fully open touch nothing; the success
threshold and its 0.5 s hold; the privileged scripted expert opens the front (grasping or
hooking); reset randomisation and seeded determinism; the front does not move freely.
What is one task's alone is in tests/test_task_door.py and tests/test_task_drawer.py."""
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

import clearance_helpers as clearance
from cabinet_helpers import (check_initial_gripper_pose_in_box_and_front_closed, check_reward_terms,
                             check_success_threshold_and_hold, check_task_specifics, run_handle_expert)
from geometry_helpers import overlap_with_base_moved_forward
from mv_bench.experts.door import DoorExpert
from mv_bench.experts.drawer import DrawerExpert
from mv_bench.tasks.door import DOOR, MVDoor
from mv_bench.tasks.drawer import DRAWER, MVDrawer
from task_helpers import EXTREME_YAWS, check_seeded_determinism, make_task


@dataclass(frozen=True)
class Cabinet:
    """One cabinet task, and the numbers its shared tests take (joint values: radians for
    the door, metres for the drawer)."""
    env_name: str
    env_cls: type
    expert_cls: type
    front: str  # the front's geom (and accessor) name: "door" or "drawer"
    joint_key: str  # the front's joint observation
    getter: str  # the env's named accessors of the joint: ``getattr(env, getter)()``
    setter: str
    handle_pos: Callable  # the fixture's handle position at a joint value
    full_open: float  # the joint's limit
    clearance_positions: np.ndarray  # the joint values the base-clearance check sweeps
    fling: float  # the joint speed that pushes a fully open front against its end stop ...
    past_limit: float  # ... which then stays at most this far past the limit
    sensor_positions: tuple  # joint values at which the handle's sensor is checked
    below: float  # just below the success threshold ...
    above: float  # ... just above it
    hold_tol: float  # how far a front held below the threshold may drift
    half_open: float  # half the success value (the shaped reward's opening term)
    open_enough: float  # a successful value (the sparse reward)
    is_open: Callable  # whether the expert's last joint value is open
    shown: Callable  # a joint value as the failure messages show it
    flick_from: float  # the front flicked from here ...
    flick_speed: float  # ... at this joint speed ...
    coast: tuple  # ... stops after moving (lo, hi), exclusive, further open

    def make(self, view="fixed", **kw):
        return make_task(self.env_name, view=view, **kw)

    def get(self, env):
        return getattr(env, self.getter)()

    def set(self, env, value):
        getattr(env, self.setter)(value)


DOOR_SPEC = Cabinet(
    env_name="MVDoor", env_cls=MVDoor, expert_cls=DoorExpert, front="door", joint_key="door_angle",
    getter="door_angle", setter="set_door_angle", handle_pos=DOOR.handle_pos,
    full_open=DOOR.angle_max, clearance_positions=np.linspace(0.0, DOOR.angle_max, 11),
    fling=2.0, past_limit=0.02, sensor_positions=tuple(np.deg2rad([0.0, 45.0, 100.0])),
    below=np.deg2rad(89.0), above=np.deg2rad(91.0), hold_tol=1e-3,
    half_open=np.deg2rad(45.0), open_enough=np.deg2rad(95.0),
    is_open=lambda q: q > np.deg2rad(90.0), shown=np.rad2deg,
    flick_from=np.deg2rad(40.0), flick_speed=2.0, coast=(-np.inf, np.deg2rad(45.0)),
)
DRAWER_SPEC = Cabinet(
    env_name="MVDrawer", env_cls=MVDrawer, expert_cls=DrawerExpert, front="drawer", joint_key="drawer_opening",
    getter="drawer_opening", setter="set_drawer_opening", handle_pos=DRAWER.handle_pos,
    full_open=DRAWER.travel, clearance_positions=np.linspace(0.0, DRAWER.travel, 6),
    fling=1.0, past_limit=0.005, sensor_positions=(0.0, 0.1, DRAWER.travel),
    below=0.229, above=0.231, hold_tol=1e-4,
    half_open=0.115, open_enough=0.24,
    is_open=lambda q: q >= DRAWER.travel - 0.02, shown=lambda q: q,
    flick_from=0.05, flick_speed=0.5, coast=(0.0, 0.06),
)


@pytest.fixture(scope="module", params=[DOOR_SPEC, DRAWER_SPEC], ids=lambda s: s.front)
def spec(request):
    return request.param


@pytest.fixture(scope="module")
def env(spec):
    e = spec.make(seed=11)
    e.reset()
    yield e
    e.close()


def run_expert(spec, env, mode="grasp", expert_seed=0):
    return run_handle_expert(env, spec.expert_cls, spec.joint_key, mode, expert_seed)


# --- building and spaces ----------------------------------------------------------------------
def test_action_dim_horizon_and_front_observations(spec):
    e = spec.make("multiview", seed=0)
    check_task_specifics(e, spec.env_cls, spec.joint_key)
    e.close()


# --- scene geometry -----------------------------------------------------------------------------
def test_cabinet_and_front_clear_of_base_footprint_at_extreme_yaws(spec, env):
    """Every cabinet/front geom (visual and collision) is disjoint from the base's boxes for
    base yaw offsets over [-0.8, 0.4] (the extremes included) with the view noise, at every
    position of the door's hinge / the drawer's slide in its range."""
    yaws = np.linspace(EXTREME_YAWS[0], EXTREME_YAWS[1], 25)
    prefixes = ("cabinet", spec.front)
    gap = clearance.min_clearance_to_base(env, prefixes, getattr(env, spec.setter), spec.clearance_positions, yaws)
    spec.set(env, 0.0)
    assert gap > 0.05, gap
    # the check does see an overlap: the nominal base moved 0.7 m forward meets the cabinet
    assert overlap_with_base_moved_forward(env, prefixes, dx=0.7) < 0


def test_open_front_clear_of_robot_and_held_at_its_limit(spec):
    """Fully open (the hinge at 125 deg, the drawer out 25 cm), at the extreme yaws, the front
    touches neither the carcass nor the arm (at its start pose) nor anything else; pushed
    past the limit, the end stop holds it there."""
    for yaw in EXTREME_YAWS:
        e = spec.make(base_yaw_range=(yaw, yaw), seed=1)
        e.reset()
        spec.set(e, spec.full_open)
        m, d = e.sim.model, e.sim.data
        front_bodies = {e.front_body_id, e.handle_body_id}
        touching = [(m.geom_id2name(c.geom1), m.geom_id2name(c.geom2)) for c in d.contact[:d.ncon]
                    if m.geom_bodyid[c.geom1] in front_bodies or m.geom_bodyid[c.geom2] in front_bodies]
        assert touching == []
        e.sim.data.qvel[e.front_qvel_addr] = spec.fling
        for _ in range(5):
            e.step(np.zeros(7))
        assert spec.get(e) <= spec.full_open + spec.past_limit
        e.close()


def test_handle_pose_sensor_matches_front_geometry(spec, env):
    env.reset()
    for q in spec.sensor_positions:
        spec.set(env, q)
        obs = env._get_observations(force_update=True)
        np.testing.assert_allclose(obs["handle_pos"], spec.handle_pos(q), atol=1e-9)
        assert float(np.ravel(obs[spec.joint_key])[0]) == pytest.approx(q)
    # the handle is in the camera's view and closed: its projection lies well inside the image
    spec.set(env, 0.0)
    T_WC = env.robots[0].camera_pose_world()
    p = np.linalg.inv(T_WC) @ np.append(env.handle_pos(), 1.0)
    u, v, w = env.camera_K @ p[:3]
    assert 4 < u / w < 60 and 4 < v / w < 44


# --- success ------------------------------------------------------------------------------------
def test_success_threshold_and_hold(spec, env):
    """Door: > 90 deg; drawer: within 2 cm of full extension."""
    check_success_threshold_and_hold(env, spec.below, spec.above, tol=spec.hold_tol)


def test_reward_shaping_terms(spec, env):
    check_reward_terms(env, spec.make(seed=0, reward_shaping=False), spec.half_open, spec.open_enough)


@pytest.mark.parametrize("view,seed", [("fixed", 0), ("fixed", 1), ("multiview", 2), ("multiview", 3)])
def test_scripted_expert_opens_front(spec, view, seed):
    e = spec.make(view=view, seed=seed)
    info, values, expert = run_expert(spec, e)
    assert info["success"], (expert.phase, spec.shown(values[-1]))
    assert spec.is_open(values[-1]) and len(values) < e.horizon
    e.close()


@pytest.mark.parametrize("yaw", EXTREME_YAWS)
def test_scripted_expert_opens_front_at_extreme_yaws(spec, yaw):
    """Out-of-distribution base yaws: the handle's whole arc (travel) stays reachable."""
    e = spec.make(view="multiview", base_yaw_range=(yaw, yaw), seed=5)
    info, values, _ = run_expert(spec, e)
    assert info["success"], spec.shown(values[-1])
    e.close()


def test_front_can_be_hooked_open(spec):
    """The handle also works as a hook (the paper's DoorReal and DrawerReal): closed fingers
    in the gap behind the bar."""
    e = spec.make(view="multiview", seed=4)
    info, values, _ = run_expert(spec, e, mode="hook")
    assert info["success"], spec.shown(values[-1])
    e.close()


# --- randomisation and determinism -----------------------------------------------------------------
def test_initial_gripper_pose_in_box_and_front_closed(spec):
    check_initial_gripper_pose_in_box_and_front_closed(spec.make(view="multiview", seed=21), spec.joint_key)


def test_seeded_determinism(spec):
    """Two envs of the same seed reset alike (poses, the front, images); another seed differs."""
    same = ("base_pose", "handle_pos", spec.joint_key, "robot0_base_to_eef_pos", "basecam_image", "basecam_depth")
    check_seeded_determinism(spec.make, (5, 6), same, changed=("base_pose", "robot0_base_to_eef_pos"))


def test_front_does_not_move_freely(spec, env):
    """A door flicked open at 2 rad/s, a drawer flicked out at 0.5 m/s, stops within a few
    tenths of a second (a few centimetres) and stays put."""
    env.reset()
    spec.set(env, spec.flick_from)
    env.sim.data.qvel[env.front_qvel_addr] = spec.flick_speed
    for _ in range(5):
        env.step(np.zeros(7))
    stopped = spec.get(env)
    assert abs(env.sim.data.qvel[env.front_qvel_addr]) < 1e-3
    assert spec.coast[0] < stopped - spec.flick_from < spec.coast[1]
    for _ in range(10):
        env.step(np.zeros(7))
    assert spec.get(env) == pytest.approx(stopped, abs=1e-4)
