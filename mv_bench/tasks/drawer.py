"""MVDrawer: hook or grasp a drawer's handle and pull the drawer open to within 2 cm of its
full extension (the paper's *DrawerReal*: "hook drawer handle, open within 2 cm of max").

Scene (world frame W, metres; the base's arc is centred on ``WORKSPACE_CENTRE`` =
(0.55, 0, 0.80), and the nominal base, yaw 0, stands at about (-0.036, 0.032) facing +x):
  * a cabinet FIXED in the world (``mv_bench.tasks.cabinet``): a carcass 0.44 wide
    (y in [-0.22, 0.22]), 0.40 deep (x in [0.738, 1.138]), from z = 0.60 to 0.81, on a
    plinth, its open front facing the base (-x);
  * a drawer on a slide joint along -x: an overlay front panel 0.44 x 0.215 x 0.02 and an
    open box 0.32 deep behind it, inside the carcass with 4 mm clearance all round
    (contacts between the drawer and the carcass are excluded anyway). Travel [0, 0.25] m
    (joint limits), damping 10 N s / m and friction 2 N, so it does not slide freely;
  * a bright orange U-shaped handle centred on the front near its top edge: a horizontal
    bar (2 cm thick, 11.6 cm long) on two standoffs, its centre 7.5 cm out from the front
    and 1.5 cm below the front's top edge, at ``HANDLE_CLOSED`` = (0.64, 0, 0.80) with the
    drawer closed and 0.25 m nearer the base when fully open. The gripper takes it from
    above, the hand passing over the front's top edge; the 6.5 cm gap behind the bar
    takes one open finger (a grasp, closing across the bar) or the closed fingers (a
    hook: pull with the fingers behind the bar; the standoffs stop them sliding off).
    The handle stays 0.43 to 0.72 m (horizontally) from the arm's axis over its travel at
    every base yaw offset in [-0.8, 0.4] rad.
  The carcass and the drawer (at any opening) stay clear of the base's footprint at every
  base yaw offset in [-0.8, 0.4] rad with the view noise (see ``tests/test_task_drawer.py``);
  the drawer's lowest point (z = 0.60) is above the chassis.

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (multiview yaw offset ~ U(-3pi/16, pi/16)):
  * the initial gripper pose: grip site uniform in a 12 x 5 x 5 cm box (x, y, z in the
    BASE frame) centred at ``START_BOX_CENTRE_B`` = (0.46, -0.05, 1.00), hand pointing down
    with the fingers closing along B's y axis (the same standard start as MVDoor);
  * the drawer always starts closed (opening 0).

Success (instantaneous): opening >= travel - 2 cm = 0.23 m (``success_opening``); like
the other tasks it must hold for ``success_hold_time`` = 0.5 s before MVEnv reports
``info["success"]`` and ends the episode.

Reward (shaped, divided by 2.5 and multiplied by ``reward_scale``): completion 2.5 while
open enough; otherwise reaching ``1 - tanh(10 d)`` (d: grip site to the bar's centre) +
0.25 while the gripper touches the handle (a hook) + 0.25 more while both finger pads do
(a grasp) + opening ``1.0 * clip(opening / 0.23, 0, 1)``. Sparse: 1 on completion, times
``reward_scale``.

Actions: 7 dims, OSC_POSE deltas in the base frame + gripper (MVEnv's default controller).
Horizon: 120 steps at 10 Hz.

Observations: MVEnv's (basecam_image, basecam_depth, robot0_base_to_eef_pos/quat,
robot0_gripper_qpos_history; privileged base_pose) plus the privileged ``handle_pos`` and
``handle_quat`` (xyzw) of the handle bar's centre (world frame) and ``drawer_opening``
(metres, 0 closed).

The scripted expert is ``mv_bench.experts.drawer.DrawerExpert``.
"""
from __future__ import annotations

import numpy as np
from robosuite.utils.observables import sensor

from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS
from mv_bench.tasks import cabinet
from mv_bench.tasks.base import MVEnv
from mv_bench.tasks.door import START_BOX_CENTRE_B, START_BOX_HALF_B, START_EEF_R_B

# --- Scene (world frame, metres) -----------------------------------------------------------
CARCASS = cabinet.Carcass(front_x=0.738, centre_y=0.0, bottom_z=0.60, top_z=0.81, width=0.44, depth=0.40)
DRAWER = cabinet.DrawerSpec(carcass=CARCASS, travel=0.25, box_depth=0.32, damping=10.0, frictionloss=2.0)
HANDLE_CLOSED = DRAWER.handle_pos(0.0)
WORKSPACE_CENTRE = np.array([0.55, 0.0, 0.80])


class MVDrawer(MVEnv):
    """Pull a drawer open to within 2 cm of its full extension, seen from the base camera.
    See the module docstring."""

    workspace_centre = WORKSPACE_CENTRE
    nominal_base_yaw = 0.0
    multiview_yaw_bounds = MULTIVIEW_YAW_BOUNDS
    default_horizon = 120
    success_hold_time = 0.5

    drawer = DRAWER
    #: opening at and beyond which the task is solved (metres)
    success_opening = DRAWER.travel - 0.02

    # --- scene -----------------------------------------------------------------------------
    def _load_scene(self, arena):
        cabinet.add_carcass(arena.worldbody, "cabinet", CARCASS)
        cabinet.add_drawer(arena.worldbody, "drawer", DRAWER)
        cabinet.exclude_contacts_with_world(arena, "drawer")
        cabinet.exclude_contacts_with_world(arena, "drawer_handle")
        return []

    def _setup_references(self):
        super()._setup_references()
        m = self.sim.model
        self.drawer_body_id = m.body_name2id("drawer")
        self.handle_body_id = m.body_name2id("drawer_handle")
        self.slide_qpos_addr = m.get_joint_qpos_addr("drawer_slide")
        self.slide_qvel_addr = m.get_joint_qvel_addr("drawer_slide")
        self.handle_geoms = [m.geom_id2name(g) for g in range(m.ngeom)
                             if m.geom_bodyid[g] == self.handle_body_id and m.geom_contype[g] != 0]

    # --- initial-state randomisation ---------------------------------------------------------
    def _prepare_robot_start(self):
        if getattr(self, "_start_q_centre", None) is None:
            self._start_q_centre = self.arm_qpos_for_eef(START_BOX_CENTRE_B, START_EEF_R_B, iters=300)
        pos = START_BOX_CENTRE_B + self.rng.uniform(-START_BOX_HALF_B, START_BOX_HALF_B)
        self.robots[0].init_qpos = self.arm_qpos_for_eef(pos, START_EEF_R_B, q_start=self._start_q_centre, iters=200)

    def _randomize_episode(self):
        self.set_drawer_opening(0.0)

    # --- state access ---------------------------------------------------------------------------
    def drawer_opening(self) -> float:
        """How far the drawer is out (metres): 0 closed, ``DRAWER.travel`` fully open."""
        return float(self.sim.data.qpos[self.slide_qpos_addr])

    def set_drawer_opening(self, opening: float) -> None:
        """Put the drawer at ``opening`` (metres), at rest; calls ``sim.forward()``."""
        self.sim.data.qpos[self.slide_qpos_addr] = opening
        self.sim.data.qvel[self.slide_qvel_addr] = 0.0
        self.sim.forward()

    def handle_pos(self) -> np.ndarray:
        """World position of the handle bar's centre."""
        return np.array(self.sim.data.body_xpos[self.handle_body_id])

    # --- success and reward -------------------------------------------------------------------
    def _check_success(self) -> bool:
        return self.drawer_opening() >= self.success_opening

    def reward(self, action=None) -> float:
        if self._check_success():
            reward = 2.5
        elif self.reward_shaping:
            gripper = self.robots[0].gripper
            eef = self.sim.data.site_xpos[self.robots[0].eef_site_id["right"]]
            reward = 1.0 - np.tanh(10.0 * np.linalg.norm(eef - self.handle_pos()))
            if self.check_contact(gripper, self.handle_geoms):
                reward += 0.25
                if self._check_grasp(gripper=gripper, object_geoms=self.handle_geoms):
                    reward += 0.25
            reward += float(np.clip(self.drawer_opening() / self.success_opening, 0.0, 1.0))
        else:
            reward = 0.0
        return reward * self.reward_scale / 2.5

    # --- observations ---------------------------------------------------------------------------
    def _object_sensors(self):
        sensors = self._body_pose_sensors("handle", "handle_body_id")

        @sensor(modality="object")
        def drawer_opening(obs_cache):
            return np.array([self.drawer_opening()])

        return sensors + [drawer_opening]


__all__ = ["MVDrawer", "DRAWER", "CARCASS", "HANDLE_CLOSED", "WORKSPACE_CENTRE"]
