"""Offscreen rendering of one MuJoCo camera in an env's GL context.

:func:`render_camera` is robosuite's ``MjSim.render`` of an RGB-D image (the same MuJoCo
calls with the same arguments, without its Python layers), in the sim's own GL context and
with the poses brought up to date first, so that an image is a function of the simulator
state. :func:`render_rgbd` turns its output into the images of the observations: rows top
first, metric and normalised depth (``mv_bench.sim.depth``).
"""
from __future__ import annotations

import mujoco
import numpy as np
from robosuite.utils import binding_utils

from mv_bench.sim import gl_contexts
from mv_bench.sim.depth import depth_images_from_zbuffer

__all__ = ["render_camera", "render_rgbd"]


def render_camera(sim, camera_name: str, width: int, height: int, segmentation: bool = False):
    """Camera ``camera_name`` of robosuite's ``MjSim`` ``sim``, rendered in the sim's
    offscreen GL context with the poses up to date: (rgb uint8 (H, W, 3), z-buffer float32
    (H, W)), or with ``segmentation`` robosuite's (H, W, 2) object types and ids; rows
    bottom first."""
    context = sim._render_context_offscreen
    # robosuite makes an env's GL context current only when creating it: with several
    # envs in one process, render in the right one.
    gl_contexts.make_current(context.gl_ctx)
    # After mj_step the poses in mjData still belong to the state before the step;
    # bring them up to date (positions only: no effect on the dynamics), so that an
    # image is a function of the simulator state and a restored state renders the same.
    model, data = sim.model._model, sim.data._data
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    if segmentation or width > context.con.offWidth or height > context.con.offHeight:
        # robosuite decodes segmentation and grows the offscreen buffer
        return sim.render(camera_name=camera_name, width=width, height=height, depth=not segmentation,
                          segmentation=segmentation)
    # robosuite's MjSim.render of an RGB-D image: the same MuJoCo calls with the same
    # arguments, without its Python layers
    context.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
    context.cam.fixedcamid = sim.model.camera_name2id(camera_name)
    viewport = mujoco.MjrRect(0, 0, width, height)
    rgb, zbuffer = np.empty((height, width, 3), dtype=np.uint8), np.empty((height, width), dtype=np.float32)
    with binding_utils._MjSim_render_lock:
        mujoco.mjv_updateScene(model, data, context.vopt, context.pert, context.cam, mujoco.mjtCatBit.mjCAT_ALL,
                               context.scn)
        mujoco.mjr_render(viewport=viewport, scn=context.scn, con=context.con)
        mujoco.mjr_readPixels(rgb=rgb, depth=zbuffer, viewport=viewport, con=context.con)
    return rgb, zbuffer


def render_rgbd(sim, camera_name: str, width: int, height: int, depth_near: float, depth_far: float):
    """Camera ``camera_name``'s rgb uint8 (H, W, 3), metric depth float32 (H, W) in metres
    along the optical axis and normalised depth float32 (H, W, 1) (``depth_near`` and
    ``depth_far``, metres, mapped to 0 and 1, clipped), rows top first, from one render."""
    rgb, zbuf = render_camera(sim, camera_name, width, height)
    extent = sim.model.stat.extent
    znear, zfar = sim.model.vis.map.znear * extent, sim.model.vis.map.zfar * extent
    metric, normalised = depth_images_from_zbuffer(zbuf, znear, zfar, depth_near, depth_far)
    return rgb[::-1], metric, normalised
