"""Ground truth for analysis (not an observation): which MuJoCo geom, and which class of
thing (``LABEL_*``), the base camera sees at each pixel."""
from __future__ import annotations

import mujoco
import numpy as np

from mv_bench.robots import mv_panda
from mv_bench.sim import render

#: per-pixel ground-truth classes of ``MVEnv.basecam_labels``
LABEL_ELSEWHERE, LABEL_GRIPPER, LABEL_OBJECT = 0, 1, 2
LABEL_NAMES = ("elsewhere", "gripper", "object")


class GroundTruthLabels:
    """``MVEnv``'s segmentation methods; they need its ``sim``, ``robots`` and
    ``task_object_bodies``."""

    def render_basecam_segmentation(self, width=mv_panda.CAMERA_WIDTH, height=mv_panda.CAMERA_HEIGHT):
        """The MuJoCo geom seen at each base-camera pixel: int32 (H, W) geom ids, -1 where
        no geom is (or something other than a geom), row 0 at the top, pixel for pixel
        the image of :meth:`render_basecam` in the same state."""
        seg = render.render_camera(self.sim, self.robots[0].camera_name, width, height, segmentation=True)
        # (H, W, 2): MuJoCo object type and id per pixel, bottom row first
        ids = np.where(seg[..., 0] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 1], -1)
        return ids[::-1].astype(np.int32)

    def geom_labels(self) -> np.ndarray:
        """uint8 (ngeom,): ``LABEL_GRIPPER`` for the geoms of the gripper (the bodies rigidly
        attached to it and everything below them: the arm's last link, which the hand is
        bolted to, the hand and the fingers), ``LABEL_OBJECT`` for those of
        ``task_object_bodies`` (and the bodies below them), ``LABEL_ELSEWHERE`` otherwise."""
        m = self.sim.model
        parent = np.asarray(m.body_parentid)
        gripper = m.body_name2id(self.robots[0].gripper["right"].root_body)
        while m.body_jntnum[gripper] == 0 and parent[gripper] != 0:  # up through fixed attachments
            gripper = parent[gripper]

        def subtree(root_id):
            inside = np.zeros(m.nbody, dtype=bool)
            inside[root_id] = True
            for b in range(m.nbody):  # MuJoCo numbers a parent before its children
                inside[b] |= b != 0 and inside[parent[b]]
            return inside

        labels = np.full(m.nbody, LABEL_ELSEWHERE, dtype=np.uint8)
        for name in self.task_object_bodies:
            labels[subtree(m.body_name2id(name))] = LABEL_OBJECT
        labels[subtree(gripper)] = LABEL_GRIPPER
        return labels[np.asarray(m.geom_bodyid)]

    def basecam_labels(self, width=mv_panda.CAMERA_WIDTH, height=mv_panda.CAMERA_HEIGHT) -> np.ndarray:
        """uint8 (H, W) ground-truth class of each base-camera pixel (``LABEL_*``; no geom
        counts as ``LABEL_ELSEWHERE``), row 0 at the top."""
        ids = self.render_basecam_segmentation(width, height)
        return np.where(ids >= 0, self.geom_labels()[np.maximum(ids, 0)], LABEL_ELSEWHERE).astype(np.uint8)


__all__ = ["GroundTruthLabels", "LABEL_ELSEWHERE", "LABEL_GRIPPER", "LABEL_OBJECT", "LABEL_NAMES"]
