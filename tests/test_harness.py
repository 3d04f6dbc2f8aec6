"""The benchmark harness end to end on the smoke suite: a run killed part-way resumes and
redoes nothing that had finished; records made by other code are stale, refused by
``--resume`` and re-run by ``--rerun-stale``; ``mv-bench verify`` re-makes the records; the
Ray backend gives the local backend's results; ``mv-bench eval`` scores an outside policy
into the leaderboard."""
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from mv_bench import provenance
from mv_bench.harness import lock, records

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE = os.path.join(ROOT, "configs", "suites", "smoke.json")
SMOKE_JOBS = 12  # 2 collect, 2 train, 2 x (2 views + 2 yaw ranges) eval


def mv_bench(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "mv_bench.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=900, **kwargs)


def snapshot(runs):
    """{record path: (mtime_ns, content)} of every record under ``runs``."""
    out = {}
    for dirpath, _, files in os.walk(runs):
        for name in files:
            path = os.path.join(dirpath, name)
            with open(path) as f:
                out[path] = (os.stat(path).st_mtime_ns, f.read())
    return out


def group_alive(pgid: int) -> bool:
    """Whether a process of process group ``pgid`` still runs (zombies do not count)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:  # it exited while we looked
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            return True
    return False


def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """The smoke suite, killed (SIGKILL to the runner's process group) once its first
    training record exists, then finished with --resume."""
    base = tmp_path_factory.mktemp("smoke")
    results, work = str(base / "results"), str(base / "work")
    args = ["--suite", SMOKE, "--results", results, "--work", work, "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "mv_bench.cli", "run", *args], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    train_records = os.path.join(results, "runs", "smoke", "train")
    locks = [os.path.join(folder, lock.LOCK_FILE) for folder in (results, work)]
    deadline = time.time() + 600
    while time.time() < deadline and proc.poll() is None and not all(map(os.path.exists, locks)):
        time.sleep(0.2)
    concurrent = mv_bench("run", *args, "--resume")  # a second run while the first holds the folders
    while time.time() < deadline and proc.poll() is None:
        if os.path.isdir(train_records) and any(files for _, _, files in os.walk(train_records)):
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    # the job processes share the runner's process group and die with it (PR_SET_PDEATHSIG)
    wait_until(lambda: not group_alive(proc.pid), timeout=60, what="the killed run's job processes to exit")
    before = snapshot(os.path.join(results, "runs"))
    stale = [os.path.exists(path) for path in locks]
    again = mv_bench("run", *args)
    resumed = mv_bench("run", *args, "--resume")
    return {"results": results, "work": work, "before": before, "again": again, "resumed": resumed, "pid": proc.pid,
            "concurrent": concurrent, "stale": stale, "locks": locks}


def test_a_second_run_is_refused_while_the_first_runs_and_takes_over_once_it_is_killed(smoke_run):
    concurrent = smoke_run["concurrent"]
    assert concurrent.returncode == 2 and len(concurrent.stderr.strip().splitlines()) == 1, concurrent.stderr
    assert f"is in use by another mv-bench run (pid {smoke_run['pid']}, since " in concurrent.stderr
    assert smoke_run["stale"] == [True, True]  # the killed run left its locks
    assert f"locked by a run that is gone (pid {smoke_run['pid']}); taking it over" in smoke_run["again"].stdout
    assert not any(map(os.path.exists, smoke_run["locks"]))  # the resumed run removed its own at the end


def test_killed_run_resumes_without_redoing_finished_jobs(smoke_run):
    before = smoke_run["before"]
    assert 3 <= len(before) < SMOKE_JOBS  # the two datasets and a policy were done, not everything
    assert not any(p.endswith(".tmp") for p in before)  # no half-written record
    # a second run without --resume refuses to mix with the first
    assert smoke_run["again"].returncode == 2
    assert "pass --resume" in smoke_run["again"].stderr and len(smoke_run["again"].stderr.strip().splitlines()) == 1
    resumed = smoke_run["resumed"]
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert f"{len(before)} skipped" in resumed.stdout
    after = snapshot(os.path.join(smoke_run["results"], "runs"))
    assert len(after) == SMOKE_JOBS
    for path, state in before.items():
        assert after[path] == state, f"{path} was redone"


def test_smoke_run_records_and_report(smoke_run):
    results = smoke_run["results"]
    evals = records.load_records(os.path.join(results, "runs"), kind="eval", suite="smoke")
    assert len(evals) == 8
    for r in evals:
        assert r["episodes"] == 2 and len(r["episode_success"]) == 2 and len(r["episode_returns"]) == 2
        assert r["successes"] == sum(r["episode_success"])
        assert r["git_commit"] is None or len(r["git_commit"]) == 40
        assert r["versions"]["robosuite"] == "1.5.2" and r["hardware"]["cores"] >= 1 and r["wall_time_s"] > 0
        if r["yaw_range"] is not None:
            lo, hi = r["yaw_range"]
            assert all(lo - 0.03 <= yaw <= hi + 0.03 for yaw in r["episode_base_yaw"])  # + the seeding noise
        elif r["eval_view"] == "fixed":
            assert all(yaw == pytest.approx(0.0, abs=1e-9) for yaw in r["episode_base_yaw"])
    # every policy saw the same initial conditions in the same condition
    by_condition = {}
    for r in evals:
        by_condition.setdefault((r["eval_view"], str(r["yaw_range"])), []).append(r["episode_base_yaw"])
    for yaws in by_condition.values():
        assert len(yaws) == 2 and yaws[0] == yaws[1]
    for name in ("leaderboard.md", "leaderboard.csv", "index.html"):
        assert os.path.isfile(os.path.join(results, name)), name
    assert "π_m" in smoke_run["resumed"].stdout  # the leaderboard table is printed
    trains = records.load_records(os.path.join(results, "runs"), kind="train", suite="smoke")
    assert len(trains) == 2 and {r["device"] for r in trains} == {"cpu"}  # train.gpus is 0


def test_ray_backend_gives_the_local_results(smoke_run, tmp_path):
    pytest.importorskip("ray")
    results = str(tmp_path / "results")
    out = mv_bench("run", "--suite", SMOKE, "--backend", "ray", "--results", results, "--work", str(tmp_path / "work"),
                   "--quiet", "--no-report", "--set", 'views=["multiview"]', "--set", "ood=null")
    assert out.returncode == 0, out.stderr[-3000:]
    ray_evals = records.load_records(os.path.join(results, "runs"), kind="eval")
    assert len(ray_evals) == 1
    local = records.read_record(records.record_path(os.path.join(smoke_run["results"], "runs"), "smoke",
                                                    ray_evals[0]["job"]))
    for key in ("config_hash", "episode_success", "episode_steps", "episode_base_yaw"):
        assert ray_evals[0][key] == local[key], key
    assert ray_evals[0]["episode_returns"] == pytest.approx(local["episode_returns"], rel=1e-6)


def test_outside_policy_enters_the_leaderboard(smoke_run, tmp_path):
    module = tmp_path / "my_policies.py"
    module.write_text("import numpy as np\n"
                      "from mv_bench.tasks import POLICY_KEYS\n"
                      "class Still:\n"
                      "    def __init__(self, privileged):\n        self.privileged = privileged\n"
                      "    def reset(self):\n        self.t = 0\n"
                      "    def __call__(self, obs):\n"
                      "        assert ('base_pose' in obs) == self.privileged, sorted(obs)\n"
                      "        assert set(POLICY_KEYS) <= set(obs), sorted(obs)\n"
                      "        self.t += 1\n"
                      "        return np.full(7, np.nan if self.privileged and self.t == 3 else 0.0)\n"
                      "def make_policy():\n    return Still(False)\n"
                      "def make_privileged():\n    return Still(True)\n")
    results = smoke_run["results"]
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    out = mv_bench("eval", "--policy", "my_policies:make_policy", "--task", "door", "--view", "multiview",
                   "--episodes", "2", "--name", "still", "--results", results, "--quiet", env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "0/2 successes" in out.stdout and "privileged" not in out.stdout
    privileged = mv_bench("eval", "--policy", "my_policies:make_privileged", "--task", "door", "--view",
                          "multiview", "--episodes", "2", "--name", "peek", "--results", results, "--quiet",
                          "--observations", "all", env=env)
    assert privileged.returncode == 0, privileged.stderr[-2000:]
    assert "with privileged observations, 2 ended by a non-finite action" in privileged.stdout
    assert "non-finite action: entry 0 is nan" in privileged.stderr
    from mv_bench.tasks import POLICY_KEYS

    outside = {r["policy"]: r for r in records.load_records(os.path.join(results, "runs"), suite="outside")}
    assert outside["still"]["observation_keys"] == sorted(POLICY_KEYS) and outside["still"]["privileged"] is False
    assert "base_pose" in outside["peek"]["observation_keys"] and outside["peek"]["privileged"] is True
    assert outside["peek"]["episode_failure_reason"] == ["non-finite action"] * 2
    assert outside["peek"]["episode_steps"] == [2, 2] and outside["still"]["episode_failure_reason"] == [None, None]
    # the suite's own policies are given the policy keys too, and every eval record lists them
    for r in records.load_records(os.path.join(results, "runs"), kind="eval", suite="smoke"):
        assert r["observation_keys"] == sorted(POLICY_KEYS) and r["privileged"] is False
    again = mv_bench("eval", "--policy", "my_policies:make_policy", "--task", "door", "--view", "multiview",
                     "--episodes", "2", "--name", "still", "--results", results, env=env)
    assert again.returncode == 2 and "exists" in again.stderr
    report = mv_bench("report", "--runs", os.path.join(results, "runs"), "--out", results)
    assert report.returncode == 0, report.stderr[-2000:]
    with open(os.path.join(results, "leaderboard.csv")) as f:
        text = f.read()
    assert "still" in text
    with open(os.path.join(results, "leaderboard.md")) as f:
        text = f.read()
    assert "| still |" in text and "| peek (privileged) |" in text


def _copy_run(smoke_run, tmp_path):
    """A copy of the smoke run's results and work folders (tests that change them)."""
    results, work = str(tmp_path / "results"), str(tmp_path / "work")
    shutil.copytree(smoke_run["results"], results)
    shutil.copytree(smoke_run["work"], work)
    return results, work


def test_a_source_change_makes_every_record_stale_and_resume_refuses(smoke_run, tmp_path):
    results, work = _copy_run(smoke_run, tmp_path)
    before = snapshot(os.path.join(results, "runs"))
    # the same package with one comment more, imported instead of the checkout's
    code = tmp_path / "code"
    shutil.copytree(os.path.join(ROOT, "mv_bench"), code / "mv_bench", ignore=shutil.ignore_patterns("__pycache__"))
    with open(code / "mv_bench" / "harness" / "suite.py", "a") as f:
        f.write("\n# a change that makes no difference but to the source's hash\n")
    out = subprocess.run([sys.executable, "-m", "mv_bench.cli", "run", "--suite", SMOKE, "--results", results,
                          "--work", work, "--quiet", "--resume"], capture_output=True, text=True, timeout=300,
                         cwd=str(tmp_path), env=dict(os.environ, PYTHONPATH=str(code)))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr[-2000:]
    assert f"{SMOKE_JOBS} records in {os.path.join(results, 'runs', 'smoke')} are stale" in out.stderr
    assert "--rerun-stale" in out.stderr
    assert snapshot(os.path.join(results, "runs")) == before  # nothing moved or rewritten


def test_rerun_stale_runs_exactly_the_stale_jobs_and_keeps_the_old_records(smoke_run, tmp_path):
    results, work = _copy_run(smoke_run, tmp_path)
    runs = os.path.join(results, "runs")
    stale = ["eval/door/multiview/4demos/seed1/fixed", "eval/door/fixed/4demos/seed1/yaw+0.20_+0.40"]
    old = {}
    for job in stale:
        path = records.record_path(runs, "smoke", job)
        record = records.read_record(path)
        record["code_fingerprint"] = "0" * 16  # as if other code had made it
        records.write_record(path, record)
        old[path] = record
    before = snapshot(runs)
    args = ["run", "--suite", SMOKE, "--results", results, "--work", work, "--quiet", "--no-report", "--resume"]
    refused = mv_bench(*args)
    assert refused.returncode == 2 and f"2 records in {os.path.join(runs, 'smoke')} are stale" in refused.stderr
    assert snapshot(runs) == before
    rerun = mv_bench(*args, "--rerun-stale")
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"2 jobs run, {SMOKE_JOBS - 2} skipped" in rerun.stdout
    after = snapshot(runs)
    assert set(after) == set(before)
    for path, state in before.items():
        if path in old:  # made again by this code, with the same episodes
            new = records.read_record(path)
            assert new["code_fingerprint"] == provenance.code()["code_fingerprint"]
            assert new["episode_success"] == old[path]["episode_success"]
            assert new["episode_returns"] == old[path]["episode_returns"]
        else:
            assert after[path] == state, f"{path} was redone"
    kept = records.load_records(os.path.join(results, "superseded", "0" * 16, "runs"))
    assert sorted(r["job"] for r in kept) == sorted(stale)
    for r in kept:  # the videos went with their records
        assert all(os.path.isfile(os.path.join(results, "superseded", "0" * 16, v)) for v in r["videos"].values())


def test_verify_agrees_with_the_run_and_finds_a_changed_record(smoke_run, tmp_path):
    results, _ = _copy_run(smoke_run, tmp_path)
    out = mv_bench("verify", results, "--quiet")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "0 disagree" in out.stdout
    assert out.stdout.count("\nagree    eval ") + out.stdout.startswith("agree    eval ") == 8
    assert out.stdout.count("agree    collect") == 2 and out.stdout.count("agree    train") == 2
    # one episode of the first eval record changed: verify (on a sample that holds it) disagrees, naming it
    runs = os.path.join(results, "runs")
    first = records.load_records(runs, kind="eval", suite="smoke")[0]
    first["episode_success"][0] = not first["episode_success"][0]
    first["successes"] = sum(first["episode_success"])
    records.write_record(first.pop("_path"), first)
    out = mv_bench("verify", results, "--quiet", "--sample", "1")
    assert out.returncode == 1, out.stdout[-2000:] + out.stderr[-2000:]
    lines = [line for line in out.stdout.splitlines() if line.startswith("DISAGREE")]
    assert len(lines) == 1 and first["job"] in lines[0] and "episode 0: success" in lines[0]
    # a policy file that is not the one its record names
    train = records.load_records(runs, kind="train", suite="smoke")[0]
    with open(os.path.join(results, train["policy_file"]), "ab") as f:
        f.write(b"x")
    out = mv_bench("verify", results, "--quiet", "--sample", "1")
    assert out.returncode == 1 and f"DISAGREE train   {train['job']}" in out.stdout


def test_the_quick_reference_reproduces_here_from_its_committed_policies():
    """results/reference/quick's records, re-made from its committed policies: a sample of
    its evaluations, every train record's policy file and the first demo of each dataset
    (the whole folder agrees too: its README says how long that takes)."""
    reference = os.path.join(ROOT, "results", "reference", "quick")
    out = mv_bench("verify", reference, "--sample", "2", "--demos", "1", "--quiet")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    assert "0 disagree, 0 skipped" in out.stdout
    assert [line.split()[1] for line in out.stdout.splitlines() if line.startswith("agree")] == [
        "collect", "collect", "train", "train", "eval", "eval"]


def test_verify_bad_input_is_one_line(tmp_path):
    out = mv_bench("verify", str(tmp_path))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1
    assert "not a results folder" in out.stderr


@pytest.mark.parametrize("args, message", [
    (["run", "--suite", "nope.json"], "does not exist"),
    (["eval", "--policy", "no_such_module:f", "--task", "door", "--view", "multiview"], "cannot import"),
    (["eval", "--policy", "missing.pth", "--task", "door", "--view", "multiview"], "does not exist"),
    (["eval", "--policy", "x:y", "--task", "dor", "--view", "multiview"], "unknown task"),
])
def test_cli_bad_input_is_one_line(args, message, tmp_path):
    out = mv_bench(*args, "--results", str(tmp_path)) if args[0] == "eval" else mv_bench(*args)
    assert out.returncode == 2
    assert message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
