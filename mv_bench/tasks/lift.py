"""MVLift: reach a block on a table and lift it (the paper's *LiftSim*).

Scene (world frame W, metres; the nominal base stands at the origin facing +x):
  * a fixed table, top surface at z = ``TABLE_TOP_Z`` (0.78), spanning x in [0.34, 0.82] and
    y in [-0.21, 0.20]. It stays clear of the base's footprint (the chassis) at every base
    yaw offset in [-0.8, 0.4] rad: by 4 cm on the noiseless arc, so also with the base
    noise (see ``tests/test_task_lift.py``);
  * one free-jointed, bright red 5 cm cube (``block``), resting on the table.
  The camera's optical axis passes through ``workspace_centre`` = (0.55, 0, 0.82), 4 cm
  above the table top, 1.5 cm above a resting block's centre.

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (yaw offset ~ U(-3pi/16, pi/16) in the multiview setting):
  * block centre (x, y) ~ U over a 25 x 25 cm box centred at ``BLOCK_BOX_CENTRE`` =
    (0.51, 0.01), i.e. 5 cm from the workspace centre towards the middle of the base
    arc, so that every point of the box is 0.34 to 0.69 m from the arm's axis at every
    base yaw in [-0.8, 0.4] rad on the arc (the base noise adds at most 3 cm);
  * block yaw ~ U(-pi, pi).
  The arm starts at a fixed pose (not randomised): gripper open, pointing down, 9.5 cm
  above a resting block's centre height and beyond the blocks as the camera sees them
  (``START_EEF_POS_B``), so that the whole gripper is in the first image.

Success: the block's centre is at least ``lift_height`` (7.5 cm) above its resting height
(table top + half the block size) -- "reach block and lift above 7.5 cm" -- for
``success_hold_time`` = 0.5 s (MVEnv counts the hold and ends the episode).

Reward (robosuite Lift style, divided by 2.25 and multiplied by ``reward_scale``):
  completion 2.25 while the block is lifted; otherwise reaching ``1 - tanh(10 d)`` (d: grip
  site to block centre), + 0.25 while grasping, + lifting ``0.75 * clip(dz / 7.5 cm, 0, 1)``
  while grasping (dz: height gained). Sparse (``reward_shaping=False``): completion only.

Actions: 4 dims, end-effector translation velocity in the base frame (x, y, z in [-1, 1],
3 cm per step at full scale) and the gripper (-1 open, 1 close); the hand keeps its start
orientation (OSC_POSITION). Horizon: 90 steps at 10 Hz (demos: 60).

Observations: MVEnv's (basecam_image, basecam_depth, robot0_base_to_eef_pos/quat,
robot0_gripper_qpos_history; privileged base_pose) plus the privileged ``block_pos`` and
``block_quat`` (xyzw), in the world frame.
"""
from __future__ import annotations

import numpy as np

from mv_bench.robots import mv_panda
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS
from mv_bench.tasks.base import MVEnv, policy_horizon
from mv_bench.tasks.scene import BLOCK_BOX_CENTRE, BLOCK_REST_Z, START_EEF_POS_B, add_block_table, make_block, set_block_pose
from mv_bench.tasks.scene import BLOCK_WORKSPACE_CENTRE as WORKSPACE_CENTRE


class MVLift(MVEnv):
    """Lift a red block 7.5 cm off a table, seen from the base camera. See the module docstring."""

    task_name = "lift"
    expert = "mv_bench.experts.lift:LiftExpert"

    workspace_centre = WORKSPACE_CENTRE
    nominal_base_yaw = 0.0
    multiview_yaw_bounds = MULTIVIEW_YAW_BOUNDS
    controller_config_path = mv_panda.POSITION_CONTROLLER
    demo_horizon = 60
    default_horizon = policy_horizon(demo_horizon)
    success_hold_time = 0.5
    success_reward = 2.25

    #: side of the square the block centre is drawn from (metres)
    block_box_size = 0.25
    #: lift height for success (metres above the resting height)
    lift_height = 0.075
    task_object_bodies = ("block_main",)
    start_eef_pos_B = START_EEF_POS_B

    # --- scene -----------------------------------------------------------------------------
    def _load_scene(self, arena):
        add_block_table(arena)
        self.block = make_block("block", (0.95, 0.05, 0.05, 1.0))
        return [self.block]

    def _setup_references(self):
        super()._setup_references()
        self.block_body_id = self.sim.model.body_name2id(self.block.root_body)

    # --- initial-state randomisation ---------------------------------------------------------
    def _randomize_episode(self):
        half = self.block_box_size / 2
        xy = BLOCK_BOX_CENTRE + self.rng.uniform(-half, half, size=2)
        yaw = self.rng.uniform(-np.pi, np.pi)
        set_block_pose(self.sim, self.block, xy, yaw)

    # --- success and reward -------------------------------------------------------------------
    def block_height_gain(self) -> float:
        """How far (metres) the block's centre is above its resting height."""
        return float(self.sim.data.body_xpos[self.block_body_id][2] - BLOCK_REST_Z)

    def _check_success(self) -> bool:
        return self.block_height_gain() > self.lift_height

    def reward(self, action=None) -> float:
        if self._check_success():
            reward = 2.25
        elif self.reward_shaping:
            dist = self.grip_site_distance(self.sim.data.body_xpos[self.block_body_id])
            reward = 1.0 - np.tanh(10.0 * dist)
            if self._check_grasp(gripper=self.robots[0].gripper["right"], object_geoms=self.block):
                reward += 0.25 + 0.75 * float(np.clip(self.block_height_gain() / self.lift_height, 0.0, 1.0))
        else:
            reward = 0.0
        return self.scaled_reward(reward)

    # --- observations ---------------------------------------------------------------------------
    def _object_sensors(self):
        return self._body_pose_sensors("block", "block_body_id")


__all__ = ["MVLift"]
