"""Datasets: expert collection into robomimic's layout, robomimic's own scripts on them,
replay, filter keys, resumable writes, validation of bad files, and teleoperation."""
import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

import mv_bench  # noqa: F401
from mv_bench.data.collect import attempt_seeds, collect
from mv_bench.data.dataset import DatasetError, DatasetWriter, env_meta, episode_digests, filter_keys
from mv_bench.data.teleop import ScriptedDevice, record_teleop
from mv_bench.data.validate import _replay, validate
from mv_bench.experts import DARTNoise, make_expert, run_episode
from mv_bench.tasks import make_env

PY = sys.executable


def run(*args, timeout=600):
    return subprocess.run([PY, *args], capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def lift_dataset(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("data") / "lift_multiview.hdf5")
    report = collect("lift", "multiview", 4, out, seed=3, workers=1, counts=(2,), progress=False)
    assert report.demos == 4 and os.path.exists(out)
    assert not os.path.exists(out + ".parts")
    return out


def test_layout_matches_robomimic(lift_dataset):
    with h5py.File(lift_dataset, "r") as f:
        data = f["data"]
        meta = json.loads(data.attrs["env_args"])
        assert meta["env_name"] == "MVLift" and meta["type"] == 1 and meta["env_kwargs"]["view"] == "multiview"
        demos = sorted(data.keys())
        assert demos == [f"demo_{i}" for i in range(4)]
        total = 0
        for name in demos:
            d = data[name]
            T = d.attrs["num_samples"]
            total += T
            assert d["actions"].shape == (T, 4) and d["states"].shape[0] == T
            assert d["obs/basecam_image"].shape == (T, 48, 64, 3) and d["obs/basecam_image"].dtype == np.uint8
            assert d["obs/basecam_depth"].shape == (T, 48, 64, 1) and d["obs/basecam_depth"].dtype == np.float32
            assert d["next_obs/robot0_gripper_qpos_history"].shape == (T, 6)
            assert len(d.attrs["base_pose"]) == 4 and "<mujoco" in d.attrs["model_file"]
            # next_obs[t] is obs[t + 1]
            np.testing.assert_array_equal(d["next_obs/basecam_image"][:-1], d["obs/basecam_image"][1:])
            assert d["dones"][-1] == 1
        assert data.attrs["total"] == total
        camera = json.loads(data.attrs["mv_bench"])["camera"]
        assert camera["width"] == 64 and len(camera["T_base_camera"]) == 4
        mask = {k: sorted(x.decode() for x in f["mask"][k]) for k in f["mask"]}
    assert set(mask["2_demos"]) <= set(mask["4_demos"])
    assert set(mask["4_demos_train"]) | set(mask["4_demos_valid"]) == set(mask["4_demos"])
    assert not set(mask["4_demos_train"]) & set(mask["4_demos_valid"])


def test_collected_demos_succeed_and_replay(lift_dataset):
    report = validate(lift_dataset, replay_demos=2)
    assert report.ok, report.text()
    drifts = [float(x.split()[-1]) for x in report.facts["replay drift"].split(",")]  # "demo_0 1.0e-07, ..."
    assert max(drifts) < 1e-5


def test_dart_demos_label_the_clean_expert_actions_and_replay_the_executed_ones(tmp_path):
    """With DART noise, a demo's ``actions`` (what BC learns) are the expert's clean
    commands, re-derived here by re-running the same attempt, and its ``executed_actions``
    the noisy ones that produced the recorded states: replaying those stays on the states,
    replaying the labels drifts off them."""
    sigma, seed = 0.1, 5
    out = str(tmp_path / "lift_dart.hdf5")
    collect("lift", "multiview", 2, out, seed=seed, workers=1, noise=DARTNoise(sigma=sigma), counts=(2,),
            progress=False)
    env = make_env("lift", view="multiview")
    try:
        with h5py.File(out, "r") as f:
            assert json.loads(f["data"].attrs["mv_bench"])["dart_sigma"] == sigma
            for name in ("demo_0", "demo_1"):
                group = f["data"][name]
                labels, executed = np.asarray(group["actions"]), np.asarray(group["executed_actions"])
                env_seed = int(group.attrs["seed"])
                expert_seed = attempt_seeds(seed, env_seed - attempt_seeds(seed, 0)[0])[1]
                expert = make_expert(env, np.random.default_rng(expert_seed), DARTNoise(sigma=sigma))
                _, _, episode = run_episode(env, expert, seed=env_seed, record=True)
                np.testing.assert_array_equal(labels, np.asarray(episode["actions"]))
                np.testing.assert_array_equal(executed, np.asarray(episode["executed_actions"]))
                noise = executed[:, :-1] - labels[:, :-1]
                assert 0.5 * sigma < noise.std() < 1.5 * sigma
                np.testing.assert_array_equal(executed[:, -1], labels[:, -1])  # the gripper is never perturbed
                assert _replay(env, group) < 1e-5
                # the same replay with the labels in place of the executed actions leaves the states
                clean = {"states": np.asarray(group["states"]), "actions": labels}
                assert _replay(env, clean) > 1e-3
    finally:
        env.close()


def test_robomimic_get_dataset_info_reads_it(lift_dataset):
    proc = run("-m", "mv_bench.robomimic_scripts", "get_dataset_info", "--dataset", lift_dataset)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "total transitions" in proc.stdout and "4_demos_train" in proc.stdout


def test_robomimic_playback_with_actions_stays_on_the_recorded_states(lift_dataset):
    proc = run("-m", "mv_bench.robomimic_scripts", "playback_dataset", "--dataset", lift_dataset, "--use-actions", "--n", "1")
    assert proc.returncode == 0, proc.stderr[-2000:]
    # robomimic warns on any inexact state; whatever it reports must be below 1e-5
    diverged = [float(x) for x in re.findall(r"diverged by ([0-9.e+-]+)", proc.stdout + proc.stderr)]
    assert all(d < 1e-5 for d in diverged), diverged[:5]


def test_filter_keys_are_nested_and_split_by_demo():
    names = [f"demo_{i}" for i in range(200)]
    keys = filter_keys(names, range(25, 201, 25), seed=0)
    for small, large in zip(range(25, 176, 25), range(50, 201, 25)):
        assert set(keys[f"{small}_demos"]) < set(keys[f"{large}_demos"])
    assert len(keys["50_demos_train"]) == 40 and len(keys["50_demos_valid"]) == 10
    assert keys != filter_keys(names, range(25, 201, 25), seed=1)


REFERENCE_COLLECTION = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results",
                                    "reference", "ladder_defaults", "runs", "defaults_200demos", "collect")


def test_demos_are_collected_within_the_demo_horizon_and_equal_the_reference_collections(tmp_path):
    # policies play for longer than the experts plan for; the demos are the ones the
    # reference collection (made when both horizons were the demo horizon) recorded
    env = make_env("lift", view="fixed", seed=0)
    assert (env.demo_horizon, env.horizon) == (60, 90)
    env.close()
    out = str(tmp_path / "lift_fixed.hdf5")
    collect("lift", "fixed", 3, out, seed=0, noise=DARTNoise(0.1), counts=(3,), progress=False)
    with open(os.path.join(REFERENCE_COLLECTION, "lift", "fixed.json")) as f:
        reference = json.load(f)
    assert reference["params"] == {**reference["params"], "seed": 0, "dart_sigma": 0.1}
    assert episode_digests(out) == reference["episode_digests"][:3]
    with h5py.File(out, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["env_kwargs"]["horizon"] == 90  # what policies play with


def test_interrupted_collection_leaves_no_file_and_resumes(tmp_path):
    out = str(tmp_path / "lift.hdf5")
    env = make_env("lift", view="fixed", seed=0)
    writer = DatasetWriter(out, env_meta(env))
    ok, _, episode = run_episode(env, make_expert(env, np.random.default_rng([0, 0])), seed=0, record=True)
    assert ok
    writer.add(0, episode)
    env.close()
    # "killed" here: no dataset, a resumable parts folder
    assert not os.path.exists(out) and os.path.isdir(out + ".parts")
    with pytest.raises(DatasetError, match="--resume"):
        collect("lift", "fixed", 2, out, seed=0, progress=False)
    report = collect("lift", "fixed", 2, out, seed=0, resume=True, counts=(1,), progress=False)
    assert report.demos == 2 and os.path.exists(out) and not os.path.exists(out + ".parts")
    assert validate(out, replay_demos=1).ok


def test_a_task_without_an_expert_is_a_clear_error_before_anything_is_written(tmp_path, monkeypatch):
    import mv_bench.experts as experts
    from mv_bench.cli import main

    monkeypatch.delitem(experts.EXPERTS, "MVLift")
    out = tmp_path / "lift.hdf5"
    with pytest.raises(experts.NoExpertError, match="no scripted expert for MVLift: add it to EXPERTS"):
        collect("lift", "fixed", 1, str(out), progress=False)
    assert not os.path.exists(out) and not os.path.exists(str(out) + ".parts")
    assert main(["collect", "--task", "lift", "--view", "fixed", "--episodes", "1", "--out", str(out)]) == 2


def test_collect_into_a_folder_that_cannot_be_written_is_a_one_line_error(tmp_path, capsys):
    from mv_bench.cli import main

    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a folder")
    unwritable = "/proc/x.hdf5" if os.path.isdir("/proc/self") else None  # /proc takes no new files, even as root
    for out, message in ((str(a_file / "x.hdf5"), "cannot make its folder"), (unwritable, "cannot write in /proc")):
        if out is None:
            continue
        code = main(["collect", "--task", "lift", "--view", "fixed", "--episodes", "1", "--out", out])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.startswith("mv-bench: error:") and message in err and "\n" not in err, err
    with pytest.raises(DatasetError, match="cannot write in"):
        collect("lift", "fixed", 1, str(a_file) + "/x.hdf5", progress=False)


def test_validate_rejects_bad_files(tmp_path, lift_dataset):
    text = tmp_path / "notes.hdf5"
    text.write_text("not a dataset\n")
    with pytest.raises(DatasetError, match="not an HDF5 file"):
        validate(str(text))
    truncated = tmp_path / "truncated.hdf5"
    raw = open(lift_dataset, "rb").read()
    truncated.write_bytes(raw[: len(raw) // 3])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        validate(str(truncated))
    foreign = tmp_path / "foreign.hdf5"
    with h5py.File(foreign, "w") as f:
        g = f.create_group("data")
        g.attrs["env_args"] = json.dumps({"env_name": "Lift", "type": 1, "env_kwargs": {"robots": "Panda"}})
        g.attrs["total"] = 0
    with pytest.raises(DatasetError, match="not of an mv_bench task"):
        validate(str(foreign))
    # the CLI: one line, non-zero exit
    for path in (text, truncated, foreign):
        proc = run("-m", "mv_bench.cli", "validate", str(path))
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_validate_reports_defects(tmp_path, lift_dataset):
    broken = str(tmp_path / "broken.hdf5")
    with open(lift_dataset, "rb") as src, open(broken, "wb") as dst:
        dst.write(src.read())
    with h5py.File(broken, "a") as f:
        del f["data/demo_1/obs/basecam_depth"]
        f["data"].attrs["total"] = 1
    report = validate(broken, replay_demos=0)
    assert not report.ok
    assert any("basecam_depth" in d for d in report.defects) and any("total" in d for d in report.defects)
    assert run("-m", "mv_bench.cli", "validate", broken, "--replay", "0").returncode == 1


def test_validate_reports_every_defect_non_finite_values_and_empty_demos_without_a_traceback(tmp_path, lift_dataset):
    broken = str(tmp_path / "broken.hdf5")
    with open(lift_dataset, "rb") as src, open(broken, "wb") as dst:
        dst.write(src.read())
    with h5py.File(broken, "a") as f:
        f["data/demo_0/actions"][3, 1] = np.nan  # the demo validate would replay first
        depth = f["data/demo_1/obs/basecam_depth"]
        depth[0, 0, 0, 0] = np.inf
        demo = f["data/demo_1"]
        del demo["obs/robot0_base_to_eef_pos"]
        empty = f["data"].create_group("demo_9")
        empty.attrs["num_samples"] = 0
        empty.attrs["model_file"] = demo.attrs["model_file"]
    proc = run("-m", "mv_bench.cli", "validate", broken, "--replay", "2")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    defects = [line for line in proc.stdout.splitlines() if "DEFECT" in line]
    for expected in ("demo_0/actions: 1 non-finite", "demo_1/obs/basecam_depth: 1 non-finite",
                     "demo_1/obs: missing key robot0_base_to_eef_pos", "demo_9: holds no samples"):
        assert any(expected in d for d in defects), (expected, defects)
    (replayed,) = [line for line in proc.stdout.splitlines() if "replay drift:" in line]
    assert "demo_0" not in replayed and "demo_1" not in replayed  # a demo with a defect is not replayed


def test_teleop_loop_records_a_scripted_device_and_appends(tmp_path):
    """A device that replays an expert's motion through robosuite's Device interface: the
    loop keeps the successful episode, discards a reset one, and appends to the file."""
    env = make_env("lift", view="multiview", seed=0)
    seed = 5
    ok, _, expert_episode = run_episode(env, make_expert(env, np.random.default_rng(1)), seed=seed * 1_000_003, record=True)
    assert ok
    step = env.robots[0].part_controllers["right"].output_max[0]
    states = [dict(dpos=a[:3] * step, rotation=np.eye(3), raw_drotation=np.zeros(3), grasp=a[-1] > 0, reset=False)
              for a in expert_episode["actions"]]
    out = str(tmp_path / "teleop.hdf5")
    counts = record_teleop(env, ScriptedDevice(env, states), out, episodes=1, seed=seed)
    assert counts == {"kept": 1, "discarded": 0}
    reset_now = [dict(dpos=np.zeros(3), rotation=np.eye(3), raw_drotation=np.zeros(3), grasp=False, reset=True)]
    counts = record_teleop(env, ScriptedDevice(env, reset_now), out, episodes=1, seed=seed)
    assert counts == {"kept": 0, "discarded": 1}
    with h5py.File(out, "r") as f:
        assert len([k for k in f["data"] if k.startswith("demo_")]) == 1
        np.testing.assert_allclose(f["data/demo_0/actions"][:, :3], np.clip(np.asarray(expert_episode["actions"])[:, :3], -1, 1))
    env.close()
    assert validate(out, replay_demos=1).ok
