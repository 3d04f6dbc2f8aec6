"""Tests for mv_bench.compat.robomimic and the ``python -m mv_bench.robomimic_scripts`` launcher.

They use robosuite's stock ``Lift`` task with ``Panda`` (default BASIC composite controller,
OSC_POSE arm) and build envs the way robomimic does, from env metadata.
"""
import json
import os
import pickle
import re
import subprocess
import sys

import h5py
import mujoco
import numpy as np
import pytest
import torch

from mv_bench import compat as mv_compat
from mv_bench.compat import robomimic as compat
from mv_bench.data.replay import resync_controllers
from mv_bench.training.checkpoint import load_checkpoint

mv_compat.apply()

import robomimic.utils.env_utils as EnvUtils  # noqa: E402  (needs the compat layer first)
import robomimic.utils.file_utils as FileUtils  # noqa: E402
import robomimic.utils.obs_utils as ObsUtils  # noqa: E402
from robomimic.envs.env_robosuite import EnvRobosuite  # noqa: E402

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STEPS = 20
LOW_DIM_KEYS = ["robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object"]
LIFT_KWARGS = dict(robots="Panda", control_freq=20, reward_shaping=False, seed=0)


def init_obs_utils(low_dim=("robot0_eef_pos",), rgb=(), depth=()):
    """Tell robomimic's ObsUtils which observation keys have which modality."""
    ObsUtils.initialize_obs_utils_with_obs_specs(
        {"obs": {"low_dim": list(low_dim), "rgb": list(rgb), "depth": list(depth)}}
    )


def make_env(use_image_obs=False, **env_kwargs):
    """robomimic EnvRobosuite for Lift, built from env metadata as a dataset would give it."""
    env_meta = dict(env_name="Lift", type=1, env_kwargs={**LIFT_KWARGS, **env_kwargs})
    return EnvUtils.create_env_from_metadata(env_meta=env_meta, use_image_obs=use_image_obs)


def record_episode(env, steps=STEPS, seed=0):
    """Reset ``env`` and take ``steps`` random actions, recording what a robomimic dataset holds."""
    actions = np.random.default_rng(seed).uniform(-1, 1, (steps, env.action_dimension))
    obs = env.reset()
    initial = env.get_state()
    states, all_obs, all_next_obs, rewards = [], [], [], []
    for action in actions:
        states.append(env.get_state()["states"])
        all_obs.append(obs)
        obs, reward, _, _ = env.step(action)
        all_next_obs.append(obs)
        rewards.append(reward)
    stack = lambda seq: {k: np.array([o[k] for o in seq]) for k in seq[0]}  # noqa: E731
    return dict(
        initial=initial,
        actions=actions,
        states=np.array(states),
        final_state=env.get_state()["states"],
        obs=stack(all_obs),
        next_obs=stack(all_next_obs),
        rewards=np.array(rewards),
    )


def replay_drift(env, episode, reset_to):
    """Largest state error after each action when replaying ``episode`` from its initial state."""
    env.reset()
    reset_to(env, episode["initial"])
    expected = np.concatenate([episode["states"][1:], episode["final_state"][None]])
    drift = []
    for action, want in zip(episode["actions"], expected):
        env.step(action)
        drift.append(np.abs(env.get_state()["states"] - want).max())
    return np.array(drift)


def launch(*args, timeout=300):
    """Run ``python -m mv_bench.robomimic_scripts ARGS`` with stdin closed."""
    return subprocess.run(
        [sys.executable, "-m", "mv_bench.robomimic_scripts", *args],
        cwd=REPO_ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )


def launcher_stderr(result):
    """stderr lines of a launch, minus robosuite's import-time log lines (from ``import mv_bench``)."""
    return [line for line in result.stderr.splitlines() if not line.startswith("[robosuite ")]


@pytest.fixture(scope="module")
def lowdim_env():
    init_obs_utils()
    return make_env()


@pytest.fixture(scope="module")
def episode(lowdim_env):
    init_obs_utils()
    return record_episode(lowdim_env)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, lowdim_env, episode):
    """A one-demo robomimic-format HDF5 file of ``episode``."""
    path = tmp_path_factory.mktemp("data") / "lift.hdf5"
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        demo = data.create_group("demo_0")
        for group in ("obs", "next_obs"):
            for key, value in episode[group].items():
                demo.create_dataset(f"{group}/{key}", data=value)
        demo.create_dataset("actions", data=episode["actions"])
        demo.create_dataset("rewards", data=episode["rewards"])
        demo.create_dataset("dones", data=(np.arange(STEPS) == STEPS - 1).astype(np.int64))
        demo.create_dataset("states", data=episode["states"])
        demo.attrs["num_samples"] = STEPS
        demo.attrs["model_file"] = episode["initial"]["model"]
        data.attrs["total"] = STEPS
        data.attrs["env_args"] = json.dumps(lowdim_env.serialize())
    return str(path)


def train_config(tmp_path, name, low_dim_keys):
    """Path of a tiny BC config (one epoch of two steps, no rollouts, nothing saved)."""
    config = {
        "algo_name": "bc",
        "experiment": {
            "name": name,
            "validate": False,
            "epoch_every_n_steps": 2,
            "save": {"enabled": False},
            "rollout": {"enabled": False},
            "logging": {"terminal_output_to_txt": False, "log_tb": False},
        },
        "train": {"output_dir": str(tmp_path / "out"), "num_epochs": 1, "batch_size": 4, "cuda": False},
        "observation": {"modalities": {"obs": {"low_dim": low_dim_keys, "rgb": []}}},
    }
    path = tmp_path / f"{name}.json"
    path.write_text(json.dumps(config))
    return str(path)


# --- in-process fixes -------------------------------------------------------------------


def test_apply_is_idempotent_and_stubs_mujoco_py(lowdim_env):
    reset_to, factory = EnvRobosuite.reset_to, FileUtils.policy_from_checkpoint
    mv_compat.apply()
    assert EnvRobosuite.reset_to is reset_to and FileUtils.policy_from_checkpoint is factory
    assert not hasattr(reset_to.__wrapped__, "__wrapped__"), "patched twice"
    assert sys.modules["mujoco_py"].builder.MujocoException is mujoco.FatalError
    assert lowdim_env.rollout_exceptions is mujoco.FatalError


def test_depth_reaches_observation():
    init_obs_utils(rgb=["agentview_image"], depth=["agentview_depth"])
    env = make_env(use_image_obs=True, camera_names=["agentview"], camera_heights=48, camera_widths=64,
                   camera_depths=True)
    obs = env.reset()
    depth = obs["agentview_depth"]
    assert depth.shape == (1, 48, 64) and depth.dtype == np.float32
    assert 0.0 <= depth.min() < depth.max() <= 1.0
    raw = env.env._get_observations(force_update=True)["agentview_depth"]
    np.testing.assert_array_equal(depth, raw[::-1].transpose(2, 0, 1))  # flipped like rgb
    assert obs["agentview_image"].shape == (3, 48, 64)
    assert env.serialize()["env_kwargs"]["camera_depths"] is True  # kept in checkpoint env metadata


def test_depth_only_policy_gets_camera_obs(tmp_path):
    path = tmp_path / "depth_only.hdf5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data/demo_0/actions", data=np.zeros((2, 7)))
        f.create_dataset("data/demo_0/obs/agentview_depth", data=np.zeros((2, 6, 8, 1), dtype=np.float32))
    init_obs_utils(low_dim=(), depth=["agentview_depth"])
    shape_meta = FileUtils.get_shape_metadata_from_dataset(str(path), all_obs_keys=["agentview_depth"])
    assert shape_meta["use_images"] is True  # train.py / checkpoints build envs with use_image_obs=use_images
    assert shape_meta["all_shapes"]["agentview_depth"] == [1, 6, 8]


def test_custom_keys_pass_through_and_object_state_is_optional(lowdim_env):
    init_obs_utils(low_dim=["robot0_eef_pos", "task_phase"], rgb=["basecam_image"], depth=["basecam_depth"])
    rng = np.random.default_rng(0)
    raw = {
        "basecam_image": rng.integers(0, 256, (6, 8, 3), dtype=np.uint8),
        "basecam_depth": rng.random((6, 8, 1), dtype=np.float32),
        "sidecam_depth": rng.random((6, 8, 1), dtype=np.float32),  # unknown to ObsUtils: still a depth key
        "task_phase": np.array([0.5]),
        "robot0_eef_pos": np.zeros(3),
        "unconfigured_key": np.ones(2),
    }
    obs = lowdim_env.get_observation(raw)
    assert set(obs) == {"basecam_image", "basecam_depth", "sidecam_depth", "task_phase", "robot0_eef_pos"}
    np.testing.assert_allclose(obs["basecam_image"], raw["basecam_image"][::-1].transpose(2, 0, 1) / 255.0,
                               rtol=1e-6)
    for key in ("basecam_depth", "sidecam_depth"):
        np.testing.assert_array_equal(obs[key], raw[key][::-1].transpose(2, 0, 1))
    np.testing.assert_array_equal(obs["task_phase"], [0.5])


def test_is_success_returns_python_bools(lowdim_env):
    success = lowdim_env.is_success()
    assert success and all(type(value) is bool for value in success.values())
    json.dumps(success)


def test_replay_from_restored_state_reproduces_episode(lowdim_env, episode):
    init_obs_utils()
    drift = replay_drift(lowdim_env, episode, EnvRobosuite.reset_to)
    assert drift.max() < 1e-5, drift


def test_replay_without_controller_resync_diverges(lowdim_env, episode):
    init_obs_utils()
    drift = replay_drift(lowdim_env, episode, EnvRobosuite.reset_to.__wrapped__)  # robomimic's own reset_to
    assert drift[0] > 1e-3, drift


def test_resync_controllers_rebuilds_controller_state_from_sim(lowdim_env, episode):
    env = lowdim_env
    env.reset()
    for action in episode["actions"][:3]:  # make gripper and goals non-trivial
        env.step(np.concatenate([action[:-1], [1.0]]))
    EnvRobosuite.reset_to.__wrapped__(env, {"states": episode["states"][0]})
    robot = env.env.robots[0]
    arm = robot.part_controllers["right"]
    joints = env.env.sim.data.qpos[arm.qpos_index]
    assert not np.allclose(arm.initial_joint, joints)
    assert np.any(robot.gripper["right"].current_action != 0)

    resync_controllers(env.env)
    arm = robot.part_controllers["right"]
    np.testing.assert_array_equal(arm.initial_joint, joints)
    np.testing.assert_array_equal(arm.goal_pos, arm.ref_pos)
    np.testing.assert_array_equal(arm.goal_ori, arm.ref_ori_mat)
    np.testing.assert_array_equal(robot.gripper["right"].current_action, 0)


def test_checkpoint_with_numpy_stats_loads(tmp_path):
    stats = {"robot0_eef_pos": {"mean": np.arange(3.0), "std": np.ones(3)}}
    path = tmp_path / "model.pth"
    torch.save({"model": {"w": torch.ones(2)}, "obs_normalization_stats": stats}, path)
    with pytest.raises(pickle.UnpicklingError):
        torch.load(path)  # torch's default (weights_only=True) refuses it
    loaded = [FileUtils.load_dict_from_checkpoint(str(path)), FileUtils.maybe_dict_from_checkpoint(ckpt_path=str(path)),
              load_checkpoint(str(path))]
    for ckpt in loaded:
        np.testing.assert_array_equal(ckpt["obs_normalization_stats"]["robot0_eef_pos"]["mean"], np.arange(3.0))
        assert torch.equal(ckpt["model"]["w"], torch.ones(2))
    with pytest.raises(pickle.UnpicklingError):
        torch.load(path)  # loading through load_checkpoint left torch's default as it was


class Payload:
    """An object whose unpickling would call ``os.system``: what no checkpoint may hold."""

    def __reduce__(self):
        return (os.system, ("true",))


def test_checkpoint_loading_refuses_arbitrary_objects(tmp_path):
    path = tmp_path / "evil.pth"
    torch.save({"model": {}, "payload": Payload()}, path)
    for load in (FileUtils.load_dict_from_checkpoint, load_checkpoint):
        with pytest.raises(pickle.UnpicklingError):
            load(str(path))


# --- launcher ---------------------------------------------------------------------------


def test_unknown_script_exits_2_with_one_line():
    result = launch("no_such_script")
    assert result.returncode == 2
    (line,) = launcher_stderr(result)
    assert line.startswith("mv_bench.robomimic_scripts: error: unknown robomimic script 'no_such_script'")


def test_missing_dataset_exits_2(tmp_path):
    missing = str(tmp_path / "missing.hdf5")
    for args in (["--dataset", missing], [f"--dataset={missing}"]):
        result = launch("get_dataset_info", *args)
        assert result.returncode == 2
        assert launcher_stderr(result) == [f"mv_bench.robomimic_scripts: error: --dataset {missing} does not exist"]


def test_get_dataset_info(dataset):
    result = launch("get_dataset_info", "--dataset", dataset)
    assert result.returncode == 0, result.stderr
    assert f"total transitions: {STEPS}" in result.stdout
    assert "total trajectories: 1" in result.stdout


def test_playback_with_actions_does_not_diverge(dataset):
    result = launch("playback_dataset", "--dataset", dataset, "--use-actions", "--n", "1")
    assert result.returncode == 0, result.stderr
    assert "Playing back episode: demo_0" in result.stdout
    # robomimic prints "warning: playback diverged by <err> at step <i>" for any inexact state
    errors = [float(e) for e in re.findall(r"playback diverged by (\S+) at step", result.stdout)]
    assert max(errors, default=0.0) < 1e-5, result.stdout


def test_train_succeeds_with_exit_0(tmp_path, dataset):
    result = launch("train", "--config", train_config(tmp_path, "ok", LOW_DIM_KEYS), "--dataset", dataset)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "finished run successfully!" in result.stdout


def test_failing_train_exits_1_and_existing_output_dir_does_not_prompt(tmp_path, dataset):
    config = train_config(tmp_path, "broken", LOW_DIM_KEYS + ["key_not_in_dataset"])
    old_run = tmp_path / "out" / "broken" / "old_run"
    old_run.mkdir(parents=True)
    result = launch("train", "--config", config, "--dataset", dataset, timeout=120)
    assert result.returncode == 1, result.stdout[-3000:]
    assert "run failed with error" in result.stdout and "key_not_in_dataset" in result.stdout
    assert old_run.is_dir()  # the existing experiment folder was kept ...
    runs = sorted(p.name for p in old_run.parent.iterdir())
    assert len(runs) == 2 and re.fullmatch(r"\d{14}", runs[0]), runs  # ... and this run got its own folder
