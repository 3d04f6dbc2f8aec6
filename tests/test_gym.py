"""The gymnasium interface exposes the paper's observation dict and the action box."""
import gymnasium
import numpy as np

import mv_bench  # noqa: F401
from mv_bench.tasks.gym import POLICY_KEYS, make_gym


def test_gym_env_spaces_and_step():
    env = gymnasium.make("mv_bench/Lift-multiview-v0", seed=0)
    obs, info = env.reset(seed=3)
    assert set(obs) == set(POLICY_KEYS)
    assert env.observation_space.contains(obs)
    assert obs["basecam_image"].shape == (48, 64, 3) and obs["basecam_depth"].shape == (48, 64, 1)
    assert env.action_space.shape == (4,)  # Lift: xyz velocity + gripper
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs)
    assert isinstance(reward, float) and terminated is False and "success" in info
    env.close()


def test_gym_reset_seed_reproduces_episode_start():
    env = make_gym("stack", view="multiview")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=12)
    c, _ = env.reset(seed=11)
    assert np.array_equal(a["basecam_image"], c["basecam_image"])
    assert not np.array_equal(a["basecam_image"], b["basecam_image"])
    env.close()
