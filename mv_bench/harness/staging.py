"""Jobs and runs over a :class:`~mv_bench.harness.storage.Storage`: what each job reads and
writes there, a job staged through a node-local folder, and the driver's records,
artifacts and run lock.

Under the storage's URI a run's two folders are mirrored::

    <URI>/results/runs/<suite>/<job id>.json      every job's record (uploaded last)
    <URI>/results/policies/<suite>/...            train: the policy copy
    <URI>/results/videos/<suite>/...              eval: the rollout GIFs
    <URI>/work/data/<task>_<view>.hdf5            collect: the dataset
    <URI>/work/train/<task>_<view>_<N>demos_seed<S>/   train: mv-bench train's output folder
    <URI>/work/logs/<job>.log                     every job: its output
    <URI>/work/inputs/train_config_<sha256>.json  the suite's robomimic config, by content
    <URI>/work/inputs/index.json                  {the driver's config path: its key}
    <URI>/.mv-bench-run.lock                      object stores: the advisory run lock

A staged job (:func:`run_staged`) runs in a node-local folder (``$MV_BENCH_LOCAL_WORK``,
else a temporary folder), with ``work/`` and ``results/`` below it laid out as above: it
downloads its inputs (a train job its dataset, an eval job its checkpoint), runs the job
there, uploads its outputs, then its log, then its record, and removes the local folder.
Every file goes up to a temporary key beside its own (``<key>.<random>.tmp``) and is then
moved into place, so a reader sees no half-written file; and since the record goes up
after every file the job made, a record in storage means its artifacts are there whole.
A job stopped half-way leaves no record and is run again from its inputs (what it had
made on its node is not kept).

Records name storage URIs (``dataset``, ``checkpoint``, ``policy_source``) instead of the
node-local paths the job used; the URIs in them are stripped of user information and
query strings.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime
import hashlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
import uuid

from mv_bench.harness.storage import SCHEMES, Storage, StorageError, is_uri, open_storage, public_uri

LOCK_KEY = ".mv-bench-run.lock"
#: {driver's config path: key} of the train configs the driver uploaded
INPUTS_INDEX = "work/inputs/index.json"


# --------------------------------------------------------------------------------------
# what each job reads and writes
# --------------------------------------------------------------------------------------
def _key(paths, local: str) -> str:
    """The storage key of a file under ``paths``' work or results folder."""
    for name, folder in (("results", paths.results), ("work", paths.work)):
        rel = os.path.relpath(local, folder)
        if not rel.startswith(".."):
            return f"{name}/{rel.replace(os.sep, '/')}"
    raise ValueError(f"{local} is neither in {paths.work} nor in {paths.results}")


def record_key(suite: str, job_id: str) -> str:
    return f"results/runs/{suite}/{job_id}.json"


def artifact_key(job, paths) -> str | None:
    """The key of the file later jobs read from ``job`` (None for eval jobs)."""
    artifact = paths.artifact(job)
    return None if artifact is None else _key(paths, artifact)


def config_key(config_path: str) -> str:
    """Where a train job's robomimic config file goes in storage: by its content."""
    with open(config_path, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()[:16]
    return f"work/inputs/train_config_{digest}.json"


def upload_inputs(store: Storage, jobs: list) -> dict:
    """Put the train jobs' robomimic config files into storage; {local path: key}. Called
    by the driver, so that a node without the suite's files can read them."""
    keys = json.loads(store.read_bytes(INPUTS_INDEX)) if store.exists(INPUTS_INDEX) else {}
    added = False
    for job in jobs:
        path = job.params.get("config") if job.kind == "train" else None
        if path and config_key(path) != keys.get(path):
            keys[path] = config_key(path)
            added = True
            if not store.exists(keys[path]):
                with open(path, "rb") as f:
                    store.write_bytes(keys[path], f.read())
    if added:
        store.write_bytes(INPUTS_INDEX, json.dumps(keys, indent=1).encode())
    return keys


@dataclasses.dataclass
class Transfer:
    """What a staged job moved: seconds and bytes in (inputs) and out (outputs, log and
    record)."""

    in_s: float = 0.0
    out_s: float = 0.0
    bytes_in: int = 0
    bytes_out: int = 0

    def to_dict(self) -> dict:
        return {k: round(v, 4) if isinstance(v, float) else v for k, v in dataclasses.asdict(self).items()}


def local_root(job_id: str) -> str:
    """A fresh node-local folder for one job: under ``$MV_BENCH_LOCAL_WORK`` where set,
    else the system's temporary folder."""
    base = os.environ.get("MV_BENCH_LOCAL_WORK") or None
    if base:
        os.makedirs(base, exist_ok=True)
    return tempfile.mkdtemp(prefix=f"mv-bench-{job_id.replace('/', '_')}-", dir=base)


def stage_in(store: Storage, job, paths, transfer: Transfer):
    """Download ``job``'s inputs into ``paths``; returns the job to execute (a train job
    whose config file is not on this node reads the storage's copy)."""
    from mv_bench.harness.suite import Job

    start = time.perf_counter()
    p = job.params
    if job.kind == "train":
        dataset = paths.dataset(job.task, p["view"])
        transfer.bytes_in += store.get_file(_key(paths, dataset), dataset)
        if not os.path.isfile(p["config"]):
            local = os.path.join(paths.work, "inputs", os.path.basename(p["config"]))
            transfer.bytes_in += store.get_file(config_key_remote(store, p["config"]), local)
            job = Job.from_dict({**job.to_dict(), "params": {**p, "config": local}})
    elif job.kind == "eval":
        checkpoint = paths.checkpoint(*paths.trained(job))
        transfer.bytes_in += store.get_file(_key(paths, checkpoint), checkpoint)
    transfer.in_s += time.perf_counter() - start
    return job


def config_key_remote(store: Storage, config_path: str) -> str:
    """The key of the storage's copy of the config file ``config_path`` (a driver's path
    that is not on this node), from ``work/inputs/index.json``."""
    key = json.loads(store.read_bytes(INPUTS_INDEX)).get(config_path) if store.exists(INPUTS_INDEX) else None
    if key is None:
        raise StorageError(f"storage {store.public}: no copy of the train config {config_path}")
    return key


def stage_out(store: Storage, job, paths, record: dict, transfer: Transfer) -> None:
    """Upload ``job``'s outputs, then its log; the record is not uploaded here."""
    start = time.perf_counter()
    p = job.params
    files = []
    if job.kind == "collect":
        files.append(paths.dataset(job.task, p["view"]))
    elif job.kind == "train":
        out = paths.train_dir(*paths.trained(job))
        checkpoint = paths.checkpoint(*paths.trained(job))
        for folder, _, names in os.walk(out):
            files += [os.path.join(folder, n) for n in sorted(names)
                      if os.path.join(folder, n) != checkpoint and not n.endswith(".tmp")]
        files.append(checkpoint)  # last: the file later jobs read
        files.append(os.path.join(paths.results, record["policy_file"]))
    for rel in record.get("videos", {}).values():
        files.append(os.path.join(paths.results, rel))
    for path in files:
        transfer.bytes_out += store.put_file(path, _key(paths, path))
    transfer.out_s += time.perf_counter() - start


def _storage_fields(store: Storage, job, paths, record: dict) -> dict:
    """The record with the node-local paths it names replaced by storage URIs."""
    p = job.params
    record = dict(record)
    if job.kind == "collect":
        record["dataset"] = store.url(_key(paths, paths.dataset(job.task, p["view"])))
    elif job.kind == "train":
        record["checkpoint"] = store.url(_key(paths, paths.checkpoint(*paths.trained(job))))
    elif job.kind == "eval":
        record["policy_source"] = store.url(_key(paths, paths.checkpoint(*paths.trained(job))))
    return record


def run_staged(job, suite: str, uri: str, resume: bool = False, progress: bool = True, log: str | None = None) -> dict:
    """Run ``job`` of ``suite`` on this node against the storage at ``uri`` (see the module
    docstring) and return its record, already in storage. ``log``: the file this process's
    output already goes to (the local backend's log), uploaded as the job's log; None: the
    job's output goes to a log file in the node-local work folder. ``resume`` is passed on
    to the job (a ``.parts`` folder is gone with its node, so a job starts again from its
    inputs). The record's ``staging`` field holds the :class:`Transfer` (seconds and bytes
    in and out; the record's own upload not counted)."""
    from mv_bench.harness.jobs import Paths, execute

    store = Storage(uri)
    root = local_root(job.id)
    paths = Paths(suite=suite, work=os.path.join(root, "work"), results=os.path.join(root, "results"))
    transfer = Transfer()
    log_key = _key(paths, paths.log(job))
    log_path = log or paths.log(job)
    os.makedirs(os.path.dirname(log_path), exist_ok=True)

    def upload_log():
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        start = time.perf_counter()
        transfer.bytes_out += store.put_file(log_path, log_key)
        transfer.out_s += time.perf_counter() - start

    try:
        with contextlib.ExitStack() as stack:
            if log is None:
                out = stack.enter_context(open(log_path, "w"))
                stack.enter_context(contextlib.redirect_stdout(out))
                stack.enter_context(contextlib.redirect_stderr(out))
            try:
                staged = stage_in(store, job, paths, transfer)
                record = execute(staged, paths, resume=resume, progress=progress)
                record["params"] = job.params
                stage_out(store, job, paths, record, transfer)
            except BaseException:
                with contextlib.suppress(Exception):
                    upload_log()
                raise
            upload_log()
        record = _storage_fields(store, job, paths, record)
        record["storage"] = store.public
        record["staging"] = transfer.to_dict()
        store.write_bytes(record_key(suite, job.id), json.dumps(record, indent=1).encode())
        return record
    finally:
        shutil.rmtree(root, ignore_errors=True)


# --------------------------------------------------------------------------------------
# the driver: records, artifacts and the run lock in storage
# --------------------------------------------------------------------------------------
def prepare_run(uri: str, paths, held: contextlib.ExitStack, command: str, rerun_stale: bool,
                on_take_over=None) -> Storage:
    """``mv-bench run --storage uri``'s start, before it plans: open and check the storage,
    hold its run lock (until ``held`` closes) and fetch the suite's records from it into
    ``paths``' results folder (:func:`mirror_records`), which ``plan`` then reads."""
    if rerun_stale:
        raise StorageError("--rerun-stale does not go with --storage (superseded records are moved on a local "
                           "results folder only)")
    store = open_storage(uri)
    held.enter_context(hold(store, command, on_take_over=on_take_over))
    mirror_records(store, paths)
    return store


def fetch_records(store: Storage, prefix: str, into: str) -> list:
    """Download every record (``*.json``) under ``prefix`` into the folder ``into``, at
    the same relative paths; returns the local paths. Nothing else is fetched."""
    written = []
    for key in store.list(prefix, ".json"):
        prefix = prefix.strip("/")
        local = os.path.join(into, *(key[len(prefix) + 1:] if prefix else key).split("/"))
        store.get_file(key, local)
        written.append(local)
    return written


@contextlib.contextmanager
def records_from(runs: str, suite: str | None = None):
    """Yield a local runs folder for ``runs``: ``runs`` itself when it is a path; for a
    storage URI (``s3://BUCKET/PREFIX/results/runs``) a temporary folder holding only its
    records (of ``suite``, or all), removed when the block ends."""
    if not is_uri(runs):
        yield runs
        return
    store = open_storage(runs, create=False)
    prefix = suite or ""
    with tempfile.TemporaryDirectory(prefix="mv-bench-records-") as folder:
        into = os.path.join(folder, "runs")
        fetch_records(store, prefix, os.path.join(into, suite) if suite else into)
        yield into


def mirror_records(store: Storage, paths) -> int:
    """Make ``paths``' results folder hold exactly the storage's records of the suite:
    fetch them into ``<results>/runs/<suite>/``. A local record of the suite that storage
    lacks is an error (it would count as done though no node can read its artifact);
    nothing local is deleted. Returns how many records were fetched."""
    local_dir = os.path.join(paths.runs, paths.suite)
    prefix = f"results/runs/{paths.suite}"
    keys = set(store.list(prefix, ".json"))
    extra = []
    for folder, _, names in os.walk(local_dir):
        for name in names:
            if name.endswith(".json"):
                rel = os.path.relpath(os.path.join(folder, name), local_dir).replace(os.sep, "/")
                if f"{prefix}/{rel}" not in keys:
                    extra.append(rel)
    if extra:
        raise StorageError(f"{local_dir} holds {len(extra)} records that storage {store.public} lacks (such as "
                           f"{extra[0]}); pass another --results for a run with --storage")
    return len(fetch_records(store, prefix, local_dir))


def artifact_exists(store: Storage, paths):
    """``plan``'s test of whether a finished job's artifact is still there, in storage."""
    def exists(local: str) -> bool:
        return store.exists(_key(paths, local))
    return exists


def _lock_text(command: str) -> dict:
    from mv_bench.harness import lock

    return {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
            "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "start_ticks": lock._start_ticks(os.getpid()), "token": uuid.uuid4().hex}


@contextlib.contextmanager
def hold(store: Storage, command: str, on_take_over=None):
    """One run per storage, until the block ends. A local storage (``file://``) takes the
    run lock of :mod:`mv_bench.harness.lock` on its folder. An object store cannot lock:
    there the run writes an *advisory* lock object, ``<URI>/.mv-bench-run.lock`` (pid, host,
    command, start), and refuses to start where one exists, unless it was left by a run of
    this host that is gone (taken over, ``on_take_over(uri, holder)``). Two runs that start
    within the same moment can both pass the check; the lock object is removed when the
    run ends."""
    from mv_bench.harness import lock

    if store.local:
        with lock.hold({store.root: ("storage", "--storage")}, command, on_take_over=on_take_over):
            yield
        return
    where = store.url(LOCK_KEY)
    if store.exists(LOCK_KEY):
        try:
            holder = json.loads(store.read_bytes(LOCK_KEY))
        except ValueError:
            holder = {}
        me_host = socket.gethostname()
        gone = (holder.get("host") == me_host and isinstance(holder.get("pid"), int)
                and not lock._alive(holder["pid"], holder.get("start_ticks")))
        if not gone:
            since = f", since {holder.get('started')}" if holder.get("started") else ""
            raise StorageError(f"the storage {store.public} is in use by another mv-bench run (pid {holder.get('pid')} "
                               f"on host {holder.get('host')}{since}); this lock is advisory: if that run is gone, "
                               f"delete {where}, or pass another --storage")
        if on_take_over is not None:
            on_take_over(store.public, holder)
    me = _lock_text(command)
    store.write_bytes(LOCK_KEY, json.dumps(me).encode())
    try:
        yield
    finally:
        with contextlib.suppress(StorageError, ValueError):
            if json.loads(store.read_bytes(LOCK_KEY)).get("token") == me["token"]:
                store.delete(LOCK_KEY)


__all__ = ["SCHEMES", "StorageError", "Storage", "open_storage", "is_uri", "public_uri", "run_staged",
           "upload_inputs", "fetch_records", "mirror_records", "artifact_exists", "record_key", "artifact_key",
           "hold", "Transfer"]
