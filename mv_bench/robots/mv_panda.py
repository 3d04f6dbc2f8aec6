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

Rendering is the hot path (a 64x48 RGB-D image every control step), so the arm and the
gripper use the low-poly visual meshes in ``assets/meshes`` (made once by
``scripts/make_lowpoly_meshes.py``) instead of robosuite's ~345k-vertex visual meshes.
"""
from __future__ import annotations

import os
from copy import deepcopy

import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.controllers.composite.composite_controller import CompositeController
from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
from robosuite.models.bases import register_base
from robosuite.models.bases.mobile_base_model import MobileBaseModel
from robosuite.models.grippers import register_gripper
from robosuite.models.grippers.panda_gripper import PandaGripper
from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel
from robosuite.robots import ROBOT_CLASS_MAPPING
from robosuite.robots.fixed_base_robot import FixedBaseRobot
from robosuite.utils import transform_utils as T
from robosuite.utils.mjcf_utils import array_to_string, find_elements, new_element, xml_path_completion
from robosuite.utils.observables import sensor

from mv_bench.robots import camera as cam
from mv_bench.robots.fast_osc import is_fast_osc, use_fast_osc
from mv_bench.robots.placement import BasePose

ASSETS = os.path.join(os.path.dirname(__file__), "assets")
MESHES = os.path.join(ASSETS, "meshes")

# --- The base camera -------------------------------------------------------------------
CAMERA_NAME = "basecam"  # robosuite prefixes it: "mobilebase0_basecam"
CAMERA_WIDTH = 64
CAMERA_HEIGHT = 48
#: vertical field of view, degrees: that of the simulated camera of Ablett et al. (2021),
#: whose images are 64x48 as ours
CAMERA_FOVY_DEG = 70.0
#: distance from the camera centre to the workspace centre along the optical axis, metres.
#: The paper's simulated platform uses 0.3 m (its authors' ``cam_workspace_distance``);
#: 0.35 m keeps the camera above the hand's working heights while the objects stay large at
#: 64x48 (measured by ``benchmarks/framing.py``; the figures and the reasons are in
#: docs/tasks.md, "Framing").
CAMERA_DISTANCE = 0.35
#: the optical axis' angle from straight down, degrees, and the heading of its horizontal
#: part, degrees from B's +x towards -y: the camera stands to the left of the workspace and
#: looks down and to the right across it, "already at an angle to the left of the scene"
#: as the paper's does, so that the arm, which reaches in from behind, hides little of it
CAMERA_TILT_DEG = 48.0
CAMERA_HEADING_DEG = 88.0
#: the point CAMERA_DISTANCE along the optical axis, in B (metres). Every task puts its
#: workspace centre at this height, so the arc sampler keeps the base on the floor; at the
#: nominal base pose the workspace centre is this point.
CAMERA_AIM_B = np.array([0.55, 0.0, 0.82])
# Depth normalisation range (metres along the optical axis): basecam_depth = (z - near) /
# (far - near), clipped: the hand comes within about 0.1 m of the camera, and everything of
# the task lies within 0.8 m of it.
DEPTH_NEAR = 0.05
DEPTH_FAR = 1.0


def camera_optical_axis_B() -> np.ndarray:
    """Unit optical axis of the base camera in B (see ``CAMERA_TILT_DEG``)."""
    tilt, heading = np.radians(CAMERA_TILT_DEG), np.radians(CAMERA_HEADING_DEG)
    return np.array([np.sin(tilt) * np.cos(heading), -np.sin(tilt) * np.sin(heading), -np.cos(tilt)])


def camera_position_B() -> np.ndarray:
    """The camera centre in B (metres): ``CAMERA_DISTANCE`` back along the optical axis
    from ``CAMERA_AIM_B``, so its height and its offset from the workspace follow from the
    distance and the axis."""
    return CAMERA_AIM_B - CAMERA_DISTANCE * camera_optical_axis_B()


# Height of the arm's mounting flange (link0) above the floor, in B.
ARM_MOUNT_HEIGHT = 0.85
_CHASSIS_TOP = 0.30  # see assets/mv_mobile_base.xml
#: x in B of the camera mast, which rises from the chassis at the camera's y
_MAST_X = 0.05

# Low-poly visuals: body name (unprefixed) -> (mesh file in assets/meshes, rgba).
_ARM_WHITE = "0.92 0.92 0.92 1"
_ARM_GREY = "0.30 0.30 0.32 1"
LOWPOLY_ARM = {
    "link0": ("panda_link0.stl", _ARM_WHITE),
    "link1": ("panda_link1.stl", _ARM_WHITE),
    "link2": ("panda_link2.stl", _ARM_WHITE),
    "link3": ("panda_link3.stl", _ARM_WHITE),
    "link4": ("panda_link4.stl", _ARM_WHITE),
    "link5": ("panda_link5.stl", _ARM_WHITE),
    "link6": ("panda_link6.stl", _ARM_WHITE),
    "link7": ("panda_link7.stl", _ARM_GREY),
}
# The gripper's visual geoms, by unprefixed geom name. The fingers are dark against the
# white hand so that the gripper opening is visible at 64x48.
LOWPOLY_GRIPPER = {
    "hand_visual": ("panda_hand.stl", "0.95 0.95 0.95 1"),
    "finger1_visual": ("panda_finger.stl", "0.10 0.10 0.12 1"),
    "finger2_visual": ("panda_finger.stl", "0.10 0.10 0.12 1"),
}


def look_at_xyaxes(position: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MuJoCo ``xyaxes`` (camera x right, camera y up, in the parent frame) for a camera at
    ``position`` looking at ``target``; MuJoCo cameras look along their -z axis."""
    forward = np.asarray(target, float) - np.asarray(position, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    return np.concatenate([right, cam_up])


def camera_pose_in_base() -> np.ndarray:
    """T_BC: the camera's optical frame in the base frame B, a 4x4 homogeneous transform."""
    position = camera_position_B()
    xyaxes = look_at_xyaxes(position, CAMERA_AIM_B)
    x, y = xyaxes[:3], xyaxes[3:]
    R_mujoco = np.stack([x, y, np.cross(x, y)], axis=1)
    T = np.eye(4)
    T[:3, :3] = R_mujoco @ cam.MUJOCO_TO_OPTICAL
    T[:3, 3] = position
    return T


def camera_intrinsics() -> np.ndarray:
    """3x3 pinhole matrix of the base camera (pixels; u right, v down)."""
    return cam.camera_intrinsics(CAMERA_WIDTH, CAMERA_HEIGHT, CAMERA_FOVY_DEG)


# --- Models (XML) ----------------------------------------------------------------------
@register_base
class MVMobileBase(MobileBaseModel):
    """The mobile base: chassis, arm column and the camera's mast and boom, on three
    unactuated joints (x and y slides and a yaw hinge) that hold the pose set at reset."""

    def __init__(self, idn=0):
        super().__init__(os.path.join(ASSETS, "mv_mobile_base.xml"), idn=idn)
        position = camera_position_B()
        mount = find_elements(self.worldbody, "body", {"name": self.correct_naming("camera_mount")}, return_first=True)
        mount.set("pos", array_to_string(position))
        camera = find_elements(self.worldbody, "camera", {"name": self.correct_naming(CAMERA_NAME)}, return_first=True)
        camera.set("xyaxes", array_to_string(look_at_xyaxes(position, CAMERA_AIM_B)))
        camera.set("fovy", str(CAMERA_FOVY_DEG))
        # The mast rises from the chassis at the camera's y; a boom along x, just above the
        # camera, reaches out to it (behind the camera's field of view).
        x, y, z = position
        top = z + 0.03
        mast = find_elements(self.worldbody, "geom", {"name": self.correct_naming("mast_vis")}, return_first=True)
        mast.set("pos", array_to_string(np.array([_MAST_X, y, (_CHASSIS_TOP + top) / 2])))
        mast.set("size", array_to_string(np.array([0.02, 0.02, (top - _CHASSIS_TOP) / 2])))
        boom = find_elements(self.worldbody, "geom", {"name": self.correct_naming("boom_vis")}, return_first=True)
        boom.set("pos", array_to_string(np.array([(_MAST_X + x) / 2, y, top])))
        boom.set("size", array_to_string(np.array([abs(x - _MAST_X) / 2 + 0.02, 0.015, 0.01])))
        support = find_elements(self.worldbody, "body", {"name": self.correct_naming("support")}, return_first=True)
        support.set("pos", array_to_string(np.array([0.0, 0.0, ARM_MOUNT_HEIGHT])))

    @property
    def top_offset(self):
        return np.array((0.0, 0.0, ARM_MOUNT_HEIGHT))

    @property
    def horizontal_radius(self):
        return 0.45


def _swap_visual_meshes(model, targets: dict, by: str) -> None:
    """Replace the visual mesh geoms of ``model`` with one low-poly mesh each.

    ``by="body"``: ``targets`` maps body names; all visual mesh geoms of such a body are
    removed and one geom with the low-poly mesh takes their place (robosuite's per-link
    visual parts share the link frame). ``by="geom"``: ``targets`` maps visual geom names,
    replaced one for one, keeping each geom's pos/quat. Unused mesh assets are dropped, so
    the heavy meshes are not even loaded.
    """
    prefix = model.naming_prefix
    for key, (fname, rgba) in targets.items():
        mesh_name = "mv_lowpoly_" + os.path.splitext(fname)[0]
        if find_elements(model.asset, "mesh", {"name": prefix + mesh_name}, return_first=True) is None:
            model.asset.append(new_element("mesh", name=prefix + mesh_name, file=os.path.join(MESHES, fname)))
        if by == "body":
            body = find_elements(model.worldbody, "body", {"name": prefix + key}, return_first=True)
            old = [g for g in body.findall("geom") if g.get("group") == "1" and g.get("type") == "mesh"]
            anchor = old[0]
        else:
            anchor = find_elements(model.worldbody, "geom", {"name": prefix + key}, return_first=True)
            body, old = None, [anchor]
        geom = deepcopy(anchor)
        for attr in ("material", "name"):
            geom.attrib.pop(attr, None)
        geom.set("mesh", prefix + mesh_name)
        geom.set("rgba", rgba)
        geom.set("name", anchor.get("name") or prefix + key + "_visual")
        parent = body if body is not None else _parent_of(model.worldbody, anchor)
        parent.insert(list(parent).index(anchor), geom)
        for g in old:
            parent.remove(g)
    used = {g.get("mesh") for g in model.worldbody.iter("geom")}
    for mesh in list(model.asset.findall("mesh")):
        if mesh.get("name") not in used:
            model.asset.remove(mesh)
    # robosuite caches geom names at load time: keep its lists in step with the tree.
    names = {g.get("name") for g in model.worldbody.iter("geom")}
    model._visual_geoms = [n for n in model._visual_geoms if model.correct_naming(n) in names]
    model._elements["visual_geoms"] = [g for g in model._elements.get("visual_geoms", []) if g.get("name") in names]


def _parent_of(root, element):
    for parent in root.iter():
        if element in list(parent):
            return parent
    raise ValueError("element not found in tree")


@register_gripper
class MVPandaGripper(PandaGripper):
    """robosuite's Panda gripper (same kinematics, collision geoms, actuators) with
    low-poly visual meshes."""

    def __init__(self, idn=0):
        super().__init__(idn=idn)
        _swap_visual_meshes(self, LOWPOLY_GRIPPER, by="geom")


class MVPanda(ManipulatorModel):
    """Panda arm on the ``MVMobileBase``, with low-poly visual meshes.

    The kinematics, inertias, collision meshes and actuators are robosuite's Panda's.
    """

    arms = ["right"]

    def __init__(self, idn=0):
        super().__init__(xml_path_completion("robots/panda/robot.xml"), idn=idn)
        self.set_joint_attribute(attrib="damping", values=np.array((0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01)))
        _swap_visual_meshes(self, LOWPOLY_ARM, by="body")
        # robosuite's "robotview" camera hangs on the fixed root body, not on the base.
        for camera in list(self.worldbody.iter("camera")):
            if camera.get("name") == self.naming_prefix + "robotview":
                _parent_of(self.worldbody, camera).remove(camera)
        self.cameras = self.get_element_names(self.worldbody, "camera")

    @property
    def default_base(self):
        return "MVMobileBase"

    @property
    def default_gripper(self):
        return {"right": "MVPandaGripper"}

    @property
    def default_controller_config(self):
        return {"right": "default_panda"}

    @property
    def init_qpos(self):
        # robosuite's Panda rest pose: elbow up, hand pointing down in front of the column.
        return np.array([0.0, np.pi / 16.0, 0.0, -np.pi / 2.0 - np.pi / 3.0, 0.0, np.pi - 0.2, np.pi / 4])

    @property
    def base_xpos_offset(self):
        return {"empty": (0.0, 0.0, 0.0)}

    @property
    def top_offset(self):
        return np.array((0, 0, 1.0))

    @property
    def _horizontal_radius(self):
        return 0.5

    @property
    def arm_type(self):
        return "single"


# --- Robot (simulation-side behaviour) ---------------------------------------------------
DEFAULT_CONTROLLER = os.path.join(ASSETS, "mvpanda_osc_pose.json")
POSITION_CONTROLLER = os.path.join(ASSETS, "mvpanda_osc_position.json")
BASE_JOINTS = ("joint_mobile_x", "joint_mobile_y", "joint_mobile_yaw")
#: the sampler's position noise for this planar base: the seed's +-2 cm in x and y; its
#: +-2 mm in z is dropped, since the base pose is in SE(2) as in the paper (a vertical slide
#: would have to carry the whole robot's weight and would sink under it).
BASE_POS_NOISE = (0.02, 0.02, 0.0)


class MVPandaRobot(FixedBaseRobot):
    """The robosuite robot for ``robots="MVPanda"``.

    Defaults: robosuite's OSC_POSE arm controller, delta end-effector commands in the base
    frame, run through ``FastOSC`` (same torques, a fraction of the Python cost). The base
    pose is applied at every reset from ``base_pose`` (set it with ``set_base_pose`` before
    ``env.reset()`` internals reset the robot; the tasks do this).
    """

    def __init__(self, robot_type: str, composite_controller_config=None, **kwargs):
        if composite_controller_config is None:
            composite_controller_config = load_composite_controller_config(controller=DEFAULT_CONTROLLER)
        self._deferred_pushes = []  # see fused_policy_step
        self.references_sim = None  # the MjSim that setup_references last read
        super().__init__(robot_type=robot_type, composite_controller_config=composite_controller_config, **kwargs)
        self.base_pose = BasePose(0.0, 0.0, 0.0, 0.0)

    def _load_controller(self):
        super()._load_controller()
        use_fast_osc(self)
        arm = self.part_controllers["right"]
        self._arm_actuators = np.array(self._ref_actuators_indexes_dict["right"])
        self._arm_ctrl_range = self.sim.model.actuator_ctrlrange[self._arm_actuators].T.copy()
        self._arm_origin_site = self.sim.model.site_name2id(f"{arm.naming_prefix}{arm.part_name}_center")
        self._action_dim = super().action_dim
        if "right_gripper" in self.part_controllers:
            self._grip_actuators = np.array(self._ref_actuators_indexes_dict["right_gripper"])
            self._grip_ctrl_range = self.sim.model.actuator_ctrlrange[self._grip_actuators].T.copy()
            self._grip_lean = self._lean_grip_constants()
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
        arm.update_origin(data.site_xpos[self._arm_origin_site], data.site_xmat[self._arm_origin_site].reshape(3, 3))
        torques = arm.run_controller()
        data.ctrl[self._arm_actuators] = np.clip(torques, self._arm_ctrl_range[0], self._arm_ctrl_range[1])

    def fused_policy_reason(self):
        """None if :meth:`fused_policy_step` does what ``control(action, policy_step=True)``
        does (all but the arm's torques), else why not: it covers robosuite's basic
        composite controller with FastOSC on the arm and the simple grip controller, no
        interpolator, on the gripper, both enabled."""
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
        gripper arithmetic, :meth:`_grip_command`), and the proprioceptive buffers'
        pushes, recorded and applied when a buffer is next read (``_apply_deferred_pushes``).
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
        data.ctrl[self._grip_actuators] = np.clip(self._grip_command(action[start:end]), *self._grip_ctrl_range)
        sensordata = data.sensordata
        self._deferred_pushes.append((
            self._joint_positions, np.array(action), self.torques,
            *(np.array(sensordata[s]) for s in self._ft_slices),
            arm.ref_pos.copy(), arm.ref_ori_mat.copy(), arm._ref_vel6.copy(),
        ))  # fmt: skip

    def _lean_grip_constants(self):
        """What :meth:`_grip_command` needs to compute robosuite's gripper command itself, or
        None where it hands the command to robosuite's code: a gripper model other than
        robosuite's Panda gripper (whose ``format_action`` steps the command by ``speed``
        towards the sign of the action), or a grip controller other than the simple one with
        action scaling and no interpolator."""
        grip, model = self.part_controllers["right_gripper"], self.gripper["right"]
        if type(model).format_action is not PandaGripper.format_action or type(model).speed is not PandaGripper.speed:
            return None
        if type(grip) is not SimpleGripController or not grip.use_action_scaling or grip.interpolator is not None:
            return None
        # the terms robosuite computes at every call, from values fixed once loaded
        ctrl_range = np.stack([grip.actuator_min, grip.actuator_max], axis=-1)
        return {
            "step": np.array([-1.0, 1.0]) * model.speed,
            "bias": 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0]),
            "weight": 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0]),
            "qpos": np.array(grip.qpos_index, dtype=np.intp),
            "qvel": np.array(grip.qvel_index, dtype=np.intp),
        }

    def _grip_command(self, grip_action):
        """The gripper's command (actuator units, before the ``ctrl`` range clip) for the
        gripper part ``grip_action`` of a policy action: what
        ``grip.set_goal(model.format_action(grip_action))`` then ``grip.run_controller()``
        return, with the same state left (the model's ``current_action``, the controller's
        joint state, goal, velocities and update flag) and the same numpy operations on the
        same values, less robosuite's call layers and the terms it recomputes from fixed
        values. robosuite's code where ``_lean_grip_constants`` gave None."""
        grip, model, lean = self.part_controllers["right_gripper"], self.gripper["right"], self._grip_lean
        if lean is None or grip.action_scale is None:  # action_scale: set by the first scale_action
            grip.set_goal(model.format_action(grip_action))
            return grip.run_controller()
        assert len(grip_action) == model.dof
        current = model.current_action = np.clip(model.current_action + lean["step"] * np.sign(grip_action), -1.0, 1.0)
        # SimpleGripController.set_goal: update(), then the scaled goal
        if grip.new_update:
            data = self.sim.data._data
            grip.joint_pos, grip.joint_vel = data.qpos[lean["qpos"]], data.qvel[lean["qvel"]]
            grip.new_update = False
        assert len(current) == grip.control_dim
        clipped = np.clip(current, grip.input_min, grip.input_max)
        grip.goal_qvel = (clipped - grip.action_input_transform) * grip.action_scale + grip.action_output_transform
        # run_controller: velocities from the goal, then mark the state stale
        grip.vels = lean["bias"] + lean["weight"] * np.array(grip.goal_qvel)
        grip.new_update = True
        return grip.vels

    def _apply_deferred_pushes(self):
        """Push the values recorded by :meth:`fused_policy_step` into robosuite's buffers, in
        order, as ``FixedBaseRobot.control`` pushes them at a policy step (with its
        end-effector acceleration estimate: the mean of the last ten velocity differences)."""
        pending, self._deferred_pushes = self._deferred_pushes, []
        for qpos, action, torques, force, torque, ref_pos, ref_ori_mat, vel in pending:
            self.recent_qpos.push(qpos)
            self.recent_actions.push(action)
            self.recent_torques.push(torques)
            self.recent_ee_forcetorques["right"].push(np.concatenate((force, torque)))
            self.recent_ee_pose["right"].push(np.concatenate((ref_pos, T.mat2quat(ref_ori_mat))))
            self.recent_ee_vel["right"].push(vel)
            self.recent_ee_vel_buffer["right"].push(vel)
            diffs = np.vstack([
                self.recent_ee_acc["right"].current,
                self.control_freq * np.diff(self.recent_ee_vel_buffer["right"].buf, axis=0),
            ])  # fmt: skip
            self.recent_ee_acc["right"].push(
                np.array([np.convolve(col, np.ones(10) / 10.0, mode="valid")[0] for col in diffs.transpose()])
            )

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
        self._deferred_pushes = []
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


#: robosuite's proprioceptive buffers, which ``FixedBaseRobot.control`` pushes at each policy step
_POLICY_BUFFERS = ("recent_qpos", "recent_actions", "recent_torques", "recent_ee_forcetorques", "recent_ee_pose",
                   "recent_ee_vel", "recent_ee_vel_buffer", "recent_ee_acc")


def _deferred_buffer(name):
    """A property for robosuite's buffer attribute ``name`` of MVPandaRobot: reading or
    replacing it first applies the pushes that ``fused_policy_step`` recorded, so every
    read sees what robosuite's code would have left there."""
    key = "_" + name

    def get(self):
        if self.__dict__.get("_deferred_pushes"):
            self._apply_deferred_pushes()
        return self.__dict__.get(key)

    def set(self, value):
        if self.__dict__.get("_deferred_pushes"):
            self._apply_deferred_pushes()
        self.__dict__[key] = value

    return property(get, set, doc=f"robosuite's ``{name}``, with the fused policy steps' pushes applied")


for _name in _POLICY_BUFFERS:
    setattr(MVPandaRobot, _name, _deferred_buffer(_name))

ROBOT_CLASS_MAPPING["MVPanda"] = MVPandaRobot
