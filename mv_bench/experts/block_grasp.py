"""The top-down block grasp that the MVLift and MVStack experts share (``GraspMixin``):
the reach towards a grasp point through a hover point, down once the open fingers clear
the block (see ``mv_bench.experts.lift`` for the details)."""
from __future__ import annotations

import numpy as np

from mv_bench.experts.base import TRANSIT_NORM, wrap_quarter, yaw_of
from mv_bench.tasks.scene import BLOCK_HALF

#: half the distance between the open finger pads' inner faces (metres)
OPEN_PAD_HALF_GAP = 0.0384
#: half the pads' width across the closing axis (metres)
PAD_HALF_WIDTH = 0.008
#: grip site above the pads' lower edge (metres)
PAD_BELOW_SITE = 0.0045
#: horizontal error scale over which the descent blends from hover to grasp height (metres)
FUNNEL = 0.012
def cube_extent(rel_yaw: float) -> float:
    """Half-extent (metres) of a cube along an axis at ``rel_yaw`` to one of its faces."""
    a = abs(wrap_quarter(rel_yaw))
    return BLOCK_HALF * (np.cos(a) + np.sin(a))


class GraspMixin:
    """Shared reach-and-close logic of the block experts. Needs ``self.rng``, ``self.reserve``
    and the ``Expert`` helpers."""

    def _draw_grasp_style(self):
        r = self.rng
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
                self.hesitate = min(self.hesitate - 1, self.slack(self.reserve))
        else:
            height = grasp[2]
        target = np.array([grasp[0], grasp[1], height])
        norm = TRANSIT_NORM if not self.descending else 1.0
        fine = np.linalg.norm(err_grasp) < 0.003 + 0.5 * clearance
        ready = self.descending and fine and eef[2] - grasp[2] < 0.006
        return grasp, target, norm, ready


__all__ = ["GraspMixin", "cube_extent", "OPEN_PAD_HALF_GAP", "PAD_HALF_WIDTH", "PAD_BELOW_SITE", "FUNNEL"]
