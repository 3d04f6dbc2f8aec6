"""The gripper's command at a policy step, computed with robosuite's arithmetic and without
its call layers: robosuite's Panda gripper model (``format_action``) driven by its simple
grip controller (``SimpleGripController``, action scaling, no interpolator).

:func:`lean_grip_constants` gathers, once per controller load, the terms robosuite
recomputes at every call from values fixed once loaded; :func:`grip_command` then gives the
command robosuite's code gives, leaving the same state behind.
"""
from __future__ import annotations

import mujoco
import numpy as np
from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
from robosuite.models.grippers.panda_gripper import PandaGripper

__all__ = ["lean_grip_constants", "grip_command"]


def lean_grip_constants(grip, model) -> dict | None:
    """What :func:`grip_command` needs to compute robosuite's gripper command itself for grip
    controller ``grip`` and gripper model ``model``, or None where it hands the command to
    robosuite's code: a gripper model other than robosuite's Panda gripper (whose
    ``format_action`` steps the command by ``speed`` towards the sign of the action), or a
    grip controller other than the simple one with action scaling and no interpolator."""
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


def grip_command(grip, model, lean: dict | None, grip_action, data: mujoco.MjData) -> np.ndarray:
    """The gripper's command (actuator units, before the ``ctrl`` range clip) for the
    gripper part ``grip_action`` of a policy action: what
    ``grip.set_goal(model.format_action(grip_action))`` then ``grip.run_controller()``
    return, with the same state left (the model's ``current_action``, the controller's
    joint state, goal, velocities and update flag) and the same numpy operations on the
    same values, less robosuite's call layers and the terms it recomputes from fixed
    values. ``lean``: :func:`lean_grip_constants` of ``grip`` and ``model``; robosuite's
    code where it is None. ``data``: the MjData the controller reads its joints from."""
    if lean is None or grip.action_scale is None:  # action_scale: set by the first scale_action
        grip.set_goal(model.format_action(grip_action))
        return grip.run_controller()
    assert len(grip_action) == model.dof
    current = model.current_action = np.clip(model.current_action + lean["step"] * np.sign(grip_action), -1.0, 1.0)
    # SimpleGripController.set_goal: update(), then the scaled goal
    if grip.new_update:
        grip.joint_pos, grip.joint_vel = data.qpos[lean["qpos"]], data.qvel[lean["qvel"]]
        grip.new_update = False
    assert len(current) == grip.control_dim
    clipped = np.clip(current, grip.input_min, grip.input_max)
    grip.goal_qvel = (clipped - grip.action_input_transform) * grip.action_scale + grip.action_output_transform
    # run_controller: velocities from the goal, then mark the state stale
    grip.vels = lean["bias"] + lean["weight"] * np.array(grip.goal_qvel)
    grip.new_update = True
    return grip.vels
