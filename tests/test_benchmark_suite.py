"""Suites, their expansion into jobs, run records, the runner's plan and its GPU
scheduling (no simulation)."""
import concurrent.futures
import json
import os
import sys
import threading
import time

import pytest

from mv_bench import provenance
from mv_bench.harness import records
from mv_bench.harness import backends, runner
from mv_bench.harness.jobs import Paths, train_device
from mv_bench.harness.gpus import GpuPool, local_gpu_ids, visible_gpus
from mv_bench.harness.runner import RunError, plan, schedule
from mv_bench.harness.suite import SuiteError, count_jobs, expand, load_suite
from mv_bench.robots.placement import MULTIVIEW_YAW_BOUNDS, STACK_YAW_BOUNDS

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SUITES = os.path.join(ROOT, "configs", "suites")


def suite_file(tmp_path, **fields):
    """A suite of bc_quick (best-validation weights, so no snapshot ensemble) with ``fields``
    (``train``'s keys merged into that)."""
    train = {"config": os.path.join(ROOT, "configs", "bc_quick.json"), "snapshot_ensemble": None,
             **fields.pop("train", {})}
    spec = {"name": "t", "train": train, **fields}
    path = tmp_path / "suite.json"
    path.write_text(json.dumps(spec))
    return str(path)


def test_paper_suite_is_the_papers_grid():
    suite = load_suite(os.path.join(SUITES, "paper.json"))
    jobs = expand(suite)
    # 5 tasks x 2 views datasets; x 8 demo counts x 5 seeds policies; each evaluated in
    # both views, and the 200-demo ones in 12 yaw ranges
    assert count_jobs(jobs) == {"collect": 10, "train": 400, "eval": 400 * 2 + 5 * 2 * 5 * 12}
    assert len({j.id for j in jobs}) == len(jobs)
    evals = [j for j in jobs if j.kind == "eval"]
    assert {j.params["env_seed"] for j in evals} == {100}
    assert {j.params["episodes"] for j in evals} == {50}
    ood = [j for j in evals if j.params["yaw_range"] is not None]
    assert {j.params["demos"] for j in ood} == {200}
    ranges = sorted({tuple(j.params["yaw_range"]) for j in ood})
    assert len(ranges) == 12 and ranges[0] == (-0.8, -0.7) and ranges[-1] == (0.3, 0.4)
    assert all(j.params["eval_view"] == "multiview" for j in ood)
    collects = [j for j in jobs if j.kind == "collect"]
    assert {j.params["episodes"] for j in collects} == {200}
    assert collects[0].params["counts"] == list(range(25, 201, 25))
    # each policy's record names the yaws it was trained on: its task's own arc (Stack's is wider)
    train_yaws = {(j.task, j.params["train_view"]): tuple(j.params["train_yaw_range"]) for j in evals}
    assert train_yaws[("stack", "multiview")] == STACK_YAW_BOUNDS
    assert train_yaws[("door", "multiview")] == train_yaws[("lift", "multiview")] == MULTIVIEW_YAW_BOUNDS
    assert train_yaws[("stack", "fixed")] == (0.0, 0.0)
    # pi_m and pi_f each in T_m and T_f
    door = {(j.params["train_view"], j.params["eval_view"]) for j in evals if j.task == "door" and j.params["yaw_range"] is None}
    assert door == {("multiview", "multiview"), ("multiview", "fixed"), ("fixed", "multiview"), ("fixed", "fixed")}


def test_jobs_come_after_their_dependencies():
    for name in ("paper", "quick", "smoke"):
        seen = set()
        for job in expand(load_suite(os.path.join(SUITES, f"{name}.json"))):
            assert all(dep in seen for dep in job.deps), job.id
            seen.add(job.id)


def test_config_hash_follows_what_determines_a_result(tmp_path):
    base = {j.id: j.config_hash for j in expand(load_suite(suite_file(tmp_path, demo_counts=[10])))}
    more_epochs = {j.id: j.config_hash for j in expand(load_suite(
        suite_file(tmp_path, demo_counts=[10]), ["train.overrides={\"train\": {\"num_epochs\": 2}}"]))}
    for job_id in base:
        if job_id.startswith("collect/"):
            assert base[job_id] == more_epochs[job_id]  # collection does not depend on training
        else:
            assert base[job_id] != more_epochs[job_id], job_id  # training and everything after it does
    # the number of evaluation workers does not change a result, nor where training runs
    for resources in (["eval.workers=2"], ["train.gpus=0.25"]):
        assert {j.id: j.config_hash for j in expand(load_suite(suite_file(tmp_path, demo_counts=[10]), resources))} \
            == base, resources


def test_a_suite_without_training_settings_trains_snapshot_ensembles_of_the_benchmark_config():
    suite = load_suite(os.path.join(ROOT, "configs", "ladder", "defaults_200demos.json"))
    train = [j for j in expand(suite) if j.kind == "train"]
    assert train and all(j.params["snapshot_ensemble"] == [30, 40, 50] and j.params["ensemble"] == 1
                         and j.params["config"] == os.path.join(ROOT, "configs", "bc_benchmark.json") for j in train)


@pytest.mark.parametrize("fields, message", [
    ({"bogus": 1}, "suite key 'bogus' does not exist"),
    ({"eval": {"episode": 3}}, "suite key 'eval.episode' does not exist"),
    ({"tasks": ["dor"]}, "unknown task 'dor'"),
    ({"views": ["side"]}, "unknown view 'side'"),
    ({"demo_counts": [0]}, "'demo_counts' must hold positive integers"),
    ({"eval": {"env_seed": 0}}, "policies would be scored on training scenes"),
    ({"ood": {"demos": 7}}, "ood.demos (7) must be one of demo_counts"),
    ({"ood": {"demos": 200, "yaw_ranges": [[0.2, 0.1]]}}, "lo <= hi"),
    ({"train": {"config": "nope.json"}}, "does not exist"),
    ({"train": {"snapshot_ensemble": [3, 5]}}, "needs experiment.save.on_best_validation false"),
    ({"train": {"config": os.path.join(ROOT, "configs", "bc_benchmark.json"), "snapshot_ensemble": [30, 40, 50],
                "overrides": {"train": {"num_epochs": 40}}}}, "epoch 50 is after the run's last"),
])
def test_bad_suites_are_one_line_errors(tmp_path, fields, message):
    with pytest.raises(SuiteError, match=None) as err:
        load_suite(suite_file(tmp_path, **fields))
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("value", ["2", "-0.5", "true", "\"half\""])
def test_train_gpus_is_a_share_of_one_gpu(tmp_path, value):
    with pytest.raises(SuiteError, match="train.gpus must be a number from 0 to 1"):
        load_suite(suite_file(tmp_path), [f"train.gpus={value}"])


def test_bad_suite_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SuiteError, match="not valid JSON"):
        load_suite(str(bad))
    with pytest.raises(SuiteError, match="does not exist"):
        load_suite(str(tmp_path / "missing.json"))
    with pytest.raises(SuiteError, match="expected KEY=VALUE"):
        load_suite(suite_file(tmp_path), ["eval.episodes"])


def fake_record(paths, job):
    record = records.make_record(job.kind, paths.suite, job.id, job.task, job.config_hash, 1.0)
    records.write_record(paths.record(job), record)


def test_plan_skips_finished_jobs_and_redoes_missing_artifacts(tmp_path):
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"])))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    todo, finished, _ = plan(jobs, paths, resume=False)
    assert [j.id for j in todo] == [j.id for j in jobs] and not finished

    collect, train, evals = jobs[0], jobs[1], jobs[2:]
    for job in (collect, train):
        fake_record(paths, job)
    with pytest.raises(RunError, match="pass --resume"):
        plan(jobs, paths, resume=False)
    # the checkpoint is gone and evaluations still need it: train again; the dataset too
    todo, finished, _ = plan(jobs, paths, resume=True)
    assert [j.id for j in todo] == [j.id for j in jobs] and not finished
    # with both artifacts there, only the evaluations run
    for artifact in (paths.artifact(collect), paths.artifact(train)):
        os.makedirs(os.path.dirname(artifact), exist_ok=True)
        open(artifact, "w").close()
    todo, finished, _ = plan(jobs, paths, resume=True)
    assert [j.id for j in todo] == [j.id for j in evals] and finished == {collect.id, train.id}
    # once everything is evaluated, nothing runs, whether or not the artifacts exist
    for job in evals:
        fake_record(paths, job)
    os.remove(paths.artifact(train))
    todo, finished, _ = plan(jobs, paths, resume=True)
    assert todo == [] and finished == {j.id for j in jobs}


def test_plan_counts_records_of_other_code_as_stale_and_reruns_them_when_asked(tmp_path):
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"])))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    collect, train, evals = jobs[0], jobs[1], jobs[2:]
    for job in jobs:
        fake_record(paths, job)
    for artifact in (paths.artifact(collect), paths.artifact(train)):
        os.makedirs(os.path.dirname(artifact), exist_ok=True)
        open(artifact, "w").close()
    todo, finished, stale = plan(jobs, paths, resume=True)
    assert todo == [] and not stale  # all made by this code
    # the training record from other code: it and the evaluations that read its policy are stale
    old = records.read_record(paths.record(train))
    old.update(code_fingerprint="0123456789abcdef", git_commit="f" * 40)
    records.write_record(paths.record(train), old)
    with pytest.raises(RunError) as refused:
        plan(jobs, paths, resume=True)
    message = str(refused.value)
    assert f"{1 + len(evals)} records in " in message and "are stale" in message and "0123456789abcdef" in message
    assert "ffffffffffff" in message and "--rerun-stale" in message and "\n" not in message
    todo, finished, stale = plan(jobs, paths, resume=True, rerun_stale=True)
    assert [j.id for j in todo] == [train.id] + [j.id for j in evals] and finished == {collect.id}
    assert set(stale) == {train.id} | {j.id for j in evals}
    # a record from before fingerprints is stale too, identified by its commit
    del old["code_fingerprint"]
    records.write_record(paths.record(train), old)
    with pytest.raises(RunError, match="commit f{40}"):
        plan(jobs, paths, resume=True)


def test_supersede_keeps_stale_records_and_their_files_in_a_results_folder_of_their_own(tmp_path):
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"])))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    job = jobs[2]
    record = records.make_record("eval", "t", job.id, job.task, job.config_hash, 1.0,
                                 videos={"success": "videos/t/a_success.gif"})
    record["code_fingerprint"] = "0123456789abcdef"
    records.write_record(paths.record(job), record)
    video = os.path.join(paths.results, "videos", "t", "a_success.gif")
    os.makedirs(os.path.dirname(video))
    with open(video, "wb") as f:
        f.write(b"GIF89a")
    folders = runner.supersede({job.id: record}, paths)
    old = os.path.join(paths.results, runner.SUPERSEDED, "0123456789abcdef")
    assert folders == [old]
    assert not os.path.exists(paths.record(job)) and not os.path.exists(video)
    moved = records.load_records(os.path.join(old, "runs"))
    assert [r["job"] for r in moved] == [job.id]
    with open(os.path.join(old, moved[0]["videos"]["success"]), "rb") as f:
        assert f.read() == b"GIF89a"  # the record's relative paths hold in its new folder


def test_plan_refuses_records_made_under_other_settings(tmp_path):
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"])))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    stale = jobs[0]
    record = records.make_record("collect", "t", stale.id, stale.task, "0" * 16, 1.0)
    records.write_record(paths.record(stale), record)
    with pytest.raises(RunError, match="made with other settings"):
        plan(jobs, paths, resume=True)


def test_records_are_written_atomically_and_checked(tmp_path):
    path = str(tmp_path / "runs" / "s" / "eval" / "x.json")
    record = records.make_record("eval", "s", "eval/x", "door", "abc", 2.5, successes=3)
    records.write_record(path, record)
    assert os.listdir(os.path.dirname(path)) == ["x.json"]  # no temporary file left
    back = records.read_record(path)
    assert back["successes"] == 3 and back["schema"] == records.SCHEMA and back["hardware"]["cores"] >= 1
    assert set(provenance.VERSIONED) <= set(back["versions"])
    assert back["code_fingerprint"] == provenance.code()["code_fingerprint"]
    foreign = tmp_path / "runs" / "s" / "foreign.json"
    foreign.write_text(json.dumps({"hello": 1}))
    with pytest.raises(records.RecordError, match="not an mv_bench run record"):
        records.load_records(str(tmp_path / "runs"))
    newer = dict(back, schema="mv_bench.run_record/2")
    foreign.write_text(json.dumps(newer))
    with pytest.raises(records.RecordError, match="schema mv_bench.run_record/2, which this mv_bench"):
        records.load_records(str(tmp_path / "runs"))
    foreign.write_text("{")
    with pytest.raises(records.RecordError, match="not a readable run record"):
        records.load_records(str(tmp_path / "runs"))
    foreign.unlink()
    assert [r["job"] for r in records.load_records(str(tmp_path / "runs"), kind="eval")] == ["eval/x"]
    assert records.load_records(str(tmp_path / "runs"), kind="train") == []


# --------------------------------------------------------------------------------------
# GPUs
# --------------------------------------------------------------------------------------
def test_train_jobs_take_their_gpu_share_and_train_on_cuda_only_then(tmp_path):
    default = expand(load_suite(suite_file(tmp_path, demo_counts=[10])))
    assert all(j.gpus == 0 for j in default)
    assert {train_device(j) for j in default if j.kind == "train"} == {"cpu"}
    shared = expand(load_suite(suite_file(tmp_path, demo_counts=[10]), ["train.gpus=0.25"]))
    assert {j.kind: j.gpus for j in shared} == {"collect": 0, "train": 0.25, "eval": 0}
    assert {train_device(j) for j in shared if j.kind == "train"} == {"cuda"}


def test_gpu_pool_packs_shares_onto_the_emptiest_gpu():
    pool = GpuPool(2)
    assert [pool.take(0.5) for _ in range(4)] == [0, 1, 0, 1]
    assert pool.take(0.5) is None  # both full
    pool.give(1, 0.5)
    assert pool.take(0.25) == 1 and pool.take(0.25) == 1 and pool.take(0.25) is None
    tenths = GpuPool(1)
    assert [tenths.take(0.1) for _ in range(10)] == [0] * 10 and tenths.take(0.1) is None  # exact, no rounding drift
    assert GpuPool(0).take(0.1) is None


def test_visible_gpus_follow_cuda_visible_devices():
    assert visible_gpus({"CUDA_VISIBLE_DEVICES": "2,3"}) == ["2", "3"]
    assert visible_gpus({"CUDA_VISIBLE_DEVICES": ""}) == []
    assert visible_gpus({"CUDA_VISIBLE_DEVICES": "-1"}) == []
    assert local_gpu_ids(0) == []


class FakeBackend:
    """Runs nothing: a job 'takes' 50 ms; records which GPU each job got and how many GPU
    jobs ran at once."""

    def __init__(self):
        self.gpus, self.lock, self.now, self.most = {}, threading.Lock(), 0, 0
        self.pool = concurrent.futures.ThreadPoolExecutor(8)

    def submit(self, job, gpu=None):
        self.gpus[job.id] = gpu

        def work():
            with self.lock:
                self.now += job.gpus > 0
                self.most = max(self.most, self.now)
            time.sleep(0.05)
            with self.lock:
                self.now -= job.gpus > 0
            return job.id

        return self.pool.submit(work)


def test_schedule_never_puts_more_than_a_whole_gpu_of_jobs_on_a_gpu(tmp_path):
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], seeds=[1, 2, 3, 4], views=["multiview"]),
                             ["train.gpus=0.5"]))
    backend = FakeBackend()
    outcome = schedule(jobs, set(), backend, cpus=8, gpus=1, progress=False)
    assert sorted(outcome["done"]) == sorted(j.id for j in jobs) and not outcome["failed"]
    assert backend.most == 2  # four half-GPU training jobs, two at a time
    assert {backend.gpus[j.id] for j in jobs if j.kind == "train"} == {0}
    assert {backend.gpus[j.id] for j in jobs if j.kind != "train"} == {None}
    with pytest.raises(RunError, match="no GPU|none to give"):
        schedule(jobs, set(), FakeBackend(), cpus=8, gpus=0, progress=False)


def test_schedule_starts_collections_then_trainings_then_evaluations(tmp_path):
    # two view sets beside both views: in todo order a set's collection comes after the
    # first policies' evaluations; the schedule starts every ready collection first
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], seeds=[1], view_sets={"a": [-0.5, 0.1], "b": [0.0, 0.2]})))
    first_eval = next(k for k, j in enumerate(jobs) if j.kind == "eval")
    assert any(j.kind == "collect" for j in jobs[first_eval:])  # the order the schedule has to fix
    backend = FakeBackend()
    started = []
    submit = backend.submit
    backend.submit = lambda job, gpu=None: started.append(job.kind) or submit(job, gpu)
    outcome = schedule(jobs, set(), backend, cpus=1, progress=False)
    assert sorted(outcome["done"]) == sorted(j.id for j in jobs) and not outcome["failed"]
    assert started == sorted(started, key=records.KINDS.index)


def test_local_backend_shows_a_job_only_its_gpu(tmp_path, monkeypatch):
    seen = []

    class Proc:
        def __init__(self, cmd, env, **kwargs):
            seen.append(env["CUDA_VISIBLE_DEVICES"])

        def wait(self):
            return 0

    monkeypatch.setattr(backends.subprocess, "Popen", Proc)
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"]), ["train.gpus=1"]))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    backend = backends.LocalBackend(paths, resume=False, cpus=2, gpus=["4", "7"])
    backend.submit(jobs[1], 1).result()
    backend.submit(jobs[0], None).result()
    backend.shutdown()
    assert seen == ["7", ""]


def test_ray_backend_asks_ray_for_the_gpu_share(tmp_path):
    asked = []

    class Remote:
        def options(self, **kwargs):
            asked.append(kwargs)
            return self

        def remote(self, *args):
            class Ref:
                def future(self):
                    f = concurrent.futures.Future()
                    f.set_result({})
                    return f
            return Ref()

    backend = backends.RayBackend.__new__(backends.RayBackend)  # no Ray started: only submit's options are checked
    backend.remote, backend.paths, backend.resume = Remote(), Paths("t", str(tmp_path), str(tmp_path)), False
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"]), ["train.gpus=0.25"]))
    for job in jobs[:2]:
        backend.submit(job).result()
    assert asked == [{"num_cpus": 1, "num_gpus": 0.0}, {"num_cpus": 1, "num_gpus": 0.25}]


def test_run_without_gpus_refuses_gpu_training_in_one_line(tmp_path):
    import subprocess

    suite = suite_file(tmp_path, demo_counts=[10], views=["multiview"])
    base = [sys.executable, "-m", "mv_bench.cli", "run", "--suite", suite, "--results", str(tmp_path / "r"),
            "--work", str(tmp_path / "w"), "--set", "train.gpus=0.5"]
    out = subprocess.run(base + ["--gpus", "0"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "train.gpus is 0.5 but this machine (the local backend) has no CUDA GPU" in out.stderr
    assert not os.path.exists(tmp_path / "r" / "runs")
    plan_ = subprocess.run(base + ["--gpus", "1", "--dry-run"], capture_output=True, text=True, timeout=300)
    assert plan_.returncode == 0, plan_.stderr
    assert f"to run on local ({os.cpu_count()} cores, 1 GPU)" in plan_.stdout
    assert "train/door/multiview/10demos/seed1  (1 core, 0.5 GPU)" in plan_.stdout


# --------------------------------------------------------------------------------------
# one run per results and work folder
# --------------------------------------------------------------------------------------
HOLDER = r"""
import sys, time
from mv_bench.harness import lock
lock.acquire(sys.argv[1], "a run that holds the folder")
print("held", flush=True)
time.sleep(600)
"""


def test_a_second_run_is_refused_while_a_live_process_holds_the_folder_and_a_dead_ones_lock_is_taken_over(
        tmp_path):
    import subprocess

    from mv_bench.harness import lock

    results, work = tmp_path / "r", tmp_path / "w"
    suite = suite_file(tmp_path, demo_counts=[10], views=["multiview"])
    run_args = [sys.executable, "-m", "mv_bench.cli", "run", "--suite", suite, "--results", str(results),
                "--work", str(work), "--no-report", "--quiet"]
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(results)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        held = (results / lock.LOCK_FILE).read_text()
        out = subprocess.run(run_args, capture_output=True, text=True, timeout=300)
        assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert f"in use by another mv-bench run (pid {holder.pid}, since " in out.stderr
        assert "wait for it to end, or pass another --results" in out.stderr
        # the first is unharmed: still running, its lock as it was; nothing of the second's was made
        assert holder.poll() is None and (results / lock.LOCK_FILE).read_text() == held
        assert os.listdir(results) == [lock.LOCK_FILE] and not work.exists()
        with pytest.raises(lock.LockError, match=f"pid {holder.pid}"):
            lock.acquire(str(results), "test")
        dry = subprocess.run(run_args + ["--dry-run"], capture_output=True, text=True, timeout=300)
        assert dry.returncode == 0, dry.stderr  # a dry run only reads
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone (killed): its lock is stale, and taken over
    taken = lock.acquire(str(results), "test")
    assert taken["took_over"]["pid"] == holder.pid
    assert json.loads((results / lock.LOCK_FILE).read_text())["pid"] == os.getpid()
    lock.release(taken)
    assert not (results / lock.LOCK_FILE).exists()


def test_a_run_holds_its_folders_locks_until_it_ends_however_it_ends(tmp_path, monkeypatch):
    from mv_bench.harness import lock
    from mv_bench.cli import main

    results, work = tmp_path / "r", tmp_path / "w"
    suite = suite_file(tmp_path, demo_counts=[10], views=["multiview"])
    seen = []

    def plan_then(outcome):
        def fake_plan(jobs, paths, resume, rerun_stale=False):
            for folder in (results, work):  # held while the run reads the records
                seen.append(json.loads((folder / lock.LOCK_FILE).read_text())["pid"])
            if isinstance(outcome, BaseException):
                raise outcome
            return [], set(), {}
        return fake_plan

    args = ["run", "--suite", suite, "--results", str(results), "--work", str(work), "--no-report", "--quiet"]
    for outcome in (None, RuntimeError("boom"), KeyboardInterrupt()):
        monkeypatch.setattr(runner, "plan", plan_then(outcome))
        if outcome is None:
            assert main(args) == 0
        elif isinstance(outcome, Exception):  # a bug: one line and exit 1 (its traceback with --debug)
            assert main(args) == 1
        else:
            with pytest.raises(type(outcome)):
                main(args)
        assert not (results / lock.LOCK_FILE).exists() and not (work / lock.LOCK_FILE).exists()
        assert not results.exists() and not work.exists()  # the folders it made, empty, are gone too
    assert seen == [os.getpid()] * 6
    # the same folder as --results and --work is locked once
    work = results
    monkeypatch.setattr(runner, "plan", plan_then(None))
    assert main(["run", "--suite", suite, "--results", str(results), "--work", str(results), "--no-report",
                 "--quiet"]) == 0
    assert seen == [os.getpid()] * 8 and not results.exists()


# --------------------------------------------------------------------------------------
# progress
# --------------------------------------------------------------------------------------
def test_train_progress_counts_the_finished_epochs_in_the_jobs_log(tmp_path):
    from mv_bench.harness.jobs import train_progress

    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"],
                                        train={"overrides": {"train": {"num_epochs": 7}}})))
    train = [j for j in jobs if j.kind == "train"][0]
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    assert train_progress(train, paths) == (0, 7)  # not started
    folder = paths.train_dir(train.task, "multiview", 10, 1)
    os.makedirs(folder)
    with open(os.path.join(folder, "log.jsonl"), "w") as f:
        f.write('{"epoch": 1}\n{"epoch": 2}\n{"epoch": 3}\n')
    assert train_progress(train, paths) == (3, 7)


class EpochBackend(FakeBackend):
    """A train job 'trains' ``epochs`` epochs of 0.1 s, each a line of its log.jsonl (as
    mv-bench train writes them), and stops there (early stopping, when fewer than the
    config's); other jobs take no time."""

    def __init__(self, paths, epochs):
        super().__init__()
        self.paths, self.epochs = paths, epochs

    def submit(self, job, gpu=None):
        if job.kind != "train":
            return super().submit(job, gpu)

        def work():
            folder = self.paths.train_dir(job.task, job.params["view"], job.params["demos"], job.params["seed"])
            os.makedirs(folder, exist_ok=True)
            with open(os.path.join(folder, "log.jsonl"), "w") as f:
                for epoch in range(1, self.epochs + 1):
                    time.sleep(0.1)
                    f.write(json.dumps({"epoch": epoch}) + "\n")
                    f.flush()
            time.sleep(0.1)
            return job.id

        return self.pool.submit(work)


def test_the_train_bar_moves_per_epoch(tmp_path, monkeypatch):
    import tqdm

    from mv_bench.harness.jobs import train_progress

    shown = {}

    class Bar(tqdm.tqdm):  # what each bar shows whenever it is drawn
        def __init__(self, *args, **kwargs):
            shown[kwargs["desc"].strip()] = self.seen = []
            super().__init__(*args, **kwargs)

        def refresh(self, *args, **kwargs):
            self.seen.append((self.n, self.total))
            return super().refresh(*args, **kwargs)

    monkeypatch.setattr(tqdm, "tqdm", Bar)
    jobs = expand(load_suite(suite_file(tmp_path, demo_counts=[10], views=["multiview"], seeds=[1, 2],
                                        train={"overrides": {"train": {"num_epochs": 6}}})))
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    outcome = schedule(jobs, set(), EpochBackend(paths, epochs=4), cpus=1, progress=True,
                       epochs=lambda job: train_progress(job, paths), poll_s=0.02)
    assert not outcome["failed"] and len(outcome["done"]) == len(jobs)
    train = shown["train"]
    assert {total for _, total in train} == {12}  # 2 jobs x 6 epochs
    # one job at a time (1 core): epochs 1..4 of the first (each drawn, unless the machine is too busy to
    # poll every 0.1 s), its end (early stopped: all 6 of its epochs count), then the second's
    seen = {n for n, _ in train}
    assert {0, 6, 12} <= seen and seen & {1, 2, 3, 4} and seen & {7, 8, 9, 10}, train
    assert [n for n, _ in train] == sorted(n for n, _ in train) and train[-1][0] == 12
    # without epochs, the bar counts jobs, as the other kinds' bars do
    shown.clear()
    schedule(jobs, set(), EpochBackend(paths, epochs=1), cpus=2, progress=True)
    assert {total for _, total in shown["train"]} == {2} and shown["eval"][-1] == (2, 2)
