"""Scripted experts: demonstrators with privileged access to the simulator.

An expert reads object and handle poses from the env (privileged state, never a policy
input) and outputs the same actions a policy would: end-effector velocity commands in the
base frame B, normalised to [-1, 1], plus the gripper (-1 open, +1 closed).

To look like a careful human rather than a planner, each episode draws a speed scale and
short pauses from the expert's generator, and every motion is a smooth approach (a
proportional command, saturated, then eased near the target) rather than a straight-line
plan. Optional DART-style noise (Laskey et al. 2017) perturbs the *executed* action while
the *clean* action is what a dataset records, which widens the states the data covers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DARTNoise:
    """Gaussian noise on the executed action (normalised units), gripper excluded.

    ``sigma``: standard deviation per arm action dimension. ``prob``: the probability that
    a given step is perturbed at all."""

    sigma: float = 0.1
    prob: float = 1.0


class Expert:
    """Base class of the scripted experts.

    Subclasses implement ``_plan(obs) -> (arm_command, gripper)`` where ``arm_command`` is
    the normalised arm action (3 or 6 dims). ``act`` adds the style and the noise.

    Args:
        env: the mv_bench env the expert acts in (privileged access).
        rng: the expert's own generator (per-episode style, DART noise).
        noise: optional ``DARTNoise``.
    """

    def __init__(self, env, rng: np.random.Generator, noise: DARTNoise | None = None):
        self.env = env
        self.rng = rng
        self.noise = noise
        self.action_dim = env.action_dim
        self.speed = 1.0

    def reset(self, obs) -> None:
        """Start an episode: draw this episode's speed scale (0.6 to 1.0 of full speed)."""
        self.speed = float(self.rng.uniform(0.6, 1.0))
        self._reset(obs)

    def _reset(self, obs) -> None:
        """Per-task episode start (phase machine, waypoints)."""

    def act(self, obs):
        """(executed action, clean action) for this step."""
        arm, gripper = self._plan(obs)
        clean = np.concatenate([np.clip(arm, -1.0, 1.0), [gripper]])
        executed = clean
        if self.noise is not None and self.rng.random() < self.noise.prob:
            executed = clean.copy()
            executed[:-1] = np.clip(clean[:-1] + self.rng.normal(0.0, self.noise.sigma, clean.size - 1), -1.0, 1.0)
        return executed, clean

    def _plan(self, obs):
        raise NotImplementedError

    # --- helpers for subclasses -------------------------------------------------------
    def to_base(self, p_world) -> np.ndarray:
        """A world point in the base frame B (metres)."""
        T_WB = self.env.base_to_world()
        return T_WB[:3, :3].T @ (np.asarray(p_world, float) - T_WB[:3, 3])

    def rot_to_base(self, R_world) -> np.ndarray:
        """A world rotation matrix expressed in B."""
        return self.env.base_to_world()[:3, :3].T @ np.asarray(R_world, float)

    def position_command(self, eef_B, target_B, gain=12.0, max_norm=1.0) -> np.ndarray:
        """Normalised translation command toward ``target_B``: proportional to the error
        (in units of the controller's per-step limit), saturated at ``max_norm`` times
        this episode's speed scale."""
        step_limit = self.env.robots[0].part_controllers["right"].output_max[0]  # metres per control step
        cmd = (np.asarray(target_B) - np.asarray(eef_B)) / step_limit * (gain / 10.0)
        limit = max_norm * self.speed
        norm = np.linalg.norm(cmd)
        return cmd if norm <= limit else cmd * (limit / norm)

    def rotation_command(self, R_B, target_R_B, gain=1.0, max_norm=1.0) -> np.ndarray:
        """Normalised rotation command (axis-angle, in B) turning ``R_B`` toward ``target_R_B``."""
        step_limit = self.env.robots[0].part_controllers["right"].output_max[3]  # radians per control step
        err = 0.5 * sum(np.cross(R_B[:, i], target_R_B[:, i]) for i in range(3))
        cmd = err / step_limit * gain
        norm = np.linalg.norm(cmd)
        return cmd if norm <= max_norm else cmd * (max_norm / norm)
