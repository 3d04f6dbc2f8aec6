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
norm up to ``TRANSIT_NORM`` (times the speed scale), scaled back so that no axis exceeds 1
(the direction is kept): the OSC realises about 45 % of a commanded step per control
step, so a norm-1 cap at speed 0.6 would not cross the workspace within the 60 steps.
"""
from __future__ import annotations

import numpy as np
from robosuite.utils.transform_utils import quat2mat

from mv_bench.experts.base import Expert
from mv_bench.tasks.lift import BLOCK_HALF, BLOCK_REST_Z

#: half the distance between the open finger pads' inner faces (metres)
OPEN_PAD_HALF_GAP = 0.0384
#: half the pads' width across the closing axis (metres)
PAD_HALF_WIDTH = 0.008
#: grip site above the pads' lower edge (metres)
PAD_BELOW_SITE = 0.0045
#: horizontal error scale over which the descent blends from hover to grasp height (metres)
FUNNEL = 0.012
#: transit speed: the norm of the normalised command at speed scale 1 (all axes at most 1)
TRANSIT_NORM = 1.7


def wrap_quarter(a):
    """An angle modulo a quarter turn, in [-pi/4, pi/4) (a cube's yaw symmetry)."""
    return (a + np.pi / 4) % (np.pi / 2) - np.pi / 4


def yaw_of(R) -> float:
    """Yaw (about z) of a rotation matrix's x axis."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def within_unit_box(cmd) -> np.ndarray:
    """Scale a command so that no component exceeds 1 (keeps its direction, unlike clipping)."""
    cmd = np.asarray(cmd, float)
    m = np.abs(cmd).max() if cmd.size else 0.0
    return cmd / m if m > 1.0 else cmd


def cube_extent(rel_yaw: float) -> float:
    """Half-extent (metres) of a cube along an axis at ``rel_yaw`` to one of its faces."""
    a = abs(wrap_quarter(rel_yaw))
    return BLOCK_HALF * (np.cos(a) + np.sin(a))


def fingers(obs):
    """(finger opening now, change over the last control step), metres."""
    h = np.asarray(obs["robot0_gripper_qpos_history"], float)
    now, prev = h[0] - h[1], h[2] - h[3]
    return now, now - prev


class GraspMixin:
    """Shared reach-and-close logic of the block experts. Needs ``self.rng`` and the
    ``Expert`` helpers."""

    def _draw_grasp_style(self):
        r = self.rng
        self.t = 0
        self.gain = float(r.uniform(10.0, 14.0))
        self.hover = float(r.uniform(0.05, 0.08))
        # offset across the closing axis (the pads are 16 mm wide), along it (the fingers
        # re-centre the block as they close), and in depth below the block's centre (at
        # 6 mm below it the palm touches the block's top)
        self.offset_across = float(r.uniform(-0.005, 0.005))
        self.offset_along = float(r.uniform(-0.0015, 0.0015))
        self.grasp_depth = float(r.uniform(-0.003, 0.004))
        self.hesitate = int(r.integers(0, 3))
        self.close_pause = int(r.integers(1, 4))
        self.n = 0
        self.descending, self.backoff = False, 0

    def _grasp_frame(self, R_eef_B):
        """(closing axis, across axis), horizontal unit vectors in B from the hand's pose."""
        along = np.array([R_eef_B[0, 0], R_eef_B[1, 0], 0.0])
        along /= np.linalg.norm(along)
        across = np.array([-along[1], along[0], 0.0])
        return along, across

    def _reach_target(self, eef, block_B, block_R_B, R_eef_B, gripper_on_block=False):
        """One step of the reach: (grasp point, position target, transit norm, ready to
        close). ``hesitate`` is spent here, hovering over the aligned grasp point."""
        along, across = self._grasp_frame(R_eef_B)
        # gap between an open pad and the block along the closing axis, less a margin
        clearance = max(OPEN_PAD_HALF_GAP - cube_extent(yaw_of(block_R_B) - yaw_of(R_eef_B)) - 0.0015, 0.001)
        off_along = float(np.clip(self.offset_along, -0.5 * clearance, 0.5 * clearance))
        grasp = block_B + off_along * along + self.offset_across * across
        grasp[2] = block_B[2] - self.grasp_depth
        # misalignment beyond what lets the open pads pass the block: along the closing
        # axis (measured from the block's centre), and across it (pads off the block)
        err_block, err_grasp = (block_B - eef)[:2], (grasp - eef)[:2]
        tol_across = PAD_HALF_WIDTH + 0.004
        excess = max(abs(err_block @ along[:2]) - clearance, abs(err_block @ across[:2]) - tol_across, 0.0)
        # hysteresis: a descent under way goes on through a little jitter, and whatever
        # the misalignment once the pads are past the block's top edge
        past_top = eef[2] < block_B[2] + BLOCK_HALF + PAD_BELOW_SITE - 0.002
        self.descending = excess <= (0.001 if self.descending else 0.0) or (self.descending and past_top)
        if gripper_on_block:  # a pad came down on the block: back up and try again
            self.backoff, self.descending = 3, False
        safe_z = block_B[2] + BLOCK_HALF + PAD_BELOW_SITE + 0.008  # pads above the block's top
        hover_z = max(grasp[2] + self.hover, safe_z)
        if self.backoff > 0:
            self.backoff -= 1
            height = hover_z
        elif not self.descending:
            # the pads stay above the block's top until aligned; higher when further away
            height = safe_z + (hover_z - safe_z) * min(excess / FUNNEL, 1.0)
        elif self.hesitate > 0 and eef[2] > safe_z - 0.005:
            height = safe_z  # a moment's hover over the block before going down
            if abs(eef[2] - safe_z) < 0.01:
                self.hesitate = min(self.hesitate - 1, self._slack(self.reserve))
        else:
            height = grasp[2]
        target = np.array([grasp[0], grasp[1], height])
        norm = TRANSIT_NORM if not self.descending else 1.0
        fine = np.linalg.norm(err_grasp) < 0.003 + 0.5 * clearance
        ready = self.descending and fine and eef[2] - grasp[2] < 0.006
        return grasp, target, norm, ready

    def _slack(self, steps_needed):
        return max(0, self.env.horizon - self.t - steps_needed)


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
        eef = np.asarray(obs["robot0_base_to_eef_pos"], float)
        R_eef = quat2mat(obs["robot0_base_to_eef_quat"])
        block = self.to_base(obs["block_pos"])
        block_R = self.rot_to_base(quat2mat(obs["block_quat"]))
        opening, d_opening = fingers(obs)
        fast = TRANSIT_NORM
        self.t += 1

        if self.phase in ("close", "lift"):
            # missed or dropped: the block is not between the fingers
            if np.linalg.norm(block - eef) > 0.03 or opening < 0.01:
                self.phase, self.hesitate = "reach", 0
        if self.phase == "reach":
            gripper = self.env.robots[0].gripper["right"]
            on_block = self.env.check_contact(gripper, self.env.block) and eef[2] > block[2] + 0.01
            grasp, target, norm, ready = self._reach_target(eef, block, block_R, R_eef, on_block)
            if ready and opening > 0.07:
                self.phase, self.n, self.hold = "close", 0, eef.copy()
                self.hold[2] = grasp[2]
            else:
                return within_unit_box(self.position_command(eef, target, self.gain, norm)), -1.0
        if self.phase == "close":
            self.n += 1
            settled = self.n >= 3 and abs(d_opening) < 5e-4
            if settled:
                self.close_pause = min(self.close_pause, self._slack(self.reserve - 8))
                if self.close_pause <= 0:
                    self.phase = "lift"
                self.close_pause -= 1
            if self.phase == "close":
                return within_unit_box(self.position_command(eef, self.hold, self.gain, 0.5)), 1.0
        # lift
        rest = self.to_base(np.array([0.0, 0.0, BLOCK_REST_Z]))[2]
        target = np.array([self.hold[0], self.hold[1], rest + self.lift_height - (block[2] - eef[2])])
        return within_unit_box(self.position_command(eef, target, self.gain, fast)), 1.0


__all__ = ["LiftExpert", "GraspMixin", "wrap_quarter", "yaw_of", "within_unit_box", "cube_extent", "fingers"]
