"""The no-shared-disk case, for real: a local Ray cluster of a head and two worker nodes,
each node in a mount namespace of its own (``unshare --mount``) in which the run's work
and results folders, the node-local work folder and the repository's ``configs/`` are
fresh tmpfs mounts, so no file one node writes there is seen by another or by the
driver; the storage is moto's S3 server on localhost.

The smoke suite (without its OOD sweep) runs through it; a worker node and the driver are
killed (SIGKILL to every process of the node's namespace, and to the driver's group)
once the first training record is in storage; ``--resume`` finishes the run. Its
records are those before the kill, unchanged, plus the rest; its leaderboard, read from
storage by ``mv-bench report --runs s3://...``, is the local backend's.

Needs root (mount namespaces, tmpfs), Ray and moto; minutes of simulation (``slow``).
"""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from mv_bench.harness import records, storage
from tests.test_storage import free_port

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE = os.path.join(ROOT, "configs", "suites", "smoke.json")
SETS = ["--set", "ood=null"]  # 2 collect, 2 train, 4 eval jobs
JOBS = 8

pytestmark = pytest.mark.slow


def mv_bench(*args, env=None, timeout=1500):
    return subprocess.run([sys.executable, "-m", "mv_bench.cli", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env=env)


def namespace(pid: int) -> str | None:
    try:
        return os.readlink(f"/proc/{pid}/ns/mnt")
    except OSError:
        return None


def kill_namespace(ns: str) -> None:
    """SIGKILL every process in mount namespace ``ns`` (one node of the cluster)."""
    for _ in range(20):
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit() and namespace(int(p)) == ns]
        if not pids:
            return
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.5)


def _daemon_priority() -> None:
    """preexec_fn of a node: its Ray daemons at niceness 0. The raylet gives its agents a
    fixed ~15 s to start, which a nice-19 process on a busy machine can miss; the jobs
    themselves run in Ray's worker processes, at niceness 19 (``RAY_worker_niceness``)."""
    os.setpriority(os.PRIO_PROCESS, 0, 0)


class Node:
    """``ray start --block`` in a mount namespace of its own, with tmpfs over ``private``."""

    def __init__(self, args: list, private: list, env: dict, log: str):
        mounts = "".join(f"mount -t tmpfs tmpfs {p} && " for p in private)
        ray = os.path.join(os.path.dirname(sys.executable), "ray")
        self.out = open(log, "w")
        self.proc = subprocess.Popen(["unshare", "--mount", "--propagation", "private", "sh", "-c",
                                      f"{mounts}exec {ray} start --block --disable-usage-stats " + " ".join(args)],
                                     env=env, stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True,
                                     preexec_fn=_daemon_priority)
        deadline = time.time() + 30
        while time.time() < deadline:
            self.ns = namespace(self.proc.pid)
            if self.ns and self.ns != namespace(os.getpid()):
                break
            time.sleep(0.1)
        else:
            self.kill()
            pytest.fail("unshare did not start")

    def kill(self) -> None:
        if getattr(self, "ns", None) and self.ns != namespace(os.getpid()):
            kill_namespace(self.ns)
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        self.out.close()


def wait_for(condition, timeout, what):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        time.sleep(1)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture
def cluster(tmp_path, monkeypatch):
    """(ray address, storage URI, folders, env, nodes) of a head, two workers and moto."""
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("needs root and unshare (mount namespaces)")
    pytest.importorskip("ray")
    pytest.importorskip("moto.server")
    boto3 = pytest.importorskip("boto3")
    folders = {name: str(tmp_path / name) for name in ("results", "work", "node")}
    for folder in folders.values():
        os.makedirs(folder)
    port, s3_port = free_port(), free_port()
    endpoint = f"http://127.0.0.1:{s3_port}"
    env = dict(os.environ, AWS_ACCESS_KEY_ID="test-key", AWS_SECRET_ACCESS_KEY="test-secret",
               AWS_ENDPOINT_URL=endpoint, MV_BENCH_LOCAL_WORK=folders["node"], PYTHONPATH=ROOT,
               RAY_DEDUP_LOGS="0", RAY_worker_niceness="19")
    for key in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY", "AWS_ENDPOINT_URL"):
        monkeypatch.setenv(key, env[key])
    temp = tempfile.mkdtemp(prefix="rs", dir="/tmp")  # Ray's sockets need a short path
    moto = subprocess.Popen([sys.executable, "-m", "moto.server", "-p", str(s3_port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    nodes = []
    try:
        def moto_up():
            try:
                socket.create_connection(("127.0.0.1", s3_port), timeout=1).close()
                return True
            except OSError:
                return False
        wait_for(moto_up, 180, "moto")
        boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1").create_bucket(Bucket="bench")
        common = ["--node-ip-address=127.0.0.1", f"--temp-dir={temp}"]
        nodes.append(Node(["--head", f"--port={port}", "--num-cpus=0", "--include-dashboard=false", *common], [], env,
                          str(tmp_path / "head.log")))
        address = f"127.0.0.1:{port}"
        wait_for(lambda: subprocess.run([os.path.join(os.path.dirname(sys.executable), "ray"), "status",
                                         f"--address={address}"], capture_output=True, env=env).returncode == 0,
                 120, "the Ray head")
        private = [folders["results"], folders["work"], folders["node"], os.path.join(ROOT, "configs")]

        def workers(n):
            out = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address='{address}', "
                                  "log_to_driver=False); print(int(ray.cluster_resources().get('CPU', 0)))"],
                                 capture_output=True, text=True, env=env)
            return out.stdout.strip().endswith(str(n))
        for i in range(2):  # one at a time: a node that misses Ray's start-up deadline is started again
            for attempt in range(3):
                node = Node([f"--address={address}", "--num-cpus=1", *common], private, env,
                            str(tmp_path / f"worker{i}.{attempt}.log"))
                nodes.append(node)
                deadline = time.time() + 180
                while node.proc.poll() is None and time.time() < deadline and not workers(i + 1):
                    time.sleep(2)
                if node.proc.poll() is None and workers(i + 1):
                    break
                node.kill()
                nodes.remove(node)
            else:
                pytest.fail(f"worker node {i} did not start")
        yield {"address": address, "uri": "s3://bench/cluster", "folders": folders, "env": env, "nodes": nodes}
    finally:
        for node in reversed(nodes):
            node.kill()
        moto.kill()
        moto.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_a_ray_cluster_without_a_shared_disk_resumes_after_a_node_dies(cluster, tmp_path):
    env, folders, uri = cluster["env"], cluster["folders"], cluster["uri"]
    store = storage.open_storage(uri)
    args = ["run", "--suite", SMOKE, *SETS, "--backend", "ray", "--address", cluster["address"], "--cpus", "2",
            "--storage", uri, "--results", folders["results"], "--work", folders["work"], "--quiet", "--no-report"]
    driver = subprocess.Popen([sys.executable, "-m", "mv_bench.cli", *args], cwd=ROOT, env=env,
                              stdout=open(tmp_path / "driver.log", "w"), stderr=subprocess.STDOUT,
                              start_new_session=True)
    try:
        wait_for(lambda: driver.poll() is not None or store.list("results/runs/smoke/train", ".json"), 1200,
                 "the first training record in storage")
        assert driver.poll() is None, open(tmp_path / "driver.log").read()[-3000:]
        cluster["nodes"][1].kill()  # a worker node dies, and the driver with it
        os.killpg(driver.pid, signal.SIGKILL)
    finally:
        if driver.poll() is None:
            os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
    before = {k: store.read_bytes(k) for k in store.list("results/runs/smoke", ".json")}
    assert 3 <= len(before) < JOBS
    # no dataset, checkpoint or log reached the driver's disk
    assert sorted(os.listdir(folders["work"])) in ([], [".mv-bench-run.lock"])
    resumed = mv_bench(*args, "--resume", env=env)
    assert resumed.returncode == 0, resumed.stdout[-2000:] + resumed.stderr[-3000:]
    assert f"{len(before)} skipped" in resumed.stdout
    after = {k: store.read_bytes(k) for k in store.list("results/runs/smoke", ".json")}
    assert len(after) == JOBS and all(after[k] == v for k, v in before.items())  # nothing redone, nothing lost
    for text in after.values():
        assert b"test-secret" not in text and b"test-key" not in text
    evals = [json.loads(v) for k, v in after.items() if "/eval/" in k]
    assert len(evals) == 4 and all(r["policy_source"].startswith("s3://bench/cluster/work/train/") for r in evals)
    assert all(store.exists(f"results/{path}") for r in evals for path in r["videos"].values())

    # the same suite on the local backend, no storage: the same outcomes and leaderboard
    local = str(tmp_path / "local")
    out = mv_bench("run", "--suite", SMOKE, *SETS, "--results", local, "--work", str(tmp_path / "local_work"),
                   "--quiet", "--no-report")
    assert out.returncode == 0, out.stderr[-3000:]
    for r in evals:
        mine = records.read_record(records.record_path(os.path.join(local, "runs"), "smoke", r["job"]))
        for key in ("config_hash", "episode_success", "episode_steps", "episode_base_yaw"):
            assert r[key] == mine[key], (r["job"], key)
        assert r["episode_returns"] == pytest.approx(mine["episode_returns"], rel=1e-6)
    remote = mv_bench("report", "--runs", f"{uri}/results/runs", "--out", str(tmp_path / "remote_report"), env=env)
    assert remote.returncode == 0, remote.stderr[-2000:]
    here = mv_bench("report", "--runs", os.path.join(local, "runs"), "--out", str(tmp_path / "local_report"))
    assert here.returncode == 0, here.stderr[-2000:]
    assert (open(tmp_path / "remote_report" / "leaderboard.csv").read()
            == open(tmp_path / "local_report" / "leaderboard.csv").read())
