"""robosuite's proprioceptive buffers with the policy step's pushes deferred.

At each policy step robosuite's ``FixedBaseRobot.control`` pushes the joint positions, the
action, the torques, the hand's force and torque, the end-effector pose and velocity and an
acceleration estimate into the robot's buffers (``recent_qpos``, ...). Nothing reads them
during a control step, so :class:`DeferredPolicyBuffers` (a robot mixin, before
robosuite's robot class in the bases) records the values (:meth:`defer_policy_push`) and
pushes them, in order, when a buffer is next read or replaced: every read sees what
robosuite's code would have left there.
"""
from __future__ import annotations

import numpy as np
from robosuite.utils import transform_utils as T

__all__ = ["DeferredPolicyBuffers", "POLICY_BUFFERS"]

#: robosuite's proprioceptive buffers, which ``FixedBaseRobot.control`` pushes at each policy step
POLICY_BUFFERS = ("recent_qpos", "recent_actions", "recent_torques", "recent_ee_forcetorques", "recent_ee_pose",
                  "recent_ee_vel", "recent_ee_vel_buffer", "recent_ee_acc")


class DeferredPolicyBuffers:
    """Robot mixin for one arm (``"right"``): the buffers of :data:`POLICY_BUFFERS` as
    properties that first apply the pushes recorded by :meth:`defer_policy_push`. The
    robot calls :meth:`discard_deferred_pushes` in its ``__init__``, before robosuite's."""

    def defer_policy_push(self, qpos, action, torques, force, torque, ref_pos, ref_ori_mat, vel) -> None:
        """Record one policy step's pushes: joint positions, action, torques (N m), the
        hand's force (N) and torque (N m), the end-effector position (m, world), rotation
        matrix and velocity (6,: m/s then rad/s, world). The arrays must be the caller's
        copies."""
        self._deferred_pushes.append((qpos, action, torques, force, torque, ref_pos, ref_ori_mat, vel))

    def discard_deferred_pushes(self) -> None:
        """Drop the recorded pushes (the buffers are about to be made anew, at a reset)."""
        self._deferred_pushes = []

    def _apply_deferred_pushes(self):
        """Push the values recorded by :meth:`defer_policy_push` into robosuite's buffers, in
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


def _deferred_buffer(name):
    """A property for robosuite's buffer attribute ``name``: reading or replacing it first
    applies the recorded pushes, so every read sees what robosuite's code would have left
    there."""
    key = "_" + name

    def get(self):
        if self.__dict__.get("_deferred_pushes"):
            self._apply_deferred_pushes()
        return self.__dict__.get(key)

    def set(self, value):
        if self.__dict__.get("_deferred_pushes"):
            self._apply_deferred_pushes()
        self.__dict__[key] = value

    return property(get, set, doc=f"robosuite's ``{name}``, with the deferred policy-step pushes applied")


for _name in POLICY_BUFFERS:
    setattr(DeferredPolicyBuffers, _name, _deferred_buffer(_name))
