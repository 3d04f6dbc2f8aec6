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
from types import SimpleNamespace

import mujoco
import numpy as np

from mv_bench.tasks.arm_ik import orientation_error

#: transit speed: the norm of the normalised translation command at speed scale 1 (all
#: axes at most 1 after ``within_unit_box``): the OSC realises only part of a commanded
#: step per control step, so a norm-1 cap at the slowest speed scale would not cross the
#: workspace within a table task's horizon
TRANSIT_NORM = 1.7


def within_unit_box(cmd) -> np.ndarray:
    """Scale a command so that no component exceeds 1 (keeps its direction, unlike clipping)."""
    cmd = np.asarray(cmd, float)
    m = np.abs(cmd).max() if cmd.size else 0.0
    return cmd / m if m > 1.0 else cmd


def finger_opening(obs):
    """(finger opening now, change over the last control step), metres."""
    h = np.asarray(obs["robot0_gripper_qpos_history"], float)
    now, prev = h[0] - h[1], h[2] - h[3]
    return now, now - prev


def yaw_of(R) -> float:
    """Yaw (about z) of a rotation matrix's x axis."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


def wrap_quarter(a):
    """An angle modulo a quarter turn, in [-pi/4, pi/4) (a cube's yaw symmetry)."""
    return (a + np.pi / 4) % (np.pi / 2) - np.pi / 4


def _geom_points(model, data, geom: int) -> np.ndarray:
    """World points (N, 3), metres, that bound a geom: a mesh's vertices, a box's corners,
    else the corners of the cube of its bounding radius."""
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        start = model.mesh_vertadr[mesh]
        local = model.mesh_vert[start:start + model.mesh_vertnum[mesh]]
    else:
        half = model.geom_size[geom] if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_BOX else \
            np.full(3, model.geom_rbound[geom])
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    return data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T


def closed_gripper_extent(env):
    """The box the closed fingers fill, relative to the grip site: ``(lo, hi)``, each (3,)
    in metres along the base frame B's axes, with the hand at its current orientation
    and the finger joints at the closed end of their range (their collision geoms; the
    hand's own geom, higher up, is left out). With the hand pointing down (MVLift's start
    orientation) ``-lo[2]`` is how far the fingertips reach below the grip site (about
    8 mm) and ``hi[:2] - lo[:2]`` the closed fingers' footprint on the table. Computed on a
    scratch copy of the state; the env's own state is not touched."""
    robot = env.robots[0]
    model, data = env.sim.model._model, env.sim.data._data
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    gripper = robot.gripper["right"]
    for name in gripper.joints:
        joint = model.joint(name).id
        lo, hi = model.jnt_range[joint]
        scratch.qpos[model.jnt_qposadr[joint]] = lo if abs(lo) < abs(hi) else hi  # closed: the end nearer 0
    mujoco.mj_kinematics(model, scratch)
    fingers = [model.geom(name).id for name in gripper.contact_geoms if "finger" in name]
    points = np.vstack([_geom_points(model, scratch, g) for g in fingers])
    rel_B = (points - scratch.site_xpos[robot.eef_site_id["right"]]) @ env.base_to_world()[:3, :3]
    return rel_B.min(axis=0), rel_B.max(axis=0)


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
    the normalised arm action (3 or 6 dims). ``act`` adds the style and the noise. A
    phase machine keeps its phase in ``self.phase`` and implements each phase ``x`` as a
    method ``_phase_x(step)``; ``run_phases(step)`` runs them (see there). ``self.t``
    counts the control steps of the episode (1 in the first ``_plan``).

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
        self.t = 0
        self._reset(obs)

    def _reset(self, obs) -> None:
        """Per-task episode start (phase machine, waypoints)."""

    def act(self, obs):
        """(executed action, clean action) for this step."""
        self.t += 1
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
    def run_phases(self, step: SimpleNamespace):
        """The action of the current phase: ``_phase_<self.phase>(step)``, where ``step``
        holds this step's observed quantities. A phase method that moves on to another
        phase (setting ``self.phase``) returns None, and the new phase's method runs in
        the same step; otherwise it returns ``(arm_command, gripper)``."""
        while True:
            action = getattr(self, f"_phase_{self.phase}")(step)
            if action is not None:
                return action

    def slack(self, steps_needed: int) -> int:
        """Control steps left in the demos' horizon (the task's ``demo_horizon``, or the
        env's horizon where that is shorter) beyond ``steps_needed``: what pauses may use."""
        return max(0, min(self.env.horizon, self.env.demo_horizon) - self.t - steps_needed)

    def wrist(self):
        """(angle, lower limit, upper limit) of the arm's last joint (radians), the wrist's
        roll: about -1 rad of joint per rad of hand yaw when the hand points down."""
        robot = self.env.robots[0]
        lo, hi = self.env.sim.model.jnt_range[robot._ref_joint_indexes[-1]]
        return float(self.env.sim.data.qpos[robot._ref_joint_pos_indexes[-1]]), float(lo), float(hi)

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
        cmd = orientation_error(R_B, target_R_B) / step_limit * gain
        norm = np.linalg.norm(cmd)
        return cmd if norm <= max_norm else cmd * (max_norm / norm)


__all__ = ["DARTNoise", "Expert", "TRANSIT_NORM", "within_unit_box", "finger_opening", "yaw_of", "wrap_quarter",
           "closed_gripper_extent"]
