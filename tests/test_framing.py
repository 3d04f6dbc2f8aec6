"""The base camera's framing: at 64x48 the task object and the gripper are large in the
image at the start of an episode, at the fixed view, on the multiview arc and at the
paper's out-of-distribution extremes; and the counting itself, on a hand-made case."""
import numpy as np
import pytest

import mv_bench  # noqa: F401
from mv_bench.analysis.framing import EpisodeFraming, framing_geoms, pixel_counts, visible_fractions
from mv_bench.tasks import TASKS, make_env

#: yaw offsets (radians): the fixed view, both ends of the multiview arc, both OOD extremes
YAWS = (0.0, -0.59, 0.19, -0.8, 0.4)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_object_and_gripper_are_large_at_reset(task):
    env = make_env(task, view="fixed", seed=0)
    obj_px, grip_px = [], []
    for i, yaw in enumerate(YAWS):
        env.base_yaw_range = (yaw, yaw)
        env.reset(seed=i)
        o, g = pixel_counts(env)
        obj_px.append(o)
        grip_px.append(g)
    env.close()
    # the paper's 64x48 image shows what the policy must see: every count, not only the median
    assert min(obj_px) >= 20, obj_px
    assert min(grip_px) >= 40, grip_px


def test_pixel_counts_agree_with_the_segmentation_labels():
    """The gripper's pixels are a subset of MVEnv's gripper label (which also counts the
    arm's last link), the task object's equal its object label for a one-body object."""
    env = make_env("lift", view="fixed", seed=0)
    env.reset(seed=0)
    labels = env.basecam_labels()
    obj, grip = pixel_counts(env)
    obj_mask, grip_mask = framing_geoms(env)
    env.close()
    assert obj == int((labels == 2).sum())
    assert 0 < grip <= int((labels == 1).sum())
    assert obj_mask.sum() >= 1 and grip_mask.sum() >= 3  # the block; the hand and two fingers


def test_visible_fractions_by_hand():
    a = EpisodeFraming(object_px=[30, 30, 4, 0], gripper_px=[50, 9, 10, 40], grasp_frame=2, success=True)
    b = EpisodeFraming(object_px=[6, 5], gripper_px=[0, 12], grasp_frame=None, success=False)
    # gripper: 50, 10, 40, 12 of 6 frames reach 10 px; object until the grasp: a's first two
    # frames, all of b's (no grasp): 4 of 4 reach 5 px
    assert visible_fractions([a, b], object_until_grasp=True) == (pytest.approx(4 / 6), 1.0)
    # every frame: 30, 30, 6, 5 of 6
    assert visible_fractions([a, b], object_until_grasp=False)[1] == pytest.approx(4 / 6)
    assert np.isclose(visible_fractions([b], object_until_grasp=False)[0], 0.5)
