"""MVStack: stack a blue block on a green block (the paper's *StackSim*).

Scene (world frame W, metres; the nominal base stands at the origin facing +x): MVLift's
table (top at z = 0.78, x in [0.34, 0.82], y in [-0.21, 0.20], clear of the base's
footprint at every base yaw offset in [-0.8, 0.4] rad) with two free-jointed 5 cm cubes
in flat colours, ``blue_block`` (the one to move) and ``green_block`` (the base of the
stack). The camera's optical axis passes through ``workspace_centre`` = (0.55, 0, 0.82).

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (yaw offset ~ U(-pi/8, pi/8) in the multiview setting):
  * both block centres (x, y) ~ U over a 15 x 15 cm box centred at (0.51, 0.01), drawn
    blue first, then green, redrawing the pair until their centres are at least
    ``min_block_separation`` (8 cm, more than a block's diagonal, so they never overlap
    whatever their yaws) apart; at most ``max_placement_tries`` tries, then RuntimeError;
  * each block's yaw ~ U(-pi, pi).
  The arm starts at MVLift's fixed pose (gripper open, pointing down, in view on the far
  side of the blocks from the camera).

Success: the blue block rests on the green block -- blue's bottom face within
``stack_height_tol`` (4 mm) of green's top face (centre heights differ by one block size),
their centres less than one block size apart horizontally (so the blocks overlap whatever
their yaws), blue touching green, and the gripper not touching blue -- for
``success_hold_time`` = 0.5 s (MVEnv counts the hold and ends the episode).

Reward (robosuite Stack style: the max of three stages, divided by 2 and multiplied by
``reward_scale``): reach-and-grasp ``0.25 (1 - tanh(10 d)) + 0.25 [grasping blue]``;
lift-and-align ``1 [blue lifted 4 cm] + 0.5 (1 - tanh(10 h))`` (h: horizontal distance
from blue to green, counted while lifted); stack 2.0 while the success test holds. Sparse
(``reward_shaping=False``): the stack term only.

Actions: 7 dims (OSC_POSE), end-effector translation and rotation velocity in the base
frame and the gripper. Horizon: 150 steps at 10 Hz (demos: 100).

Observations: MVEnv's (basecam_image, basecam_depth, robot0_base_to_eef_pos/quat,
robot0_gripper_qpos_history; privileged base_pose) plus the privileged
``blue_block_pos``/``blue_block_quat`` and ``green_block_pos``/``green_block_quat`` (xyzw),
in the world frame.
"""
from __future__ import annotations

import numpy as np

from mv_bench.robots import mv_panda
from mv_bench.robots.placement import STACK_YAW_BOUNDS
from mv_bench.tasks.base import MVEnv, policy_horizon
from mv_bench.tasks.scene import (BLOCK_BOX_CENTRE, BLOCK_HALF, BLOCK_REST_Z, BLOCK_WORKSPACE_CENTRE, START_EEF_POS_B,
                                  add_block_table, make_block, set_block_pose)


class MVStack(MVEnv):
    """Stack the blue block on the green one, seen from the base camera. See the module docstring."""

    task_name = "stack"
    expert = "mv_bench.experts.stack:StackExpert"
    workspace_centre = BLOCK_WORKSPACE_CENTRE
    nominal_base_yaw = 0.0
    multiview_yaw_bounds = STACK_YAW_BOUNDS
    controller_config_path = mv_panda.DEFAULT_CONTROLLER
    demo_horizon = 100
    default_horizon = policy_horizon(demo_horizon)
    success_hold_time = 0.5
    success_reward = 2.0

    #: side of the square both block centres are drawn from (metres)
    block_box_size = 0.15
    #: least distance between the two block centres at reset (metres)
    min_block_separation = 0.08
    max_placement_tries = 100
    #: tolerance on blue's bottom face against green's top face (metres)
    stack_height_tol = 0.004
    #: blue counts as lifted this far above its resting height (metres)
    lift_margin = 0.04
    start_eef_pos_B = START_EEF_POS_B
    task_object_bodies = ("blue_block_main",)  # the block to move (green counts as elsewhere)

    # --- scene -----------------------------------------------------------------------------
    def _load_scene(self, arena):
        add_block_table(arena)
        self.blue = make_block("blue_block", (0.10, 0.25, 1.0, 1.0))
        self.green = make_block("green_block", (0.10, 0.80, 0.15, 1.0))
        return [self.blue, self.green]

    def _setup_references(self):
        super()._setup_references()
        self.blue_body_id = self.sim.model.body_name2id(self.blue.root_body)
        self.green_body_id = self.sim.model.body_name2id(self.green.root_body)

    # --- initial-state randomisation ---------------------------------------------------------
    def _randomize_episode(self):
        half = self.block_box_size / 2
        for _ in range(self.max_placement_tries):
            blue_xy, green_xy = BLOCK_BOX_CENTRE + self.rng.uniform(-half, half, size=(2, 2))
            if np.linalg.norm(blue_xy - green_xy) >= self.min_block_separation:
                break
        else:
            raise RuntimeError(f"no non-overlapping block placement in {self.max_placement_tries} tries")
        blue_yaw, green_yaw = self.rng.uniform(-np.pi, np.pi, size=2)
        set_block_pose(self.sim, self.blue, blue_xy, blue_yaw)
        set_block_pose(self.sim, self.green, green_xy, green_yaw)

    # --- success and reward -------------------------------------------------------------------
    def _blue_on_green(self) -> bool:
        """Blue rests on green (geometry and contact); says nothing about the gripper."""
        blue = self.sim.data.body_xpos[self.blue_body_id]
        green = self.sim.data.body_xpos[self.green_body_id]
        face_gap = (blue[2] - BLOCK_HALF) - (green[2] + BLOCK_HALF)
        return (
            abs(face_gap) < self.stack_height_tol
            and np.linalg.norm(blue[:2] - green[:2]) < 2 * BLOCK_HALF
            and self.check_contact(self.blue, self.green)
        )

    def _check_success(self) -> bool:
        return self._blue_on_green() and not self.check_contact(self.robots[0].gripper["right"], self.blue)

    def staged_rewards(self):
        """(reach and grasp, lift and align, stack), unscaled, as in robosuite's Stack."""
        blue = self.sim.data.body_xpos[self.blue_body_id]
        green = self.sim.data.body_xpos[self.green_body_id]
        r_reach = 0.25 * (1.0 - np.tanh(10.0 * self.grip_site_distance(blue)))
        if self._check_grasp(gripper=self.robots[0].gripper["right"], object_geoms=self.blue):
            r_reach += 0.25
        r_lift = 0.0
        if blue[2] > BLOCK_REST_Z + self.lift_margin:
            r_lift = 1.0 + 0.5 * (1.0 - np.tanh(10.0 * np.linalg.norm(blue[:2] - green[:2])))
        r_stack = 2.0 if self._check_success() else 0.0
        return r_reach, r_lift, r_stack

    def reward(self, action=None) -> float:
        r_reach, r_lift, r_stack = self.staged_rewards()
        if self.reward_shaping:
            reward = max(r_reach, r_lift, r_stack)
        else:
            reward = r_stack
        return self.scaled_reward(reward)

    # --- observations ---------------------------------------------------------------------------
    def _object_sensors(self):
        return (self._body_pose_sensors("blue_block", "blue_body_id")
                + self._body_pose_sensors("green_block", "green_body_id"))


__all__ = ["MVStack"]
