"""Scripted expert for MVDrawer: take the drawer's handle from above and pull it straight
out along the slide to the end stop, then hold it there while the success hold runs out.

The phases and the per-episode style are ``mv_bench.experts.handle``'s; the drawer adds
its kinematics: the joint value is ``drawer_opening`` (metres, 0 closed), the front does
not turn (yaw 0: its inward normal is world +x), and the target while pulling is the
handle's position ``lead`` (4 to 6 cm) further out than the drawer is now
(``MVDrawer.drawer.handle_pos``), up to a goal 0.5 to 1.5 cm beyond the end stop, so that
the hand keeps the drawer against the stop. ``mode="grasp"`` (the default) closes the
fingers across the bar; ``mode="hook"`` (the paper's DrawerReal) pulls with the closed
fingers in the gap behind it. ``docs/experts.md`` lists its success rates and episode
lengths (``benchmarks/expert_success.py``).
"""
from __future__ import annotations

import numpy as np

from mv_bench.experts.handle import HandleExpert
from mv_bench.tasks.drawer import DRAWER


class DrawerExpert(HandleExpert):
    """Scripted expert for MVDrawer (see the module docstring)."""

    def joint_value(self, obs) -> float:
        return float(np.ravel(obs["drawer_opening"])[0])

    def front_yaw(self, q: float) -> float:
        return 0.0

    def handle_at(self, q: float) -> np.ndarray:
        return DRAWER.handle_pos(q)

    def _draw_pull(self, rng):
        return float(rng.uniform(0.04, 0.06)), float(DRAWER.travel + rng.uniform(0.005, 0.015))


__all__ = ["DrawerExpert"]
