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

import os
from collections import OrderedDict

import numpy as np
import mujoco
from robosuite import macros as robosuite_macros
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import Arena
from robosuite.models.grippers import GripperModel
from robosuite.models.tasks import ManipulationTask
from robosuite.utils import binding_utils
from robosuite.utils.observables import NO_CORRUPTION, NO_DELAY, NO_FILTER, Observable, sensor
from robosuite.utils.transform_utils import convert_quat, mat2quat

from mv_bench.robots import camera as cam
from mv_bench.robots import mv_panda
from mv_bench.robots.placement import (FIXED_VIEW, MULTIVIEW_YAW_BOUNDS, BasePose, check_yaw_set, sample_base_pose,
                                       sample_base_pose_from_yaws)
from mv_bench.tasks import gl_contexts, registry
from mv_bench.tasks.arm_ik import solve_arm_qpos
from mv_bench.tasks.contacts import ContactIndex
from mv_bench.tasks.fast_step import FusedStepMixin
from mv_bench.tasks.labels import GroundTruthLabels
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


class MVEnv(FusedStepMixin, GroundTruthLabels, ManipulationEnv):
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
            (``mv_bench.tasks.fast_step``).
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
    #: default horizon (control steps at 10 Hz)
    default_horizon = 100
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
        fingers = self._finger_qpos()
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
        self._gripper_history = [self._finger_qpos(), *self._gripper_history[:2]]
        return reward, done, info

    def _check_success(self) -> bool:
        raise NotImplementedError

    def grip_site_distance(self, point_W) -> float:
        """Distance (metres) from the gripper's grip site to ``point_W`` (world frame,
        metres): what robosuite's ``_gripper_to_target(..., return_distance=True)`` gives
        for a body's position, without its name look-ups at each call."""
        return np.linalg.norm(point_W - self.sim.data.site_xpos[self.robots[0].eef_site_id["right"]])

    # --- contacts: robosuite's answers, from geom masks built once per model ----------------
    def _contact_index(self) -> ContactIndex:
        index = self.__dict__.get("_contacts")
        if index is None or index.model is not self.sim.model._model:
            index = self._contacts = ContactIndex(self.sim.model._model)
        return index

    def check_contact(self, geoms_1, geoms_2=None) -> bool:
        """robosuite's ``check_contact`` (same answer), tested on :class:`ContactIndex` masks."""
        if not (ContactIndex.covers(geoms_1) and (geoms_2 is None or ContactIndex.covers(geoms_2))):
            return super().check_contact(geoms_1, geoms_2)
        index = self._contact_index()
        mask_2 = None if geoms_2 is None else index.mask(geoms_2)
        return index.touching(self.sim.data._data, index.mask(geoms_1), mask_2)

    def _check_grasp(self, gripper, object_geoms) -> bool:
        """robosuite's ``_check_grasp`` (same answer): a gripper model grasps when both of
        its finger pads touch the object (robosuite's code takes other forms, and asks this
        method again for each gripper of a dict)."""
        if not (isinstance(gripper, GripperModel) and ContactIndex.covers(object_geoms)):
            return super()._check_grasp(gripper, object_geoms)
        index = self._contact_index()
        data, obj = self.sim.data._data, index.mask(object_geoms)
        return all(index.touching(data, pad, obj) for pad in index.fingerpad_masks(gripper))

    def scaled_reward(self, raw: float) -> float:
        """A task's unnormalised reward ``raw`` (at most ``success_reward``, paid on
        success) scaled so that success pays ``reward_scale``; with ``reward_scale=None``,
        ``raw`` itself, as robosuite's own tasks do."""
        return float(raw) if self.reward_scale is None else float(raw) * self.reward_scale / self.success_reward

    def _update_observables(self, force=False):
        # robosuite polls every observable at every physics substep; ours are sampled once
        # per control step, from the state the step ends in (see _get_observations).
        if force:
            super()._update_observables(force=True)

    def polls_observables_at_step_end_only(self) -> bool:
        """True if this env's ``_update_observables`` is MVEnv's (a class or an instance
        may set its own): nothing polls the observables between substeps, and the
        observations come from one pass at the end of a step."""
        return getattr(self._update_observables, "__func__", None) is MVEnv._update_observables

    def _get_observations(self, force_update=False):
        """robosuite's ``_get_observations(force_update=True)`` in one pass: each enabled
        observable updated as ``Observable.update(force=True)`` does (its sensor, corrupter
        and filter, the cache entry, its sampling clock and delay), and the active ones
        gathered, per modality too, as robosuite gathers them; the same dict, values and
        observable state, without robosuite's per-observable method and property calls. An
        env with an ``_update_observables`` of its own gets robosuite's code, which calls it."""
        if not self.polls_observables_at_step_end_only():
            return super()._get_observations(force_update=True)
        cache, dt = self._obs_cache, self.model_timestep
        observations, by_modality = OrderedDict(), OrderedDict()
        skipped_modality = None if robosuite_macros.CONCATENATE_IMAGES else "image-state"
        for name, o in self._observables.items():
            if not o._enabled:
                continue
            o._time_since_last_sample += dt
            # robosuite's defaults for the corrupter and the filter are identities, and its
            # default delayer returns 0.0: their calls are skipped, their results kept
            obs = o._sensor(cache)
            if o._corrupter is not NO_CORRUPTION:
                obs = o._corrupter(obs)
            if o._filter is not NO_FILTER:
                obs = o._filter(obs)
            obs = np.array(obs)
            value = obs[0] if obs.ndim == 1 and obs.shape[0] == 1 else obs
            o._current_observed_value = value
            cache[o.name] = np.array(value)
            o._sampled = True
            o._current_delay = 0.0 if o._delayer is NO_DELAY else o._delayer()
            if o._time_since_last_sample >= o._sampling_timestep:
                o._time_since_last_sample %= o._sampling_timestep
                o._sampled = False
            if o._active:
                observations[name] = value
                modality = o._sensor.__modality__ + "-state"
                if modality != skipped_modality:
                    # robosuite concatenates copies; the concatenation is a new array either way
                    as_array = np.array([value]) if type(value) in (int, float) or not value.shape else value
                    by_modality.setdefault(modality, []).append(as_array)
        for modality, values in by_modality.items():
            observations[modality] = np.concatenate(values, axis=-1)
        return observations

    # --- observations -------------------------------------------------------------------
    def _finger_qpos(self) -> np.ndarray:
        # the robot's index array for its gripper_qpos sensor (a fancy index: a new array)
        return self.sim.data._data.qpos[self.robots[0]._obs_index["gripper_qpos"]]

    def _render_basecam_raw(self, width, height, segmentation=False):
        """The base camera's render in this env's GL context, with the poses up to date:
        (rgb uint8 (H, W, 3), z-buffer float32 (H, W)), or with ``segmentation`` robosuite's
        (H, W, 2) object types and ids; rows bottom first."""
        context = self.sim._render_context_offscreen
        # robosuite makes an env's GL context current only when creating it: with several
        # envs in one process, render in the right one.
        gl_contexts.make_current(context.gl_ctx)
        # After mj_step the poses in mjData still belong to the state before the step;
        # bring them up to date (positions only: no effect on the dynamics), so that an
        # image is a function of the simulator state and a restored state renders the same.
        model, data = self.sim.model._model, self.sim.data._data
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        if segmentation or width > context.con.offWidth or height > context.con.offHeight:
            # robosuite decodes segmentation and grows the offscreen buffer
            return self.sim.render(camera_name=self.robots[0].camera_name, width=width, height=height,
                                   depth=not segmentation, segmentation=segmentation)
        # robosuite's MjSim.render of an RGB-D image: the same MuJoCo calls with the same
        # arguments, without its Python layers
        context.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        context.cam.fixedcamid = self.sim.model.camera_name2id(self.robots[0].camera_name)
        viewport = mujoco.MjrRect(0, 0, width, height)
        rgb, zbuffer = np.empty((height, width, 3), dtype=np.uint8), np.empty((height, width), dtype=np.float32)
        with binding_utils._MjSim_render_lock:
            mujoco.mjv_updateScene(model, data, context.vopt, context.pert, context.cam, mujoco.mjtCatBit.mjCAT_ALL,
                                   context.scn)
            mujoco.mjr_render(viewport=viewport, scn=context.scn, con=context.con)
            mujoco.mjr_readPixels(rgb=rgb, depth=zbuffer, viewport=viewport, con=context.con)
        return rgb, zbuffer

    def render_basecam(self, width=mv_panda.CAMERA_WIDTH, height=mv_panda.CAMERA_HEIGHT):
        """Render the base camera: (rgb uint8 (H, W, 3), metric depth float32 (H, W)), row 0 at the top."""
        return self._render_basecam_images(width, height)[:2]

    def _render_basecam_images(self, width, height):
        """The base camera's rgb uint8 (H, W, 3), metric depth float32 (H, W) in metres and
        normalised depth float32 (H, W, 1) (``normalize_depth`` of the metric one), row 0
        at the top, from one render."""
        rgb, zbuf = self._render_basecam_raw(width, height)
        extent = self.sim.model.stat.extent
        znear, zfar = self.sim.model.vis.map.znear * extent, self.sim.model.vis.map.zfar * extent
        metric, normalised = cam.depth_images_from_zbuffer(zbuf, znear, zfar, self.depth_near, self.depth_far)
        return rgb[::-1], metric, normalised

    def normalize_depth(self, depth_m):
        return cam.normalize_depth(depth_m, self.depth_near, self.depth_far)

    def base_to_world(self) -> np.ndarray:
        """T_WB from the simulator."""
        T = np.eye(4)
        bid = self.robots[0].base_body_id
        T[:3, :3] = self.sim.data.body_xmat[bid].reshape(3, 3)
        T[:3, 3] = self.sim.data.body_xpos[bid]
        return T

    def _setup_observables(self):
        observables = super()._setup_observables()
        robot = self.robots[0]
        eef_site = robot.eef_site_id["right"]

        @sensor(modality="image")
        def basecam_image(obs_cache):
            rgb, _, obs_cache["_basecam_depth_normalised"] = self._render_basecam_images(
                mv_panda.CAMERA_WIDTH, mv_panda.CAMERA_HEIGHT
            )
            return rgb

        @sensor(modality="image")
        def basecam_depth(obs_cache):
            if "_basecam_depth_normalised" in obs_cache:
                return obs_cache["_basecam_depth_normalised"]
            return self._render_basecam_images(mv_panda.CAMERA_WIDTH, mv_panda.CAMERA_HEIGHT)[2]

        @sensor(modality="robot0_proprio")
        def robot0_base_to_eef_pos(obs_cache):
            data, bid = self.sim.data._data, robot.base_body_id
            R = data.xmat[bid].reshape(3, 3)
            pos = R.T @ (data.site_xpos[eef_site] - data.xpos[bid])
            obs_cache["_eef_R_B"] = R.T @ data.site_xmat[eef_site].reshape(3, 3)
            return pos

        @sensor(modality="robot0_proprio")
        def robot0_base_to_eef_quat(obs_cache):
            if "_eef_R_B" not in obs_cache:
                robot0_base_to_eef_pos(obs_cache)
            return mat2quat(obs_cache["_eef_R_B"])

        @sensor(modality="robot0_proprio")
        def robot0_gripper_qpos_history(obs_cache):
            return np.concatenate(self._gripper_history)

        @sensor(modality="object")
        def base_pose(obs_cache):
            return robot.base_pose_array()

        sensors = [robot0_base_to_eef_pos, robot0_base_to_eef_quat, robot0_gripper_qpos_history, base_pose]
        if self.has_offscreen_renderer:
            sensors = [basecam_image, basecam_depth] + sensors
        for s in sensors:
            observables[s.__name__] = Observable(name=s.__name__, sensor=s, sampling_rate=self.control_freq)
        if self.use_object_obs:
            for s in self._object_sensors():
                observables[s.__name__] = Observable(name=s.__name__, sensor=s, sampling_rate=self.control_freq)
        return observables

    def _object_sensors(self) -> list:
        """Privileged object-state sensors (modality "object"); tasks override."""
        return []

    def _body_pose_sensors(self, name: str, body_id_attr: str) -> list:
        """Two privileged sensors, ``{name}_pos`` and ``{name}_quat`` (xyzw), of a body
        whose id the env stores in attribute ``body_id_attr``."""

        def pos(obs_cache):
            return np.array(self.sim.data._data.xpos[getattr(self, body_id_attr)])

        def quat(obs_cache):
            return convert_quat(np.array(self.sim.data._data.xquat[getattr(self, body_id_attr)]), to="xyzw")

        pos.__name__, quat.__name__ = f"{name}_pos", f"{name}_quat"
        return [sensor(modality="object")(pos), sensor(modality="object")(quat)]

    # --- metadata for datasets and analysis -----------------------------------------------
    def camera_metadata(self) -> dict:
        """Everything needed to reproject basecam pixels without the simulator."""
        return OrderedDict(
            camera_name=self.robots[0].camera_name,
            width=mv_panda.CAMERA_WIDTH,
            height=mv_panda.CAMERA_HEIGHT,
            fovy_deg=mv_panda.CAMERA_FOVY_DEG,
            intrinsics=self.camera_K.tolist(),
            T_base_camera=self.T_BC.tolist(),
            depth_near=self.depth_near,
            depth_far=self.depth_far,
        )


__all__ = ["MVEnv", "MVArena", "VIEWS", "POLICY_KEYS", "NonFiniteActionError"]
