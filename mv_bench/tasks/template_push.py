"""MVPush, the template task of ``docs/adding_a_task.md``: push a flat red puck into a
green disc painted on the table. Not registered by default: ``mv_bench.tasks`` does not
import this module, and importing it registers ``push`` (``mv_bench.tasks.registry``).
Copy it to ``mv_bench/tasks/<task>.py`` to start a task of your own.

Scene (world frame W, metres; the nominal base stands at the origin facing +x): MVLift's
table (``scene.add_block_table``: top at z = 0.78, x in [0.34, 0.82], y in [-0.21, 0.20],
clear of the base's footprint at every base yaw offset in [-0.8, 0.4] rad) with
  * one free-jointed 6 x 6 x 3 cm puck (``block``, half-sizes ``PUCK_HALF``) resting on it:
    flat, so that the closed fingers push it below its top without tipping it (a 5 cm
    cube pushed at or below its centre height tips over);
  * a purely visual green disc of radius ``TARGET_RADIUS`` (3 cm) centred at ``TARGET_XY``
    = (0.66, 0), 0.5 mm thick on the table top (no collisions, geom group 1).
  The camera's optical axis passes through ``workspace_centre`` = (0.55, 0, 0.82), MVLift's.

Initial-state randomisation (all from ``self.rng``), besides the base pose that MVEnv draws
on the view arc (yaw offset ~ U(-3pi/16, pi/16) in the multiview setting):
  * puck centre x ~ U(``PUCK_X``) = U(0.42, 0.52), y ~ U(``PUCK_Y``) = U(-0.06, 0.06): 14
    to 25 cm from the disc's centre, the disc on the puck's far side from the base (+x),
    at most 24 degrees off the x axis;
  * puck yaw ~ U(-pi, pi).
  The arm starts at MVLift's fixed pose (``scene.START_EEF_POS_B``: pointing down, 9.5 cm
  above a block's centre height, in view beyond the objects).

Success: the puck lies flat (its centre within 1 cm of its resting height) with its centre
within ``TARGET_RADIUS`` of the disc's centre, for ``success_hold_time`` = 0.5 s.

Reward (divided by ``success_reward`` = 2 and multiplied by ``reward_scale``): 2 while the
success test holds; otherwise reaching ``0.5 (1 - tanh(10 d_grip))`` (d_grip: grip site to
puck centre) + pushing ``1 - tanh(5 d_target)`` (d_target: puck centre to disc centre,
horizontal), at most 1.5. Sparse (``reward_shaping=False``): the success term only.

Actions: 4 dims (OSC_POSITION), end-effector translation velocity in the base frame B
(3 cm per step at full scale) and the gripper (-1 open, 1 close). Horizon: 150 steps at
10 Hz (demos: 100).

Observations: MVEnv's plus the privileged ``block_pos`` and ``block_quat`` (xyzw), world frame.
"""
from __future__ import annotations

import numpy as np
from robosuite.utils.mjcf_utils import new_element

from mv_bench.robots import mv_panda
from mv_bench.tasks.base import MVEnv, policy_horizon
from mv_bench.tasks.scene import (BLOCK_WORKSPACE_CENTRE, START_EEF_POS_B, TABLE_TOP_Z, add_block_table, make_block,
                                  set_block_pose)

#: the puck's half-sizes (x, y, z in its own frame, metres)
PUCK_HALF = (0.03, 0.03, 0.015)
#: height of a resting puck's centre (world z, metres)
PUCK_REST_Z = TABLE_TOP_Z + PUCK_HALF[2]
#: the ranges the puck centre's world x and y are drawn from (metres)
PUCK_X, PUCK_Y = (0.42, 0.52), (-0.05, 0.05)
#: the target disc's centre (world x, y) and radius (metres)
TARGET_XY = np.array([0.66, 0.0])
TARGET_RADIUS = 0.03


class MVPush(MVEnv):
    """Push the red puck into the green disc, seen from the base camera. See the module docstring."""

    task_name = "push"
    expert = "mv_bench.experts.template_push:PushExpert"
    workspace_centre = BLOCK_WORKSPACE_CENTRE
    controller_config_path = mv_panda.POSITION_CONTROLLER
    demo_horizon = 100
    default_horizon = policy_horizon(demo_horizon)
    success_hold_time = 0.5
    success_reward = 2.0
    start_eef_pos_B = START_EEF_POS_B
    task_object_bodies = ("block_main",)

    # --- scene -------------------------------------------------------------------------------
    def _load_scene(self, arena):
        add_block_table(arena)
        arena.worldbody.append(new_element(
            "geom", name="push_target_visual", type="cylinder", rgba="0.1 0.7 0.2 1",
            pos=f"{TARGET_XY[0]} {TARGET_XY[1]} {TABLE_TOP_Z + 0.0005}", size=f"{TARGET_RADIUS} 0.0005",
            group="1", contype="0", conaffinity="0"))
        self.block = make_block("block", (0.95, 0.05, 0.05, 1.0), half_size=PUCK_HALF)
        return [self.block]

    def _setup_references(self):
        super()._setup_references()
        self.block_body_id = self.sim.model.body_name2id(self.block.root_body)

    # --- initial-state randomisation -----------------------------------------------------------
    def _randomize_episode(self):
        xy = np.array([self.rng.uniform(*PUCK_X), self.rng.uniform(*PUCK_Y)])
        set_block_pose(self.sim, self.block, xy, self.rng.uniform(-np.pi, np.pi), z=PUCK_REST_Z)

    # --- success and reward ----------------------------------------------------------------------
    def target_distance(self) -> float:
        """Horizontal distance (metres) from the puck's centre to the disc's centre."""
        return float(np.linalg.norm(self.sim.data.body_xpos[self.block_body_id][:2] - TARGET_XY))

    def _check_success(self) -> bool:
        flat = abs(self.sim.data.body_xpos[self.block_body_id][2] - PUCK_REST_Z) < 0.01
        return bool(flat and self.target_distance() < TARGET_RADIUS)

    def reward(self, action=None) -> float:
        if self._check_success():
            reward = self.success_reward
        elif self.reward_shaping:
            d_grip = self.grip_site_distance(self.sim.data.body_xpos[self.block_body_id])
            reward = 0.5 * (1.0 - np.tanh(10.0 * d_grip)) + 1.0 - np.tanh(5.0 * self.target_distance())
        else:
            reward = 0.0
        return self.scaled_reward(reward)

    # --- observations -------------------------------------------------------------------------------
    def _object_sensors(self):
        return self._body_pose_sensors("block", "block_body_id")


__all__ = ["MVPush", "PUCK_HALF", "PUCK_REST_Z", "PUCK_X", "PUCK_Y", "TARGET_XY", "TARGET_RADIUS"]
