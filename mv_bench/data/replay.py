"""Replaying a demo in a robosuite env from a recorded state.

A recorded MuJoCo state does not hold everything an env steps from: the controllers keep
state of their own. :func:`resync_controllers` puts them back in their just-reset state
after the sim state was overwritten; :mod:`mv_bench.data.validate` uses it to replay
demos, and the robomimic adaptation (:mod:`mv_bench.compat.robomimic`) after robomimic's
``reset_to``.
"""
import numpy as np


def resync_controllers(env):
    """Put every robot's controllers of robosuite env ``env`` in their just-reset state.

    Call after the sim state was overwritten (``sim.set_state_from_flattened`` +
    ``sim.forward()``). Controllers keep state that is not part of the MuJoCo state:
    the OSC nullspace target ``initial_joint`` and ``initial_ref_pos/ori``, the goal pose
    (``goal_pos``/``goal_ori``), the base frame ``origin_pos/ori``, interpolators, and each
    gripper's accumulated ``current_action``. ``Robot.reset`` builds them from the sim
    state of the episode start; after ``EnvRobosuite.reset_to`` they still describe
    whatever pose the env was last reset to (the noise-free ``init_qpos`` after a model
    reload), so replayed actions diverge at once. This redoes the controller part of
    ``Robot.reset`` from the restored state: rebuild the controllers
    (``_load_controller``, which snapshots the current joints as ``initial_joint``),
    update their origin, reset their goals, and zero the gripper actions.

    For a state recorded right after ``env.reset()`` (what ``playback_dataset
    --use-actions`` restores) this reproduces the controllers exactly; for a mid-episode
    state the recorded nullspace target and gripper action are not in the sim state, so
    the controllers restart from that state instead.
    """
    for robot in env.robots:
        robot._load_controller()
        robot.composite_controller.update_state()
        robot.composite_controller.reset()
        for arm in robot.arms:
            if robot.has_gripper[arm]:
                robot.gripper[arm].current_action = np.zeros(robot.gripper[arm].dof)
    # env-side episode state that is not in the sim state either (mv_bench tasks: the
    # gripper history and the success streak)
    if hasattr(env, "on_state_restored"):
        env.on_state_restored()
