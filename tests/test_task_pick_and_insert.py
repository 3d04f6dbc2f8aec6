"""Tests for MVPickAndInsert (mv_bench.tasks.pick_and_insert): scene layout, the hole's
geometry and contact behaviour (aligned pegs and pegs within the lead-in go in, tilted
pegs and pegs beyond the lead-in jam), a scripted
privileged pick-and-insert, success/failure, reward and seeded determinism."""
import numpy as np
import pytest
import robosuite
from scipy.spatial.transform import Rotation

import mv_bench.tasks.pick_and_insert as pi
from mv_bench.robots import camera as cam
from mv_bench.robots import mv_panda
from mv_bench.tasks.pick_and_insert import MVPickAndInsert
from mv_bench.tasks.scene import START_EEF_POS_B, TABLE_TOP_Z

from geometry_helpers import check_fixtures_clear_of_the_base

ZERO = np.zeros(7)
HAND_INERTIA = 0.01  # armature of the held peg's free joint (kg m^2 for rotation, kg for translation)


def make(view="fixed", seed=0, **kw):
    return MVPickAndInsert(robots="MVPanda", view=view, seed=seed, **kw)


@pytest.fixture(scope="module")
def env():
    e = make()
    yield e
    e.close()


def peg_tilt_deg(env):
    R = env.sim.data.body_xmat[env.peg_body_id].reshape(3, 3)
    return float(np.degrees(np.arccos(np.clip(R[2, 2], -1.0, 1.0))))


# --- privileged helpers ------------------------------------------------------------------
def place_peg_over_hole(env, offset_xy=(0.0, 0.0), tilt_deg=0.0, gap=0.003):
    """Peg with its bottom centre ``offset_xy`` from the hole axis and its lowest point
    ``gap`` above the fixture's top, tilted about world y. Returns the orientation."""
    R = Rotation.from_euler("y", tilt_deg, degrees=True)
    low = pi.PEG_RADIUS * np.sin(np.radians(abs(tilt_deg)))
    bottom = np.array([*(env.hole_xy + np.asarray(offset_xy)), env.hole_top_z + gap + low])
    x, y, z, w = R.as_quat()
    env.set_peg_pose(bottom + pi.PEG_HALF_LENGTH * R.apply([0.0, 0.0, 1.0]), [w, x, y, z])
    return R


class HandHeldPegTask(MVPickAndInsert):
    """The task with a 'hand' holding the peg, for the contact tests: the peg's free joint
    gets HAND_INERTIA of armature (the hand's inertia, 0.01 kg m^2, and 10 g of mass: a
    76 g peg alone is too light for a stiff rotational spring applied as an explicit
    force at the 2 ms timestep; the armature must be in the compiled model, as MuJoCo
    precomputes the mass matrix of such simple bodies). Everything else (geometry,
    contact parameters, timestep) is the task's."""

    def _load_scene(self, arena):
        objects = super()._load_scene(arena)
        joint = self.peg.get_obj().find(".//joint")
        joint.set("armature", str(HAND_INERTIA))
        return objects


@pytest.fixture(scope="module")
def held_env():
    e = HandHeldPegTask(robots="MVPanda", view="fixed", seed=0)
    yield e
    e.close()


def run_held_peg(env, target_xy, push, R_target, steps=15):
    """Step ``env`` (a HandHeldPegTask; the arm holds still) while the hand holds the peg:
    a horizontal spring to ``target_xy`` (the peg's centre, 2000 N/m, critically damped),
    a rotational spring to ``R_target`` (HAND_INERTIA * 150^2 = 225 Nm/rad, critically
    damped) and a downward push (N) that ramps up over 0.2 s (a light peg shoved with the
    full force from a few mm away would hit the rim at over 1 m/s). Returns the heights of
    the peg's bottom above the hole's bottom after each step and whether info["success"]
    was ever set."""
    model, data, bid = env.sim.model, env.sim.data, env.peg_body_id
    dof = model.jnt_dofadr[model.joint_name2id(env.peg.joints[0])]
    assert model.dof_armature[dof + 3] == HAND_INERTIA
    mass = float(model.body_mass[bid]) + HAND_INERTIA
    inertia = np.array(model.body_inertia[bid]) + HAND_INERTIA
    kp, wn = 2000.0, 150.0
    original, t0 = env._pre_action, data.time

    def pre_action(action, policy_step=False):
        original(action, policy_step)
        R = data.body_xmat[bid].reshape(3, 3)
        lin, ang_local = data.qvel[dof:dof + 3], data.qvel[dof + 3:dof + 6]  # free joint: world lin, local ang
        force = np.zeros(3)
        force[:2] = kp * (target_xy - data.body_xpos[bid][:2]) - 2 * np.sqrt(kp * mass) * lin[:2]
        force[2] = -push * min(1.0, (data.time - t0) / 0.2)
        err_local = R.T @ (R_target * Rotation.from_matrix(R).inv()).as_rotvec()
        torque_local = inertia * (wn ** 2 * err_local - 2 * wn * ang_local)
        data.xfrc_applied[bid, :3] = force
        data.xfrc_applied[bid, 3:] = R @ torque_local

    env._pre_action = pre_action
    heights, success = [], False
    try:
        for _ in range(steps):
            _, _, done, info = env.step(ZERO)
            heights.append(env.peg_bottom()[2] - env.hole_bottom_z)
            success |= info["success"]
            if done:
                break
    finally:
        env._pre_action = original
        data.xfrc_applied[bid] = 0.0
    return np.array(heights), success


class ScriptedInsert:
    """Privileged waypoint expert on OSC_POSE deltas: over the peg, down, close, lift,
    carry the peg's bottom over the hole (closing the loop on the peg's own pose), settle,
    descend slowly. ``tilt_deg`` tilts the hand (about its x axis) before the carry."""

    def __init__(self, env, tilt_deg=0.0, offset_xy=(0.0, 0.0)):
        self.env, self.tilt, self.offset = env, tilt_deg, np.asarray(offset_xy, float)
        self.phase, self.t, self.settled, self.R_goal = "above", 0, 0, None

    def _next(self, phase):
        self.phase, self.t = phase, 0

    def act(self, obs):
        T_WB = self.env.base_to_world()

        def to_B(p):
            return T_WB[:3, :3].T @ (np.asarray(p) - T_WB[:3, 3])

        eef = obs["robot0_base_to_eef_pos"]
        R = Rotation.from_quat(obs["robot0_base_to_eef_quat"]).as_matrix()
        if self.R_goal is None:
            self.R_goal = R.copy()
        R_peg = Rotation.from_quat(obs["peg_quat"]).as_matrix()
        grasp = obs["peg_pos"] + R_peg[:, 2] * (pi.PEG_HALF_LENGTH - 0.02)
        bottom = obs["peg_pos"] - R_peg[:, 2] * pi.PEG_HALF_LENGTH
        hole = obs["hole_pos"] + np.array([*self.offset, 0.0])
        off = to_B(bottom) - eef  # the peg's bottom relative to the grip site, in B
        grip, target, gain, vmax = -1.0, eef.copy(), 1.0, 1.0
        self.t += 1
        if self.phase == "above":
            target = to_B(grasp + [0.0, 0.0, 0.06])
            if np.linalg.norm(target - eef) < 0.01:
                self._next("down")
        elif self.phase == "down":
            target = to_B(grasp)
            if np.linalg.norm(target - eef) < 0.004 or self.t > 15:
                self._next("close")
        elif self.phase == "close":
            target, grip = to_B(grasp), 1.0
            if self.t >= 6:
                self._next("lift")
        else:
            grip = 1.0
            if self.phase == "lift":
                target = to_B([bottom[0], bottom[1], hole[2] + 0.03]) - off
                if abs(target[2] - eef[2]) < 0.01:
                    self._next("over")
                    self.R_goal = self.R_goal @ Rotation.from_euler("x", self.tilt, degrees=True).as_matrix()
            elif self.phase == "over":
                target = to_B([hole[0], hole[1], hole[2] + 0.01]) - off
                err = np.linalg.norm((bottom - hole)[:2])
                gain = 0.5 if err < 0.02 else 1.0
                self.settled = self.settled + 1 if err < 0.0006 else 0
                if self.settled >= 2 or self.t > 30:
                    self._next("descend")
            else:  # descend: 1.8 cm per step at most, always 6 mm below the peg's bottom
                target = to_B([hole[0], hole[1], bottom[2] - 0.006]) - off
                vmax = 0.4
        dpos = np.clip(gain * (target - eef) / 0.03, -vmax, vmax)
        drot = np.clip(Rotation.from_matrix(self.R_goal @ R.T).as_rotvec() / 0.25, -1.0, 1.0)
        return np.concatenate([dpos, drot, [grip]])


def run_scripted(env, **kw):
    obs = env.reset()
    expert = ScriptedInsert(env, **kw)
    info, t, done = {"success": False}, 0, False
    for t in range(env.horizon):
        obs, reward, done, info = env.step(expert.act(obs))
        if done:
            break
    return info["success"], done, t + 1, expert


# --- building, specs, layout ---------------------------------------------------------------
def test_action_dim_horizon_and_peg_observations():
    # (identical spaces across the views: tests/test_tasks_common.py)
    e = robosuite.make("MVPickAndInsert", robots="MVPanda", view="multiview", seed=3)
    obs = e.reset()
    assert isinstance(e, MVPickAndInsert) and e.action_dim == 7
    assert e.demo_horizon == 100 and e.horizon == 150
    for key in ("peg_pos", "peg_quat", "hole_pos", "base_pose"):
        assert key in obs
    e.close()


# --- scene geometry -----------------------------------------------------------------------------
def test_fixtures_clear_of_the_base_and_its_camera_mount(env):
    """The table (top and legs) and the insertion fixture stay clear, in 3D, of the base and
    its camera mount over the arc (closest: a table leg and the chassis at -0.8 rad with the
    noise, both visual). The lead-in's inclined boxes lie inside the fixture block's
    outline (``insert_block_visual``), which is checked instead."""
    check_fixtures_clear_of_the_base(env, ("table", "insert_ring", "insert_top", "insert_frame", "insert_block"), 0.0)


@pytest.mark.parametrize("yaw", [-0.8, 0.0, 0.4])
def test_peg_and_hole_visible_and_unoccluded(yaw):
    e = make(base_yaw_range=(yaw, yaw), seed=1)
    obs = e.reset()
    T_WC = e.robots[0].camera_pose_world()
    points = np.array([obs["peg_pos"] + [0.0, 0.0, pi.PEG_HALF_LENGTH], obs["peg_pos"], obs["hole_pos"]])
    uv, z = cam.project_points(points, T_WC, e.camera_K)
    _, depth = e.render_basecam()
    for (u, v), zz in zip(uv, z):
        assert 4 <= u < mv_panda.CAMERA_WIDTH - 4 and 4 <= v < mv_panda.CAMERA_HEIGHT - 4
        # the rendered surface at that pixel is the point's own (not the arm in front of it)
        assert depth[int(v), int(u)] == pytest.approx(zz, abs=0.03)
    e.close()


# --- the hole -----------------------------------------------------------------------------
def test_hole_geometry_and_clearance(env):
    m = env.sim.model
    assert pi.HOLE_RADIUS * 2 - pi.PEG_RADIUS * 2 == pytest.approx(0.0008)
    ring = [i for i in env.fixture_geom_ids if m.geom_id2name(i).startswith("insert_ring")]
    assert len(ring) == pi.HOLE_SEGMENTS >= 16
    centre = np.array([*env.hole_xy, env.hole_bottom_z])
    for i in ring:
        p = env.sim.data.geom_xpos[i] - centre
        R = env.sim.data.geom_xmat[i].reshape(3, 3)
        radial = np.array([p[0], p[1], 0.0]) / np.linalg.norm(p[:2])
        assert abs(R[:, 0] @ radial) == pytest.approx(1.0)  # box x axis is radial
        inner = np.linalg.norm(p[:2]) - m.geom_size[i][0]
        assert inner == pytest.approx(pi.HOLE_RADIUS, abs=1e-6)
        assert p[2] - m.geom_size[i][2] == pytest.approx(0.0, abs=1e-9)
        assert p[2] + m.geom_size[i][2] == pytest.approx(pi.HOLE_DEPTH - pi.CHAMFER)
    # the lead-in: each inclined box's inner face lies on the 45-degree cone from the bore's
    # radius at CHAMFER below the top to HOLE_RADIUS + CHAMFER at the top, and the box lies
    # wholly behind that face (its corners no nearer the axis than the cone, none above the top)
    chamfer = [i for i in env.fixture_geom_ids if m.geom_id2name(i).startswith("insert_chamfer")]
    assert len(chamfer) == pi.HOLE_SEGMENTS and 0.002 <= pi.CHAMFER <= 0.005
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    for i in chamfer:
        p = env.sim.data.geom_xpos[i] - centre
        R = env.sim.data.geom_xmat[i].reshape(3, 3)
        radial = np.array([p[0], p[1], 0.0]) / np.linalg.norm(p[:2])
        normal = -R[:, 0]  # the inner face's normal, into the hole
        assert normal == pytest.approx((-radial + [0.0, 0.0, 1.0]) / np.sqrt(2), abs=1e-4)  # (XML rounded to 1 um)
        face_centre = p + normal * m.geom_size[i][0]
        mid = np.array([pi.HOLE_RADIUS + pi.CHAMFER / 2, pi.HOLE_DEPTH - pi.CHAMFER / 2])
        assert [face_centre[:2] @ radial[:2], face_centre[2]] == pytest.approx(mid, abs=1e-5)
        corners = p + (signs * m.geom_size[i]) @ R.T
        along = corners[:, :2] @ radial[:2]  # distance from the axis along this box's radial
        assert np.all(corners[:, 2] <= pi.HOLE_DEPTH + 1e-9) and np.all(corners[:, 2] >= 0.0)
        assert np.all(np.abs(corners[:, :2]) < pi.BLOCK_HALF)  # inside the block's outline
        cone = pi.HOLE_RADIUS + np.clip(corners[:, 2] - (pi.HOLE_DEPTH - pi.CHAMFER), 0.0, None)
        assert np.all(along >= cone - 1e-5)
    top = [i for i in env.fixture_geom_ids if m.geom_id2name(i).startswith("insert_top")]
    for i in top:
        p = env.sim.data.geom_xpos[i] - centre
        assert np.linalg.norm(p[:2]) - m.geom_size[i][0] == pytest.approx(pi.HOLE_RADIUS + pi.CHAMFER, abs=1e-6)
        assert p[2] + m.geom_size[i][2] == pytest.approx(pi.HOLE_DEPTH)
    # the 24-gon's corners lie < 0.15 mm beyond its inscribed circle (the peg cannot use
    # them: its clearance is the inscribed circle's, 0.4 mm radial)
    corner = pi.HOLE_RADIUS / np.cos(np.pi / pi.HOLE_SEGMENTS)
    assert corner - pi.HOLE_RADIUS < 0.00015
    # no fixture geom reaches inside the mouth's circle (frame opening larger than the mouth)
    assert pi.FRAME_INNER_HALF > pi.HOLE_RADIUS + pi.CHAMFER
    assert pi.FRAME_INNER_HALF * np.sqrt(2) < pi.RING_OUTER  # ring covers the frame's corners
    peg_geom = m.geom_name2id(env.peg.contact_geoms[0])
    assert m.geom_type[peg_geom] == 5  # mjGEOM_CYLINDER
    assert m.geom_size[peg_geom][0] == pytest.approx(pi.PEG_RADIUS)
    assert m.geom_margin[peg_geom] == 0.0  # a margin would enlarge the peg beyond the hole
    assert all(m.geom_margin[i] == 0.0 for i in env.fixture_geom_ids)
    assert pi.HOLE_DEPTH >= 0.03


def test_aligned_peg_falls_in_under_gravity(env):
    env.reset()
    place_peg_over_hole(env, gap=0.005)
    heights, success = [], False
    for _ in range(10):
        _, _, done, info = env.step(ZERO)
        heights.append(env.peg_bottom()[2] - env.hole_bottom_z)
        success |= info["success"]
        if done:
            break
    assert success and env._check_success()
    assert min(heights) > -0.002  # it does not sink through the hole's bottom
    assert np.linalg.norm(env.peg_bottom()[:2] - env.hole_xy) < 0.001


@pytest.mark.parametrize("push", [5.0, 40.0])
def test_aligned_peg_pushed_in(held_env, push):
    env = held_env
    env.reset()
    R = place_peg_over_hole(env, offset_xy=(0.0002, -0.0001), gap=0.0005)
    target = env.sim.data.body_xpos[env.peg_body_id][:2].copy()
    heights, success = run_held_peg(env, target, push, R)
    assert success
    assert heights.min() > -0.001  # pushed onto the hole's bottom, not through it


@pytest.mark.parametrize("offset", [(0.003, 0.0), (0.0, -0.004), (0.0035 * np.cos(0.13), 0.0035 * np.sin(0.13))])
@pytest.mark.parametrize("push", [20.0, 60.0])
def test_offset_peg_is_guided_in_by_the_lead_in(held_env, offset, push):
    """3-4 mm off centre (the radial clearance is 0.4 mm, the lead-in CHAMFER = 4 mm wide),
    held upright by a hand whose 2000 N/m spring keeps pulling it back to where it started
    (8 N at 4 mm) and pushed down with 20-60 N: the 45-degree lead-in (friction 0.3) turns
    the push into a larger sideways force, slides the peg onto the axis and it goes in. (At
    10 N the sideways force, about 5 N, loses to the spring beyond 2.7 mm.) The third offset
    points at a corner of the 24-gon."""
    env = held_env
    env.reset()
    R = place_peg_over_hole(env, offset_xy=offset, gap=0.0005)
    target = env.sim.data.body_xpos[env.peg_body_id][:2].copy()
    heights, success = run_held_peg(env, target, push, R, steps=20)
    assert success and env._check_success()
    assert heights.min() > -0.001


@pytest.mark.parametrize("offset", [(0.006, 0.0), (0.0, -0.007), (0.0065 * np.cos(0.13), 0.0065 * np.sin(0.13))])
@pytest.mark.parametrize("push", [10.0, 60.0])
def test_offset_peg_beyond_the_lead_in_stays_on_the_rim(held_env, offset, push):
    """6-7 mm off centre, beyond the lead-in, held upright and pushed down (up to 60 N, six
    times what the arm's controller can push with): the peg rests on the rim without
    sinking into it or slipping into the hole."""
    env = held_env
    env.reset()
    R = place_peg_over_hole(env, offset_xy=offset, gap=0.0005)
    target = env.sim.data.body_xpos[env.peg_body_id][:2].copy()
    heights, success = run_held_peg(env, target, push, R)
    assert not success and not env._check_success()
    rim = pi.HOLE_DEPTH
    assert heights.min() > rim - 0.0005, f"sank {1000 * (rim - heights.min()):.2f} mm into the rim"
    assert np.linalg.norm(env.peg_bottom()[:2] - env.hole_xy) > 0.005  # not shoved towards the hole
    assert peg_tilt_deg(env) < 1.0


def test_offset_peg_goes_in_once_centred(held_env):
    """The same held peg, centred after resting on the rim, goes in: the rim test above is
    not passing for a peg that could never enter."""
    env = held_env
    env.reset()
    R = place_peg_over_hole(env, offset_xy=(0.0065, 0.0), gap=0.0005)
    target = env.sim.data.body_xpos[env.peg_body_id][:2].copy()
    heights, _ = run_held_peg(env, target, 10.0, R, steps=5)
    assert heights[-1] > pi.HOLE_DEPTH - 0.0005
    heights, success = run_held_peg(env, target - [0.0065, 0.0], 10.0, R)
    assert success


@pytest.mark.parametrize("tilt,jams", [(5.0, True), (-5.0, True), (1.0, False)])
def test_tilted_peg_held_rigidly(held_env, tilt, jams):
    """A peg held rigidly at 5 degrees, its bottom centred on the hole, wedges about 1 cm
    deep: a rigid peg tilted by t fits at most (30.8 - 30 cos t) / sin t deep, 10.5 mm at
    5 degrees. At 1 degree that is 46 mm, more than the hole's depth: it goes in."""
    env = held_env
    env.reset()
    R = place_peg_over_hole(env, tilt_deg=tilt, gap=0.0005)
    heights, success = run_held_peg(env, env.hole_xy + R.apply([0, 0, pi.PEG_HALF_LENGTH])[:2], 15.0, R, steps=20)
    if jams:
        assert not success
        # depth of the bottom's centre: 10.5 mm along the high side, + 1.3 mm to the centre,
        # + a few mm from the contacts' compliance (amplified 1 / sin 5deg = 11x by the wedge)
        depth = pi.HOLE_DEPTH - heights.min()
        assert 0.009 < depth < 0.02, f"depth {1000 * depth:.1f} mm"
        assert peg_tilt_deg(env) > 4.0
    else:
        assert success


def test_tilted_peg_held_by_the_robot_jams():
    """The robot carries the peg over the hole with its hand tilted by 5 degrees and
    pushes down: the peg wedges about 1 cm deep (a rigid 5-degree tilt fits at most
    (30.8 - 30 cos 5deg) / sin 5deg = 10.5 mm deep) and never reaches the bottom."""
    e = make(seed=0)
    success, done, steps, expert = run_scripted(e, tilt_deg=5.0)
    assert expert.phase == "descend" and not success and steps == e.horizon
    depth = e.hole_top_z - e.peg_bottom()[2]
    assert 0.003 < depth < 0.02, f"depth {depth * 1000:.1f} mm"
    assert peg_tilt_deg(e) > 3.0
    e.close()


def test_offset_peg_held_by_the_robot_stays_on_the_rim():
    """Aimed 6 mm off the axis, beyond the lead-in: the robot's insertion jams."""
    e = make(seed=0)
    success, done, steps, expert = run_scripted(e, offset_xy=(0.0, 0.006))
    assert expert.phase == "descend" and not success and steps == e.horizon
    assert e.peg_bottom()[2] > e.hole_top_z - 0.01
    e.close()


@pytest.mark.parametrize("offset", [(0.0, 0.003), (-0.003, 0.0)])
def test_offset_peg_held_by_the_robot_is_guided_in(offset):
    """Aimed 3 mm off the axis, within the lead-in: the robot's insertion succeeds."""
    e = make(seed=0)
    success, done, steps, expert = run_scripted(e, offset_xy=offset)
    assert success and done and steps < e.horizon
    e.close()


# --- scripted task, success and failure ------------------------------------------------------
@pytest.mark.parametrize("view,seed", [("fixed", 0), ("fixed", 1), ("fixed", 2), ("multiview", 3)])
def test_scripted_pick_and_insert_succeeds(view, seed):
    e = make(view=view, seed=seed)
    success, done, steps, _ = run_scripted(e)
    assert success and done and steps < e.horizon
    assert e._check_success()
    bottom = e.peg_bottom()
    assert abs(bottom[2] - e.hole_bottom_z) < pi.SUCCESS_DEPTH_TOL
    assert np.linalg.norm(bottom[:2] - e.hole_xy) < pi.HOLE_RADIUS - pi.PEG_RADIUS + 0.0003
    assert e.reward() == pytest.approx(e.reward_scale)
    e.close()


def test_scripted_insertion_at_extreme_yaws():
    for yaw in (-0.8, 0.4):
        e = make(base_yaw_range=(yaw, yaw), seed=5)
        success, done, steps, _ = run_scripted(e)
        assert success, f"yaw {yaw}"
        e.close()


def test_failure_states_stay_false(env):
    # untouched peg standing on the table, held for a while: never success
    env.reset()
    for _ in range(20):
        _, reward, done, info = env.step(ZERO)
        assert not info["success"] and not done
    assert reward < 0.5 * env.reward_scale
    # a peg standing on the table right beside the fixture has its bottom at the hole
    # bottom's height, but it is not in the hole
    env.reset()
    env.set_peg_pose([env.hole_xy[0], env.hole_xy[1] - pi.BLOCK_HALF - pi.PEG_RADIUS - 0.005,
                      TABLE_TOP_Z + pi.PEG_HALF_LENGTH], [1, 0, 0, 0])
    for _ in range(5):
        _, _, done, info = env.step(ZERO)
        assert not info["success"]
    assert abs(env.peg_bottom()[2] - env.hole_bottom_z) < pi.SUCCESS_DEPTH_TOL
    assert not env._check_success()


def test_success_needs_the_full_depth(env):
    """A peg held half-way down the hole is not a success; at the bottom it is, and
    info["success"] needs it for success_hold_time."""
    env.reset()
    for depth, expect in ((0.02, False), (0.003, False), (0.001, True)):
        env.set_peg_pose([*env.hole_xy, env.hole_bottom_z + depth + pi.PEG_HALF_LENGTH], [1, 0, 0, 0])
        assert env._check_success() == expect
    env.reset()
    place_peg_over_hole(env, gap=0.005)
    flags = []
    for _ in range(10):
        _, _, done, info = env.step(ZERO)
        flags.append((env._check_success(), info["success"]))
        if done:
            break
    first = [c for c, _ in flags].index(True)
    assert not any(s for _, s in flags[:first + env.success_hold_steps])
    assert flags[-1][1] and done


def test_reward_stages_and_sparse_mode():
    e = make(seed=4)
    obs = e.reset()
    r0 = e.reward()
    assert 0.0 <= r0 < 0.1 * e.reward_scale
    expert = ScriptedInsert(e)
    rewards, phases, inside = [], [], []
    for _ in range(e.horizon):
        obs, r, done, info = e.step(expert.act(obs))
        rewards.append(r)
        phases.append(expert.phase)
        inside.append(e._check_success())
        if done:
            break
    assert info["success"] and rewards[-1] == pytest.approx(e.reward_scale)
    first = inside.index(True)
    assert all(r == pytest.approx(e.reward_scale) for r in rewards[first:])
    before = list(zip(rewards[:first], phases[:first]))
    # grasped and lifted beats reaching; over the hole beats lifted; inserting beats over
    lift = max(r for r, p in before if p == "lift")
    over = max(r for r, p in before if p == "over")
    descend = max(r for r, p in before if p == "descend")
    assert r0 < lift < over < descend <= 0.8 * e.reward_scale + 1e-9
    e.close()
    s = make(seed=4, reward_shaping=False)
    s.reset()
    assert s.reward() == 0.0
    s.set_peg_pose([*s.hole_xy, s.hole_bottom_z + pi.PEG_HALF_LENGTH], [1, 0, 0, 0])
    assert s.reward() == 1.0
    s.close()


# --- randomisation and determinism -----------------------------------------------------------
def test_peg_start_distribution(env):
    xy = []
    for _ in range(30):
        obs = env.reset()
        xy.append(obs["peg_pos"][:2])
        assert obs["peg_pos"][2] == pytest.approx(TABLE_TOP_Z + pi.PEG_HALF_LENGTH)
        assert peg_tilt_deg(env) < 1e-3
        assert np.allclose(obs["robot0_base_to_eef_pos"], START_EEF_POS_B, atol=0.005)
    d = np.array(xy) - pi.PEG_NOMINAL_XY
    assert np.all(np.abs(d) <= pi.PEG_XY_HALF_RANGE + 1e-9)
    assert np.ptp(d[:, 0]) > 0.015 and np.ptp(d[:, 1]) > 0.015


def test_seeded_determinism():
    obs = []
    for seed in (11, 11, 12):
        e = make(view="multiview", seed=seed)
        obs.append(e.reset())
        e.close()
    a, b, c = obs
    for key in ("peg_pos", "peg_quat", "base_pose", "basecam_image", "basecam_depth", "robot0_base_to_eef_pos"):
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.allclose(a["peg_pos"], c["peg_pos"])
    assert not np.allclose(a["base_pose"], c["base_pose"])
