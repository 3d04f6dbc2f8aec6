"""How large the task object and the gripper appear in the base camera's 64x48 image.

A policy can only learn what its image shows, so the framing of the base camera is
measured, not assumed: from MuJoCo's segmentation render of the policy's own image (same
camera, same resolution), this module counts the pixels that belong to

* the **task object**: the first body of the task's ``task_object_bodies`` and every body
  below it (the Lift block, the Stack's blue block, the peg, the door's or drawer's handle);
* the **gripper**: the gripper's root body (the hand) and every body below it (the
  fingers); the arm's links do not count.

``benchmarks/framing.py`` prints these counts at reset over the view arc and its
out-of-distribution extremes, and how often each is visible over expert episodes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mv_bench.experts import make_expert

#: a gripper is "visible" in a frame from this many pixels on (of 64 x 48)
GRIPPER_VISIBLE_PX = 10
#: a task object is "visible" in a frame from this many pixels on
OBJECT_VISIBLE_PX = 5


def _subtree_geoms(model, root_body: int) -> np.ndarray:
    """Bool (ngeom,): the geoms of ``root_body`` and of every body below it."""
    parent = np.asarray(model.body_parentid)
    inside = np.zeros(model.nbody, dtype=bool)
    inside[root_body] = True
    for b in range(1, model.nbody):  # MuJoCo numbers a parent before its children
        inside[b] |= inside[parent[b]]
    return inside[np.asarray(model.geom_bodyid)]


def framing_geoms(env) -> tuple[np.ndarray, np.ndarray]:
    """(object, gripper): bool (ngeom,) masks of the task object's and the gripper's geoms."""
    m = env.sim.model
    obj = _subtree_geoms(m, m.body_name2id(env.task_object_bodies[0]))
    gripper = _subtree_geoms(m, m.body_name2id(env.robots[0].gripper["right"].root_body))
    return obj, gripper


def pixel_counts(env, masks=None) -> tuple[int, int]:
    """(task object pixels, gripper pixels) in the env's current base-camera image."""
    obj, gripper = framing_geoms(env) if masks is None else masks
    ids = env.render_basecam_segmentation()
    seen = ids[ids >= 0]
    return int(obj[seen].sum()), int(gripper[seen].sum())


def object_geom_names(env) -> list:
    """Names of the task object's collision geoms (for the grasp test)."""
    m = env.sim.model
    obj, _ = framing_geoms(env)
    return [m.geom_id2name(g) for g in np.flatnonzero(obj) if m.geom_contype[g] != 0 and m.geom_id2name(g)]


@dataclass
class EpisodeFraming:
    """Per-frame counts of one expert episode (frame 0 is the reset image)."""

    object_px: list
    gripper_px: list
    #: index of the first frame in which the gripper grasps the task object (None: never)
    grasp_frame: int | None
    success: bool


def expert_episode_framing(env, seed: int, expert_seed: int, track_grasp: bool) -> EpisodeFraming:
    """Roll out the task's scripted expert from ``env.reset(seed=seed)``, counting the task
    object's and the gripper's pixels in every frame. With ``track_grasp``, also find the
    first frame in which the gripper grasps the task object (robosuite's grasp test: both
    finger pads touch it)."""
    obs = env.reset(seed=seed)
    expert = make_expert(env, np.random.default_rng(expert_seed))
    expert.reset(obs)
    masks = framing_geoms(env)
    geoms = object_geom_names(env) if track_grasp else None
    counts = [pixel_counts(env, masks)]
    grasp, success, done = None, False, False
    while not done:
        executed, _ = expert.act(obs)
        obs, _, done, info = env.step(executed)
        success = success or bool(info.get("success", False))
        counts.append(pixel_counts(env, masks))
        if track_grasp and grasp is None and env._check_grasp(gripper=env.robots[0].gripper["right"], object_geoms=geoms):
            grasp = len(counts) - 1
    obj, grip = zip(*counts)
    return EpisodeFraming(list(obj), list(grip), grasp, success)


def visible_fractions(episodes, object_until_grasp: bool) -> tuple[float, float]:
    """(gripper, object): the fraction of all frames of ``episodes`` in which the gripper has
    at least ``GRIPPER_VISIBLE_PX`` pixels, and of the frames in which the task object has
    at least ``OBJECT_VISIBLE_PX``; with ``object_until_grasp``, the object's fraction is
    over the frames before each episode's grasp only (all frames of an episode without one)."""
    grip = np.concatenate([np.asarray(e.gripper_px) for e in episodes])
    obj = [np.asarray(e.object_px[: e.grasp_frame] if object_until_grasp and e.grasp_frame is not None else e.object_px)
           for e in episodes]
    obj = np.concatenate(obj)
    return float(np.mean(grip >= GRIPPER_VISIBLE_PX)), float(np.mean(obj >= OBJECT_VISIBLE_PX))


__all__ = ["GRIPPER_VISIBLE_PX", "OBJECT_VISIBLE_PX", "framing_geoms", "pixel_counts", "object_geom_names",
           "EpisodeFraming", "expert_episode_framing", "visible_fractions"]
