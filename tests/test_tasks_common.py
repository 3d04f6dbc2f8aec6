"""Properties every task must have: identical spaces across views, initial states that are
a function of the seed alone (across fresh processes), and demos that replay exactly."""
import json
import subprocess
import sys

import numpy as np
import pytest

import mv_bench  # noqa: F401
from mv_bench.data.collect import collect
from mv_bench.data.validate import validate
from mv_bench.tasks import TASKS, VIEWS, make_env

FINGERPRINT = r"""
import hashlib, importlib, json, sys
import mv_bench
from mv_bench.tasks import TASKS, VIEWS, make_env
tasks = sorted(TASKS)
if sys.argv[1:]:  # task modules the package does not import: their tasks only
    for module in sys.argv[1:]:
        importlib.import_module(module)
    tasks = sorted(set(TASKS) - set(tasks))
out = {}
for task in tasks:
    for view in VIEWS:
        env = make_env(task, view=view, seed=7)
        obs = env.reset()
        h = hashlib.sha256(env.sim.get_state().flatten().tobytes())
        h.update(obs["basecam_image"].tobytes()); h.update(obs["basecam_depth"].tobytes())
        out[f"{task}/{view}"] = h.hexdigest()
        env.close()
print(json.dumps(out))
"""


def fingerprints_in_two_processes(*modules):
    """The seeded initial states' and images' fingerprints (one per task and view), each
    from a fresh process: every registered task's, or only those of the task modules
    ``modules`` (which the package does not import)."""
    runs = [subprocess.run([sys.executable, "-c", FINGERPRINT, *modules], capture_output=True, text=True, timeout=600)
            for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr[-2000:]
    return [json.loads(r.stdout.strip().splitlines()[-1]) for r in runs]


def test_seeded_initial_states_and_images_match_across_fresh_processes():
    a, b = fingerprints_in_two_processes()
    assert a == b
    assert len(set(a.values())) == len(a) == 2 * len(TASKS)  # and every (task, view) differs


@pytest.mark.parametrize("task", sorted(TASKS))
def test_observation_and_action_specs_identical_across_views(task):
    specs = []
    for view in VIEWS:
        env = make_env(task, view=view, seed=0)
        obs = env.reset()
        specs.append(({k: (np.asarray(v).shape, np.asarray(v).dtype) for k, v in obs.items()},
                      [a.tolist() for a in env.action_spec]))
        env.close()
    assert specs[0] == specs[1]


@pytest.mark.parametrize("task", sorted(TASKS))
def test_reward_scale_none_gives_the_unnormalised_reward(task):
    """robosuite's convention: ``reward_scale=None`` is the task's own reward, a number
    scales it so that success pays that number."""
    rewards = {}
    for scale in (None, 1.0, 3.0):
        env = make_env(task, view="fixed", seed=0, reward_scale=scale, has_offscreen_renderer=False)
        env.reset(seed=4)
        rewards[scale] = [env.step(np.full(env.action_dim, 0.3))[1] for _ in range(3)]
        env.close()
    success_reward = type(env).success_reward
    assert success_reward > 1.0 and rewards[None][0] > 0.0
    np.testing.assert_allclose(np.array(rewards[1.0]) * success_reward, rewards[None], rtol=1e-12)
    np.testing.assert_allclose(rewards[3.0], np.array(rewards[1.0]) * 3.0, rtol=1e-12)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_collected_demo_replays_through_robomimic(task, tmp_path):
    """One multiview expert demo per task: our replay stays within 1e-5 of the recorded
    states, and robomimic's playback_dataset --use-actions reports nothing larger."""
    out = collected_demo(task, tmp_path)
    proc = subprocess.run([sys.executable, "-m", "mv_bench.robomimic_scripts", "playback_dataset", "--dataset", out,
                           "--use-actions", "--n", "1"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    import re

    diverged = [float(x) for x in re.findall(r"diverged by ([0-9.e+-]+)", proc.stdout + proc.stderr)]
    assert all(d < 1e-5 for d in diverged), max(diverged)


def collected_demo(task, tmp_path):
    """The path of one multiview expert demo of ``task`` (seed 1) under ``tmp_path``, after
    checking that it validates and that our replay of it stays within 1e-5 of the
    recorded states."""
    out = str(tmp_path / f"{task}.hdf5")
    collect(task, "multiview", 1, out, seed=1, counts=(), progress=False)
    report = validate(out, replay_demos=1)
    assert report.ok, report.text()
    return out


# two tasks for time: a cabinet and a block task, both with OSC_POSE
@pytest.mark.parametrize("task", ["door", "stack"])
def test_hard_reset_episodes_equal_soft_reset_ones(task):
    """A hard reset (a new MjSim from the XML, so the robot's references are made again
    before the start-pose hook) gives the episodes that resetting the same sim gives."""
    envs = [make_env(task, view="multiview", seed=5, hard_reset=h) for h in (False, True)]
    rng = np.random.default_rng(0)
    low, high = envs[0].action_spec
    for episode in range(3):
        for env in envs:
            env.reset(seed=10 + episode)
        sims = [env.sim for env in envs]
        assert np.array_equal(sims[0].get_state().flatten(), sims[1].get_state().flatten()), f"episode {episode}"
        for _ in range(4):
            action = rng.uniform(low, high)
            obs = [env.step(action)[0] for env in envs]
        assert np.array_equal(sims[0].get_state().flatten(), sims[1].get_state().flatten())
        assert obs[0]["basecam_image"].tobytes() == obs[1]["basecam_image"].tobytes()
    assert envs[1].robots[0].references_sim is envs[1].sim
    for env in envs:
        env.close()
