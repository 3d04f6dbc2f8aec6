"""What every mv_bench task shares: a fixed world, a base placed on the view arc at each
reset, and the paper's observations from the base camera.

A task subclass declares its scene (``_load_scene``), its per-episode randomisation
(``_randomize_episode``), its success test (``_check_success``) and its reward; this class
does the rest. The two views of a task differ only in the base pose distribution:

* ``view="fixed"``: the nominal pose, yaw offset 0, no noise.
* ``view="multiview"``: yaw offset ~ U(task's bounds), then the arc solve, then the seed's
  uniform noise (``mv_bench.robots.placement``).
* ``base_yaw_range=(lo, hi)`` overrides the yaw bounds (out-of-distribution sweeps); the
  noise stays that of the view.
* ``base_yaws=(y1, y2, ...)`` instead draws the yaw offset from a discrete set, uniformly
  over its entries, then adds the view's noise (held-out-view studies train on such sets,
  with ``view="multiview"``); see ``placement.sample_base_pose_from_yaws`` for the draw
  order. It excludes ``base_yaw_range``. The spaces are those of every other variant.

Observations a policy may use (identical keys and shapes in both views):
  ``basecam_image``  uint8 (48, 64, 3), row 0 at the top;
  ``basecam_depth``  float32 (48, 64, 1), metric depth z along the optical axis mapped
                     linearly to [0, 1] over [DEPTH_NEAR, DEPTH_FAR] metres and clipped;
  ``robot0_base_to_eef_pos`` (3, metres) and ``robot0_base_to_eef_quat`` (4, xyzw): the
                     end-effector (grip site) pose in the base frame B;
  ``robot0_gripper_qpos_history`` (6): both finger joint positions (metres) now, one and
                     two control steps ago (oldest last), filled with the current value
                     at reset.
Privileged observations (for experts and analysis only, never a policy input):
  ``base_pose`` (x, y, z, yaw of B in the world) and each task's object poses.

Ground truth for analysis (not an observation): ``render_basecam_segmentation`` gives the
MuJoCo geom seen at each base-camera pixel (same 64x48 image, same upright orientation as
``basecam_image``) and ``basecam_labels`` maps it to ``LABEL_ELSEWHERE`` / ``LABEL_GRIPPER``
/ ``LABEL_OBJECT``; a task names its manipulated object in ``task_object_bodies``.
"""
from __future__ import annotations

import math
import os

import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import Arena
from robosuite.models.tasks import ManipulationTask

from mv_bench.robots import mv_panda
from mv_bench.robots.placement import (FIXED_VIEW, MULTIVIEW_YAW_BOUNDS, BasePose, check_yaw_set, sample_base_pose,
                                       sample_base_pose_from_yaws)
from mv_bench.sim.contacts import ContactQueries
from mv_bench.sim.fused_step import FusedStepMixin
from mv_bench.sim.observations import StepEndObservations
from mv_bench.tasks import registry
from mv_bench.tasks.arm_ik import solve_arm_qpos
from mv_bench.tasks.labels import GroundTruthLabels
from mv_bench.tasks.observables import TaskObservations
from mv_bench.tasks.scene import START_EEF_R_B, fast_render_settings

VIEWS = ("fixed", "multiview")
#: the observations a policy may use (the paper's inputs, listed in the module docstring;
#: no privileged state): what outside policies are given (``mv-bench eval``) and what the
#: gymnasium wrapper exposes
POLICY_KEYS = (
    "basecam_image",
    "basecam_depth",
    "robot0_base_to_eef_pos",
    "robot0_base_to_eef_quat",
    "robot0_gripper_qpos_history",
)
ASSETS = os.path.join(os.path.dirname(__file__), "assets")
#: a policy's episode lasts this many times the demos' horizon
POLICY_TIME_FACTOR = 1.5


def policy_horizon(demo_horizon: int) -> int:
    """A task's episode length for policies (control steps): :data:`POLICY_TIME_FACTOR`
    times its demos' horizon, rounded up to whole seconds at 10 Hz (e.g. 100 -> 150,
    60 -> 90). The scripted experts' longest demos nearly fill their horizon; an imitator,
    slower and with corrections of its own, gets half as long again."""
    return int(math.ceil(POLICY_TIME_FACTOR * demo_horizon / 10) * 10)


class NonFiniteActionError(ValueError):
    """An action with a NaN or infinite entry, refused by :meth:`MVEnv.step` (one-line message)."""


class MVArena(Arena):
    """A plain room built for fast CPU rendering (see ``assets/arena.xml``).

    robosuite's ``Arena`` adds two mocap bodies for its mjgui teleoperation device, each a
    translucent box and sphere in geom group ``MJGUI_MARKER_GROUP``, parked at z = -1 m
    under the floor; nothing else of a task's scene is in that group."""

    MJGUI_MARKER_GROUP = 2

    def __init__(self):
        super().__init__(os.path.join(ASSETS, "arena.xml"))


class MVEnv(FusedStepMixin, StepEndObservations, ContactQueries, TaskObservations, GroundTruthLabels, ManipulationEnv):
    """Base class of the mv_bench tasks. See the module docstring; a task declares its
    names with ``task_name``, ``expert`` and ``gym_name`` (``mv_bench.tasks.registry``).

    Args:
        robots: must be ``"MVPanda"`` (the camera-carrying mobile base).
        view: ``"fixed"`` or ``"multiview"``.
        base_yaw_range: optional (lo, hi) yaw offset bounds in radians, relative to the
            task's nominal base yaw, overriding the view's.
        base_yaws: optional sequence of yaw offsets in radians, relative to the nominal
            yaw: each reset draws one (uniformly over the entries), then adds the view's
            noise. Not with ``base_yaw_range`` (ValueError).
        controller_configs: robosuite composite controller config; default: the task's.
        horizon: episode length in control steps; default: the task's.
        control_freq: Hz; 10 as in the paper.
        hard_reset: robosuite's; default False here, since every per-episode change (base
            pose, objects, arm start) is a change of qpos, and rebuilding the model and
            the render context at every reset costs more than an episode's rendering.
        has_offscreen_renderer: True (default) renders the base camera every step; False
            drops ``basecam_image`` and ``basecam_depth`` from the observations (state
            replay, e.g. robomimic's playback_dataset without video).
        fused_substeps: True (default) runs the physics substeps after each policy step
            in one compiled loop, False on robosuite's Python path; same trajectory
            (``mv_bench.sim.fused_step``).
        Other keyword arguments are robosuite's (``seed``, ``use_camera_obs`` and
        ``camera_names`` for extra views, ``has_renderer``, ...).
    """

    #: the task's short name (CLI, configs); declaring it registers the class as a task
    task_name: str | None = None
    #: "module:Class" of the task's scripted expert, if it has one
    expert: str | None = None
    #: the task part of its gymnasium ids; None: ``task_name`` in CamelCase
    gym_name: str | None = None
    #: world-frame point the camera's optical axis passes through, ``camera_distance`` in
    #: front of the camera (metres); set by tasks, at the height of the camera's aim point
    #: (``mv_panda.CAMERA_AIM_B``), so that the base stands on the floor
    workspace_centre = np.array([0.55, 0.0, mv_panda.CAMERA_AIM_B[2]])
    #: nominal base yaw in the world (radians)
    nominal_base_yaw = 0.0
    #: multiview yaw offset bounds (radians)
    multiview_yaw_bounds = MULTIVIEW_YAW_BOUNDS
    #: composite controller config file
    controller_config_path = mv_panda.DEFAULT_CONTROLLER
    #: the demos' horizon (control steps at 10 Hz): the scripted expert plans its pauses to
    #: end within it, and a collection attempt that has not succeeded by then fails
    demo_horizon = 100
    #: a policy's episode length (control steps): :func:`policy_horizon` of the demos'
    default_horizon = policy_horizon(demo_horizon)
    #: how long success must hold before the episode ends (seconds)
    success_hold_time = 0.0
    #: the task's unnormalised reward on success (``scaled_reward`` maps it to ``reward_scale``)
    success_reward = 1.0
    #: image observations already in row-0-at-the-top order (robosuite's own camera
    #: observations are bottom row first); robomimic's wrapper must not flip these
    upright_image_keys = ("basecam_image", "basecam_depth")
    #: the arm's fixed start, the grip site in the base frame B (metres), with the hand at
    #: ``start_eef_R_B``; None: the task sets the start in ``_prepare_robot_start``
    start_eef_pos_B = None
    start_eef_R_B = START_EEF_R_B
    #: the task object (what the policy manipulates), for analysis: MuJoCo body names,
    #: each with every body below it; the first body's frame is the object frame and its
    #: origin the point the gripper closes on (``mv_bench.analysis.features``)
    task_object_bodies: tuple = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "task_name" in cls.__dict__:
            registry.register(cls)

    def __init__(
        self,
        robots="MVPanda",
        view="fixed",
        base_yaw_range=None,
        controller_configs=None,
        base_yaws=None,
        horizon=None,
        control_freq=10,
        use_camera_obs=False,
        camera_names=None,
        camera_heights=256,
        camera_widths=256,
        camera_depths=False,
        has_offscreen_renderer=True,
        initialization_noise=None,
        hard_reset=False,
        reward_scale=1.0,
        reward_shaping=True,
        use_object_obs=True,
        **kwargs,
    ):
        if view not in VIEWS:
            raise ValueError(f"view must be one of {VIEWS}, got {view!r}")
        robot_names = [robots] if isinstance(robots, str) else list(robots)
        if robot_names != ["MVPanda"]:
            raise ValueError(f"mv_bench tasks need robots='MVPanda' (the camera is on its base), got {robots!r}")
        self.view = view
        if base_yaw_range is not None:
            lo, hi = (float(v) for v in base_yaw_range)
            if lo > hi:
                raise ValueError(f"base_yaw_range must be (lo, hi) with lo <= hi, got {base_yaw_range!r}")
            base_yaw_range = (lo, hi)
        self.base_yaw_range = base_yaw_range
        if base_yaws is not None:
            if base_yaw_range is not None:
                raise ValueError("base_yaws and base_yaw_range exclude each other: give a discrete set of yaws "
                                 "or a range, not both")
            base_yaws = check_yaw_set(base_yaws)
        self.base_yaws = base_yaws
        self.reward_scale = reward_scale
        self.reward_shaping = reward_shaping
        self.use_object_obs = use_object_obs
        self.success_hold_steps = int(round(self.success_hold_time * control_freq))
        self._success_streak = 0
        self.T_BC = mv_panda.camera_pose_in_base()
        self.camera_K = mv_panda.camera_intrinsics()
        self.depth_near, self.depth_far = mv_panda.DEPTH_NEAR, mv_panda.DEPTH_FAR
        self.camera_distance = mv_panda.CAMERA_DISTANCE
        if abs(self.workspace_centre[2] - mv_panda.CAMERA_AIM_B[2]) > 1e-9:
            raise ValueError(f"{type(self).__name__}.workspace_centre must be at the base camera's aim height "
                             f"{mv_panda.CAMERA_AIM_B[2]} m (so that the base stands on the floor), "
                             f"got z = {self.workspace_centre[2]}")
        if controller_configs is None:
            controller_configs = load_composite_controller_config(controller=self.controller_config_path)
        if camera_names is None:
            camera_names = []
        super().__init__(
            robots=robots,
            controller_configs=controller_configs,
            horizon=self.default_horizon if horizon is None else horizon,
            control_freq=control_freq,
            use_camera_obs=use_camera_obs and len(camera_names) > 0,
            camera_names=camera_names,
            camera_heights=camera_heights,
            camera_widths=camera_widths,
            camera_depths=camera_depths,
            has_offscreen_renderer=has_offscreen_renderer,
            initialization_noise=initialization_noise,
            hard_reset=hard_reset,
            **kwargs,
        )

    # --- scene ---------------------------------------------------------------------------
    def _load_model(self):
        super()._load_model()
        robot_model = self.robots[0].robot_model
        robot_model.set_base_xpos(np.zeros(3))
        arena = MVArena()
        objects = self._load_scene(arena)
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot_model], mujoco_objects=objects)
        fast_render_settings(self.model)

    def _load_scene(self, arena: Arena) -> list:
        """Add the fixed fixtures to ``arena`` and return the movable objects (robosuite
        MujocoObjects). Subclasses implement this."""
        raise NotImplementedError

    # --- per-episode randomisation ------------------------------------------------------
    def base_pose_for_yaw(self, yaw_offset: float) -> BasePose:
        """The noiseless base pose on the arc for a yaw offset from the nominal yaw."""
        return sample_base_pose(
            self.T_BC, self.workspace_centre, self.camera_distance, np.random.default_rng(0),
            nominal_yaw=self.nominal_base_yaw, fixed_yaw=yaw_offset, **{k: v for k, v in FIXED_VIEW.items() if k != "yaw_bounds"},
        )

    def _sample_base_pose(self) -> BasePose:
        yaws = getattr(self, "base_yaws", None)
        if yaws is not None:
            if self.base_yaw_range is not None:
                raise ValueError("base_yaws and base_yaw_range exclude each other: set one of them to None")
            # the view's noise, as with base_yaw_range
            noise = ({k: v for k, v in FIXED_VIEW.items() if k != "yaw_bounds"} if self.view == "fixed"
                     else {"pos_noise": mv_panda.BASE_POS_NOISE})
            return sample_base_pose_from_yaws(self.T_BC, self.workspace_centre, self.camera_distance, self.rng, yaws,
                                              nominal_yaw=self.nominal_base_yaw, **noise)
        if self.view == "fixed" and self.base_yaw_range is None:
            params = dict(FIXED_VIEW)
        else:
            params = {"pos_noise": mv_panda.BASE_POS_NOISE}
            if self.view == "fixed":
                params = {k: v for k, v in FIXED_VIEW.items() if k != "yaw_bounds"}
            params["yaw_bounds"] = self.base_yaw_range or self.multiview_yaw_bounds
        return sample_base_pose(
            self.T_BC, self.workspace_centre, self.camera_distance, self.rng, nominal_yaw=self.nominal_base_yaw, **params
        )

    def _randomize_episode(self):
        """Place this episode's objects (and, for some tasks, the arm) using ``self.rng``.
        Called after the robot has been reset at its new base pose."""

    def reset(self, seed=None):
        """robosuite's reset. With ``seed``, the episode's randomness (base pose, objects,
        arm start) is drawn from a fresh ``np.random.default_rng(seed)``, so an episode is
        a function of its seed whatever the env did before."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        return super().reset()

    def _reset_internal(self):
        if not self.deterministic_reset:
            robot = self.robots[0]
            robot.set_base_pose(self._sample_base_pose())
            # the start-pose hook needs the robot's sim references before
            # super()._reset_internal() asks for them (made once per sim)
            robot.reset_sim(self.sim)
            robot.setup_references()
            self._prepare_robot_start()
        super()._reset_internal()
        if not self.deterministic_reset:
            self._randomize_episode()
        if self.has_offscreen_renderer:
            # Policy images show the scene only: no debug sites (robosuite's grip-site
            # markers). The mjgui markers never show either (the floor hides them), but
            # llvmpipe would still transform and rasterise them, about a fifth of the base
            # camera's render; leaving them out keeps every image byte for byte.
            vopt = self.sim._render_context_offscreen.vopt
            vopt.sitegroup[:] = 0
            vopt.geomgroup[MVArena.MJGUI_MARKER_GROUP] = 0
        self.sim.forward()
        self.on_state_restored()

    def on_state_restored(self):
        """Restart the episode-side state that the sim state does not hold (the success
        streak, the gripper history, filled with the current finger positions). Called at
        reset, and by ``mv_bench.compat.robomimic`` after robomimic's ``reset_to``."""
        self._success_streak = 0
        fingers = self.robots[0].finger_qpos()
        self._gripper_history = [fingers.copy(), fingers.copy(), fingers.copy()]

    def _prepare_robot_start(self):
        """Hook run before the robot resets: sets ``self.robots[0].init_qpos``, so that the
        controllers start at that pose. By default the arm starts at ``start_eef_pos_B``
        (if set); tasks that randomise the initial gripper pose override this (see
        ``arm_qpos_for_eef``)."""
        if self.start_eef_pos_B is not None:
            self.robots[0].init_qpos = self.start_arm_qpos(self.start_eef_pos_B, self.start_eef_R_B)

    def arm_qpos_for_eef(self, pos_B, R_B=None, q_start=None, iters=100, tol=1e-5) -> np.ndarray:
        """Arm joint positions that put the grip site at ``pos_B`` (metres, base frame B)
        and, if given, at orientation ``R_B`` (3x3, in B), from ``q_start`` (default: the
        robot's rest pose). The arm rides on the base, so the answer does not depend on
        where the base stands (``arm_ik.solve_arm_qpos``, which raises RuntimeError if the
        target is not reached within ``tol``)."""
        return solve_arm_qpos(self.robots[0], self.sim, pos_B, R_B, q_start=q_start, iters=iters, tol=tol)

    def start_arm_qpos(self, pos_B, R_B, iters=300) -> np.ndarray:
        """``arm_qpos_for_eef(pos_B, R_B)`` from the rest pose, solved once per env and
        target and cached (it depends on neither the base pose nor the episode): the
        start pose of tasks whose arm starts at a fixed pose, and the seed of the solves
        of tasks that draw it from a box. Returns a copy."""
        key = (tuple(np.ravel(pos_B)), tuple(np.ravel(R_B)))
        cache = self.__dict__.setdefault("_start_arm_qpos_cache", {})
        if key not in cache:
            cache[key] = self.arm_qpos_for_eef(pos_B, R_B, iters=iters)
        return cache[key].copy()

    # --- stepping and success -------------------------------------------------------------
    def step(self, action):
        """robosuite's step; an action with a NaN or infinite entry raises
        :class:`NonFiniteActionError` (a ValueError) before anything moves."""
        values = np.asarray(action, dtype=np.float64).reshape(-1)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            entries = ", ".join(f"entry {i} is {values[i]}" for i in bad)
            raise NonFiniteActionError(f"non-finite action: {entries} (of {values.size})")
        return super().step(action)

    def _post_action(self, action):
        reward, done, info = super()._post_action(action)
        self._success_streak = self._success_streak + 1 if self._check_success() else 0
        success = self._success_streak > self.success_hold_steps
        info["success"] = bool(success)
        if success and not self.ignore_done:
            done = self.done = True
        self._gripper_history = [self.robots[0].finger_qpos(), *self._gripper_history[:2]]
        return reward, done, info

    def _check_success(self) -> bool:
        raise NotImplementedError

    def grip_site_distance(self, point_W) -> float:
        """Distance (metres) from the gripper's grip site to ``point_W`` (world frame,
        metres): what robosuite's ``_gripper_to_target(..., return_distance=True)`` gives
        for a body's position, without its name look-ups at each call."""
        return np.linalg.norm(point_W - self.sim.data.site_xpos[self.robots[0].eef_site_id["right"]])

    def scaled_reward(self, raw: float) -> float:
        """A task's unnormalised reward ``raw`` (at most ``success_reward``, paid on
        success) scaled so that success pays ``reward_scale``; with ``reward_scale=None``,
        ``raw`` itself, as robosuite's own tasks do."""
        return float(raw) if self.reward_scale is None else float(raw) * self.reward_scale / self.success_reward


__all__ = ["MVEnv", "MVArena", "VIEWS", "POLICY_KEYS", "NonFiniteActionError"]
