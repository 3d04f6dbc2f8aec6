"""Scripted expert for MVLift: a top-down pick of the red block, then a lift.

Privileged inputs: the block's pose (``block_pos``/``block_quat``, world frame) and the base
pose, from the observation dict; the grip site pose in B (``robot0_base_to_eef_*``) and the
finger positions (``robot0_gripper_qpos_history``). Output: MVLift's 4-dim action (normalised
translation in B, gripper), via ``Expert.act``.

Phases (re-planned from the current state at every step, so DART perturbations are
corrected rather than replayed):

``reach``
    Towards a grasp point (block centre plus this episode's grasp offset) through a hover
    point ``hover`` above it, on a diagonal from the start (no stop-and-drop). The height
    target stays above the block's top (pads 8 mm clear) until the hand is aligned within
    the finger clearance, then falls to the grasp height; the clearance is the gap
    between an open finger pad and the block's extent along the closing axis at the
    block's yaw (the hand cannot turn in MVLift): a block at 45 degrees leaves about
    3 mm, a square one 13 mm. A descent under way has some hysteresis (DART jitter does
    not bounce it), goes on regardless once the pads are past the block's top edge, and
    backs off to the hover height for a few steps if a pad lands on the block. Before
    the final descent the expert may hover still for a moment (``hesitate`` steps) like
    a person checking the alignment. Gripper open; it closes only when fully open and
    the hand is at the grasp point.
``close``
    Hold the hand still and close; wait until the fingers have stopped moving, then a
    further ``close_pause`` steps (a person waits to feel the grip).
``lift``
    Straight up to ``lift_height`` above the resting height (above the task's 7.5 cm;
    MVEnv ends the episode after the 0.5 s hold). If the block is not between the fingers
    (missed or dropped) the expert opens and goes back to ``reach``.

Per-episode style, all from ``self.rng``: the base class's speed scale (0.6 to 1.0), a
proportional gain, the hover height, the grasp offset (a few mm within the finger
clearance, and depth), the pauses and the lift height. Pauses are cut short when the
time left in the horizon would not cover them (``reserve`` steps are kept for what follows).

The position commands are the base class's saturated proportional ones; transit uses a
norm up to ``TRANSIT_NORM`` (``mv_bench.experts.base``; times the speed scale), scaled back
so that no axis exceeds 1 (the direction is kept). The reach is ``GraspMixin``'s
(``mv_bench.experts.block_grasp``).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from robosuite.utils.transform_utils import quat2mat

from mv_bench.experts.base import TRANSIT_NORM, Expert, finger_opening, within_unit_box
from mv_bench.experts.block_grasp import GraspMixin
from mv_bench.tasks.scene import BLOCK_REST_Z


class LiftExpert(GraspMixin, Expert):
    """Scripted expert for MVLift (see the module docstring)."""

    def _reset(self, obs):
        self._draw_grasp_style()
        self.lift_height = float(self.rng.uniform(0.10, 0.13))
        #: steps kept free of pauses for what follows the reach (close, lift, hold)
        self.reserve = 24
        self.phase = "reach"
        self.hold = None

    def _plan(self, obs):
        step = SimpleNamespace(eef=np.asarray(obs["robot0_base_to_eef_pos"], float),
                               R_eef=quat2mat(obs["robot0_base_to_eef_quat"]),
                               block=self.to_base(obs["block_pos"]),
                               block_R=self.rot_to_base(quat2mat(obs["block_quat"])))
        step.opening, step.d_opening = finger_opening(obs)
        if self.phase in ("close", "lift"):
            # missed or dropped: the block is not between the fingers
            if np.linalg.norm(step.block - step.eef) > 0.03 or step.opening < 0.01:
                self.phase, self.hesitate = "reach", 0
        return self.run_phases(step)

    def _phase_reach(self, s):
        gripper = self.env.robots[0].gripper["right"]
        on_block = self.env.check_contact(gripper, self.env.block) and s.eef[2] > s.block[2] + 0.01
        grasp, target, norm, ready = self._reach_target(s.eef, s.block, s.block_R, s.R_eef, on_block)
        if ready and s.opening > 0.07:
            self.phase, self.n, self.hold = "close", 0, s.eef.copy()
            self.hold[2] = grasp[2]
            return None
        return within_unit_box(self.position_command(s.eef, target, self.gain, norm)), -1.0

    def _phase_close(self, s):
        self.n += 1
        settled = self.n >= 3 and abs(s.d_opening) < 5e-4
        if settled:
            self.close_pause = min(self.close_pause, self.slack(self.reserve - 8))
            if self.close_pause <= 0:
                self.phase = "lift"
            self.close_pause -= 1
        if self.phase == "close":
            return within_unit_box(self.position_command(s.eef, self.hold, self.gain, 0.5)), 1.0
        return None

    def _phase_lift(self, s):
        rest = self.to_base(np.array([0.0, 0.0, BLOCK_REST_Z]))[2]
        target = np.array([self.hold[0], self.hold[1], rest + self.lift_height - (s.block[2] - s.eef[2])])
        return within_unit_box(self.position_command(s.eef, target, self.gain, TRANSIT_NORM)), 1.0


__all__ = ["LiftExpert"]
