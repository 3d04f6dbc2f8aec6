"""Scripted expert for MVDoor: take the door's handle from above and pull it round the
hinge's arc, turning the hand with the door, to the episode's goal angle (105 to 115 deg,
beyond the task's 90 deg), then hold it there while the success hold runs out.

The phases and the per-episode style are ``mv_bench.experts.handle``'s; the door adds its
kinematics: the joint value is ``door_angle`` (radians, 0 closed), the front's inward
normal turns with the door (yaw = angle), and the target while pulling is the handle's
position ``lead`` (10 to 14 deg) further round the arc than the door is now
(``MVDoor.door.handle_pos``). ``mode="grasp"`` (the default, the paper's DoorSim) closes
the fingers across the bar; ``mode="hook"`` (the paper's DoorReal) pulls with the closed
fingers in the gap behind it. ``docs/experts.md`` lists its success rates and episode
lengths (``benchmarks/expert_success.py``).
"""
from __future__ import annotations

import numpy as np

from mv_bench.experts.handle import HandleExpert
from mv_bench.tasks.door import DOOR


class DoorExpert(HandleExpert):
    """Scripted expert for MVDoor (see the module docstring)."""

    def joint_value(self, obs) -> float:
        return float(np.ravel(obs["door_angle"])[0])

    def front_yaw(self, q: float) -> float:
        return q

    def handle_at(self, q: float) -> np.ndarray:
        return DOOR.handle_pos(q)

    def _draw_pull(self, rng):
        lead = np.deg2rad(rng.uniform(10.0, 14.0))
        goal = min(np.deg2rad(rng.uniform(105.0, 115.0)), DOOR.angle_max - np.deg2rad(5.0))
        return float(lead), float(goal)


__all__ = ["DoorExpert"]
