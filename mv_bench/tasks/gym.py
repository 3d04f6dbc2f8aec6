"""A gymnasium interface to the mv_bench tasks: the paper's observation dict and the
end-effector-velocity action space.

    from mv_bench.tasks.gym import make_gym
    env = make_gym("door", view="multiview", seed=0)
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Importing this module also registers gymnasium ids ``mv_bench/<gym_name>-<view>-v0`` (for
example ``mv_bench/Door-multiview-v0``; ``gym_name`` is the task class's, see
``mv_bench.tasks.registry``) for ``gymnasium.make``, for every task defined before or after.
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from mv_bench.tasks import POLICY_KEYS, VIEWS, make_env
from mv_bench.tasks.registry import gym_id, on_register


class MVGymEnv(gymnasium.Env):
    """gymnasium wrapper of an mv_bench robosuite env.

    Observations: a ``spaces.Dict`` of ``keys`` (default ``POLICY_KEYS``). Actions: a
    ``spaces.Box`` in [-1, 1]: end-effector velocity in the base frame (3 or 6 dims) and
    the gripper (-1 open, +1 closed). ``terminated`` is the task's held success,
    ``truncated`` the horizon; ``info["success"]`` as in robosuite.
    """

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, env, keys=POLICY_KEYS):
        self.env = env
        self.keys = tuple(keys)
        obs = env.reset()
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise KeyError(f"observation keys not produced by {type(env).__name__}: {missing}")
        self.observation_space = spaces.Dict({k: _space_of(obs[k]) for k in self.keys})
        low, high = env.action_spec
        self.action_space = spaces.Box(low=low.astype(np.float32), high=high.astype(np.float32), dtype=np.float32)
        self.render_mode = "rgb_array"

    def _obs(self, raw):
        return {k: np.asarray(raw[k], dtype=self.observation_space[k].dtype) for k in self.keys}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            # robosuite draws every episode's randomness from env.rng
            self.env.rng = np.random.default_rng(seed)
        return self._obs(self.env.reset()), {}

    def step(self, action):
        raw, reward, done, info = self.env.step(np.asarray(action, dtype=np.float64))
        terminated = bool(info.get("success", False))
        truncated = bool(done and not terminated)
        return self._obs(raw), float(reward), terminated, truncated, info

    def render(self):
        return self.env.render_basecam(256, 192)[0]

    def close(self):
        self.env.close()


def _space_of(value):
    value = np.asarray(value)
    if value.dtype == np.uint8:
        return spaces.Box(0, 255, shape=value.shape, dtype=np.uint8)
    if value.ndim == 3:  # depth image, normalised
        return spaces.Box(0.0, 1.0, shape=value.shape, dtype=np.float32)
    return spaces.Box(-np.inf, np.inf, shape=value.shape, dtype=np.float64)


def make_gym(task: str, view: str = "multiview", keys=POLICY_KEYS, **kwargs) -> MVGymEnv:
    """An mv_bench task (short name or env name) as a gymnasium env."""
    return MVGymEnv(make_env(task, view=view, **kwargs), keys=keys)


def _register_gym_ids(task: str, cls) -> None:
    for view in VIEWS:
        if gym_id(cls, view) not in gymnasium.registry:
            gymnasium.register(id=gym_id(cls, view), entry_point=make_gym, kwargs={"task": task, "view": view})


on_register(_register_gym_ids)
