"""The gymnasium interface exposes the paper's observation dict and the action box."""
import gymnasium
import numpy as np
import pytest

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


def test_policy_keys_are_defined_once_in_the_task_layer_without_gymnasium():
    import subprocess
    import sys

    import mv_bench.tasks
    import mv_bench.tasks.gym as gym_module

    assert gym_module.POLICY_KEYS is mv_bench.tasks.POLICY_KEYS
    assert "base_pose" not in POLICY_KEYS
    code = "import sys, mv_bench.tasks; print('gymnasium' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "False", out.stderr[-2000:]


def test_step_refuses_non_finite_actions_in_one_line_before_anything_moves():
    from mv_bench.tasks import NonFiniteActionError, make_env

    env = make_env("lift", view="fixed", seed=0)
    env.reset(seed=1)
    state = env.sim.get_state().flatten().copy()
    for action, message in (([0.0, np.nan, 0.0, 0.0], "entry 1 is nan"),
                            (np.array([np.inf, 0.0, -np.inf, 0.0]), "entry 0 is inf, entry 2 is -inf")):
        try:
            env.step(action)
        except ValueError as err:  # a NonFiniteActionError is a ValueError
            assert isinstance(err, NonFiniteActionError)
            assert str(err).startswith("non-finite action: ") and message in str(err) and "\n" not in str(err)
        else:
            raise AssertionError("a non-finite action was stepped")
        assert np.array_equal(env.sim.get_state().flatten(), state)
    env.step(np.zeros(4))  # a finite action still steps
    assert not np.array_equal(env.sim.get_state().flatten(), state)
    env.close()
    genv = make_gym("lift", view="fixed", seed=0)
    genv.reset(seed=1)
    with pytest.raises(ValueError, match="non-finite action"):
        genv.step(np.array([0, 0, 0, np.nan], dtype=np.float32))
    genv.close()
