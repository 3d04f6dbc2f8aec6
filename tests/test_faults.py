"""Fault injection: damaged files, a full disk and SIGKILL, against the commands that meet
them. Every case asserts the exit code, the one-line message (never a traceback) and what
is left on disk; docs/faults.md ("What survives what") lists the same cases. The short
forms run by default; ``slow`` runs more offsets, more flips and later kill points."""
import glob
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from checkpoint_helpers import flat_tensors
from demo_helpers import write_reach_dataset
from mv_bench.data import dataset as D
from mv_bench.data.dataset import DatasetError, DatasetWriter, episode_digests

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "bc_quick.json")
SMOKE = os.path.join(ROOT, "configs", "suites", "smoke.json")


def mv_bench(*args, timeout=600, **kwargs):
    return subprocess.run([sys.executable, "-m", "mv_bench.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, **kwargs)


class Ran:
    """What a command did: ``returncode``, ``stdout``, ``stderr``."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def cli(capsys, *args) -> Ran:
    """``mv-bench ARGS`` in this process (an exception, a traceback's cause, fails the test)."""
    from mv_bench.cli import main

    capsys.readouterr()
    code = main(list(args))
    out = capsys.readouterr()
    return Ran(code, out.out, out.err)


def train_quick(capsys, dataset, out) -> Ran:
    """``mv-bench train`` of one bc_quick policy on the 6 demos of ``dataset`` into ``out``."""
    return cli(capsys, "train", "--config", QUICK, "--dataset", str(dataset), "--ensemble", "1", "--demos", "6",
               "--output", str(out), "--device", "cpu")


def assert_one_line_error(proc, *expected, code=2):
    """``proc`` exited with ``code`` and one line on stderr (progress bars aside) holding
    each of ``expected``, and printed no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stdout[-1500:], proc.stderr[-1500:])
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.replace("\r", "\n").splitlines()
             if line.strip() and not line.startswith(("collect ", "train", "eval"))]
    assert len(lines) == 1, proc.stderr[-3000:]
    for text in expected:
        assert text in lines[0], lines[0]


def offsets(size: int, n: int, seed: int) -> list:
    """``n`` byte offsets in (0, size), seeded: where a file is cut or a bit flipped."""
    rng = random.Random(seed)
    return sorted(rng.randrange(1, size) for _ in range(n))


def cut_copies(source: str, folder, n: int, seed: int) -> list:
    """(offset, path) of ``n`` copies of ``source`` in ``folder``, each cut at a seeded offset."""
    raw = open(source, "rb").read()
    copies = []
    for cut in offsets(len(raw), n, seed):
        path = folder / f"cut{cut}{os.path.splitext(source)[1]}"
        path.write_bytes(raw[:cut])
        copies.append((cut, path))
    return copies


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A small Door dataset (6 demos of 12 steps) and a one-epoch quick policy trained on it."""
    root = tmp_path_factory.mktemp("faults")
    data = write_reach_dataset(str(root / "door.hdf5"), 6, 12, counts=[6])
    out = str(root / "policy")
    proc = mv_bench("train", "--config", QUICK, "--dataset", data, "--ensemble", "1", "--seed", "0", "--demos", "6",
                    "--output", out, "--device", "cpu")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {"root": root, "dataset": data, "checkpoint": os.path.join(out, "model_best.pth")}


# --------------------------------------------------------------------------------------
# damaged files
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [pytest.param(3, id="short"), pytest.param(12, marks=pytest.mark.slow, id="long")])
def test_a_dataset_cut_at_any_offset_is_refused_in_one_line(small, tmp_path, capsys, n):
    for cut, path in cut_copies(small["dataset"], tmp_path, n, seed=n):
        validated = cli(capsys, "validate", str(path), "--replay", "0")
        if validated.returncode == 2:  # the file as a whole cannot be read
            assert_one_line_error(validated, str(path))
        else:  # it opens, and what cannot be read is a defect of its own
            assert validated.returncode == 1 and "DEFECT" in validated.stdout and "Traceback" not in validated.stderr
        trained = train_quick(capsys, path, tmp_path / f"out{cut}")
        assert_one_line_error(trained, str(path))
        assert not os.path.exists(tmp_path / f"out{cut}" / "model_best.pth")


def test_a_dataset_with_a_nan_is_refused_by_train_and_listed_by_validate(small, tmp_path, capsys):
    path = tmp_path / "nan.hdf5"
    path.write_bytes(open(small["dataset"], "rb").read())
    with h5py.File(path, "a") as f:
        f["data/demo_2/actions"][5, 0] = np.nan
    trained = train_quick(capsys, path, tmp_path / "out")
    assert_one_line_error(trained, "data/demo_2/actions has 1 non-finite")
    validated = cli(capsys, "validate", str(path), "--replay", "1")
    assert validated.returncode == 1 and "demo_2/actions: 1 non-finite" in validated.stdout
    assert "Traceback" not in validated.stderr


@pytest.mark.parametrize("n", [pytest.param(3, id="short"), pytest.param(10, marks=pytest.mark.slow, id="long")])
def test_a_checkpoint_cut_short_or_with_flipped_bits_never_ends_in_a_traceback(small, tmp_path, capsys, n):
    from mv_bench.training.policy import CheckpointError, CheckpointPolicy

    for _, path in cut_copies(small["checkpoint"], tmp_path, n, seed=n):
        with pytest.raises(CheckpointError, match="not a readable robomimic checkpoint"):
            CheckpointPolicy(str(path))
    raw = open(small["checkpoint"], "rb").read()
    outcomes = []
    for k, at in enumerate(offsets(len(raw), n, seed=100 + n)):
        flipped = bytearray(raw)
        flipped[at] ^= 1 << (k % 8)
        path = tmp_path / f"flip{at}.pth"
        path.write_bytes(bytes(flipped))
        try:
            CheckpointPolicy(str(path))
            outcomes.append("loads")  # a flip in a weight's bytes: another policy, which verify's digest tells
        except CheckpointError:
            outcomes.append("refused")
    assert len(outcomes) == n
    cut = tmp_path / "half.pth"
    cut.write_bytes(raw[: len(raw) // 2])
    scored = cli(capsys, "eval", "--policy", str(cut), "--task", "door", "--view", "multiview", "--episodes", "1",
                 "--results", str(tmp_path / "results"), "--quiet")
    assert_one_line_error(scored, str(cut), "not a readable robomimic checkpoint")
    assert not os.path.exists(tmp_path / "results" / "runs")


def test_a_record_or_suite_cut_short_is_a_one_line_error(tmp_path, capsys):
    from mv_bench.harness import records

    runs = tmp_path / "runs"
    record = records.make_record("eval", "s", "eval/x", "door", "h", 1.0, episodes=1, successes=0)
    path = records.record_path(str(runs), "s", "eval/x")
    records.write_record(path, record)
    text = open(path).read()
    for cut in offsets(len(text), 3, seed=0):
        with open(path, "w") as f:
            f.write(text[:cut])
        reported = cli(capsys, "report", "--runs", str(runs), "--out", str(tmp_path / "out"))
        assert_one_line_error(reported, path)
    suite = open(SMOKE).read()
    for cut in offsets(len(suite), 3, seed=1):
        cut_suite = tmp_path / f"suite{cut}.json"
        cut_suite.write_text(suite[:cut])
        ran = cli(capsys, "run", "--suite", str(cut_suite), "--results", str(tmp_path / "r"), "--work",
                  str(tmp_path / "w"), "--dry-run")
        assert_one_line_error(ran, str(cut_suite))


# --------------------------------------------------------------------------------------
# a full disk
# --------------------------------------------------------------------------------------
@pytest.fixture
def small_disk(tmp_path):
    """A tmpfs of 4 MB at ``tmp_path/disk`` (room for two Door demos, not three); yields
    (its path, a function that resizes it to N MB)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4M", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (not root)")

    def resize(mb: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={mb}M", str(disk)], check=True)

    try:
        yield disk, resize
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_a_collection_onto_a_full_disk_stops_in_one_line_and_resumes_to_the_uninterrupted_dataset(small_disk,
                                                                                                  tmp_path):
    disk, resize = small_disk
    out = str(disk / "door.hdf5")
    args = ["collect", "--task", "door", "--view", "fixed", "--episodes", "3", "--seed", "0", "--workers", "1"]
    full = mv_bench(*args, "--out", out)
    assert_one_line_error(full, "No space left on device", "kept in", "--resume")
    assert not os.path.exists(out)  # no half-written dataset
    kept = sorted(p for p in os.listdir(out + ".parts") if p.startswith("demo_"))
    assert 1 <= len(kept) < 3 and not any(p.endswith(".tmp") for p in os.listdir(out + ".parts"))
    for part in kept:  # every part kept is a whole demo
        with h5py.File(os.path.join(out + ".parts", part), "r") as f:
            assert f["demo/actions"].shape[0] == f["demo"].attrs["num_samples"]
    resize(64)
    resumed = mv_bench(*args, "--out", out, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    whole = str(tmp_path / "whole.hdf5")
    assert mv_bench(*args, "--out", whole).returncode == 0
    assert episode_digests(out) == episode_digests(whole)


def test_a_training_onto_a_full_disk_stops_in_one_line_and_leaves_no_half_written_file(small, small_disk, capsys):
    disk, _ = small_disk
    out = disk / "policy"
    trained = train_quick(capsys, small["dataset"], out)
    assert_one_line_error(trained, str(out), "No space left on device")
    left = os.listdir(out)
    assert "model_best.pth" not in left and not any(name.endswith(".tmp") for name in left)


def test_a_merge_without_room_for_the_dataset_is_refused_before_it_writes(tmp_path, monkeypatch):
    writer = DatasetWriter(str(tmp_path / "d.hdf5"), {"env_name": "MVDoor", "camera": {}})
    episode = {"actions": np.zeros((2, 4)), "rewards": [0.0, 0.0], "dones": [0, 1], "states": np.zeros((2, 3)),
               "model_file": "<mujoco/>", "base_pose": np.zeros(4), "obs": [{"x": np.zeros(2)}] * 2,
               "next_obs": [{"x": np.zeros(2)}] * 2}
    writer.add(0, episode)
    monkeypatch.setattr(D, "_free_bytes", lambda folder: 1000)
    with pytest.raises(DatasetError, match="not enough disk space to merge 1 demos"):
        writer.finalize(seed=0, counts=[1])
    assert not os.path.exists(tmp_path / "d.hdf5") and os.listdir(tmp_path / "d.hdf5.parts")


# --------------------------------------------------------------------------------------
# SIGKILL, then resume
# --------------------------------------------------------------------------------------
def _kill_when(cmd: list, ready, timeout: float = 600) -> None:
    """Start ``cmd`` (mv-bench arguments) in its own process group and SIGKILL the group
    as soon as ``ready()`` holds."""
    proc = subprocess.Popen([sys.executable, "-m", "mv_bench.cli", *cmd], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + timeout
    while not ready():
        assert proc.poll() is None, "it ended before it could be killed"
        assert time.time() < deadline, "timed out"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


@pytest.mark.parametrize("kill_at", [pytest.param(1, id="short"), pytest.param(4, marks=pytest.mark.slow, id="long")])
def test_a_collection_killed_at_a_demo_resumes_to_the_uninterrupted_dataset(tmp_path, kill_at):
    out = str(tmp_path / "door.hdf5")
    args = ["collect", "--task", "door", "--view", "multiview", "--episodes", str(kill_at + 2), "--seed", "3",
            "--workers", "1", "--dart-sigma", "0.1"]

    def parts():
        folder = out + ".parts"
        return len([p for p in os.listdir(folder) if p.endswith(".hdf5")]) if os.path.isdir(folder) else 0

    _kill_when([*args, "--out", out], lambda: parts() >= kill_at)
    assert not os.path.exists(out)
    again = mv_bench(*args, "--out", out)
    assert_one_line_error(again, "--resume")  # the plain command does not start over
    assert mv_bench(*args, "--out", out, "--resume").returncode == 0
    whole = str(tmp_path / "whole.hdf5")
    assert mv_bench(*args, "--out", whole).returncode == 0
    assert episode_digests(out) == episode_digests(whole)


@pytest.mark.parametrize("kill_after", [pytest.param(1, id="short"), pytest.param(3, marks=pytest.mark.slow, id="long")])
def test_a_training_killed_after_an_epoch_resumes_to_the_uninterrupted_weights(small, tmp_path, kill_after):
    config = tmp_path / "quick4.json"
    spec = json.load(open(QUICK))
    spec["train"]["num_epochs"] = kill_after + 2
    config.write_text(json.dumps(spec))
    args = ["train", "--config", str(config), "--dataset", small["dataset"], "--ensemble", "2", "--seed", "1",
            "--demos", "6", "--device", "cpu"]
    out = tmp_path / "killed"

    def epochs():
        log = out / "log.jsonl"
        return log.read_text().count("\n") if log.exists() else 0

    _kill_when([*args, "--output", str(out)], lambda: epochs() >= kill_after)
    assert not (out / "model_best.pth").exists()  # nothing a later step could take for a finished policy
    again = mv_bench(*args, "--output", str(out))
    assert_one_line_error(again, "--resume")
    assert mv_bench(*args, "--output", str(out), "--resume").returncode == 0
    whole = tmp_path / "whole"
    assert mv_bench(*args, "--output", str(whole)).returncode == 0
    assert_same_weights(load_model(out / "model_best.pth"), load_model(whole / "model_best.pth"), kill_after)


def _kill_after(cmd: list, seconds: float) -> bool:
    """Run ``cmd`` (mv-bench arguments) in its own process group and SIGKILL the group
    ``seconds`` after the start; True if it was killed, False if it had ended by then."""
    proc = subprocess.Popen([sys.executable, "-m", "mv_bench.cli", *cmd], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        proc.wait(timeout=seconds)
        return False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return True


def _timed(*args) -> float:
    """Seconds that ``mv-bench ARGS`` takes from start to exit (it must succeed)."""
    start = time.perf_counter()
    proc = mv_bench(*args)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return time.perf_counter() - start


def kill_times(duration: float, n: int, seed: int) -> list:
    """``n`` seeded times in (0.05, 1.0) x ``duration`` at which a command is killed:
    during start-up, during the work, during the final writes."""
    rng = random.Random(seed)
    return sorted(duration * rng.uniform(0.05, 1.0) for _ in range(n))


KILLS = [pytest.param(1, id="short"), pytest.param(6, marks=pytest.mark.slow, id="long")]


@pytest.mark.parametrize("n", KILLS)
def test_a_collection_killed_at_random_times_leaves_nothing_or_the_whole_dataset_and_resumes_to_it(tmp_path, n):
    args = ["collect", "--task", "door", "--view", "fixed", "--episodes", "3", "--seed", "5", "--workers", "1",
            "--dart-sigma", "0.1"]
    whole = str(tmp_path / "whole.hdf5")
    duration = _timed(*args, "--out", whole)
    expected = episode_digests(whole)
    for i, at in enumerate(kill_times(duration, n, seed=11)):
        out = str(tmp_path / f"killed{i}.hdf5")
        _kill_after([*args, "--out", out], at)
        if os.path.exists(out):  # nothing at the output path, or the whole dataset
            assert episode_digests(out) == expected, at
        resumed = mv_bench(*args, "--out", out, "--resume")
        assert resumed.returncode == 0, (at, resumed.stderr[-2000:])
        assert episode_digests(out) == expected, at
        assert not os.path.exists(out + ".parts"), at


@pytest.mark.parametrize("n", KILLS)
def test_a_training_killed_at_random_times_resumes_to_the_uninterrupted_weights(small, tmp_path, n):
    config = tmp_path / "quick3.json"
    spec = json.load(open(QUICK))
    spec["train"]["num_epochs"] = 3
    config.write_text(json.dumps(spec))
    args = ["train", "--config", str(config), "--dataset", small["dataset"], "--ensemble", "2", "--seed", "1",
            "--demos", "6", "--device", "cpu"]
    duration = _timed(*args, "--output", str(tmp_path / "whole"))
    expected = load_model(tmp_path / "whole" / "model_best.pth")
    for i, at in enumerate(kill_times(duration, n, seed=12)):
        out = tmp_path / f"killed{i}"
        killed = _kill_after([*args, "--output", str(out)], at)
        if killed and (out / "model_best.pth").exists():  # only once the run is complete
            assert (out / "summary.json").exists() or (out / "resume.pth").exists(), at
        resumed = mv_bench(*args, "--output", str(out), "--resume")
        assert resumed.returncode == 0, (at, resumed.stderr[-2000:])
        assert_same_weights(load_model(out / "model_best.pth"), expected, at)
        assert not (out / "resume.pth").exists() and not [p for p in os.listdir(out) if p.endswith(".tmp")], at


def load_model(path) -> dict:
    """The ``model`` dict of a checkpoint."""
    import torch

    return torch.load(path, map_location="cpu", weights_only=False)["model"]


def assert_same_weights(a: dict, b: dict, where) -> None:
    """Two robomimic ``model`` dicts hold bit-equal tensors under the same names."""
    import torch

    fa, fb = flat_tensors(a), flat_tensors(b)
    assert fa and fa.keys() == fb.keys(), where
    assert all(torch.equal(fa[k], fb[k]) for k in fa), where


SMOKE_ONE_VIEW = ["--suite", SMOKE, "--set", 'views=["multiview"]', "--set", "ood=null", "--quiet", "--no-report",
                  "--cpus", "1"]


def suite_outcomes(results) -> dict:
    """{job id: what its record says the job produced} of a results folder: per-demo
    digests, every episode's success, steps and base yaw (not the policy file's SHA-256:
    a checkpoint names the folders it was trained in)."""
    found = {}
    for path in sorted(glob.glob(os.path.join(str(results), "runs", "**", "*.json"), recursive=True)):
        with open(path) as f:
            r = json.load(f)
        found[r["job"]] = (r.get("episode_digests"), r.get("episode_success"), r.get("episode_steps"),
                           r.get("episode_base_yaw"))
    return found


@pytest.mark.parametrize("n", [pytest.param(1, id="short"), pytest.param(4, marks=pytest.mark.slow, id="long")])
def test_a_suite_run_killed_at_random_times_resumes_to_the_uninterrupted_outcomes(tmp_path, n):
    base = ["run", *SMOKE_ONE_VIEW, "--set", "eval.videos=false"]

    def run_args(name):
        return [*base, "--results", str(tmp_path / name / "results"), "--work", str(tmp_path / name / "work")]

    def outcomes(name):
        return suite_outcomes(tmp_path / name / "results")

    duration = _timed(*run_args("whole"))
    expected = outcomes("whole")
    assert len(expected) == 3
    for i, at in enumerate(kill_times(duration, n, seed=13)):
        name = f"killed{i}"
        _kill_after(run_args(name), at)
        resumed = mv_bench(*run_args(name), "--resume")
        assert resumed.returncode == 0, (at, resumed.stderr[-2000:])
        assert outcomes(name) == expected, at


def test_a_suite_whose_results_disk_fills_during_the_evaluation_keeps_its_records_and_resumes(small_disk, tmp_path):
    disk, resize = small_disk
    resize(64)
    results, work = disk / "results", tmp_path / "work"
    args = ["run", *SMOKE_ONE_VIEW, "--results", str(results), "--work", str(work)]
    assert mv_bench(*args).returncode == 0
    expected = suite_outcomes(results)
    evals = glob.glob(os.path.join(results, "runs", "**", "eval", "**", "*.json"), recursive=True)
    assert len(evals) == 1
    os.remove(evals[0])
    shutil.rmtree(results / "videos")
    before = {p: open(p, "rb").read() for p in glob.glob(os.path.join(results, "**", "*"), recursive=True)
              if os.path.isfile(p)}
    ballast = disk / "ballast"
    free = os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize
    ballast.write_bytes(b"\0" * (free - 16 * 1024))  # 16 KB left: not room for the evaluation's videos
    full = mv_bench(*args, "--resume")
    assert full.returncode != 0 and "Traceback" not in full.stderr + full.stdout, full.stderr[-2000:]
    assert "No space left on device" in full.stderr and "eval/" in full.stderr, full.stderr[-2000:]
    after = {p: open(p, "rb").read() for p in before}
    assert after == before  # the records, the policy and the lock's folder are as they were
    assert not glob.glob(os.path.join(results, "runs", "**", "eval", "**", "*.json"), recursive=True)
    assert not [p for p in glob.glob(os.path.join(results, "**", "*.tmp"), recursive=True)]
    ballast.unlink()
    resumed = mv_bench(*args, "--resume")
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert suite_outcomes(results) == expected


# --------------------------------------------------------------------------------------
# outside code, and bugs
# --------------------------------------------------------------------------------------
def test_an_outside_policy_module_that_fails_on_import_is_a_one_line_error(tmp_path, capsys, monkeypatch):
    (tmp_path / "typo.py").write_text("def make_policy(:\n")
    (tmp_path / "raises.py").write_text("raise RuntimeError('no GPU here')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    for module, message in (("typo", "importing 'typo' failed (SyntaxError"),
                            ("raises", "importing 'raises' failed (RuntimeError: no GPU here)")):
        scored = cli(capsys, "eval", "--policy", f"{module}:make_policy", "--task", "door", "--view", "multiview",
                     "--results", str(tmp_path / "results"), "--quiet")
        assert_one_line_error(scored, message)


def test_a_bug_is_one_line_without_debug_and_its_traceback_with_it(capsys, monkeypatch):
    from mv_bench import cli as cli_module

    def broken(args):
        raise ValueError("a bug")

    monkeypatch.setattr(cli_module, "_list_tasks", broken)
    assert_one_line_error(cli(capsys, "tasks"), "internal error: ValueError: a bug", "--debug", code=1)
    with pytest.raises(ValueError, match="a bug"):
        cli_module.main(["--debug", "tasks"])
