"""MVPanda's robosuite models (XML and geometry): the mobile base with the base camera's
rig, the Panda arm on it, the gripper, and the base camera's placement and intrinsics.
Frames and units are those of ``mv_bench.robots.mv_panda`` (metres, radians; B the base
frame, C the camera's optical frame).

Rendering is the hot path (a 64x48 RGB-D image every control step), so the arm and the
gripper use the low-poly visual meshes in ``assets/meshes`` (made once by
``scripts/make_lowpoly_meshes.py``) instead of robosuite's ~345k-vertex visual meshes.
"""
from __future__ import annotations

import os
from copy import deepcopy

import numpy as np
from robosuite.models.bases import register_base
from robosuite.models.bases.mobile_base_model import MobileBaseModel
from robosuite.models.grippers import register_gripper
from robosuite.models.grippers.panda_gripper import PandaGripper
from robosuite.models.robots.manipulators.manipulator_model import ManipulatorModel
from robosuite.utils.mjcf_utils import array_to_string, find_elements, new_element, xml_path_completion

from mv_bench.robots import camera as cam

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
