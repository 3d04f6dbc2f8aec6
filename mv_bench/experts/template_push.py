"""Scripted expert for MVPush, the template task (``mv_bench.tasks.template_push``): push
the puck with the closed fingers along the line from the puck to the target disc.

Privileged inputs: the puck's pose (``block_pos``/``block_quat``, world frame) and the base
pose; the grip site in B (``robot0_base_to_eef_pos``). Output: MVPush's 4-dim action
(normalised translation in B, gripper always closed), via ``Expert.act``. The closed
fingers' size comes from ``closed_gripper_extent`` (``mv_bench.experts.base``).

Phases (re-planned from the current state at every step, so DART perturbations are
corrected rather than replayed):

``approach``
    Over to the staging point behind the puck (on the far side from the disc, on the line
    through both centres, ``standoff`` clear of the puck), at a height where the
    fingertips pass ``hover`` above the puck's top. Within 1 cm of it (horizontally), on
    to ``descend``, after hovering for ``hesitate`` steps.
``descend``
    Straight down at the staging point to the push height (fingertips ``PUSH_CLEARANCE``
    above the table); within 5 mm of it, on to ``push``.
``push``
    Along the line from the puck to the disc, re-derived from the puck's pose each step:
    the goal is the contact point behind the puck (the puck's extent along the line at
    its yaw plus the closed fingers' reach), moved ``LOOKAHEAD`` (or the way still to go)
    ahead, plus ``LATERAL_GAIN`` times the fingers' error across the line, at this
    episode's ``push_norm``. The puck off the line by more than ``MAX_LATERAL`` while
    further than ``NEAR`` from the disc (it turned away), the fingers in front of the
    puck, or up off the push height by more than 2 cm, go back to ``approach`` (up and
    round). The puck's centre within ``done_radius`` of the disc's, or past its closest
    approach within 0.8 of the disc's radius: on to ``retreat``.
``retreat``
    Straight up, off the puck, and hold there while MVEnv counts the success hold; the
    puck out of the disc again goes back to ``approach``.

Per-episode style, all from ``self.rng``: the base class's speed scale (0.6 to 1.0), a
proportional gain, the hover height, the standoff, the push speed, the hesitation and the
radius at which the push stops. The hesitation is cut short when the time left in the
horizon would not cover it (``reserve`` steps are kept for the push and the hold).
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from mv_bench.experts.base import TRANSIT_NORM, Expert, closed_gripper_extent, within_unit_box
from mv_bench.tasks.scene import TABLE_TOP_Z
from mv_bench.tasks.template_push import PUCK_HALF, PUCK_REST_Z, TARGET_RADIUS, TARGET_XY

#: fingertips above the table top while pushing (metres)
PUSH_CLEARANCE = 0.008
#: the puck's centre off the pushing line by more than this (metres): start over, unless
#: the puck is within ``NEAR`` of the disc's centre
MAX_LATERAL, NEAR = 0.025, 0.045
#: how far ahead of the contact point the push aims (metres), and the extra weight of the
#: pusher's error across the pushing line
LOOKAHEAD, LATERAL_GAIN = 0.05, 0.5


def support(lo, hi, u) -> float:
    """How far (metres) the box ``[lo, hi]`` (relative to a point) reaches along the unit
    vector ``u`` from that point."""
    return float(np.sum(np.maximum(np.asarray(lo) * u, np.asarray(hi) * u)))


def puck_extent(rel_yaw: float) -> float:
    """Half-extent (metres) of the square puck along a horizontal axis at ``rel_yaw``
    (radians) to one of its faces."""
    a = abs((rel_yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)
    return PUCK_HALF[0] * (np.cos(a) + np.sin(a))


class PushExpert(Expert):
    """Scripted expert for MVPush (see the module docstring)."""

    def _reset(self, obs):
        r = self.rng
        self.gain = float(r.uniform(10.0, 14.0))
        self.hover = float(r.uniform(0.02, 0.04))
        self.standoff = float(r.uniform(0.012, 0.02))
        self.push_norm = float(r.uniform(0.8, 1.2))
        self.done_radius = float(r.uniform(0.4, 0.6)) * TARGET_RADIUS
        self.hesitate = int(r.integers(0, 3))
        #: steps kept free of pauses for the push and the hold
        self.reserve = 40
        self.lo, self.hi = closed_gripper_extent(self.env)
        self.phase = "approach"

    def _plan(self, obs):
        puck_W = np.asarray(obs["block_pos"], float)
        quat = np.asarray(obs["block_quat"], float)  # xyzw; the puck only turns about z
        step = SimpleNamespace(eef=np.asarray(obs["robot0_base_to_eef_pos"], float), puck=self.to_base(puck_W),
                               target=self.to_base([*TARGET_XY, PUCK_REST_Z]),
                               left=float(np.linalg.norm(puck_W[:2] - TARGET_XY)))
        line = step.target[:2] - step.puck[:2]
        step.u = np.array([*(line / max(np.linalg.norm(line), 1e-9)), 0.0])  # push direction in B
        puck_yaw_B = 2.0 * np.arctan2(quat[2], quat[3]) - float(obs["base_pose"][3])
        step.reach = puck_extent(puck_yaw_B - np.arctan2(step.u[1], step.u[0])) + support(self.lo, self.hi, step.u)
        step.push_z = self.to_base([0.0, 0.0, TABLE_TOP_Z])[2] - self.lo[2] + PUSH_CLEARANCE
        return self.run_phases(step)

    def _move(self, s, goal, norm):
        """(arm command toward ``goal`` (B, metres) at most ``norm`` times the speed scale, gripper closed)."""
        return within_unit_box(self.position_command(s.eef, goal, self.gain, norm)), 1.0

    def _staging(self, s, z):
        """The staging point behind the puck at height ``z`` (B, metres)."""
        p = s.puck - s.u * (s.reach + self.standoff)
        return np.array([p[0], p[1], z])

    def _phase_approach(self, s):
        top_z = s.puck[2] + PUCK_HALF[2] - self.lo[2] + self.hover  # fingertips above the puck's top
        goal = self._staging(s, top_z)
        far = np.linalg.norm((goal - s.eef)[:2])
        if far > 0.05:
            goal[2] += 0.04  # higher while crossing over the puck
        elif far < 0.01:
            self.hesitate = min(self.hesitate, self.slack(self.reserve))
            if self.hesitate <= 0:
                self.phase = "descend"
                return None
            self.hesitate -= 1
        return self._move(s, goal, TRANSIT_NORM)

    def _phase_descend(self, s):
        goal = self._staging(s, s.push_z)
        if abs(s.eef[2] - s.push_z) < 0.005:
            self.phase, self.last_left = "push", np.inf
            return None
        if np.linalg.norm((goal - s.eef)[:2]) > 0.02:
            self.phase = "approach"
            return None
        return self._move(s, goal, 1.0)

    def _phase_push(self, s):
        behind = s.eef[:2] - s.puck[:2]
        lateral = abs(behind[0] * s.u[1] - behind[1] * s.u[0])
        passing = s.left < 0.8 * TARGET_RADIUS and s.left > self.last_left  # closest approach past
        self.last_left = s.left
        if s.left < self.done_radius or passing:
            self.phase = "retreat"
            return None
        # (near the disc the line's direction swings with every millimetre: no restart there)
        if (lateral > MAX_LATERAL and s.left > NEAR) or behind @ s.u[:2] > 0 or s.eef[2] > s.push_z + 0.02:
            self.phase = "approach"
            return None
        contact = s.puck - s.u * s.reach
        contact[2] = s.push_z
        # on the line behind the puck, aiming ahead by at most the way still to go
        err = (contact - s.eef)[:2]
        lateral_err = err - (err @ s.u[:2]) * s.u[:2]
        goal = contact.copy()
        goal[:2] += s.u[:2] * min(s.left, LOOKAHEAD) + LATERAL_GAIN * lateral_err
        return self._move(s, goal, self.push_norm)

    def _phase_retreat(self, s):
        if s.left > TARGET_RADIUS:
            self.phase = "approach"
            return None
        goal = np.array([s.eef[0], s.eef[1], s.push_z + 0.06]) - s.u * 0.02
        return self._move(s, goal, 0.6)


__all__ = ["PushExpert", "support", "puck_extent", "PUSH_CLEARANCE", "MAX_LATERAL", "NEAR", "LOOKAHEAD", "LATERAL_GAIN"]
