"""Shared logic of the cabinet experts (MVDoor, MVDrawer): take the orange pull handle from
above and pull the front open along its path (the door's arc, the drawer's line).

Privileged inputs, from the observation dict: ``handle_pos`` (the bar's centre, world
frame), the task's joint value (``door_angle`` / ``drawer_opening``) and ``base_pose``
(through ``Expert.to_base``); the grip-site pose in B (``robot0_base_to_eef_pos/quat``)
and the finger positions (``robot0_gripper_qpos_history``). Output: the 7-dim OSC_POSE
action (normalised translation and rotation in B, gripper), via ``Expert.act``.

Geometry (``mv_bench.tasks.cabinet``): the bar is horizontal, along the front's width,
``HANDLE_STANDOFF`` out from the front's face and ``HANDLE_BELOW_TOP`` below its top edge,
with a 6.5 cm gap behind it. The hand points straight down. In ``mode="grasp"`` the
fingers close across the bar (along the front's normal): one open finger goes down the
gap, the other outside the bar. In ``mode="hook"`` the closed fingers lie along the bar
and go down into the gap, and pull on the bar's back.

Phases (re-planned from the current state at every step, so DART perturbations are
corrected rather than replayed; ``self.phase`` names the current one):

``approach``
    To the pre-grasp point: this episode's grasp point on the bar raised by ``above``
    (5 to 9 cm) and moved ``approach_out`` (0 to 2 cm) towards the robot, turning the
    hand to the grasp orientation on the way; gripper open (grasp) or closed (hook). A
    parallel gripper takes the bar either way round (hand yaw ``+ 0`` or ``+ pi``): the
    expert takes the one that keeps the arm's last (wrist) joint furthest from its
    limits over the turn to the grasp and, for the door, the turn with the door while
    pulling. Once there (and, for a grasp, with the fingers open wide enough to straddle
    the bar), the expert may hover for a moment (``hesitate``, 0 to 2 steps). Should
    ``approach`` or ``descend`` make no progress for ``STALL_STEPS`` steps (2 s), it
    tries the other way round.
``descend``
    Down onto the grasp point, the height target falling smoothly as the horizontal error
    shrinks (a swoop in and down, not a stop-and-drop); a horizontal error beyond the
    fingers' clearance (a DART push, say) raises the target again so that a finger never
    comes down on the bar.
``close``
    Hold the hand at the grasp point and close (grasp), or just settle (hook): wait until
    the fingers have stopped moving, then a further ``grip_pause`` steps (0 to 3; a person
    waits to feel the grip). Fingers shut on nothing (a miss) send it back to ``approach``.
``pull``
    Move the grasp point along the front's path to a point ``lead`` ahead of the front's
    current joint value (closed loop: the target follows the front, not the clock),
    turning the hand with the front, up to the episode's goal (beyond the task's success
    threshold); the speed ramps up over the first few steps. If the hand is no longer at
    the handle (slipped off, pushed away) it lets go and goes back to ``approach``.
``hold``
    At the goal: keep the handle there until the success hold ends the episode.

Per-episode style, all from ``self.rng``: the base class's speed scale (0.6 to 1.0), a
proportional gain, the pre-grasp height and stand-off, the grasp point (along the bar,
depth and distance from the bar's axis, each within the fingers' clearance), a small
hand-yaw misalignment, the pauses, the pull's lead, ramp and goal. Pauses are cut short
when the time left in the horizon would not cover them.
"""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from robosuite.utils.transform_utils import quat2mat

from mv_bench.experts.base import DARTNoise, Expert, finger_opening, within_unit_box
from mv_bench.tasks.cabinet import FRONT_T, HANDLE_BAR_RADIUS, HANDLE_STANDOFF

#: transit speed: the norm of the normalised translation command at speed scale 1
#: (``Expert.position_command`` multiplies it by the episode's speed scale); a little
#: below the table experts' ``base.TRANSIT_NORM``, the hand turning as it goes
TRANSIT_NORM = 1.6
#: pull speed (same units)
PULL_NORM = 1.7
#: rotation speed: the norm of the normalised rotation command
ROT_NORM = 1.0
#: middle of the gap between the bar and the front, from the bar's axis (metres)
GAP_MIDDLE = HANDLE_BAR_RADIUS + (HANDLE_STANDOFF - HANDLE_BAR_RADIUS - FRONT_T / 2) / 2
#: steps in ``approach`` or ``descend`` without getting 2 mm nearer the target after which
#: the expert gives up on that way of taking the bar and tries the other way round
STALL_STEPS = 20
#: the grip site within this of the grasp point (metres) ends ``descend``
GRASP_TOL = 0.009
#: horizontal error (metres) beyond which ``descend``'s height target starts to rise, and
#: the further error over which it rises to the pre-grasp height
FUNNEL_START, FUNNEL = 0.01, 0.015
#: finger opening (metres) above which an open hand straddles the bar
OPEN_ENOUGH = 0.06
#: finger opening (metres) below which closed fingers hold nothing (the bar is 2 cm thick)
CLOSED_ON_NOTHING = 0.008


def topdown_grasp_R(yaw: float) -> np.ndarray:
    """World rotation of the grip site pointing straight down (site z = -world z) with
    its x axis (the fingers' closing axis) horizontal at ``yaw``."""
    x = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return np.stack([x, np.cross(z, x), z], axis=1)


def rotation_error(R, target_R) -> float:
    """Angle (radians) between two rotation matrices."""
    c = (np.trace(np.asarray(R).T @ np.asarray(target_R)) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


class HandleExpert(Expert):
    """Take a cabinet front's handle from above and pull it along the front's path (see
    the module docstring).

    Subclasses give the front's kinematics: ``joint_value(obs)``, ``front_yaw(q)`` (the
    yaw of the front's inward normal, world frame), ``handle_at(q)`` (the world position of
    the bar's centre at joint value ``q``), and ``_draw_pull(rng)`` (this episode's lead
    and goal joint values).

    Args:
        env, rng, noise: as ``Expert``.
        mode: ``"grasp"`` (close the fingers across the bar) or ``"hook"`` (closed
            fingers in the gap behind the bar).
    """

    def __init__(self, env, rng: np.random.Generator, noise: DARTNoise | None = None, mode: str = "grasp"):
        if mode not in ("grasp", "hook"):
            raise ValueError(f"mode must be 'grasp' or 'hook', got {mode!r}")
        super().__init__(env, rng, noise)
        self.mode = mode
        self.phase = "approach"

    # --- the front's kinematics (subclasses) ------------------------------------------------
    def joint_value(self, obs) -> float:
        raise NotImplementedError

    def front_yaw(self, q: float) -> float:
        raise NotImplementedError

    def handle_at(self, q: float) -> np.ndarray:
        raise NotImplementedError

    def _draw_pull(self, rng) -> tuple:
        """(lead, goal) joint values for this episode."""
        raise NotImplementedError

    # --- episode style ------------------------------------------------------------------------
    def _reset(self, obs):
        r = self.rng
        self._enter("approach")
        self.gain = float(r.uniform(10.0, 14.0))
        self.above = float(r.uniform(0.05, 0.09))
        self.approach_out = float(r.uniform(0.0, 0.02))
        if self.mode == "grasp":
            # along the bar (pads 16 mm wide, posts 4.2 cm from the centre), from the bar's
            # axis (an open pad clears it by 2.8 cm either way) and below its axis
            self.along = float(r.uniform(-0.02, 0.02))
            self.out = float(r.uniform(-0.002, 0.008))
            self.dz = float(r.uniform(-0.008, 0.0))
            self.hand_yaw = float(r.uniform(-0.06, 0.06))
        else:
            # closed fingers (about 4 cm along the bar) in the middle of the gap
            self.along = float(r.uniform(-0.008, 0.008))
            self.out = -GAP_MIDDLE + float(r.uniform(-0.004, 0.004))
            self.dz = float(r.uniform(-0.018, -0.008))
            self.hand_yaw = float(r.uniform(-0.05, 0.05)) + np.pi / 2
        self.hesitate = int(r.integers(0, 3))
        self.grip_pause = int(r.integers(0, 4))
        self.ramp = int(r.integers(2, 5))
        self.lead, self.goal = self._draw_pull(r)
        self.grip = -1.0 if self.mode == "grasp" else 1.0
        self.flip = self._choose_flip(obs)

    # --- geometry -------------------------------------------------------------------------------
    def grasp_point(self, handle, yaw) -> np.ndarray:
        """World grasp point for the bar's centre at ``handle`` on a front at ``yaw``."""
        n_out = -np.array([np.cos(yaw), np.sin(yaw), 0.0])
        along = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        return np.asarray(handle, float) + self.out * n_out + self.along * along + np.array([0.0, 0.0, self.dz])

    def hand_R_B(self, yaw) -> np.ndarray:
        return self.rot_to_base(topdown_grasp_R(yaw + self.hand_yaw + self.flip))

    def _choose_flip(self, obs) -> float:
        """Which way round to take the bar (0 or pi about the vertical: a parallel gripper
        grips either way): the one that keeps the wrist's last joint furthest from its
        limits over the turn to the grasp and the turn with the front while pulling.
        With the hand pointing down, a turn of the hand by +a about the world's vertical
        is a turn of that joint by about -a."""
        j7, lo, hi = self.wrist()
        R = self.env.base_to_world()[:3, :3] @ quat2mat(np.asarray(obs["robot0_base_to_eef_quat"], float))
        hand_yaw_now = np.arctan2(R[1, 0], R[0, 0])
        q = self.joint_value(obs)
        pull_turn = self.front_yaw(self.goal) - self.front_yaw(q)
        best, best_margin = 0.0, -np.inf
        for flip in (0.0, np.pi):
            turn = (self.front_yaw(q) + self.hand_yaw + flip - hand_yaw_now + np.pi) % (2 * np.pi) - np.pi
            at_grasp = j7 - turn
            path = (j7, at_grasp, at_grasp - pull_turn)
            margin = min(hi - max(path), min(path) - lo)
            if margin > best_margin:
                best, best_margin = flip, margin
        return best

    def _command(self, eef, R, target_B, target_R_B, max_norm):
        pos = self.position_command(eef, target_B, self.gain, max_norm)
        rot = self.rotation_command(R, target_R_B, 1.0, ROT_NORM)
        return np.concatenate([within_unit_box(pos), rot])

    # --- the phase machine ----------------------------------------------------------------------
    def _enter(self, phase):
        self.phase, self.n, self.k, self.best = phase, 0, 0, np.inf

    def _stalled(self, err) -> bool:
        """Whether ``err`` (the current phase's distance to its target) has failed to
        improve by 2 mm for ``STALL_STEPS`` steps."""
        if err < self.best - 0.002:
            self.best, self.k = err, 0
        else:
            self.k += 1
        return self.k > STALL_STEPS

    def _restart(self, obs):
        """Let go (grasp) and go back to ``approach``, choosing afresh which way round."""
        self._enter("approach")
        self.grip = -1.0 if self.mode == "grasp" else 1.0
        self.hesitate = 0
        self.flip = self._choose_flip(obs)

    def _plan(self, obs):
        s = SimpleNamespace(eef=np.asarray(obs["robot0_base_to_eef_pos"], float),
                            R=quat2mat(np.asarray(obs["robot0_base_to_eef_quat"], float)),
                            q=self.joint_value(obs), handle=np.asarray(obs["handle_pos"], float), obs=obs)
        s.yaw = self.front_yaw(s.q)
        s.grasp_B = self.to_base(self.grasp_point(s.handle, s.yaw))
        s.target_R = self.hand_R_B(s.yaw)
        s.rot_err = rotation_error(s.R, s.target_R)
        s.opening, s.d_opening = finger_opening(obs)
        if self.phase in ("pull", "hold"):
            # the hand must stay at the handle: else let go and start again
            if np.linalg.norm(s.grasp_B - s.eef) > (0.035 if self.mode == "grasp" else 0.045):
                self._restart(obs)
        return self.run_phases(s)

    def _to(self, s, target_B, max_norm=TRANSIT_NORM):
        """This step's command towards ``target_B`` with the hand turning to the grasp
        orientation (``position_command`` applies the episode's speed scale)."""
        return self._command(s.eef, s.R, target_B, s.target_R, max_norm)

    def _phase_approach(self, s):
        n_out = -np.array([np.cos(s.yaw), np.sin(s.yaw), 0.0])
        pre = self.to_base(self.grasp_point(s.handle, s.yaw) + self.approach_out * n_out
                           + np.array([0.0, 0.0, self.above]))
        err = np.linalg.norm(pre - s.eef)
        if err < 0.015 and s.rot_err < 0.15 and (self.mode == "hook" or s.opening > OPEN_ENOUGH):
            if self.hesitate > 0:
                self.hesitate = min(self.hesitate - 1, self.slack(40))
            else:
                self._enter("descend")
                return None
        elif self._stalled(err + 0.05 * s.rot_err):
            # no progress (an arm limit, say): take the bar the other way round
            self._enter("approach")
            self.flip = np.pi - self.flip
        return self._to(s, pre), self.grip

    def _phase_descend(self, s):
        h_err = np.linalg.norm((s.grasp_B - s.eef)[:2])
        rise = float(np.clip((h_err - FUNNEL_START) / FUNNEL, 0.0, 1.0))
        target = s.grasp_B + np.array([0.0, 0.0, self.above * rise])
        err = np.linalg.norm(s.grasp_B - s.eef)
        if err < GRASP_TOL and s.rot_err < 0.12:
            self._enter("close")
            self.grip = 1.0
            return None
        if self._stalled(err + 0.05 * s.rot_err):
            self._enter("approach")
            self.flip = np.pi - self.flip
            return self._to(s, target + np.array([0.0, 0.0, self.above])), self.grip
        return self._to(s, target), self.grip

    def _phase_close(self, s):
        self.n += 1
        if self.n >= 3 and abs(s.d_opening) < 5e-4:
            if self.mode == "grasp" and s.opening < CLOSED_ON_NOTHING:  # missed the bar
                self._restart(s.obs)
                return self._to(s, s.grasp_B + np.array([0.0, 0.0, self.above])), -1.0
            self.grip_pause = min(self.grip_pause, self.slack(30))
            if self.grip_pause <= 0:
                self._enter("pull")
            self.grip_pause -= 1
        if self.phase == "close":
            return self._to(s, s.grasp_B, 0.5), self.grip
        return None

    def _phase_pull(self, s):
        """``pull`` and ``hold``: the grasp point ``lead`` ahead of the front, up to the goal."""
        self.n += 1
        q = s.q
        ahead = q if q >= self.goal else min(q + self.lead, self.goal)
        self.phase = "hold" if q >= self.goal - 0.25 * self.lead else "pull"
        yaw_ahead = self.front_yaw(ahead)
        target = self.to_base(self.grasp_point(self.handle_at(ahead), yaw_ahead))
        ramp = min(1.0, self.n / self.ramp)
        return self._command(s.eef, s.R, target, self.hand_R_B(yaw_ahead), PULL_NORM * ramp), 1.0

    _phase_hold = _phase_pull


__all__ = ["HandleExpert", "topdown_grasp_R", "rotation_error", "TRANSIT_NORM", "PULL_NORM", "GAP_MIDDLE"]
