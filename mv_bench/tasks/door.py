"""MVDoor: grasp a cabinet door's handle and open the door more than 90 degrees (the
paper's *DoorSim*: "grasp door handle, open > 90 deg").

Scene (world frame W, metres; the base's arc is centred on ``WORKSPACE_CENTRE`` =
(0.60, 0.05, 0.82), and the nominal base, yaw 0, stands at (0.05, 0.05) facing +x):
  * a cabinet FIXED in the world (``mv_bench.tasks.cabinet``): a carcass 0.34 wide
    (y in [-0.07, 0.27]), 0.36 deep (x in [0.70, 1.06]), from z = 0.42 to 0.81, on a plinth,
    its open front facing the base (-x);
  * an overlay door, 0.34 x 0.395 x 0.02, hinged on a vertical axis at (0.687, -0.07) (its
    -y edge, the right edge seen from the robot). Hinge range [0, 125] deg, damping 1 N m s
    / rad and friction 0.3 N m, so it stays where it is left and does not swing freely. Its
    free edge swings out towards the robot and over to -y, away from the side of the arc
    where the base spends most of the multiview range;
  * a bright orange U-shaped handle near the door's top edge, 7.5 cm in from the free
    edge: a horizontal bar (2 cm thick, 11.6 cm long) on two standoffs, its centre
    7.5 cm out from the door's face and 1.5 cm below the door's top edge, at
    ``HANDLE_CLOSED`` = (0.602, 0.195, 0.80) when the door is closed. The gripper takes it
    from above, the hand passing over the door's top edge; the 6.5 cm gap behind the bar
    takes one open finger (a grasp, closing across the bar) or the closed fingers (a
    hook). Along its arc up to 110 deg the handle stays 0.32 to 0.73 m (horizontally)
    from the arm's axis at every base yaw offset in [-0.8, 0.4] rad. ``WORKSPACE_CENTRE`` =
    (0.60, 0.05, 0.82), which the camera's optical axis passes through, lies between the
    closed handle and its 90 deg position (0.422, -0.155, 0.80), nearer the closed one:
    the camera (to the left of the workspace) then sees the bar beside the hand, not
    under it, while the gripper takes it.
  The carcass and the door (at every angle in its range) stay clear of the base's
  footprint at every base yaw offset in [-0.8, 0.4] rad with the view noise (see
  ``tests/test_cabinet_tasks.py``); the door's lowest edge (z = 0.42) is above the chassis.

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (multiview yaw offset ~ U(-3pi/16, pi/16)):
  * the initial gripper pose: grip site uniform in a 12 x 5 x 5 cm box (x, y, z in the
    BASE frame) centred at ``START_BOX_CENTRE_B`` = (0.46, -0.05, 0.93), hand pointing down
    with the fingers closing along B's y axis (``START_EEF_R_B``), gripper half open;
  * the door always starts closed (angle 0).

Success (instantaneous): door angle > 90 deg (``success_angle``); it must hold for
``success_hold_time`` = 0.5 s (5 control steps after the first) before MVEnv reports
``info["success"]`` and ends the episode.

Reward (shaped, robosuite style, divided by 2.5 and multiplied by ``reward_scale``):
completion 2.5 while the door is open > 90 deg; otherwise reaching ``1 - tanh(10 d)`` (d:
grip site to the bar's centre) + 0.25 while the gripper touches the handle + 0.25 more
while both finger pads do (a grasp) + opening ``1.0 * clip(angle / 90 deg, 0, 1)``. Sparse
(``reward_shaping=False``): 1 on completion, times ``reward_scale``.

Actions: 7 dims, OSC_POSE deltas in the base frame (dx, dy, dz, droll, dpitch, dyaw) +
gripper (-1 open, 1 close), MVEnv's default controller. Horizon: 180 steps at 10 Hz (demos: 120).

Observations: MVEnv's (basecam_image, basecam_depth, robot0_base_to_eef_pos/quat,
robot0_gripper_qpos_history; privileged base_pose) plus the privileged ``handle_pos`` and
``handle_quat`` (xyzw) of the handle bar's centre and ``door_angle`` (radians, 0 closed),
in the world frame.

The scripted expert is ``mv_bench.experts.door.DoorExpert``.
"""
from __future__ import annotations

import numpy as np

from mv_bench.robots import mv_panda
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS
from mv_bench.tasks import cabinet
from mv_bench.tasks.cabinet_env import CabinetEnv

# --- Scene (world frame, metres) -----------------------------------------------------------
CARCASS = cabinet.Carcass(front_x=0.70, centre_y=0.10, bottom_z=0.42, top_z=0.81, width=0.34, depth=0.36)
DOOR = cabinet.DoorSpec(carcass=CARCASS, angle_max=np.deg2rad(125.0), damping=1.0, frictionloss=0.3)
HANDLE_CLOSED = DOOR.handle_pos(0.0)
WORKSPACE_CENTRE = np.array([0.60, 0.05, mv_panda.CAMERA_AIM_B[2]])

class MVDoor(CabinetEnv):
    """Open a cabinet door past 90 degrees by its handle, seen from the base camera. See
    the module docstring."""

    task_name = "door"
    expert = "mv_bench.experts.door:DoorExpert"
    workspace_centre = WORKSPACE_CENTRE
    nominal_base_yaw = 0.0
    multiview_yaw_bounds = MULTIVIEW_YAW_BOUNDS
    success_hold_time = 0.5

    #: door angle beyond which the task is solved (radians)
    success_angle = np.deg2rad(90.0)
    door = DOOR

    carcass = CARCASS
    front_name = "door"
    front_joint = "door_hinge"
    front_sensor_name = "door_angle"

    def _add_front(self, worldbody):
        cabinet.add_door(worldbody, "door", DOOR)

    # --- state access ---------------------------------------------------------------------------
    def door_angle(self) -> float:
        """The hinge angle (radians): 0 closed, growing as the door opens."""
        return self.front_position()

    def set_door_angle(self, angle: float) -> None:
        """Put the door at ``angle`` (radians), at rest; calls ``sim.forward()``."""
        self.set_front_position(angle)

    # --- success and reward -------------------------------------------------------------------
    def _check_success(self) -> bool:
        return self.door_angle() > self.success_angle

    def progress(self) -> float:
        return self.door_angle() / self.success_angle


__all__ = ["MVDoor", "DOOR", "CARCASS", "HANDLE_CLOSED", "WORKSPACE_CENTRE"]
