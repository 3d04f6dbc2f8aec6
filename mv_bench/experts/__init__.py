"""Scripted experts, one per task, that use privileged simulator state and output the
actions a policy would (see ``mv_bench.experts.base``)."""
from __future__ import annotations

import importlib

import numpy as np

from mv_bench.experts.base import DARTNoise, Expert
from mv_bench.tasks import env_name
# robosuite env name -> "module:Class" of its expert, from each task class's ``expert``
from mv_bench.tasks.registry import EXPERTS


class NoExpertError(ValueError):
    """A task without a scripted expert in :data:`EXPERTS`, i.e. whose class declares no
    ``expert`` (message is one line)."""


def expert_class(task: str) -> type:
    """The expert class of a task given by its short or env name; :class:`NoExpertError`
    when :data:`EXPERTS` has none."""
    name = env_name(task)
    if name not in EXPERTS:
        raise NoExpertError(f"no scripted expert for {name}: add it to EXPERTS by declaring "
                            f"expert = 'module:Class' on the task class "
                            f"(experts exist for: {', '.join(sorted(EXPERTS))})")
    module, cls = EXPERTS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def make_expert(env, rng: np.random.Generator, noise: DARTNoise | None = None) -> Expert:
    """The expert for ``env``'s task."""
    return expert_class(type(env).__name__)(env, rng, noise)


def run_episode(env, expert: Expert, seed: int | None = None, record: bool = False):
    """Roll out one episode from ``env.reset(seed=seed)``. Returns ``(success, steps, episode)``;
    ``episode`` is None unless ``record``, else a dict of per-step lists: ``obs`` (before
    each action), ``next_obs``, ``actions`` (the clean actions), ``executed_actions``
    (what was sent to the env: the clean ones plus any DART noise), ``rewards``, ``dones``,
    ``states`` (flattened sim state before each action), plus ``model_file`` (the env's
    MJCF XML) and ``base_pose``."""
    obs = env.reset(seed=seed)
    expert.reset(obs)
    episode = None
    if record:
        episode = dict(obs=[], next_obs=[], actions=[], executed_actions=[], rewards=[], dones=[], states=[],
                       model_file=env.model.get_xml(), base_pose=np.asarray(obs["base_pose"]).copy())
    success, steps, done = False, 0, False
    while not done:
        executed, clean = expert.act(obs)
        state = env.sim.get_state().flatten() if record else None
        next_obs, reward, done, info = env.step(executed)
        steps += 1
        success = success or bool(info.get("success", False))
        if record:
            episode["obs"].append(obs)
            episode["next_obs"].append(next_obs)
            episode["actions"].append(clean)
            episode["executed_actions"].append(executed)
            episode["rewards"].append(float(reward))
            episode["dones"].append(bool(done))
            episode["states"].append(state)
        obs = next_obs
    return success, steps, episode


def success_rate(task: str, view: str, episodes: int, noise: DARTNoise | None = None, progress: bool = False):
    """(success rate, mean episode length in steps) of ``task``'s expert in ``view`` over
    ``episodes`` seeded episodes, each within the task's demo horizon as a collection
    runs it: episode i is ``env.reset(seed=i)`` with the expert's generator
    ``default_rng(10_000 + i)``. No camera is rendered (the experts act on privileged
    state, and rendering does not touch the physics)."""
    from tqdm import tqdm

    from mv_bench.tasks import make_env, task_class

    env = make_env(task, view=view, seed=0, has_offscreen_renderer=False, horizon=task_class(task).demo_horizon)
    successes, steps = 0, []
    try:
        for i in tqdm(range(episodes), desc=f"{task}/{view}", leave=False, disable=not progress):
            ok, n, _ = run_episode(env, make_expert(env, np.random.default_rng(10_000 + i), noise), seed=i)
            successes += ok
            steps.append(n)
    finally:
        env.close()
    return successes / episodes, float(np.mean(steps))


__all__ = ["DARTNoise", "Expert", "EXPERTS", "NoExpertError", "expert_class", "make_expert", "run_episode",
           "success_rate", "env_name"]
