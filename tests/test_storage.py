"""``mv-bench run --storage``: staged jobs upload their artifacts before their record, no
credentials reach a record, resumed runs read their records from storage, the run lock
holds on a storage, and bad storage settings are one-line errors.

The storages here are a local folder (``file://``) and, where moto is installed, an S3
endpoint of moto's server on localhost.
"""
import json
import os
import socket
import subprocess
import sys
import time

import pytest

from mv_bench.harness import records, staging, storage
from mv_bench.harness.jobs import Paths
from mv_bench.harness.runner import RunError, plan
from mv_bench.harness.suite import expand, load_suite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE = os.path.join(ROOT, "configs", "suites", "smoke.json")
SECRET = "s3cr3t-never-in-a-record"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def moto_endpoint():
    """``http://127.0.0.1:PORT`` of a moto S3 server (killed at the end), with a bucket
    ``bench``; skipped without moto."""
    pytest.importorskip("moto.server")
    boto3 = pytest.importorskip("boto3")
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "moto.server", "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.time() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if time.time() > deadline or proc.poll() is not None:
                    pytest.fail("moto's server did not start")
                time.sleep(0.2)
        boto3.client("s3", endpoint_url=url, region_name="us-east-1", aws_access_key_id="k",
                     aws_secret_access_key="s").create_bucket(Bucket="bench")
        yield url
    finally:
        proc.kill()
        proc.wait()


@pytest.fixture(params=["file", "s3"])
def store_uri(request, tmp_path, monkeypatch):
    """A fresh storage URI; the S3 credentials in the environment hold :data:`SECRET`."""
    monkeypatch.setenv("AWS_ACCESS_KEY_ID", "AKIA-test-key-id")
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", SECRET)
    if request.param == "file":
        return "file://" + str(tmp_path / "store")
    monkeypatch.setenv("AWS_ENDPOINT_URL", request.getfixturevalue("moto_endpoint"))
    return f"s3://bench/{tmp_path.name}"


def _suite(tmp_path):
    path = tmp_path / "suite.json"
    spec = json.load(open(SMOKE))
    spec.update(name="t", views=["multiview"], ood=None)
    spec["train"]["config"] = os.path.join(ROOT, "configs", "bc_quick.json")
    path.write_text(json.dumps(spec))
    return expand(load_suite(str(path)))


def fake_execute(job, paths, resume=False, progress=True):
    """What a train job writes (a train folder, its checkpoint last, the policy copy),
    without training; returns its record."""
    p = job.params
    out = paths.train_dir(job.task, p["view"], p["demos"], p["seed"])
    os.makedirs(out, exist_ok=True)
    open(os.path.join(out, "log.jsonl"), "w").write('{"epoch": 1}\n')
    open(paths.checkpoint(job.task, p["view"], p["demos"], p["seed"]), "wb").write(b"weights" * 1000)
    policy = paths.policy(job.task, p["view"], p["demos"], p["seed"])
    os.makedirs(os.path.dirname(policy), exist_ok=True)
    open(policy, "wb").write(b"weights" * 1000)
    print("training output")
    assert os.path.isfile(paths.dataset(job.task, p["view"])), "the dataset was staged in"
    return records.make_record(job.kind, paths.suite, job.id, job.task, job.config_hash, 0.5, params=job.params,
                               checkpoint=paths.checkpoint(job.task, p["view"], p["demos"], p["seed"]),
                               policy_file=os.path.relpath(policy, paths.results))


def test_a_record_is_visible_only_after_its_artifacts_and_holds_no_credentials(store_uri, tmp_path, monkeypatch):
    from mv_bench.harness import jobs as jobs_module

    collect, train = _suite(tmp_path)[:2]
    store = storage.open_storage(store_uri)
    dataset_key = staging.artifact_key(collect, Paths("t", "/w", "/r"))
    store.write_bytes(dataset_key, b"hdf5" * 100)
    staging.upload_inputs(store, [train])
    monkeypatch.setattr(jobs_module, "execute", fake_execute)
    seen = []  # (key written, keys in storage at that moment)
    put = storage.Storage._put

    def watched(self, key, write):
        put(self, key, write)
        seen.append((key, set(self.list(""))))

    monkeypatch.setattr(storage.Storage, "_put", watched)
    monkeypatch.setenv("MV_BENCH_LOCAL_WORK", str(tmp_path / "node"))
    record = staging.run_staged(train, "t", store_uri)
    record_key = staging.record_key("t", train.id)
    assert seen[-1][0] == record_key  # uploaded last
    artifacts = {k for k, _ in seen[:-1]}
    checkpoint_key = staging.artifact_key(train, Paths("t", "/w", "/r"))
    assert checkpoint_key in artifacts and f"results/{record['policy_file']}" in artifacts
    assert any(k.startswith("work/logs/") for k in artifacts)
    for key, present in seen[:-1]:
        assert record_key not in present, f"the record was visible before {key}"
    assert artifacts <= seen[-1][1]
    assert not any(k.endswith(".tmp") for k in seen[-1][1])  # no temporary key left
    text = store.read_bytes(record_key).decode()
    assert SECRET not in text and "AKIA-test-key-id" not in text
    assert json.loads(text)["checkpoint"] == store.url(checkpoint_key) == record["checkpoint"]
    assert record["storage"] == storage.public_uri(store_uri) and record["staging"]["bytes_in"] > 0
    assert not os.listdir(tmp_path / "node")  # the node-local folder is removed
    assert "training output" in store.read_bytes([k for k in artifacts if k.startswith("work/logs/")][0]).decode()


def test_resume_reads_the_records_and_artifacts_in_storage(store_uri, tmp_path):
    jobs = _suite(tmp_path)
    collect, train = jobs[:2]
    store = storage.open_storage(store_uri)
    paths = Paths(suite="t", work=str(tmp_path / "work"), results=str(tmp_path / "results"))
    for job in (collect, train):
        record = records.make_record(job.kind, "t", job.id, job.task, job.config_hash, 1.0)
        store.write_bytes(staging.record_key("t", job.id), json.dumps(record).encode())
    assert staging.mirror_records(store, paths) == 2
    exists = staging.artifact_exists(store, paths)
    todo, finished, _ = plan(jobs, paths, resume=True, artifact_exists=exists)
    assert [j.id for j in todo] == [j.id for j in jobs]  # no artifact in storage: all run again
    with pytest.raises(RunError, match="pass --resume"):
        plan(jobs, paths, resume=False, artifact_exists=exists)
    for job in (collect, train):
        store.write_bytes(staging.artifact_key(job, paths), b"x")
    todo, finished, _ = plan(jobs, paths, resume=True, artifact_exists=exists)
    assert [j.id for j in todo] == [j.id for j in jobs[2:]] and finished == {collect.id, train.id}
    # a local record the storage lacks is refused, not deleted
    extra = records.record_path(paths.runs, "t", "eval/extra")
    records.write_record(extra, records.make_record("eval", "t", "eval/extra", "door", "h", 1.0))
    with pytest.raises(storage.StorageError, match="lacks"):
        staging.mirror_records(store, paths)
    assert os.path.exists(extra)


def test_records_from_a_storage_fetch_only_records(store_uri, tmp_path):
    store = storage.open_storage(store_uri)
    store.write_bytes("results/runs/t/eval/a.json", b"{}")
    store.write_bytes("results/policies/t/p.pth", b"w")
    store.write_bytes("work/data/door_multiview.hdf5", b"d")
    with staging.records_from(store.url("results/runs")) as runs:
        got = [os.path.relpath(os.path.join(d, n), runs) for d, _, names in os.walk(runs) for n in names]
    assert got == [os.path.join("t", "eval", "a.json")] and not os.path.exists(runs)


def test_one_run_per_storage(store_uri, tmp_path):
    store = storage.open_storage(store_uri)
    with staging.hold(store, "mv-bench run first"):
        with pytest.raises(Exception) as err:
            with staging.hold(storage.open_storage(store_uri), "mv-bench run second"):
                pass
        assert "in use by another mv-bench run" in str(err.value) and "\n" not in str(err.value)
        if store.scheme == "s3":
            assert "advisory" in str(err.value) and SECRET not in store.read_bytes(staging.LOCK_KEY).decode()
    with staging.hold(store, "mv-bench run third"):  # released at the end of the first
        pass
    if store.scheme == "s3":  # a lock left by a dead run of this host is taken over
        dead = subprocess.Popen(["true"])
        dead.wait()
        store.write_bytes(staging.LOCK_KEY, json.dumps({"pid": dead.pid, "host": socket.gethostname()}).encode())
        taken = []
        with staging.hold(store, "mv-bench run fourth", on_take_over=lambda uri, holder: taken.append(holder)):
            pass
        assert taken and not store.exists(staging.LOCK_KEY)


def _run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "mv_bench.cli", "run", "--suite", SMOKE, "--quiet", *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=300,
                          env=dict(os.environ, **(env or {})))


@pytest.mark.parametrize("uri, env, message", [
    ("ftp://host/runs", {}, "unknown scheme ftp://"),
    ("s3://bench/runs", {"AWS_ENDPOINT_URL": "http://127.0.0.1:9", "AWS_ACCESS_KEY_ID": "k",
                         "AWS_SECRET_ACCESS_KEY": "s"}, "cannot reach it"),
    ("s3://k:secret@bench/runs", {}, "the URI holds credentials"),
])
def test_bad_storage_is_a_one_line_error(tmp_path, uri, env, message):
    out = _run("--storage", uri, "--results", str(tmp_path / "r"), "--work", str(tmp_path / "w"), env=env)
    assert out.returncode == 2 and message in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert "secret" not in out.stderr
