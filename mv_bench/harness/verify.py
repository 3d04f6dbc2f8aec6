"""``mv-bench verify``: re-make a results folder's records with the code here and say, job
by job, whether they agree.

    mv-bench verify results/reference/quick [--sample N] [--demos K] [--workers W] [--return-tol T]

The folder is a results folder (``runs/``, ``policies/``, ``videos/``), such as a
committed reference run. For each record under its ``runs/``:

* **collect**: the first ``--demos`` (2) demos are collected again with the job's
  parameters (task, view or view set, seed, DART noise) and their per-demo digests of
  actions and states (:func:`mv_bench.data.dataset.episode_digests`) compared with the
  record's. Collection is a pure function of its parameters, so the first demos of a
  short collection are those of the long one.
* **train**: the policy file the record names (``policy_file``, in the folder) must
  exist and have the record's SHA-256. Training is not re-run.
* **eval**: the policy of the job's train record, from the folder, is evaluated again in
  the record's condition (view, yaw range, episodes, env seed, lanes: the same episodes
  in the same batches), and every episode's success, steps and return compared with the
  record's (returns exactly, or within ``--return-tol``). ``--sample N`` re-runs N of the
  suites' eval jobs, spread evenly over their sorted paths, instead of all of them. An
  outside policy's record (``mv-bench eval``) is skipped: its policy is not in the folder.

A record made by other code (:mod:`mv_bench.provenance`) is still checked; its lines
say which code made it. What agreement means: on the machine kind that made the records
(the same CPU family, the pinned stack), everything agrees bit for bit, returns
included. Elsewhere, floating-point differences in the physics or the network may
change returns in their last bits and, through a closed loop, an episode's outcome;
``--return-tol`` admits the former, never the latter (docs/benchmark.md).

Prints one line per job (``agree``, ``DISAGREE`` or ``skipped``) and a summary. Exit
code 0: every checked job agrees; 1: some disagree; 2: bad input (no records, a folder
that is not a results folder, a policy file missing).
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import sys
import tempfile

import numpy as np

from mv_bench import provenance
from mv_bench.harness.policies import architecture
from mv_bench.harness.records import RecordError, load_records
from mv_bench.harness.suite import run_id
from mv_bench.io import file_sha256

PROG = "mv-bench verify"


class VerifyError(Exception):
    """A folder or record that cannot be verified (one-line message)."""


@dataclasses.dataclass
class Check:
    """The outcome for one record: ``agree`` True, False, or None (skipped), and why."""

    job: str
    kind: str
    agree: bool | None
    detail: str

    def line(self) -> str:
        word = {True: "agree", False: "DISAGREE", None: "skipped"}[self.agree]
        return f"{word:9s}{self.kind:8s}{self.job}  ({self.detail})"


def _made_by(record: dict) -> str:
    """Which code made ``record``, when it is not this code; else an empty string."""
    identity = provenance.code_identity(record)
    if identity == provenance.code()["code_fingerprint"]:
        return ""
    commit = provenance.commit_text(record.get("git_commit"), record.get("git_dirty"))
    return f"; made by other code: {identity}, git {commit} (this is {provenance.code()['code_fingerprint']})"


def verify_collect(record: dict, demos: int, workers: int, progress: bool) -> Check:
    """Collect the first ``demos`` demos of ``record``'s job again and compare digests."""
    from mv_bench.harness.jobs import collect_dataset
    from mv_bench.data.dataset import episode_digests

    job = record["job"]
    expected = record.get("episode_digests")
    if not expected or "params" not in record:
        return Check(job, "collect", None, "the record has no demo digests or job parameters")
    k = min(demos, len(expected))
    with tempfile.TemporaryDirectory(prefix="mv-bench-verify-") as tmp:
        out = os.path.join(tmp, "demos.hdf5")
        collect_dataset(record["task"], record["params"], out, k, workers=workers, progress=progress)
        got = episode_digests(out)
    bad = [d["demo"] for d, e in zip(got, expected[:k]) if d != e]
    if bad:
        return Check(job, "collect", False, f"demos {', '.join(bad)} of the first {k} differ{_made_by(record)}")
    return Check(job, "collect", True, f"the first {k} demos are identical")


def _policy_file(folder: str, train: dict) -> str:
    if not train.get("policy_file"):
        raise VerifyError(f"{train['_path']}: the train record names no policy file (made before policies were "
                          "kept in the results folder)")
    path = os.path.join(folder, train["policy_file"])
    if not os.path.isfile(path):
        raise VerifyError(f"{path}: the policy file of {train['job']} is missing")
    return path


def verify_train(folder: str, record: dict) -> Check:
    """The policy file of a train record is in the folder with its recorded digest."""
    if not record.get("policy_file"):
        return Check(record["job"], "train", None, "the record names no policy file")
    digest = file_sha256(_policy_file(folder, record))
    if digest != record.get("policy_sha256"):
        return Check(record["job"], "train", False, f"{record['policy_file']} has SHA-256 {digest[:16]}..., the "
                                                    f"record says {str(record.get('policy_sha256'))[:16]}...")
    return Check(record["job"], "train", True, f"{record['policy_file']} has the recorded SHA-256")


def _compare(record: dict, result: dict, return_tol: float) -> tuple:
    """(agree, detail) of a re-run against its record, episode by episode."""
    differ = []
    exact = True
    for k, (s0, s1, n0, n1, r0, r1) in enumerate(zip(record["episode_success"], result["episode_success"],
                                                     record["episode_steps"], result["episode_steps"],
                                                     record["episode_returns"], result["episode_returns"])):
        if s0 != s1 or n0 != n1 or abs(r0 - r1) > return_tol:
            differ.append(f"episode {k}: success {s0}->{s1}, steps {n0}->{n1}, return {r0:.6g}->{r1:.6g}")
        exact = exact and r0 == r1
    if differ:
        return False, f"{len(differ)} of {record['episodes']} episodes differ; " + "; ".join(differ[:3])
    how = "bit for bit" if exact else f"returns within {return_tol:g}"
    return True, f"{record['successes']}/{record['episodes']} successes, every episode the same, {how}"


def verify_eval(folder: str, record: dict, trains: dict, workers: int, return_tol: float, progress: bool) -> Check:
    """Evaluate the record's policy again in its condition and compare every episode."""
    import torch

    from mv_bench.harness.jobs import evaluate_condition
    from mv_bench.training.policy import CheckpointPolicy

    job, p = record["job"], record.get("params")
    if p is None:
        return Check(job, "eval", None, "an outside policy's record (mv-bench eval): its policy is not in the folder")
    train_id = "train/" + run_id(record["task"], p["train_view"], p["demos"], p["seed"], architecture(p))
    train = trains.get((record["suite"], train_id))
    if train is None:
        raise VerifyError(f"{record['_path']}: no record of its train job {train_id} in the folder")
    policy = _policy_file(folder, train)
    digest = file_sha256(policy)
    if record.get("policy_sha256") and digest != record["policy_sha256"]:
        return Check(job, "eval", False, f"{train['policy_file']} is not the policy the record was made with "
                                         f"(SHA-256 {digest[:16]}... against {record['policy_sha256'][:16]}...)")
    def load():  # robomimic prints its observation spec on stdout; it is not verify's output
        with contextlib.redirect_stdout(io.StringIO()):
            return CheckpointPolicy(policy, device="cpu")

    torch.set_num_threads(1)  # as the eval job ran
    with tempfile.TemporaryDirectory(prefix="mv-bench-verify-") as tmp:
        result = evaluate_condition(load, record["task"], p["eval_view"],
                                    p["yaw_range"], p["episodes"], p["env_seed"], workers, p["lanes"], tmp,
                                    record["suite"], job, False, progress)
    agree, detail = _compare(record, result, return_tol)
    return Check(job, "eval", agree, detail + ("" if agree else _made_by(record)))


def spread_sample(items: list, n: int | None) -> list:
    """``n`` of ``items`` spread evenly over them (the first and the last included), or all
    of them when ``n`` is None or at least their number."""
    if n is None or n >= len(items):
        return list(items)
    if n <= 0:
        return []
    picks = sorted({int(round(i)) for i in np.linspace(0, len(items) - 1, n)})
    return [items[i] for i in picks]


def verify(folder: str, sample: int | None = None, demos: int = 2, workers: int = 1, return_tol: float = 0.0,
           progress: bool = True, log=print) -> list:
    """Check every record of the results folder ``folder`` (module docstring); each
    :class:`Check` is passed to ``log`` as its line as soon as it is made. Raises
    :class:`VerifyError` (or :class:`RecordError`) for input that cannot be verified."""
    runs = os.path.join(folder, "runs")
    if not os.path.isdir(runs):
        raise VerifyError(f"{folder} is not a results folder (it has no runs/ folder of records)")
    everything = load_records(runs)
    if not everything:
        raise VerifyError(f"no run records under {runs}")
    others = sorted({provenance.code_identity(r) for r in everything} - {provenance.code()["code_fingerprint"]})
    if others:
        log(f"{PROG}: note: records from other code ({', '.join(others)}) than this "
            f"({provenance.code()['code_fingerprint']}, git {provenance.commit_text(*provenance.git_state())}): "
            "they are checked all the same")
    trains = {(r["suite"], r["job"]): r for r in everything if r["kind"] == "train"}
    evals = [r for r in everything if r["kind"] == "eval"]
    evals = [r for r in evals if "params" not in r] + spread_sample([r for r in evals if "params" in r], sample)
    checks = []

    def done(check: Check) -> None:
        checks.append(check)
        log(check.line())

    for r in everything:
        if r["kind"] == "collect":
            done(verify_collect(r, demos, workers, progress))
    for r in trains.values():
        done(verify_train(folder, r))
    for r in evals:
        done(verify_eval(folder, r, trains, workers, return_tol, progress))
    return checks


def add_arguments(parser) -> None:
    """The ``mv-bench verify`` options."""
    parser.add_argument("folder", help="a results folder with runs/ and policies/ (e.g. results/reference/quick)")
    parser.add_argument("--sample", type=int, default=None, metavar="N",
                        help="re-run N evaluation jobs spread over the folder's (default: all of them)")
    parser.add_argument("--demos", type=int, default=2, metavar="K",
                        help="demos of each dataset to collect again and compare (default 2)")
    parser.add_argument("--workers", type=int, default=1, help="env worker processes (results do not depend on it)")
    parser.add_argument("--return-tol", type=float, default=0.0,
                        help="largest difference of an episode's return that still agrees (default 0: exact)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    """``mv-bench verify`` with parsed ``args``: 0 all agree, 1 some disagree, 2 bad input."""
    import mv_bench  # noqa: F401  (registers the tasks)

    try:
        if args.sample is not None and args.sample < 1:
            raise VerifyError("--sample must be at least 1")
        if args.demos < 1 or args.workers < 1 or args.return_tol < 0:
            raise VerifyError("--demos and --workers must be at least 1, --return-tol at least 0")
        checks = verify(args.folder, args.sample, args.demos, args.workers, args.return_tol, not args.quiet)
    except (VerifyError, RecordError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    counts = {word: sum(c.agree is value for c in checks) for word, value in
              (("agree", True), ("disagree", False), ("skipped", None))}
    print(f"{PROG}: {args.folder}: {counts['agree']} agree, {counts['disagree']} disagree, "
          f"{counts['skipped']} skipped")
    return 1 if counts["disagree"] else 0


__all__ = ["PROG", "VerifyError", "Check", "verify", "verify_collect", "verify_train", "verify_eval",
           "spread_sample", "add_arguments", "run"]
