"""MVPanda: a Franka Panda arm and gripper on a mobile base that carries an RGB-D camera.

Frames (all right-handed, metres and radians):
  * W, the world: z up.
  * B, the base frame: the body ``mobilebase0_base``, origin on the floor under the arm,
    x forward, z up. Its pose in W is planar, (x, y, yaw), held in the three
    ``*_joint_mobile_*`` joints, so it lives in the simulator state (``sim.get_state()``, robomimic's ``reset_to``).
  * C, the camera's optical frame (OpenCV convention: z along the optical axis, x right,
    y down). MuJoCo's own camera frame looks along -z with y up; see
    ``mv_bench.robots.camera.MUJOCO_TO_OPTICAL``.

The base is placed at each reset (``MVPandaRobot.set_base_pose``) and then held still by
heavy, implicitly integrated joint damping plus dry friction; it has no actuators, so
the action space is the arm's (end-effector velocity in B) plus the gripper.

The robot's models (XML), the base camera's rig and its geometry are in
``mv_bench.robots.models``; its constants are named here too (``mv_panda.CAMERA_WIDTH``, ...).
"""
from __future__ import annotations

import os

import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.controllers.composite.composite_controller import CompositeController
from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
from robosuite.robots import ROBOT_CLASS_MAPPING
from robosuite.robots.fixed_base_robot import FixedBaseRobot
from robosuite.utils import transform_utils as T
from robosuite.utils.observables import sensor

from mv_bench.robots import camera as cam
# the models register with robosuite on import; the camera's constants and geometry are
# part of this module's interface (mv_panda.CAMERA_WIDTH, mv_panda.camera_pose_in_base(), ...)
from mv_bench.robots.models import (ASSETS, CAMERA_AIM_B, CAMERA_DISTANCE, CAMERA_FOVY_DEG,  # noqa: F401
                                    CAMERA_HEIGHT, CAMERA_NAME, CAMERA_WIDTH, DEPTH_FAR, DEPTH_NEAR, MVMobileBase,
                                    MVPanda, MVPandaGripper, camera_intrinsics, camera_pose_in_base)
from mv_bench.robots.placement import BasePose
from mv_bench.sim.fast_grip import grip_command, lean_grip_constants
from mv_bench.sim.fast_osc import is_fast_osc, use_fast_osc
from mv_bench.sim.policy_buffers import DeferredPolicyBuffers

# --- Robot (simulation-side behaviour) ---------------------------------------------------
DEFAULT_CONTROLLER = os.path.join(ASSETS, "mvpanda_osc_pose.json")
POSITION_CONTROLLER = os.path.join(ASSETS, "mvpanda_osc_position.json")
BASE_JOINTS = ("joint_mobile_x", "joint_mobile_y", "joint_mobile_yaw")
#: the sampler's position noise for this planar base: the seed's +-2 cm in x and y; its
#: +-2 mm in z is dropped, since the base pose is in SE(2) as in the paper (a vertical slide
#: would have to carry the whole robot's weight and would sink under it).
BASE_POS_NOISE = (0.02, 0.02, 0.0)


class MVPandaRobot(DeferredPolicyBuffers, FixedBaseRobot):
    """The robosuite robot for ``robots="MVPanda"``.

    Defaults: robosuite's OSC_POSE arm controller, delta end-effector commands in the base
    frame, run through ``FastOSC`` (same torques, a fraction of the Python cost). The base
    pose is applied at every reset from ``base_pose`` (set it with ``set_base_pose`` before
    ``env.reset()`` internals reset the robot; the tasks do this).
    """

    def __init__(self, robot_type: str, composite_controller_config=None, **kwargs):
        if composite_controller_config is None:
            composite_controller_config = load_composite_controller_config(controller=DEFAULT_CONTROLLER)
        self.discard_deferred_pushes()  # see fused_policy_step
        self.references_sim = None  # the MjSim that setup_references last read
        super().__init__(robot_type=robot_type, composite_controller_config=composite_controller_config, **kwargs)
        self.base_pose = BasePose(0.0, 0.0, 0.0, 0.0)

    def _load_controller(self):
        super()._load_controller()
        use_fast_osc(self)
        arm = self.part_controllers["right"]
        #: the arm's actuator ids, their (2, n) lower and upper ``ctrl`` bounds (N m), and the
        #: site id of the arm's base site (the controller's origin): what the fused substep
        #: loop (``mv_bench.sim.fused_step``) writes the torques with
        self.arm_actuators = np.array(self._ref_actuators_indexes_dict["right"])
        self.arm_ctrl_range = self.sim.model.actuator_ctrlrange[self.arm_actuators].T.copy()
        self.arm_origin_site = self.sim.model.site_name2id(f"{arm.naming_prefix}{arm.part_name}_center")
        self._action_dim = super().action_dim
        if "right_gripper" in self.part_controllers:
            self._grip_actuators = np.array(self._ref_actuators_indexes_dict["right_gripper"])
            self._grip_ctrl_range = self.sim.model.actuator_ctrlrange[self._grip_actuators].T.copy()
            self._grip_lean = lean_grip_constants(self.part_controllers["right_gripper"], self.gripper["right"])
        # sensordata slices of the hand's force and torque sensors (what ee_force/ee_torque read)
        model, sensors = self.sim.model, self.gripper["right"].important_sensors
        self._ft_slices = []
        for key in ("force_ee", "torque_ee"):
            sid = model.sensor_name2id(sensors[key])
            start = int(np.sum(model.sensor_dim[:sid]))
            self._ft_slices.append(slice(start, start + int(model.sensor_dim[sid])))

    @property
    def action_dim(self):
        # robosuite recomputes this from the controllers' limits, and asserts the action's
        # length against it at every physics substep; it is fixed once they are loaded.
        return self._action_dim

    def control(self, action, policy_step=False):
        """robosuite's control, with the physics substeps between two policy steps cut to
        what changes in them: the arm's OSC torques. The gripper's command is constant over
        a control step (its controller has no interpolator), and the goals and the
        proprioceptive buffers are set at the policy step by robosuite's own code."""
        if policy_step:
            super().control(action, policy_step=True)
            return
        arm = self.part_controllers["right"]
        data = self.sim.data
        arm.update_origin(data.site_xpos[self.arm_origin_site], data.site_xmat[self.arm_origin_site].reshape(3, 3))
        torques = arm.run_controller()
        data.ctrl[self.arm_actuators] = np.clip(torques, self.arm_ctrl_range[0], self.arm_ctrl_range[1])

    def fused_policy_reason(self):
        """None if :meth:`fused_policy_step` does what ``control(action, policy_step=True)``
        does (all but the arm's torques), else why not: it covers robosuite's basic
        composite controller with FastOSC on the arm and the simple grip controller, no
        interpolator, on the gripper, both enabled, and this class's ``control`` (not one of
        a subclass or set on the instance), which the fused substep loop stands in for."""
        if getattr(self.control, "__func__", None) is not MVPandaRobot.control:
            return "a robot with its own control"
        composite = self.composite_controller
        if type(composite) is not CompositeController or list(self.part_controllers) != ["right", "right_gripper"]:
            return "not the basic composite controller of one arm and its gripper"
        if not is_fast_osc(self.part_controllers["right"]):
            arm = self.part_controllers["right"]
            return f"arm controller off FastOSC's fast path ({getattr(arm, 'fast_path_reason', type(arm).__name__)})"
        grip = self.part_controllers["right_gripper"]
        if type(grip) is not SimpleGripController or grip.interpolator is not None:
            return "gripper controller other than robosuite's simple grip without interpolator"
        if not all(self._enabled_parts.get(part, False) for part in ("right", "right_gripper")):
            return "arm or gripper disabled"
        return None

    def fused_policy_step(self, action):
        """The policy substep's control (``control(action, policy_step=True)``), after its
        ``mj_step1``, less the arm's torques, which ``FusedStepMixin``'s compiled loop
        computes and writes next: the arm's origin (base-site pose) and goal
        (``FastOSC.set_goal_lean``), the gripper's command into ``ctrl`` (robosuite's
        gripper arithmetic, ``mv_bench.sim.fast_grip.grip_command``), and the proprioceptive
        buffers' pushes, recorded and applied when a buffer is next read
        (``mv_bench.sim.policy_buffers``).
        Same values as robosuite's code; only where :meth:`fused_policy_reason` is None."""
        assert len(action) == self.action_dim, "environment got invalid action dimension -- expected {}, got {}".format(
            self.action_dim, len(action)
        )
        composite = self.composite_controller
        composite.update_state()
        split = composite._action_split_indexes
        arm, grip = self.part_controllers["right"], self.part_controllers["right_gripper"]
        start, end = split["right"]
        arm.set_goal_lean(action[start:end])
        start, end = split["right_gripper"]
        data = self.sim.data
        command = grip_command(grip, self.gripper["right"], self._grip_lean, action[start:end], data._data)
        data.ctrl[self._grip_actuators] = np.clip(command, *self._grip_ctrl_range)
        sensordata = data.sensordata
        self.defer_policy_push(
            self._joint_positions, np.array(action), self.torques,
            *(np.array(sensordata[s]) for s in self._ft_slices),
            arm.ref_pos.copy(), arm.ref_ori_mat.copy(), arm.ref_vel6.copy(),
        )  # fmt: skip

    def setup_references(self):
        """robosuite's references (indices and ids of the robot's joints, actuators and
        sites) and ours, made once per MjSim: a model's names and ids do not change between
        resets, and robosuite asks for them again at each one (a hard reset makes a new sim)."""
        if self.references_sim is self.sim:
            return
        super().setup_references()
        prefix = self.robot_model.base.naming_prefix
        self._ref_base_qpos = np.array([self.sim.model.get_joint_qpos_addr(prefix + j) for j in BASE_JOINTS])
        self._ref_base_qvel = np.array([self.sim.model.get_joint_qvel_addr(prefix + j) for j in BASE_JOINTS])
        self.base_body_id = self.sim.model.body_name2id(prefix + "base")
        self.camera_name = prefix + CAMERA_NAME
        # robosuite's index lists as arrays, and the end-effector body's id: see setup_observables
        self._obs_index = {
            "joint_pos": np.array(self._ref_joint_pos_indexes, dtype=np.intp),
            "joint_vel": np.array(self._ref_joint_vel_indexes, dtype=np.intp),
            "gripper_qpos": np.array(self._ref_gripper_joint_pos_indexes["right"], dtype=np.intp),
            "gripper_qvel": np.array(self._ref_gripper_joint_vel_indexes["right"], dtype=np.intp),
            "eef_body": self.sim.model.body_name2id(self.robot_model.eef_name["right"]),
        }
        self.references_sim = self.sim

    def setup_observables(self):
        """robosuite's robot observables (same names, order and modality), with the sensors
        that go through robosuite's per-element lookups replaced by ones that read the same
        MjData arrays directly: index arrays instead of a Python list of per-joint reads,
        body and site ids looked up once per reset instead of by name at every call. Each
        returns what robosuite's sensor returns, value for value, dtype and shape included
        (tests/test_observations.py compares them)."""
        observables = super().setup_observables()
        pf = self.robot_model.naming_prefix
        modality = f"{pf}proprio"

        def indexed(name, field, index):
            """A sensor ``name``: MjData's array ``field`` at the index array ``_obs_index[index]``."""

            def read(obs_cache):
                return getattr(self.sim.data._data, field)[self._obs_index[index]]

            read.__name__ = name
            return sensor(modality=modality)(read)

        @sensor(modality=modality)
        def eef_pos(obs_cache):
            return np.array(self.sim.data._data.site_xpos[self.eef_site_id["right"]])

        @sensor(modality=modality)
        def eef_quat(obs_cache):
            return T.convert_quat(self.sim.data._data.xquat[self._obs_index["eef_body"]], to="xyzw")

        @sensor(modality=modality)
        def eef_quat_site(obs_cache):
            return T.mat2quat(self.sim.data._data.site_xmat[self.eef_site_id["right"]].reshape((3, 3)))

        sensors = (
            indexed("joint_pos", "qpos", "joint_pos"), indexed("joint_vel", "qvel", "joint_vel"),
            indexed("joint_acc", "qacc", "joint_vel"), eef_pos, eef_quat, eef_quat_site,
            indexed("gripper_qpos", "qpos", "gripper_qpos"), indexed("gripper_qvel", "qvel", "gripper_qvel"),
        )  # fmt: skip
        for fn in sensors:
            observables[pf + fn.__name__].set_sensor(fn)
        return observables

    def set_base_pose(self, pose: BasePose) -> None:
        """Choose the base pose (world frame) applied at the next reset. The base is
        planar: ``pose.z`` must be 0 (the floor)."""
        if abs(pose.z) > 1e-9:
            raise ValueError(f"MVPanda's base is planar: pose.z must be 0, got {pose.z}")
        self.base_pose = pose

    def reset(self, deterministic=False, rng=None):
        # robosuite's reset makes every proprioceptive buffer anew, and nothing reads one
        # before that: the pushes still pending would only fill buffers about to be dropped.
        self.discard_deferred_pushes()
        # Place the base before the arm's controllers are (re)loaded, so that their base
        # frame, nullspace target and goal are taken at the final pose.
        self.sim.data.qpos[self._ref_base_qpos] = self.base_pose.as_array()[[0, 1, 3]]
        self.sim.data.qvel[self._ref_base_qvel] = 0.0
        self.sim.forward()
        super().reset(deterministic=deterministic, rng=rng)
        # robosuite builds the controllers before it sets the gripper's joints, and a
        # controller's first step reuses the state it read when built: refresh it from the
        # final reset state, so an episode's first step depends on the sim state alone
        # (which is what makes a saved state replay exactly).
        self.sim.forward()
        for controller in self.part_controllers.values():
            controller.update(force=True)

    @property
    def base_qpos_indexes(self) -> np.ndarray:
        """The ``qpos`` addresses of the base's x, y and yaw joints (``BASE_JOINTS``), once
        ``setup_references`` has run."""
        return self._ref_base_qpos

    def finger_qpos(self) -> np.ndarray:
        """Both finger joint positions (metres) now, a new array (what the ``gripper_qpos``
        observation reads)."""
        return self.sim.data._data.qpos[self._obs_index["gripper_qpos"]]

    def get_base_pose(self) -> BasePose:
        """The base pose now, read from the simulator state."""
        return BasePose(*self.base_pose_array())

    def base_pose_array(self) -> np.ndarray:
        """The base pose now, ``[x, y, z, yaw]`` in W (metres, radians; z is 0, the base
        being planar), read from the simulator state: ``get_base_pose().as_array()``
        without building and checking a ``BasePose`` (the ``base_pose`` observation)."""
        x, y, yaw = self.sim.data._data.qpos[self._ref_base_qpos]
        return np.array([x, y, 0.0, yaw])

    def camera_pose_world(self) -> np.ndarray:
        """T_WC, the base camera's optical frame in the world, from the simulator."""
        cam_id = self.sim.model.camera_name2id(self.camera_name)
        return cam.optical_pose_from_mujoco(self.sim.data.cam_xpos[cam_id], self.sim.data.cam_xmat[cam_id])


ROBOT_CLASS_MAPPING["MVPanda"] = MVPandaRobot
