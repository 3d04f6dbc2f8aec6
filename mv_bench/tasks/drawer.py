"""MVDrawer: hook or grasp a drawer's handle and pull the drawer open to within 2 cm of its
full extension (the paper's *DrawerReal*: "hook drawer handle, open within 2 cm of max").

Scene (world frame W, metres; the base's arc is centred on ``WORKSPACE_CENTRE`` =
(0.55, 0, 0.82), and the nominal base, yaw 0, stands at the origin facing +x):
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
  base yaw offset in [-0.8, 0.4] rad with the view noise (see ``tests/test_cabinet_tasks.py``);
  the drawer's lowest point (z = 0.60) is above the chassis.

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (multiview yaw offset ~ U(-3pi/16, pi/16)):
  * the initial gripper pose: grip site uniform in a 12 x 5 x 5 cm box (x, y, z in the
    BASE frame) centred at ``START_BOX_CENTRE_B`` = (0.46, -0.05, 0.93), hand pointing down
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
Horizon: 180 steps at 10 Hz (demos: 120).

Observations: MVEnv's (basecam_image, basecam_depth, robot0_base_to_eef_pos/quat,
robot0_gripper_qpos_history; privileged base_pose) plus the privileged ``handle_pos`` and
``handle_quat`` (xyzw) of the handle bar's centre (world frame) and ``drawer_opening``
(metres, 0 closed).

The scripted expert is ``mv_bench.experts.drawer.DrawerExpert``.
"""
from __future__ import annotations

import numpy as np

from mv_bench.robots import mv_panda
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS
from mv_bench.tasks import cabinet
from mv_bench.tasks.cabinet_env import CabinetEnv

# --- Scene (world frame, metres) -----------------------------------------------------------
CARCASS = cabinet.Carcass(front_x=0.738, centre_y=0.0, bottom_z=0.60, top_z=0.81, width=0.44, depth=0.40)
DRAWER = cabinet.DrawerSpec(carcass=CARCASS, travel=0.25, box_depth=0.32, damping=10.0, frictionloss=2.0)
HANDLE_CLOSED = DRAWER.handle_pos(0.0)
WORKSPACE_CENTRE = np.array([0.55, 0.0, mv_panda.CAMERA_AIM_B[2]])


class MVDrawer(CabinetEnv):
    """Pull a drawer open to within 2 cm of its full extension, seen from the base camera.
    See the module docstring."""

    task_name = "drawer"
    expert = "mv_bench.experts.drawer:DrawerExpert"
    workspace_centre = WORKSPACE_CENTRE
    nominal_base_yaw = 0.0
    multiview_yaw_bounds = MULTIVIEW_YAW_BOUNDS
    success_hold_time = 0.5

    drawer = DRAWER
    #: opening at and beyond which the task is solved (metres)
    success_opening = DRAWER.travel - 0.02

    carcass = CARCASS
    front_name = "drawer"
    front_joint = "drawer_slide"
    front_sensor_name = "drawer_opening"

    def _add_front(self, worldbody):
        cabinet.add_drawer(worldbody, "drawer", DRAWER)

    # --- state access ---------------------------------------------------------------------------
    def drawer_opening(self) -> float:
        """How far the drawer is out (metres): 0 closed, ``DRAWER.travel`` fully open."""
        return self.front_position()

    def set_drawer_opening(self, opening: float) -> None:
        """Put the drawer at ``opening`` (metres), at rest; calls ``sim.forward()``."""
        self.set_front_position(opening)

    # --- success and reward -------------------------------------------------------------------
    def _check_success(self) -> bool:
        return self.drawer_opening() >= self.success_opening

    def progress(self) -> float:
        return self.drawer_opening() / self.success_opening


__all__ = ["MVDrawer", "DRAWER", "CARCASS", "HANDLE_CLOSED", "WORKSPACE_CENTRE"]
