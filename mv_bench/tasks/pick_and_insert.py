"""PickAndInsertSim: grasp a cylinder (peg) and insert it into a round hole with less than
1 mm of clearance (Ablett et al., IROS 2021, Table I).

Scene (world frame W, metres; the nominal base stands near the world origin with yaw 0,
``workspace_centre`` = (0.56, 0.05, 0.82), the point the base camera always looks at):
  * a table: top surface at z = ``TABLE_TOP_Z`` = 0.78, centred at (0.62, 0.0), 0.48 x 0.60 m;
    it clears the base at every yaw offset in [-0.8, 0.4] rad with the seed noise (by
    3 mm at -0.8 rad, a leg and the chassis, both visual only);
  * the insertion fixture, FIXED in the world: an orange 8 x 8 cm block, ``HOLE_DEPTH``
    = 4 cm tall, standing on the table with its round vertical hole's axis at ``HOLE_XY``
    = (0.64, 0.03). The hole goes down to the table top, which is its bottom (z = 0.78).
    Its collision shape: a bore, a ring of ``HOLE_SEGMENTS`` = 24 boxes whose inner faces
    are tangent to a circle of radius ``HOLE_RADIUS`` (the bore is the 24-gon with that
    inscribed radius; its corners lie 0.13 mm further out), from the hole's bottom to
    ``CHAMFER`` = 4 mm below the fixture's top; above it a lead-in, a 45-degree chamfer
    (24 inclined boxes) that widens the mouth to a radius of ``HOLE_RADIUS + CHAMFER``, as
    the rim of a real insertion fixture is chamfered; a ring of 24 boxes around the
    lead-in, and four frame boxes closing it all to the square block (collision
    boxes, 76 in all). Visually it is one box with a black disc on top marking the mouth;
  * the peg: a blue cylinder, diameter 2 * ``PEG_RADIUS`` = 30.0 mm, length
    2 * ``PEG_HALF_LENGTH`` = 9 cm, ~76 g, standing upright on the table (free joint),
    its centre nominally at (0.49, 0.10, 0.825).

Clearance: peg 30.0 mm, hole 30.8 mm (the 24-gon's inscribed circle): 0.8 mm diametral,
0.4 mm radial. A rigid peg tilted by t fits (30.8 - 30 cos t) / sin t deep into the bore:
10.5 mm at 5 degrees, 46 mm (more than the hole) at 1 degree. The lead-in catches a peg
whose bottom is off the axis by less than ``CHAMFER`` + 0.4 mm and slides it onto the
axis; with the fixture's friction of 0.3 (below tan 45 deg = 1) a push down is enough.
What the tests check: an aligned peg falls in under gravity and slides in under a 5-40 N
push; a peg held upright 3-4 mm off centre, by a hand that pulls it back with 2000 N/m,
is guided in by the lead-in under a 20-60 N push; one held upright 6-7 mm off centre (beyond the lead-in) rests on the rim under
pushes up to 60 N (sinking < 0.5 mm, not shoved towards the hole); a peg held at 5
degrees wedges in the bore; a scripted robot insertion succeeds, also aimed 3 mm off
centre, and the same script jams with the hand tilted 5 degrees or aimed 6 mm off centre.

Contacts (the hard part): robosuite's CylinderObject gives its geom a 1 mm margin, wider
than the clearance, so the peg is a ``PegObject`` with margin 0; it also has condim 4
(torsional friction), without which a pinch grasp lets the peg swing about the pinch axis
as soon as it touches the rim. The fixture's geoms and the table top have ``priority=1``,
so their parameters govern their contacts with the peg and the fingers: friction 0.3
(fixture) and stiff, well damped contacts, solref ``CONTACT_SOLREF`` = (5 ms, 1) and
solimp ``CONTACT_SOLIMP`` = (0.95, 0.99, 1 mm), so that a peg pushed onto the table or the
rim sinks a small fraction of the clearance (robosuite's default contacts let it sink
several millimetres; ``tests/test_task_pick_and_insert.py`` bounds the sinking).
Peg-finger contacts keep the Panda pads' high friction.
Physics timestep: robosuite's 2 ms (50 substeps per action; ``benchmarks/step_throughput.py``
measures the step rate).

The arm starts every episode at one fixed pose (``START_EEF_POS_B``, fingers straight
down), in the camera's view on the far side of the peg and the fixture from it, so that
the whole gripper is in the first image and hides neither of them.

Randomisation per episode (all from ``self.rng``): the base pose (MVEnv: the view arc,
multiview yaw offset in U(-3pi/16, pi/16)), then the peg's centre uniform in a
2.5 x 2.5 cm box around ``PEG_NOMINAL_XY``, upright, with a yaw drawn uniformly (the
cylinder is symmetric, so the yaw has no visible effect).

Success (instantaneous; it must hold for ``success_hold_time`` = 0.2 s): the centre of
the peg's bottom face is within ``SUCCESS_DEPTH_TOL`` = 1.5 mm of the hole's bottom in
height and within the hole's radius horizontally (so a peg standing on the table beside
the fixture does not count). The hole is 4 cm deep: success means a full insertion.

Observations: MVEnv's (basecam RGB-D, end-effector pose in the base frame, gripper history)
plus privileged ``peg_pos``/``peg_quat`` (the peg body's centre and orientation, xyzw),
``hole_pos`` (the hole axis at the fixture's top surface, a constant), ``base_pose``.

Actions: 7 dims, OSC_POSE deltas in the base frame + gripper (MVEnv's default).
Horizon: 150 control steps at 10 Hz (demos: 100).
"""
from __future__ import annotations

import numpy as np
from robosuite.models.objects import CylinderObject, MujocoGeneratedObject
from robosuite.utils.mjcf_utils import new_body, new_element
from robosuite.utils.observables import sensor

from mv_bench.robots import mv_panda
from mv_bench.tasks.base import MVEnv, policy_horizon
from mv_bench.tasks.scene import START_EEF_POS_B, TABLE_TOP_Z, add_table

# --- geometry (metres) -------------------------------------------------------------------
TABLE_CENTRE_XY = (0.62, 0.0)
TABLE_HALF_XY = (0.24, 0.30)

HOLE_XY = (0.64, 0.03)
HOLE_RADIUS = 0.0154  # 30.8 mm hole
HOLE_DEPTH = 0.04
HOLE_SEGMENTS = 24
BLOCK_HALF = 0.04  # the fixture block is 8 x 8 cm
#: the lead-in at the hole's mouth: a 45-degree chamfer CHAMFER deep and wide (the mouth's
#: radius is HOLE_RADIUS + CHAMFER), and the thickness of the boxes that form it
CHAMFER = 0.004
CHAMFER_BACKING = 0.004
RING_OUTER = 0.030  # radial extent of the ring boxes (their outer faces)
FRAME_INNER_HALF = 0.0205  # half-side of the frame boxes' square opening (> the mouth, < RING_OUTER / sqrt 2)
FIXTURE_FRICTION = "0.3 0.005 0.0001"
CONTACT_SOLREF = "0.005 1"
CONTACT_SOLIMP = "0.95 0.99 0.001"

PEG_RADIUS = 0.015  # 30.0 mm peg
PEG_HALF_LENGTH = 0.045
PEG_DENSITY = 1200.0  # ~76 g
PEG_NOMINAL_XY = (0.49, 0.10)
PEG_XY_HALF_RANGE = 0.0125  # 2.5 x 2.5 cm box

SUCCESS_DEPTH_TOL = 0.0015


class MVPickAndInsert(MVEnv):
    """Grasp the cylinder and insert it into the fixed fixture's hole. See the module
    docstring for the scene, randomisation, success rule and clearance numbers."""

    task_name = "pick_and_insert"
    expert = "mv_bench.experts.pick_and_insert:PickAndInsertExpert"
    workspace_centre = np.array([0.56, 0.05, mv_panda.CAMERA_AIM_B[2]])
    nominal_base_yaw = 0.0
    demo_horizon = 100
    default_horizon = policy_horizon(demo_horizon)
    success_hold_time = 0.2
    success_reward = 5.0

    hole_xy = np.array(HOLE_XY)
    hole_bottom_z = TABLE_TOP_Z
    hole_top_z = TABLE_TOP_Z + HOLE_DEPTH
    task_object_bodies = ("peg_main",)
    start_eef_pos_B = START_EEF_POS_B

    # --- scene ---------------------------------------------------------------------------
    def _load_scene(self, arena):
        top = add_table(arena, "table", TABLE_CENTRE_XY, TABLE_TOP_Z, TABLE_HALF_XY)
        # the table top is the hole's bottom: as stiff as the fixture
        top.set("solref", CONTACT_SOLREF)
        top.set("solimp", CONTACT_SOLIMP)
        top.set("priority", "1")
        arena.worldbody.append(_fixture_body())
        self.peg = PegObject(
            name="peg",
            size=[PEG_RADIUS, PEG_HALF_LENGTH],
            density=PEG_DENSITY,
            friction=[1.0, 0.005, 0.0001],
            solref=[0.01, 1.0],
            rgba=[0.15, 0.35, 0.9, 1.0],
        )
        return [self.peg]

    def _setup_references(self):
        super()._setup_references()
        self.peg_body_id = self.sim.model.body_name2id(self.peg.root_body)
        self.fixture_body_id = self.sim.model.body_name2id("insert_fixture")
        self.peg_geom_ids = [self.sim.model.geom_name2id(g) for g in self.peg.contact_geoms]
        self.fixture_geom_ids = [
            i for i in range(self.sim.model.ngeom)
            if self.sim.model.geom_bodyid[i] == self.fixture_body_id and self.sim.model.geom_contype[i] != 0
        ]

    # --- randomisation ---------------------------------------------------------------------
    def _randomize_episode(self):
        xy = np.array(PEG_NOMINAL_XY) + self.rng.uniform(-PEG_XY_HALF_RANGE, PEG_XY_HALF_RANGE, size=2)
        yaw = self.rng.uniform(-np.pi, np.pi)
        self.set_peg_pose([xy[0], xy[1], TABLE_TOP_Z + PEG_HALF_LENGTH], [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])

    def set_peg_pose(self, pos, quat_wxyz, vel=None):
        """Place the peg body (its centre) at ``pos`` with orientation ``quat_wxyz`` (MuJoCo
        order) and twist ``vel`` (6, default zero); calls ``sim.forward()``."""
        joint = self.peg.joints[0]
        self.sim.data.set_joint_qpos(joint, np.concatenate([np.asarray(pos, float), np.asarray(quat_wxyz, float)]))
        self.sim.data.set_joint_qvel(joint, np.zeros(6) if vel is None else np.asarray(vel, float))
        self.sim.forward()

    # --- success and reward ----------------------------------------------------------------
    def peg_bottom(self) -> np.ndarray:
        """World position of the centre of the peg's bottom face."""
        R = self.sim.data.body_xmat[self.peg_body_id].reshape(3, 3)
        return self.sim.data.body_xpos[self.peg_body_id] - PEG_HALF_LENGTH * R[:, 2]

    def _check_success(self) -> bool:
        bottom = self.peg_bottom()
        in_hole = np.linalg.norm(bottom[:2] - self.hole_xy) < HOLE_RADIUS
        return bool(in_hole and bottom[2] - self.hole_bottom_z < SUCCESS_DEPTH_TOL)

    def reward(self, action=None) -> float:
        """Shaped (``reward_shaping``): at most 4 before completion, 5 on success, scaled so
        that success gives ``reward_scale``:

        * reach: 1 - tanh(10 d), d = distance from the grip site to the peg's upper part;
        * grasp: 0.5 while both finger pads touch the peg;
        * lift: 0.5 * height of the peg's bottom above the hole's bottom / 5 cm (clipped to 1),
          while grasped;
        * align: 1 - tanh(20 e), e = horizontal distance from the peg's bottom to the hole
          axis, while grasped or in the hole;
        * depth: insertion depth / hole depth while the peg's bottom is in the hole (within
          the hole's radius of its axis and below its top + 2 mm).
        Sparse: 1 on success, else 0 (times ``reward_scale``).
        """
        success = self._check_success()
        if success or not self.reward_shaping:
            return self.scaled_reward(self.success_reward * success)
        bottom = self.peg_bottom()
        grasp_point = self.sim.data.body_xpos[self.peg_body_id] + np.array([0.0, 0.0, PEG_HALF_LENGTH - 0.02])
        r = 1.0 - np.tanh(10.0 * self.grip_site_distance(grasp_point))
        grasped = self._check_grasp(gripper=self.robots[0].gripper["right"], object_geoms=self.peg)
        e = np.linalg.norm(bottom[:2] - self.hole_xy)
        in_hole = e < HOLE_RADIUS and bottom[2] < self.hole_top_z + 0.002
        if grasped:
            r += 0.5
            r += 0.5 * np.clip((bottom[2] - self.hole_bottom_z) / (HOLE_DEPTH + 0.01), 0.0, 1.0)
        if grasped or in_hole:
            r += 1.0 - np.tanh(20.0 * e)
        if in_hole:
            r += np.clip((self.hole_top_z - bottom[2]) / HOLE_DEPTH, 0.0, 1.0)
        return self.scaled_reward(r)

    # --- observations ---------------------------------------------------------------------
    def _object_sensors(self) -> list:
        sensors = self._body_pose_sensors("peg", "peg_body_id")

        @sensor(modality="object")
        def hole_pos(obs_cache):
            return np.array([self.hole_xy[0], self.hole_xy[1], self.hole_top_z])

        return sensors + [hole_pos]


class PegObject(CylinderObject):
    """robosuite's cylinder without its 1 mm contact margin (a margin wider than the
    hole's clearance would make the peg collide with the rim before it touches it), and
    with torsional friction (condim 4)."""

    @staticmethod
    def get_collision_attrib_template():
        template = MujocoGeneratedObject.get_collision_attrib_template()
        # torsional friction with the finger pads: a pinch grasp would otherwise let the
        # peg swing about the pinch axis
        template["condim"] = "4"
        return template


def _ring(body, name, inner, outer, z_lo, z_hi, common):
    """HOLE_SEGMENTS boxes whose inner faces are tangent to the circle of radius ``inner``
    about the hole axis (metres, fixture frame), reaching out to ``outer``, from height
    ``z_lo`` to ``z_hi`` above the table top; wide enough to overlap their neighbours."""
    half_t = outer * np.tan(np.pi / HOLE_SEGMENTS) + 0.0005
    half_r, h = (outer - inner) / 2, (z_hi - z_lo) / 2
    for k in range(HOLE_SEGMENTS):
        a = 2 * np.pi * k / HOLE_SEGMENTS
        c = inner + half_r
        body.append(new_element(
            "geom", name=f"{name}{k}", pos=f"{c * np.cos(a):.6f} {c * np.sin(a):.6f} {z_lo + h:.6f}",
            quat=f"{np.cos(a / 2):.8f} 0 0 {np.sin(a / 2):.8f}", size=f"{half_r:.6f} {half_t:.6f} {h:.6f}", **common))


def _chamfer(body, common):
    """The lead-in: HOLE_SEGMENTS boxes, each with one face on the 45-degree cone from the
    bore's radius HOLE_RADIUS at CHAMFER below the fixture's top to HOLE_RADIUS + CHAMFER at
    the top (fixture frame, metres). Each box lies wholly behind its own face (outwards and
    down), so the lead-in is the convex 24-sided funnel those faces bound."""
    half_t = RING_OUTER * np.tan(np.pi / HOLE_SEGMENTS) + 0.0005
    half_n = CHAMFER_BACKING / 2  # box half-thickness, normal to the face
    half_s = CHAMFER * np.sqrt(2) / 2  # half the face's length down the slope
    # face centre (radial, height), then the box centre half_n behind it
    r = HOLE_RADIUS + CHAMFER / 2 + half_n / np.sqrt(2)
    z = HOLE_DEPTH - CHAMFER / 2 - half_n / np.sqrt(2)
    tilt = np.pi / 4  # about the tangent: the box's x axis goes outwards and down
    for k in range(HOLE_SEGMENTS):
        a = 2 * np.pi * k / HOLE_SEGMENTS
        # yaw a about z, then tilt about the box's own y (the tangent)
        q = (np.cos(a / 2) * np.cos(tilt / 2), -np.sin(a / 2) * np.sin(tilt / 2),
             np.cos(a / 2) * np.sin(tilt / 2), np.sin(a / 2) * np.cos(tilt / 2))
        body.append(new_element(
            "geom", name=f"insert_chamfer{k}", pos=f"{r * np.cos(a):.6f} {r * np.sin(a):.6f} {z:.6f}",
            quat=" ".join(f"{v:.8f}" for v in q), size=f"{half_n:.6f} {half_t:.6f} {half_s:.6f}", **common))


def _fixture_body():
    """The insertion fixture, a static body whose frame is the hole axis at the table top."""
    body = new_body(name="insert_fixture", pos=f"{HOLE_XY[0]} {HOLE_XY[1]} {TABLE_TOP_Z}")
    h = HOLE_DEPTH / 2
    common = dict(type="box", group="0", friction=FIXTURE_FRICTION, solref=CONTACT_SOLREF, solimp=CONTACT_SOLIMP,
                  priority="1", rgba="0.9 0.5 0.1 1")
    # the bore below the lead-in, the top ring around the lead-in, the lead-in itself
    _ring(body, "insert_ring", HOLE_RADIUS, RING_OUTER, 0.0, HOLE_DEPTH - CHAMFER, common)
    _ring(body, "insert_top", HOLE_RADIUS + CHAMFER, RING_OUTER, HOLE_DEPTH - CHAMFER, HOLE_DEPTH, common)
    _chamfer(body, common)
    s, q = BLOCK_HALF, FRAME_INNER_HALF
    frame = (((0, (s + q) / 2), (s, (s - q) / 2)), ((0, -(s + q) / 2), (s, (s - q) / 2)),
             (((s + q) / 2, 0), ((s - q) / 2, q)), ((-(s + q) / 2, 0), ((s - q) / 2, q)))
    for k, ((x, y), (hx, hy)) in enumerate(frame):
        body.append(new_element("geom", name=f"insert_frame{k}", pos=f"{x} {y} {h}", size=f"{hx} {hy} {h}", **common))
    # visuals: the block, and a black disc marking the hole's mouth (the lead-in's top)
    body.append(new_element("geom", name="insert_block_visual", type="box", pos=f"0 0 {h}", size=f"{s} {s} {h}",
                            rgba="0.9 0.5 0.1 1", group="1", contype="0", conaffinity="0"))
    body.append(new_element("geom", name="insert_hole_visual", type="cylinder", pos=f"0 0 {HOLE_DEPTH + 0.0005}",
                            size=f"{HOLE_RADIUS + CHAMFER} 0.0005", rgba="0.05 0.05 0.05 1", group="1",
                            contype="0", conaffinity="0"))
    return body


__all__ = ["MVPickAndInsert"]
