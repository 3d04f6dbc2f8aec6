"""Scene pieces and start poses the tasks share (world frame W and base frame B, metres).

* The table: ``add_table`` builds one from boxes; ``TABLE_TOP_Z`` is the height of every
  table top in mv_bench.
* The block table of MVLift and MVStack (``add_block_table``) and its 5 cm cubes or other boxes
  (``make_block``, ``set_block_pose``).
* The arm's start orientation, hand pointing straight down with the fingers closing
  along B's y axis (``START_EEF_R_B``), and the fixed start of the table tasks
  (``START_EEF_POS_B``): in the camera's view on the far side of the objects from it, so
  that the whole gripper is in the first image and hides little of the table.
* ``fast_render_settings``: the render settings every task's model gets.
"""
from __future__ import annotations

import numpy as np
from robosuite.models.arenas import Arena
from robosuite.models.objects import BoxObject
from robosuite.utils.mjcf_utils import new_element

from mv_bench.robots import mv_panda

#: height of the table tops (world z)
TABLE_TOP_Z = 0.78
TABLE_RGBA = "0.62 0.48 0.33 1"
#: the arm's start orientation in B: hand pointing straight down, fingers across B's y
START_EEF_R_B = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: the table tasks' fixed start of the grip site in B
START_EEF_POS_B = np.array([0.47, -0.10, 0.90])

# --- the block table (MVLift, MVStack) ------------------------------------------------------
BLOCK_TABLE_X = (0.34, 0.82)
BLOCK_TABLE_Y = (-0.21, 0.20)
BLOCK_HALF = 0.025
#: centre of the boxes the block centres are drawn from (world x, y)
BLOCK_BOX_CENTRE = np.array([0.51, 0.01])
#: the block tasks' workspace centre (what the camera looks at)
BLOCK_WORKSPACE_CENTRE = np.array([0.55, 0.0, mv_panda.CAMERA_AIM_B[2]])
#: height of a resting block's centre
BLOCK_REST_Z = TABLE_TOP_Z + BLOCK_HALF


def add_table(arena: Arena, name: str, centre_xy, top_z: float, half_size_xy, rgba=TABLE_RGBA, thickness=0.04):
    """A fixed table of boxes (top slab and four legs) in the world frame, metres. Returns
    the top slab's geom element; its upper surface is at height ``top_z``."""
    cx, cy = centre_xy
    hx, hy = half_size_xy
    top = new_element("geom", name=f"{name}_top", type="box", pos=f"{cx} {cy} {top_z - thickness / 2}",
                      size=f"{hx} {hy} {thickness / 2}", rgba=rgba, group="0", friction="1 0.005 0.0001")
    top_vis = new_element("geom", name=f"{name}_top_visual", type="box", pos=f"{cx} {cy} {top_z - thickness / 2}",
                          size=f"{hx} {hy} {thickness / 2}", rgba=rgba, group="1", contype="0", conaffinity="0")
    arena.worldbody.append(top)
    arena.worldbody.append(top_vis)
    leg_h = (top_z - thickness) / 2
    for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
        arena.worldbody.append(new_element(
            "geom", name=f"{name}_leg{i}_visual", type="box", pos=f"{cx + sx * (hx - 0.03)} {cy + sy * (hy - 0.03)} {leg_h}",
            size=f"0.025 0.025 {leg_h}", rgba="0.35 0.27 0.2 1", group="1", contype="0", conaffinity="0"))
    return top


def add_block_table(arena) -> None:
    """The table both block tasks use, fixed in the world."""
    (x0, x1), (y0, y1) = BLOCK_TABLE_X, BLOCK_TABLE_Y
    add_table(arena, "table", ((x0 + x1) / 2, (y0 + y1) / 2), TABLE_TOP_Z, ((x1 - x0) / 2, (y1 - y0) / 2))


def make_block(name: str, rgba, half_size=(BLOCK_HALF,) * 3) -> BoxObject:
    """A free-jointed box in one flat colour (no texture): by default a 5 cm cube, else of
    half-sizes ``half_size`` (x, y, z in its own frame, metres)."""
    return BoxObject(name=name, size=list(half_size), rgba=list(rgba), material=None,
                     friction=(1.0, 0.005, 0.0001), density=500.0)


def set_block_pose(sim, block: BoxObject, xy, yaw: float, z: float = BLOCK_REST_Z) -> None:
    """Put ``block`` at rest at (x, y, z), rotated ``yaw`` about world z."""
    quat_wxyz = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    joint = block.joints[0]
    sim.data.set_joint_qpos(joint, np.concatenate([[xy[0], xy[1], z], quat_wxyz]))
    sim.data.set_joint_qvel(joint, np.zeros(6))


def fast_render_settings(task_model) -> None:
    """Rendering at 64x48 on a CPU rasteriser: no shadows, no multisampling, an offscreen
    buffer the size of the image (robosuite grows it on demand for larger renders), and a
    near plane of 0.001 x the model's extent (about 1.3 cm in these scenes: the hand comes
    within a few centimetres of the close base camera), still far enough for a precise
    depth buffer."""
    visual = task_model.root.find("visual")
    for tag, attrs in (
        ("quality", {"shadowsize": "0", "offsamples": "0"}),
        ("global", {"offwidth": str(mv_panda.CAMERA_WIDTH), "offheight": str(mv_panda.CAMERA_HEIGHT)}),
        ("map", {"znear": "0.001", "zfar": "10"}),
    ):
        el = visual.find(tag)
        if el is None:
            el = visual.makeelement(tag, {})
            visual.append(el)
        for k, v in attrs.items():
            el.set(k, v)


__all__ = ["TABLE_TOP_Z", "TABLE_RGBA", "START_EEF_R_B", "START_EEF_POS_B", "BLOCK_HALF", "BLOCK_BOX_CENTRE",
           "BLOCK_WORKSPACE_CENTRE", "BLOCK_REST_Z", "add_table", "add_block_table", "make_block", "set_block_pose",
           "fast_render_settings"]
