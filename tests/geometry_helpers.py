"""Frames shared by the table tasks' tests (Lift, Stack): world points in the base frame."""
import numpy as np


def rot_z(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def to_base(obs, p_world):
    x, y, z, yaw = obs["base_pose"]
    return rot_z(yaw).T @ (np.asarray(p_world) - np.array([x, y, z]))
