"""Scripted expert for MVPickAndInsert: grasp the peg near its top, carry it over the
fixed fixture and push it into the hole (0.4 mm radial clearance).

Privileged inputs: the peg's pose (``peg_pos``/``peg_quat``, world frame), the hole
(``hole_pos``, the hole axis at the fixture's top surface) and the base pose, from the
observation dict; the grip site pose in B (``robot0_base_to_eef_*``) and the finger
positions (``robot0_gripper_qpos_history``). Output: the task's 7-dim action (normalised
translation and rotation in B, gripper), via ``Expert.act``.

Everything is re-planned from the current state at every step (so DART perturbations are
corrected rather than replayed). Once the peg is held, the targets are for the *peg's
bottom* (the hand's target is shifted by the bottom's current offset from the grip site),
and the hand's rotation servos the peg's *axis* to vertical, so that a grasp that
slipped or pivoted is still inserted straight. Phases:

``reach``
    Towards the grasp point on the peg's axis, ``grasp_depth`` below its top, hovering
    ``hover`` above it until the hand is over it: the height target falls smoothly from
    the hover height to the grasp height as the horizontal error shrinks past
    ``REACH_DEADBAND`` (a swoop, not a stop-and-drop; the open fingers straddle the peg
    well within that). The expert may hover still over the peg for a moment first
    (``hesitate``). Gripper open; the hand keeps its start orientation (fingers straight
    down).
``close``
    Starts on the way down, ``close_early`` above the grasp height (the fingers take
    about six steps to close onto the peg); the hand goes on to the grasp point and
    holds there. Once the fingers have stopped on the peg, a further ``close_pause``
    steps (a person waits to feel the grip).
``carry``
    Lift the peg and carry its bottom over the hole, ``carry_clearance`` above the
    fixture's top while far from the hole, sinking to ``insert_hover`` above it as the
    peg comes over it; the hand's velocity is damped (it aims short of the target by
    ``LEAD`` times the distance it moved in the last step) so that it comes to rest over
    the hole rather than overshooting. Sideways motion waits until the peg has left the
    table, and the peg may not come over the fixture before its bottom clears the
    fixture's top.
``align``
    A slower lateral servo of the peg's bottom onto the hole axis at ``insert_hover``
    above the fixture's top, with integral action (a steady error, from the arm sagging
    under the peg or from the rim's friction, is not left standing). Once the bottom is
    within ``ALIGN_TOL`` of the axis and the peg within ``TILT_TOL`` of vertical (or,
    after ``ALIGN_PATIENCE`` steps, within ``SEARCH_TOL``: under action noise the error
    jitters by millimetres and is seldom that small), perhaps a short pause
    (``pre_insert_pause``), then ``insert``.
``insert``
    Down slowly (at most ``insert_speed``; the hand's target ``PUSH`` below the peg's
    bottom), still correcting the lateral error and the tilt from the peg's observed
    pose. A peg that lands on the rim is pressed lightly onto it while the lateral servo
    keeps working, which it does as a search: the hole catches the peg as its error
    passes within the clearance; while the error is over ``SEARCH_TOL`` the peg is held
    just above the rim (``RIM_HOVER``) instead, where the rim's friction does not hold it
    back, and over ``RIM_TOL`` the expert backs up to ``align``. Once the peg is in (its
    bottom ``ENTERED_DEPTH`` below the top), the hole guides it: faster (``deep_speed``)
    down to the bottom. The episode ends on success (the peg's bottom on the hole's
    bottom for 0.2 s).

Recovery: a peg that leaves the hand before it is in the hole (missed, dropped) sends the
expert back to ``reach`` (open).

Per-episode style, all from ``self.rng``: the base class's speed scale (0.6 to 1.0), a
proportional gain, the hover heights, the grasp height (15 to 30 mm below the peg's top,
give or take where the closing fingers meet it: the pads stay well above the fixture when
the peg is fully in, and well below the peg's top) and a small grasp offset, how early
the fingers start closing on the way down, the carry clearance, the insertion speeds,
and the pauses (over the peg before the grasp, after it, over the hole before the
descent). Pauses are cut short when the time left in the horizon would not cover them.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from robosuite.utils.transform_utils import quat2mat

from mv_bench.experts.base import TRANSIT_NORM, Expert, finger_opening, within_unit_box
from mv_bench.tasks.pick_and_insert import BLOCK_HALF, HOLE_DEPTH, PEG_HALF_LENGTH, PEG_RADIUS

#: horizontal error (m) of the peg's bottom within which the insertion starts
ALIGN_TOL = 0.0003
#: tilt (rad) of the peg's axis within which the insertion starts
TILT_TOL = 0.006
#: lateral error (m) of a peg resting on the rim (not in) that sends the expert back to align
RIM_TOL = 0.008
#: how far (m) below the peg's bottom the hand aims while inserting (the push)
PUSH = 0.006
#: horizontal error scale (m) over which the reach's height blends from hover to grasp
FUNNEL = 0.02
#: horizontal error (m) of the hand over the grasp point within which it goes straight down
REACH_DEADBAND = 0.006
#: align steps after which the insertion starts with the peg within SEARCH_TOL of the axis
#: (pressing lightly on the rim while the lateral servo keeps correcting: the hole catches
#: the peg as its error passes within the clearance)
ALIGN_PATIENCE = 6
SEARCH_TOL = 0.004
#: depth (m) of the peg's bottom below the fixture's top beyond which the peg is in the hole
ENTERED_DEPTH = 0.003
#: the push once in the hole (m below the peg's bottom)
DEEP_PUSH = 0.015
#: the height (m) of the peg's bottom above the rim while the insertion corrects a lateral
#: error over SEARCH_TOL
RIM_HOVER = 0.001
#: integral gain (per step) of the lateral servo while aligning and inserting, and the
#: integral's bound (m)
KI = 0.15
I_MAX = 0.006
#: horizontal error scale (m) over which the carry's height blends to the hover height
CARRY_FUNNEL = 0.03
#: fingers closed on the 30 mm peg: the finger opening (m) is above this while it is held
HELD_OPENING = 0.02
#: velocity damping of the peg servo: aim short of the target by this many times the
#: distance the peg's bottom moved in the last step
LEAD = 1.0


def tilt_command_axis(axis_B) -> np.ndarray:
    """Small-angle rotation (axis-angle, B) that turns the unit vector ``axis_B`` to B's z."""
    return np.cross(axis_B, np.array([0.0, 0.0, 1.0]))


class PickAndInsertExpert(Expert):
    """Scripted expert for MVPickAndInsert (see the module docstring)."""

    def _reset(self, obs):
        r = self.rng
        self.gain = float(r.uniform(10.0, 14.0))
        self.hover = float(r.uniform(0.05, 0.08))
        self.grasp_depth = float(r.uniform(0.015, 0.03))  # below the peg's top
        self.grasp_offset = r.uniform(-0.002, 0.002, size=2)
        self.carry_clearance = float(r.uniform(0.02, 0.035))  # peg bottom above the fixture top
        self.insert_hover = float(r.uniform(0.003, 0.006))  # peg bottom above the fixture top
        self.insert_speed = float(r.uniform(0.2, 0.3))
        self.deep_speed = float(r.uniform(0.4, 0.6))
        self.close_early = float(r.uniform(0.02, 0.035))
        self.hesitate = int(r.integers(0, 3))
        self.close_pause = int(r.integers(0, 3))
        self.pre_insert_pause = int(r.integers(0, 3))
        self.phase = "reach"
        self.n = 0
        self.last_bottom = None
        self.integral = np.zeros(2)
        self.R_goal = quat2mat(np.asarray(obs["robot0_base_to_eef_quat"], float))
        #: steps kept free of pauses for what follows
        self.reserve = {"reach": 60, "close": 45, "align": 18}

    # --- helpers --------------------------------------------------------------------------
    def _hand_rotation(self, R_eef):
        """Keep the fingers straight down with the start yaw."""
        return self.rotation_command(R_eef, self.R_goal, gain=1.0, max_norm=self.speed)

    def _peg_rotation(self, R_eef, axis):
        """Turn the hand so that the held peg's axis goes vertical (and the hand keeps its
        yaw about the vertical)."""
        hand = self.rotation_command(R_eef, self.R_goal, gain=1.0, max_norm=1.0)
        step_limit = self.env.robots[0].part_controllers["right"].output_max[3]
        cmd = tilt_command_axis(axis) / step_limit
        cmd[2] = hand[2]
        norm = np.linalg.norm(cmd)
        return cmd if norm <= self.speed else cmd * (self.speed / norm)

    def _command(self, pos, rot):
        return within_unit_box(np.concatenate([pos, rot]))

    # --- the phases ---------------------------------------------------------------------------
    def _plan(self, obs):
        s = SimpleNamespace(eef=np.asarray(obs["robot0_base_to_eef_pos"], float),
                            R_eef=quat2mat(np.asarray(obs["robot0_base_to_eef_quat"], float)),
                            peg=self.to_base(obs["peg_pos"]), hole_top=self.to_base(obs["hole_pos"]))
        axis = self.rot_to_base(quat2mat(np.asarray(obs["peg_quat"], float)))[:, 2]
        s.axis = -axis if axis[2] < 0 else axis
        s.top, s.bottom = s.peg + PEG_HALF_LENGTH * s.axis, s.peg - PEG_HALF_LENGTH * s.axis
        s.opening, s.d_opening = finger_opening(obs)
        s.grasp = s.top - self.grasp_depth * s.axis
        s.grasp[:2] += self.grasp_offset
        # held: the grip site on the peg's axis, in its upper half, the fingers on it
        rel = s.eef - s.peg
        along = rel @ s.axis
        held = (np.linalg.norm(rel - along * s.axis) < 0.01 and 0.0 < along < PEG_HALF_LENGTH
                and s.opening > HELD_OPENING)
        in_hole = (np.linalg.norm((s.bottom - s.hole_top)[:2]) < 0.002
                   and s.bottom[2] < s.hole_top[2] - ENTERED_DEPTH)
        if self.phase in ("carry", "align", "insert") and not held and not in_hole:
            # missed or dropped: open and go back for it
            self.phase, self.hesitate, self.last_bottom = "reach", 0, None
        return self.run_phases(s)

    def _phase_reach(self, s):
        err = np.linalg.norm((s.grasp - s.eef)[:2])
        # the open fingers straddle the peg within REACH_DEADBAND: no need to wait for a
        # perfect alignment before going down
        height = s.grasp[2] + self.hover * np.clip((err - REACH_DEADBAND) / FUNNEL, 0.0, 1.0)
        norm = TRANSIT_NORM if err > 0.01 else 1.0
        if self.hesitate > 0 and err < REACH_DEADBAND:
            # hover over the peg a moment, the pads above its top
            height = max(height, s.top[2] + 0.02)
            if abs(s.eef[2] - height) < 0.01:
                self.hesitate = min(self.hesitate - 1, self.slack(self.reserve["reach"]))
        target = np.array([s.grasp[0], s.grasp[1], height])
        # the fingers take a few steps to close onto the peg: start closing on the way
        # down, once the pads are around the peg
        if self.hesitate <= 0 and err < 0.004 and s.eef[2] - s.grasp[2] < self.close_early and s.opening > 0.06:
            self.phase, self.n = "close", 0
            return None
        return self._command(self.position_command(s.eef, target, self.gain, norm), self._hand_rotation(s.R_eef)), -1.0

    def _phase_close(self, s):
        self.n += 1
        if self.n >= 2 and abs(s.d_opening) < 1.5e-3 and s.opening < 0.04:
            self.close_pause = min(self.close_pause, self.slack(self.reserve["close"]))
            if self.close_pause <= 0:
                self.phase = "carry"
            self.close_pause -= 1
        if self.phase == "close":
            pos = self.position_command(s.eef, s.grasp, self.gain, 0.6)
            return self._command(pos, self._hand_rotation(s.R_eef)), 1.0
        return None

    def _peg_motion(self, s):
        """Once per step, from the carry on: the peg's bottom's velocity ``s.vel`` (m per
        step; the servos aim short of the target by the distance the arm will coast, to
        come to rest on it without overshooting) and its lateral error from the hole axis
        (``s.lateral``, ``s.dist``)."""
        if not hasattr(s, "vel"):
            s.vel = np.zeros(3) if self.last_bottom is None else s.bottom - self.last_bottom
            self.last_bottom = s.bottom
            s.lateral = (s.hole_top - s.bottom)[:2]
            s.dist = np.linalg.norm(s.lateral)

    def _aim(self, s):
        """Once per step, while aligning and inserting: the lateral servo's aim point, the
        hole axis shifted by the integral of the lateral error (a peg pressed on the rim,
        or an arm sagging under a steady load, has a steady error that the proportional
        servo alone leaves)."""
        if not hasattr(s, "aim"):
            self.integral = self.integral + KI * s.lateral
            n = np.linalg.norm(self.integral)
            if n > I_MAX:
                self.integral *= I_MAX / n
            s.aim = s.hole_top[:2] + self.integral
        return s.aim

    def _phase_carry(self, s):
        self._peg_motion(s)
        bottom, fixture_top = s.bottom, s.hole_top[2]
        height = fixture_top + self.insert_hover + (self.carry_clearance - self.insert_hover) * min(
            s.dist / CARRY_FUNNEL, 1.0)
        # up at full speed; sideways only once off the table, and not over the fixture
        # before the peg's bottom has cleared its top
        up = self.position_command(s.eef[2:], s.eef[2:] + (height - bottom[2]), self.gain, 1.0)
        zone = BLOCK_HALF * np.sqrt(2) + PEG_RADIUS + 0.005
        gate = np.clip((bottom[2] - (fixture_top - HOLE_DEPTH) - 0.008) / 0.012, 0.0, 1.0)
        if bottom[2] < fixture_top + 0.003 and s.dist > zone - 0.005:
            # beside the fixture and below its top: up first
            gate = min(gate, np.clip((s.dist - zone) / 0.03, 0.0, 1.0))
        side = self.position_command(bottom[:2] + LEAD * s.vel[:2], s.hole_top[:2], self.gain, TRANSIT_NORM * gate)
        pos = np.clip(np.concatenate([side, up]), -1.0, 1.0)
        if s.dist < 0.004 and abs(bottom[2] - height) < 0.006:
            self.phase, self.n = "align", 0
            return None
        return self._command(pos, self._peg_rotation(s.R_eef, s.axis)), 1.0

    def _phase_align(self, s):
        self._peg_motion(s)
        aim = self._aim(s)
        self.n += 1
        goal = np.array([aim[0], aim[1], s.hole_top[2] + self.insert_hover])
        pos = self.position_command(s.bottom + LEAD * s.vel, goal, self.gain, 0.5)
        tilt = np.linalg.norm(tilt_command_axis(s.axis))
        if (s.dist < ALIGN_TOL and tilt < TILT_TOL) or (self.n >= ALIGN_PATIENCE and s.dist < SEARCH_TOL):
            # (the pause is a hover over the hole, the servo still working)
            self.pre_insert_pause = min(self.pre_insert_pause, self.slack(self.reserve["align"]))
            if self.pre_insert_pause <= 0:
                self.phase = "insert"
            self.pre_insert_pause -= 1
        if self.phase == "align":
            return self._command(pos, self._peg_rotation(s.R_eef, s.axis)), 1.0
        return None

    def _phase_insert(self, s):
        self._peg_motion(s)
        aim = self._aim(s)
        bottom, hole_top = s.bottom, s.hole_top
        entered = bottom[2] < hole_top[2] - ENTERED_DEPTH
        if not entered and s.dist > RIM_TOL:
            self.phase = "align"  # well off: back up and re-align (from the next step)
        if entered:
            # in the hole, which guides it: faster, down to the bottom
            z_goal, vmax = bottom[2] - DEEP_PUSH, self.deep_speed
        elif s.dist < SEARCH_TOL:
            z_goal, vmax = bottom[2] - PUSH, self.insert_speed
        else:
            # off the axis: just above the rim, where the lateral servo is not held by the
            # rim's friction
            z_goal, vmax = hole_top[2] + RIM_HOVER, self.insert_speed
        goal = np.array([aim[0], aim[1], z_goal])
        pos = self.position_command(bottom + LEAD * s.vel, goal, self.gain, 1.0)
        pos[2] = max(pos[2], -vmax)
        return self._command(pos, self._peg_rotation(s.R_eef, s.axis)), 1.0


__all__ = ["PickAndInsertExpert"]
