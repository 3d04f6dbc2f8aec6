"""Run records: one JSON file per finished benchmark job, under ``results/runs/``.

A record is written once, atomically (a temporary file in the same folder, then a
rename), when its job has finished; a job whose record exists is done. Every record has
the common fields below, plus those of its kind.

Common fields::

    schema        "mv_bench.run_record/1"
    kind          "collect" | "train" | "eval"
    suite         the suite's name ("quick", "paper", ...; "outside" for mv-bench eval)
    job           the job's id, unique within the suite ("eval/door/multiview/50/s1/fixed")
    task          short task name ("door")
    config_hash   hash of everything that determines the job's result (see suite.py)
    params        the job's parameters (what the suite asked of it; absent in records of
                  ``mv-bench eval``)
    code_fingerprint  the code that made it: the mv_bench package's source and the stack's
                  versions (:mod:`mv_bench.provenance`); source_sha256: the source's hash
    git_commit    the mv_bench commit (null outside a git checkout); git_dirty: bool
    versions      {package: version} of the pinned stack
    hardware      {platform, cpu, cores, memory_gb, gpu}
    wall_time_s   the job's wall time, seconds
    created       ISO-8601 UTC time the record was written

``eval`` records (one policy in one evaluation condition)::

    policy        the policy's name: "bc_<train view>" for a suite's BC policies, or the
                  name given to ``mv-bench eval``
    policy_source the checkpoint path, or "module:function"
    train_view    "multiview" | "fixed" | a view set's name | null (an outside policy)
    train_yaw_range  [lo, hi] radians of the training base yaws ([0, 0] for fixed; a view
                  set's smallest and largest yaw), or null
    train_yaws    only for a view set's policy: its training yaw offsets [radians]
    demos         training demo count, or null
    seed          training seed, or null
    eval_view     "multiview" | "fixed"
    yaw_range     null, or [lo, hi] radians: the base-yaw range of an OOD sweep point
    env_seed      the evaluation seed; episode k resets with seed episode_seeds(env_seed)[k]
    lanes         envs stepped together (one inference batch); results depend on it in the
                  last bits, so compare runs with equal lanes
    episodes, successes, success_rate
    episode_success [bool], episode_returns [float], episode_steps [int],
    episode_base_yaw [float] (radians, the base yaw of each episode), mean_base_yaw
    episode_failure_reason [str or null]: "non-finite action" for an episode ended by an
                  action with a NaN or inf entry (a failure), else null
    observation_keys  the observation keys the policy was given (sorted)
    privileged    true when those include keys beyond the policy observations
                  (mv_bench.tasks.POLICY_KEYS: ``mv-bench eval --observations all``)
    videos        {"success": path, "failure": path} relative to the results folder
                  (either may be missing: no such episode)

``train`` records: ``train_view``, ``demos``, ``seed``, ``checkpoint``, ``epochs``,
``best_epochs``, ``valid_loss``, ``members``, ``device`` (where it trained: ``"cpu"`` or
``"cuda (<GPU name>)"``). ``collect`` records: ``view``, ``dataset``,
``demos``, ``attempts``, ``failures`` (and ``base_yaws`` for a view set).
"""
from __future__ import annotations

import datetime
import glob
import json
import os

from mv_bench.io import write_json
from mv_bench.provenance import code, hardware

SCHEMA = "mv_bench.run_record/1"
KINDS = ("collect", "train", "eval")


#: the fields of an eval record that come from ``mv_bench.harness.evaluate.evaluate``'s result
EVAL_RESULT_FIELDS = ("episodes", "successes", "success_rate", "episode_success", "episode_returns", "episode_steps",
                      "episode_base_yaw", "mean_base_yaw", "lanes", "episode_failure_reason", "observation_keys",
                      "horizon")


def eval_result_fields(result: dict, results_dir: str) -> dict:
    """An evaluation's outcome as eval-record fields: :data:`EVAL_RESULT_FIELDS`,
    ``privileged`` (keys beyond the policy observations were given) and the videos, their
    paths relative to ``results_dir``."""
    from mv_bench.tasks import POLICY_KEYS

    fields = {k: result[k] for k in EVAL_RESULT_FIELDS}
    fields["privileged"] = bool(set(result["observation_keys"]) - set(POLICY_KEYS))
    fields["videos"] = {k: os.path.relpath(v, results_dir) for k, v in result.get("videos", {}).items()}
    return fields


class RecordError(Exception):
    """A record file that is not a readable mv_bench run record (one-line message)."""


_HARDWARE = None


def provenance() -> dict:
    """The fields every record shares that describe where it was made (computed once per
    process): ``code_fingerprint``, ``source_sha256``, ``git_commit``, ``git_dirty``,
    ``versions`` (:func:`mv_bench.provenance.code`) and ``hardware``."""
    global _HARDWARE
    if _HARDWARE is None:
        _HARDWARE = hardware()
    return {**code(), "versions": dict(code()["versions"]), "hardware": dict(_HARDWARE)}


def make_record(kind: str, suite: str, job: str, task: str, config_hash: str, wall_time_s: float, **fields) -> dict:
    """A record with the common fields filled in (see module docstring)."""
    if kind not in KINDS:
        raise ValueError(f"record kind {kind!r} is not one of {KINDS}")
    record = {"schema": SCHEMA, "kind": kind, "suite": suite, "job": job, "task": task, "config_hash": config_hash}
    record.update(fields)
    record.update(provenance())
    record["wall_time_s"] = float(wall_time_s)
    record["created"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    return record


def record_path(runs_dir: str, suite: str, job: str) -> str:
    """Where the record of ``job`` of ``suite`` lives: ``runs_dir/<suite>/<job>.json``."""
    return os.path.join(runs_dir, suite, job + ".json")


def write_record(path: str, record: dict) -> None:
    """Write ``record`` to ``path`` atomically (never a half-written file)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_json(path, record)


def read_record(path: str) -> dict:
    """One record; :class:`RecordError` if the file is not one."""
    try:
        with open(path) as f:
            record = json.load(f)
    except (OSError, ValueError) as err:
        raise RecordError(f"{path}: not a readable run record ({err})") from None
    schema = record.get("schema") if isinstance(record, dict) else None
    family = str(schema).rpartition("/")[0]
    if family == SCHEMA.rpartition("/")[0] and schema != SCHEMA:
        raise RecordError(f"{path}: a run record of schema {schema}, which this mv_bench (schema {SCHEMA}) cannot read; "
                          "read it with the mv_bench that wrote it")
    if schema != SCHEMA or record.get("kind") not in KINDS:
        raise RecordError(f"{path}: not an mv_bench run record (schema {SCHEMA})")
    return record


def load_records(runs_dir: str, kind: str | None = None, suite: str | None = None) -> list:
    """Every record under ``runs_dir`` (recursively; temporary files skipped), optionally
    of one kind and one suite, sorted by path. A file that is not a record raises
    :class:`RecordError`."""
    records = []
    for path in sorted(glob.glob(os.path.join(runs_dir, "**", "*.json"), recursive=True)):
        if os.path.basename(path).startswith(".tmp-"):  # a temporary file of an older mv_bench
            continue
        record = read_record(path)
        if (kind is None or record["kind"] == kind) and (suite is None or record["suite"] == suite):
            record["_path"] = path
            records.append(record)
    return records


__all__ = ["SCHEMA", "KINDS", "EVAL_RESULT_FIELDS", "eval_result_fields", "RecordError", "provenance",
           "make_record", "record_path", "write_record", "read_record", "load_records"]
