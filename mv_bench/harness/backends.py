"""Where ``mv-bench run`` runs its jobs: ``submit(job, gpu)`` -> a
``concurrent.futures.Future`` of the job's record path; ``gpu`` is the
:class:`~mv_bench.harness.gpus.GpuPool` index the scheduler gave the job (None: no GPU).

* :class:`LocalBackend`: each job in a fresh Python process (``python -m
  mv_bench.harness.runner --job ...``), which writes its record and its log.
* :class:`RayBackend`: each job as a Ray task, on a local or a given Ray cluster.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import threading

from mv_bench.harness import records
from mv_bench.harness.jobs import Paths, execute, prepare_process
from mv_bench.harness.suite import Job


class RunError(Exception):
    """A run that cannot start as asked (one-line message)."""


def _die_with_parent() -> None:
    """preexec_fn: ask Linux to SIGKILL this child when the runner dies."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class LocalBackend:
    """Each job in a fresh Python process; the process writes its record."""

    name = "local"

    def __init__(self, paths: Paths, resume: bool, cpus: int, gpus: list, storage: str | None = None):
        self.paths, self.resume, self.cpus, self.storage = paths, resume, cpus, storage
        self.gpus = list(gpus)  # CUDA_VISIBLE_DEVICES entry of each GpuPool index
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=max(1, cpus))
        self.procs = set()
        self.lock = threading.Lock()

    def _run(self, job: Job, gpu) -> str:
        log = self.paths.log(job)
        os.makedirs(os.path.dirname(log), exist_ok=True)
        cmd = [sys.executable, "-m", "mv_bench.harness.runner", "--job", json.dumps(job.to_dict()),
               "--paths", json.dumps(self.paths.to_dict())] + (["--resume-job"] if self.resume else []) \
            + (["--storage", self.storage] if self.storage else [])
        env = dict(os.environ, OMP_NUM_THREADS=str(job.cpus), MKL_NUM_THREADS=str(job.cpus),
                   CUDA_VISIBLE_DEVICES="" if gpu is None else self.gpus[gpu])
        with open(log, "w") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                    preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
            with self.lock:
                self.procs.add(proc)
            rc = proc.wait()
            with self.lock:
                self.procs.discard(proc)
        if rc != 0:
            raise RuntimeError(f"{job.id} failed (exit {rc}); see {log}: {_last_line(log)}")
        return self.paths.record(job)

    def submit(self, job: Job, gpu=None) -> concurrent.futures.Future:
        return self.pool.submit(self._run, job, gpu)

    def shutdown(self) -> None:
        with self.lock:
            for proc in self.procs:
                proc.kill()
        self.pool.shutdown(wait=True, cancel_futures=True)


def _last_line(path: str) -> str:
    try:
        with open(path, errors="replace") as f:
            lines = [line.strip() for line in f if line.strip()]
    except OSError:
        return ""
    return lines[-1][:300] if lines else ""


def _ray_job(job_dict: dict, paths_dict: dict, resume: bool, storage: str | None = None) -> dict:
    """A Ray task: run one job, its output in the job's log file; return its record. With
    a ``storage`` URI the job runs staged in a node-local folder
    (:func:`mv_bench.harness.staging.run_staged`)."""
    paths = Paths(**paths_dict)
    job = Job.from_dict(job_dict)
    if storage:
        import mv_bench  # noqa: F401  (registers the tasks in this worker)
        from mv_bench.harness.staging import run_staged

        return run_staged(job, paths.suite, storage, resume=resume, progress=True)
    log = paths.log(job)
    os.makedirs(os.path.dirname(log), exist_ok=True)
    with open(log, "w") as out, contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        prepare_process(job)
        return execute(job, paths, resume=resume, progress=True)


class RayBackend:
    """Each job a Ray task (``num_cpus`` = the job's cores) in a worker process of its
    own; the driver writes the records it returns."""

    name = "ray"

    def __init__(self, paths: Paths, resume: bool, address: str | None, cpus: int, gpus: int | None = None,
                 storage: str | None = None):
        try:
            import ray
        except ImportError:
            raise RunError("--backend ray needs Ray: pip install -e .[ray]") from None
        self.ray, self.paths, self.resume, self.storage = ray, paths, resume, storage
        self.started = not ray.is_initialized()
        if self.started:
            kwargs = {"address": address} if address else {"num_cpus": cpus, "include_dashboard": False}
            if gpus is not None and not address:
                kwargs["num_gpus"] = gpus
            ray.init(log_to_driver=False, configure_logging=False, **kwargs)
        self.remote = ray.remote(max_calls=1)(_ray_job)

    def gpu_count(self) -> int:
        """The GPUs of the Ray cluster (Ray places GPU jobs itself)."""
        return int(self.ray.cluster_resources().get("GPU", 0))

    def submit(self, job: Job, gpu=None) -> concurrent.futures.Future:
        ref = self.remote.options(num_cpus=job.cpus, num_gpus=job.gpus).remote(job.to_dict(), self.paths.to_dict(),
                                                                                self.resume,
                                                                                getattr(self, "storage", None))
        done = concurrent.futures.Future()

        def finish(source):
            try:
                record = source.result()
                path = self.paths.record(job)
                records.write_record(path, record)
                done.set_result(path)
            except Exception as err:  # noqa: BLE001  (passed on to the scheduler)
                done.set_exception(RuntimeError(f"{job.id} failed on Ray: {str(err).strip().splitlines()[-1]}"))

        ref.future().add_done_callback(finish)
        return done

    def shutdown(self) -> None:
        if self.started:
            self.ray.shutdown()


__all__ = ["RunError", "LocalBackend", "RayBackend"]
