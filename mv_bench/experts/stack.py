"""Scripted expert for MVStack: pick the blue block, carry it over the green one, set it
down, let go and back off.

Privileged inputs: both blocks' poses (``blue_block_*``/``green_block_*``, world frame) and
the base pose from the observation dict, and, to tell when blue has come to rest on
green, the env's contact test. Output: MVStack's 7-dim action (normalised translation and
rotation in B, gripper), via ``Expert.act``.

The hand always points straight down; its yaw is steered (rotation command about B's z)
to a target that changes smoothly. Phases, re-planned from the current state at every
step (so DART perturbations are corrected, not replayed):

``reach``
    MVLift's reach (``GraspMixin``: swoop towards a hover point over the grasp point,
    down once aligned within the finger clearance, perhaps a short hover first) while
    turning the hand so that the fingers face two of blue's sides, plus a small
    per-episode yaw offset. Which pair is chosen at the start: where green is near (the
    blocks may start 8 cm apart, and the open fingers reach about 5 cm from blue's
    centre), the pair whose closing axis points away from green, so that no finger comes
    down on green; otherwise the pair that needs the smaller turn. Gripper open.
``close``
    Hold still and close; wait for the fingers to stop, then ``close_pause`` more steps.
``carry``
    Lift blue; it moves sideways only once its bottom is above green's top by a margin
    (or it is still well clear of green), then goes over green at ``carry_clearance``
    above it, turning so that blue's sides line up with green's. Targets here are for
    the *block* (the hand's target is shifted by the block's offset in the hand), so a
    grasp that slipped is still placed right.
``lower``
    Once over green (within 4 mm of the spot, green's centre plus a small per-episode
    placement offset), set blue down slowly towards resting on green, until blue's bottom
    is less than ``drop_height`` (per episode, 4-12 mm) above green's top within 6 mm of
    the spot, or rests on it. Pushed more than 8 mm off the spot, it hovers 1 cm above
    green and re-centres.
``release``
    Hold still and open (blue drops the last few millimetres onto green) until the
    fingers have cleared blue's sides, then ``release_pause`` steps. Letting go a little
    above green, rather than on contact, makes the moment to open one an imitator can
    see: its estimate of blue's height need only be good to the drop height.
``retreat``
    Up and away by ``retreat_height``; MVEnv ends the episode after the 0.5 s hold.

Recovery: a block that leaves the hand (missed, dropped), or blue falling off green after
the release, sends the expert back to ``reach``.

Per-episode style, all from ``self.rng``: MVLift's (speed scale, gain, hover height, grasp
offsets and depth, hesitation, pause after closing) plus the grasp yaw offset, carry
clearance, placement offset and yaw, rotation gain, the drop height, the pause after
opening, and the retreat height.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from robosuite.utils.transform_utils import quat2mat

from mv_bench.experts.base import TRANSIT_NORM, Expert, finger_opening, within_unit_box, wrap_quarter, yaw_of
from mv_bench.experts.block_grasp import GraspMixin
from mv_bench.tasks.scene import BLOCK_HALF, START_EEF_R_B

#: fingers open enough to have let go of a 5 cm block (finger joint opening, metres)
RELEASED_OPENING = 0.07


def wrap_half(a):
    """An angle modulo a half turn, in [-pi/2, pi/2) (a parallel gripper's symmetry)."""
    return (a + np.pi / 2) % np.pi - np.pi / 2


def wrap_pi(a):
    """An angle in [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def rot_z(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hand_down(yaw: float) -> np.ndarray:
    """The hand pointing straight down with its x axis at ``yaw`` in B."""
    return rot_z(yaw - yaw_of(START_EEF_R_B)) @ START_EEF_R_B


class StackExpert(GraspMixin, Expert):
    """Scripted expert for MVStack (see the module docstring)."""

    def _reset(self, obs):
        self._draw_grasp_style()
        r = self.rng
        self.grasp_yaw_offset = float(r.uniform(-0.06, 0.06))
        self.carry_clearance = float(r.uniform(0.02, 0.04))
        self.place_offset = r.uniform(-0.003, 0.003, size=2)
        self.place_yaw_offset = float(r.uniform(-0.05, 0.05))
        self.rot_gain = float(r.uniform(1.2, 1.6))
        self.drop_height = float(r.uniform(0.004, 0.012))
        self.release_pause = int(r.integers(0, 3))
        self.retreat_height = float(r.uniform(0.06, 0.10))
        #: steps kept free of pauses for what follows the reach
        self.reserve = 45
        self.phase = "reach"
        self.hold = None
        hand_yaw = yaw_of(quat2mat(obs["robot0_base_to_eef_quat"]))
        self.hand_yaw_goal = hand_yaw
        self.grasp_side = self._choose_grasp_side(obs)
        # of the two hand yaws (a half turn apart) that close on those sides, the smaller
        # turn the wrist joint allows
        blue_yaw = yaw_of(self.rot_to_base(quat2mat(obs["blue_block_quat"])))
        want = wrap_half(blue_yaw + self.grasp_side * np.pi / 2 + self.grasp_yaw_offset - hand_yaw)
        self.hand_yaw_goal = hand_yaw + self._feasible_turn([want - np.pi, want, want + np.pi])
        self.blue_yaw_goal = None

    # --- helpers --------------------------------------------------------------------------
    def _turn(self, R_eef, yaw_goal):
        """Rotation command towards the hand pointing down at ``yaw_goal`` (at this episode's speed)."""
        return self.rotation_command(R_eef, hand_down(yaw_goal), gain=self.rot_gain, max_norm=self.speed)

    def _act(self, pos_cmd, rot_cmd, gripper):
        return within_unit_box(np.concatenate([pos_cmd, rot_cmd])), gripper

    def _block_target(self, eef, block, goal, norm):
        """Position command moving the hand so that ``block`` (held) goes to ``goal``."""
        return self.position_command(eef, eef + (goal - block), self.gain, norm)

    def _blue_on_green(self, blue, green) -> bool:
        face_gap = (blue[2] - BLOCK_HALF) - (green[2] + BLOCK_HALF)
        return (abs(face_gap) < 0.003 and np.linalg.norm(blue[:2] - green[:2]) < 2 * BLOCK_HALF
                and self.env.check_contact(self.env.blue, self.env.green))

    def _feasible_turn(self, turns, margin=0.25) -> float:
        """Of these hand turns about B's z (radians), the smallest that keeps the last arm
        joint (the wrist's roll, which turns the hand about its axis: about -1 rad of joint
        per rad of hand yaw when the hand points down) ``margin`` inside its limits; the
        least violating one if none does."""
        q7, lo, hi = self.wrist()
        lo, hi = lo + margin, hi - margin

        def violation(turn):
            q = q7 - turn
            return max(lo - q, q - hi, 0.0)

        return float(min(turns, key=lambda t: (violation(t), abs(t))))

    def _choose_grasp_side(self, obs) -> int:
        """Which pair of blue's sides the fingers close on: 0 (the pair facing blue's x
        axis) or 1. The open fingers reach about 5 cm from blue's centre along the closing
        axis, and green may be as close as 8 cm (centres): close across the line from blue
        to green where green is near, else on the pair that needs the smaller turn."""
        blue, green = self.to_base(obs["blue_block_pos"]), self.to_base(obs["green_block_pos"])
        blue_yaw = yaw_of(self.rot_to_base(quat2mat(obs["blue_block_quat"])))
        to_green = green[:2] - blue[:2]
        turn = [abs(wrap_half(blue_yaw + k * np.pi / 2 - self.hand_yaw_goal)) for k in (0, 1)]
        if np.linalg.norm(to_green) < 0.13:
            heading = np.arctan2(to_green[1], to_green[0])
            facing = [abs(np.cos(blue_yaw + k * np.pi / 2 - heading)) for k in (0, 1)]
            if abs(facing[0] - facing[1]) > 0.2:
                return int(np.argmin(facing))
        return int(np.argmin(turn))

    # --- the phases ---------------------------------------------------------------------------
    def _plan(self, obs):
        R_eef = quat2mat(obs["robot0_base_to_eef_quat"])
        s = SimpleNamespace(eef=np.asarray(obs["robot0_base_to_eef_pos"], float), R_eef=R_eef, hand_yaw=yaw_of(R_eef),
                            blue=self.to_base(obs["blue_block_pos"]), green=self.to_base(obs["green_block_pos"]),
                            blue_R=self.rot_to_base(quat2mat(obs["blue_block_quat"])))
        s.blue_yaw, s.green_yaw = yaw_of(s.blue_R), yaw_of(self.rot_to_base(quat2mat(obs["green_block_quat"])))
        s.opening, s.d_opening = finger_opening(obs)

        held = np.linalg.norm(s.blue - s.eef) < 0.03 and s.opening > 0.01
        if self.phase in ("close", "carry", "lower") and not held:
            self.phase, self.hesitate = "reach", 0
        fell_off = not self._blue_on_green(s.blue, s.green) and s.blue[2] < s.green[2] + BLOCK_HALF
        if self.phase in ("release", "retreat") and fell_off:
            self.phase, self.hesitate = "reach", 0  # pick it up again
        return self.run_phases(s)

    def _phase_reach(self, s):
        # the fingers face the pair of blue's sides chosen at the start (the fingers pass
        # beside green, not onto it), by the nearest half turn (continuous from the last
        # goal, so that it cannot flip)
        want = s.blue_yaw + self.grasp_side * np.pi / 2 + self.grasp_yaw_offset
        self.hand_yaw_goal += wrap_half(want - self.hand_yaw_goal)
        gripper = self.env.robots[0].gripper["right"]
        on_block = self.env.check_contact(gripper, self.env.blue) and s.eef[2] > s.blue[2] + 0.01
        grasp, target, norm, ready = self._reach_target(s.eef, s.blue, s.blue_R, s.R_eef, on_block)
        aligned = abs(wrap_pi(self.hand_yaw_goal - s.hand_yaw)) < 0.05
        if ready and aligned and s.opening > RELEASED_OPENING:
            self.phase, self.n, self.hold = "close", 0, s.eef.copy()
            self.hold[2] = grasp[2]
            return None
        return self._act(self.position_command(s.eef, target, self.gain, norm),
                         self._turn(s.R_eef, self.hand_yaw_goal), -1.0)

    def _phase_close(self, s):
        self.n += 1
        if self.n >= 3 and abs(s.d_opening) < 5e-4:
            self.close_pause = min(self.close_pause, self.slack(self.reserve - 8))
            if self.close_pause <= 0:
                self.phase = "carry"
                # blue's sides to line up with green's: the smallest quarter turn the
                # wrist joint allows, fixed now
                d = wrap_quarter(s.green_yaw + self.place_yaw_offset - s.blue_yaw)
                self.blue_yaw_goal = s.blue_yaw + self._feasible_turn([d - np.pi / 2, d, d + np.pi / 2])
                self.hold = s.blue.copy()
            self.close_pause -= 1
        if self.phase == "close":
            return self._act(self.position_command(s.eef, self.hold, self.gain, 0.5),
                             self._turn(s.R_eef, self.hand_yaw_goal), 1.0)
        return None

    def _in_hand(self, s):
        """With blue in the hand: the hand's yaw goal (blue's yaw is steered through the
        hand's), the placing spot over green and green's top face's height."""
        yaw_goal = s.hand_yaw + wrap_pi(self.blue_yaw_goal - s.blue_yaw)
        return yaw_goal, s.green[:2] + self.place_offset, s.green[2] + BLOCK_HALF

    def _phase_carry(self, s):
        yaw_goal, place, green_top = self._in_hand(s)
        blue, green = s.blue, s.green
        carry_z = green_top + BLOCK_HALF + self.carry_clearance
        clear_above = blue[2] - BLOCK_HALF > green_top + 0.008
        # well clear of green sideways (more than two half-diagonals), and off the table
        clear_beside = np.linalg.norm(blue[:2] - green[:2]) > 0.085 and blue[2] > self.hold[2] + 0.015
        xy = place if (clear_above or clear_beside) else blue[:2]
        goal = np.array([xy[0], xy[1], carry_z])
        over = np.linalg.norm(blue[:2] - place) < 0.004 and clear_above
        if over and abs(wrap_pi(s.blue_yaw - self.blue_yaw_goal)) < 0.08:
            self.phase, self.n = "lower", 0
            return None
        return self._act(self._block_target(s.eef, blue, goal, TRANSIT_NORM), self._turn(s.R_eef, yaw_goal), 1.0)

    def _phase_lower(self, s):
        yaw_goal, place, green_top = self._in_hand(s)
        off_centre = np.linalg.norm(s.blue[:2] - place)
        drop = (s.blue[2] - BLOCK_HALF) - green_top
        if off_centre < 0.006 and (drop < self.drop_height or self._blue_on_green(s.blue, s.green)):
            self.phase, self.n, self.hold = "release", 0, s.eef.copy()
            return None
        # set down, pressing 2 mm; pushed off centre, hover just above and re-centre
        down = green_top + BLOCK_HALF - (0.002 if off_centre < 0.006 else -0.01)
        goal = np.array([place[0], place[1], down])
        return self._act(self._block_target(s.eef, s.blue, goal, 0.7), self._turn(s.R_eef, yaw_goal), 1.0)

    def _phase_release(self, s):
        self.n += 1
        if self.n >= 2 and s.opening > RELEASED_OPENING:
            self.release_pause = min(self.release_pause, self.slack(10))
            if self.release_pause <= 0:
                self.phase = "retreat"
            self.release_pause -= 1
        if self.phase == "release":
            return self._act(self.position_command(s.eef, self.hold, self.gain, 0.5), np.zeros(3), -1.0)
        return None

    def _phase_retreat(self, s):
        target = self.hold + np.array([0.0, 0.0, self.retreat_height])
        return self._act(self.position_command(s.eef, target, self.gain, 1.0), np.zeros(3), -1.0)


__all__ = ["StackExpert"]
