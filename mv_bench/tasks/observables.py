"""What an mv_bench task observes: the paper's observations (the base camera's RGB-D image,
the end-effector pose in the base frame, the gripper history), the privileged state, and
the camera metadata of datasets. ``mv_bench.tasks.base`` lists the observations; the
rendering is ``mv_bench.sim.render``'s.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
from robosuite.utils.observables import Observable, sensor
from robosuite.utils.transform_utils import convert_quat, mat2quat

from mv_bench.robots import mv_panda
from mv_bench.sim import depth, render

__all__ = ["TaskObservations"]


class TaskObservations:
    """``MVEnv``'s observables and base-camera renders (a mixin before robosuite's env
    class); they need its ``sim``, ``robots``, ``depth_near``/``depth_far``, ``camera_K``,
    ``T_BC``, ``control_freq``, ``has_offscreen_renderer``, ``use_object_obs`` and
    ``_gripper_history``."""

    def _render_basecam_raw(self, width, height, segmentation=False):
        """The base camera's render (``mv_bench.sim.render.render_camera``): (rgb uint8
        (H, W, 3), z-buffer float32 (H, W)), or with ``segmentation`` robosuite's (H, W, 2)
        object types and ids; rows bottom first."""
        return render.render_camera(self.sim, self.robots[0].camera_name, width, height, segmentation)

    def render_basecam(self, width=mv_panda.CAMERA_WIDTH, height=mv_panda.CAMERA_HEIGHT):
        """Render the base camera: (rgb uint8 (H, W, 3), metric depth float32 (H, W)), row 0 at the top."""
        return self._render_basecam_images(width, height)[:2]

    def _render_basecam_images(self, width, height):
        """The base camera's rgb uint8 (H, W, 3), metric depth float32 (H, W) in metres and
        normalised depth float32 (H, W, 1) (``normalize_depth`` of the metric one), row 0
        at the top, from one render (``mv_bench.sim.render.render_rgbd``)."""
        return render.render_rgbd(self.sim, self.robots[0].camera_name, width, height, self.depth_near,
                                  self.depth_far)

    def normalize_depth(self, depth_m):
        """Metric depth (metres along the optical axis) as ``basecam_depth`` encodes it."""
        return depth.normalize_depth(depth_m, self.depth_near, self.depth_far)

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
