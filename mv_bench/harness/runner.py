"""``mv-bench run``: expand a suite into jobs and run them, locally or on Ray.

    mv-bench run --suite configs/suites/quick.json [--resume [--rerun-stale]] [--set KEY=VALUE] [--backend local|ray]
                 [--address ADDR] [--cpus N] [--gpus N] [--results results] [--work data/suites/<suite>]
                 [--storage URI] [--dry-run] [--no-report]

Jobs run as soon as the jobs they depend on have finished, as many at once as their
``cpus`` fit in the machine's cores (``--cpus``, default all) and their ``gpus`` in its
GPUs (``--gpus``, default: the CUDA GPUs this process sees). Training jobs take
``train.gpus`` of one GPU each (0, the default: they train on the CPU; 0.25: four share
a GPU); the other jobs run on the CPU:

* **local** (default): each job is a fresh Python process (``python -m
  mv_bench.harness.runner``), its output in ``<work>/logs/<job>.log``; it writes its
  own record. A job process dies with the runner (Linux ``PR_SET_PDEATHSIG``). It sees
  only the GPU it was given (``CUDA_VISIBLE_DEVICES``), or none.
* **ray** (``pip install -e .[ray]``): each job is a Ray task with ``num_cpus`` = its
  cores and ``num_gpus`` = its GPU share (Ray hides GPUs from a task that asks for
  none), in a worker process of its own (``max_calls=1``); the driver writes the records.
  ``--address`` joins a running cluster (``ray start --head`` there); without it a local
  Ray instance is started. On a cluster, ``--work`` must be a folder every node sees
  (datasets and checkpoints pass between jobs through it) and mv_bench must be installed
  on every node.
* ``--storage URI`` (either backend): jobs pass datasets, checkpoints and records through
  a storage (``s3://``, ``gs://``, ``file://``) instead of ``--work``, each staged in a
  node-local folder (:mod:`mv_bench.harness.staging`, docs/cluster.md).

A job whose record exists (same config hash) is finished and is never redone: ``--resume``
continues a run that was stopped at any point (a half-collected dataset continues from
its ``.parts``, a half-trained policy from its last finished epoch). Without
``--resume``, existing records of the suite are an error, so that a second run never
mixes with or overwrites the first. A finished collect or train
job is only run again when its dataset or checkpoint is gone and a job still to run
needs it. A record made under other settings (another config hash) is an error: move it
away or use another ``--results``.

A record made by other code (another code fingerprint, :mod:`mv_bench.provenance`: the
package's source and the stack's versions; a record older than fingerprints counts as
other code) is *stale*, and so is one that depends on a stale job. ``--resume`` counts
them and refuses; ``--resume --rerun-stale`` runs exactly those jobs again, after moving
their records, and the videos and policy files these name, to
``<results>/superseded/<their code fingerprint>/`` (the same layout as a results folder,
so ``mv-bench report`` reads it). Nothing is deleted.

When the jobs are done the report is written (``mv-bench report``), the leaderboard is
printed and a summary line closes the run. The report is a layer above the harness: the
command line hands :func:`run` its writer (:func:`mv_bench.report.write.write_report`),
and nothing here imports it. Exit code 0: every job finished; 1: some failed (their logs
are named); 2: bad input.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import json
import os
import re
import shlex
import sys
import time

from mv_bench import provenance
from mv_bench.harness import lock, records, staging, storage
from mv_bench.harness.backends import LocalBackend, RayBackend, RunError
from mv_bench.harness.gpus import GpuPool, check_gpus, local_gpu_ids
from mv_bench.harness.jobs import Paths, execute, prepare_process, train_progress
from mv_bench.harness.records import KINDS
from mv_bench.harness.suite import Job, SuiteError, count_jobs, expand, load_suite

PROG = "mv-bench run"
BACKENDS = ("local", "ray")


# --------------------------------------------------------------------------------------
# planning
# --------------------------------------------------------------------------------------
def stale_records(jobs: list, finished: dict) -> dict:
    """{job id: record} of the ``finished`` jobs ({job id: record}) whose record is stale:
    made by other code (its :func:`mv_bench.provenance.code_identity` is not this code's
    fingerprint), or depending on a job whose record is stale (its input will be made
    again)."""
    current = provenance.code()["code_fingerprint"]
    stale = {}
    for job in jobs:  # dependencies come first
        record = finished.get(job.id)
        if record is not None and (provenance.code_identity(record) != current
                                   or any(dep in stale for dep in job.deps)):
            stale[job.id] = record
    return stale


def _stale_error(stale: dict, paths: Paths) -> str:
    made_by = sorted({provenance.code_identity(r) for r in stale.values()})
    commits = sorted({provenance.commit_text(r.get("git_commit"), r.get("git_dirty")) for r in stale.values()})
    return (f"{len(stale)} record{'s' if len(stale) != 1 else ''} in {os.path.join(paths.runs, paths.suite)} "
            f"{'are' if len(stale) != 1 else 'is'} stale: made by other code ({', '.join(made_by)}; git "
            f"{', '.join(commits)}) than this ({provenance.code()['code_fingerprint']}); pass --rerun-stale to run "
            f"them again (the old records move to {os.path.join(paths.results, SUPERSEDED)}/), or --results DIR "
            f"for a new run")


def plan(jobs: list, paths: Paths, resume: bool, rerun_stale: bool = False, artifact_exists=os.path.exists) -> tuple:
    """(jobs to run, ids of finished jobs, {job id: stale record}) for ``jobs`` given the
    records in ``paths.runs``; see the module docstring for the rules. Stale records
    (:func:`stale_records`) are an error unless ``rerun_stale``, when their jobs run
    again. ``artifact_exists(path)``: whether a finished job's artifact is still there
    (with a storage: in the storage, :func:`mv_bench.harness.staging.artifact_exists`)."""
    finished = {}
    for job in jobs:
        path = paths.record(job)
        if not os.path.exists(path):
            continue
        record = records.read_record(path)
        if record.get("config_hash") != job.config_hash:
            raise RunError(f"{path} was made with other settings (config hash {record.get('config_hash')} != "
                           f"{job.config_hash}); move it away or pass --results DIR")
        finished[job.id] = record
    if finished and not resume:
        raise RunError(f"{os.path.join(paths.runs, paths.suite)} already holds {len(finished)} records of this suite; "
                       f"pass --resume to finish that run (finished jobs are skipped) or --results DIR for a new one")
    stale = stale_records(jobs, finished)
    if stale and not rerun_stale:
        raise RunError(_stale_error(stale, paths))
    finished = set(finished) - set(stale)
    dependants = {job.id: [] for job in jobs}
    for job in jobs:
        for dep in job.deps:
            dependants[dep].append(job)
    needed = set()
    for job in reversed(jobs):  # dependants come after their dependencies
        if job.id not in finished:
            needed.add(job.id)
        elif any(d.id in needed for d in dependants[job.id]):
            artifact = paths.artifact(job)
            if artifact is not None and not artifact_exists(artifact):
                needed.add(job.id)
    todo = [job for job in jobs if job.id in needed]
    return todo, finished - needed, stale


#: where superseded records go, under the results folder: ``superseded/<code identity>/``
#: mirrors the results folder (``runs/<suite>/<job>.json``, the videos and policy files
#: the records name), so it can be reported on like any results folder
SUPERSEDED = "superseded"


def supersede(stale: dict, paths: Paths) -> list:
    """Move each stale record ({job id: record}), and the results files it names (videos,
    ``policy_file``), to ``<results>/superseded/<code identity>/``, at the same paths
    relative to that folder as they had to the results folder; nothing is deleted.
    Returns the folders written to."""
    folders = []
    for job_id, record in stale.items():
        identity = re.sub(r"[^\w.-]+", "-", provenance.code_identity(record)).strip("-")  # "commit-3f2a..-dirty"
        folder = os.path.join(paths.results, SUPERSEDED, identity)
        named = [*record.get("videos", {}).values(), *([record["policy_file"]] if record.get("policy_file") else [])]
        record_rel = os.path.relpath(records.record_path(paths.runs, paths.suite, job_id), paths.results)
        for rel in [*named, record_rel]:
            source = os.path.join(paths.results, rel)
            if os.path.exists(source):
                target = os.path.join(folder, rel)
                os.makedirs(os.path.dirname(target), exist_ok=True)
                if os.path.exists(target):
                    raise RunError(f"cannot supersede {source}: {target} exists already")
                os.replace(source, target)
        if folder not in folders:
            folders.append(folder)
    return folders


# --------------------------------------------------------------------------------------
# scheduling
# --------------------------------------------------------------------------------------
def _progress_bars(todo: list, train_epochs: dict, progress: bool) -> dict:
    """{kind: tqdm bar} for the kinds ``todo`` has; the train bar counts epochs when
    ``train_epochs`` ({job id: [finished, most]}) is given."""
    from tqdm import tqdm

    bars = {}
    for kind in KINDS:
        total = sum(j.kind == kind for j in todo)
        if kind == "train" and train_epochs:
            bars[kind] = tqdm(total=sum(most for _, most in train_epochs.values()), desc=f"{kind:8s}", unit="epoch",
                              initial=sum(n for n, _ in train_epochs.values()), position=len(bars), leave=True)
            bars[kind].set_postfix(jobs=f"0/{total}")
        elif total:
            bars[kind] = tqdm(total=total, desc=f"{kind:8s}", position=len(bars), disable=not progress, leave=True)
    return bars


def _count_ended(job, bars: dict, ended: dict, train_epochs: dict, failed: dict) -> None:
    """``job`` has ended (done, failed or skipped): its bar moves."""
    ended[job.kind] += 1
    bar = bars[job.kind]
    if job.id in train_epochs:
        train_epochs[job.id][0] = train_epochs[job.id][1]
        bar.n = sum(n for n, _ in train_epochs.values())
        n_failed = sum(1 for j in failed if j.startswith("train"))
        bar.set_postfix(jobs=f"{ended['train']}/{len(train_epochs)}", **({"failed": n_failed} if n_failed else {}))
    else:
        bar.update(1)
        bar.set_postfix(failed=sum(1 for j in failed if j.startswith(job.kind)))


def schedule(todo: list, finished: set, backend, cpus: int, gpus: int = 0, progress: bool = True, epochs=None,
             poll_s: float = 1.0) -> dict:
    """Run ``todo`` on ``backend``: a job starts when its dependencies are finished, its
    cores fit in ``cpus`` (a job wider than ``cpus`` runs alone) and its GPU share fits on
    one of ``gpus`` GPUs (:class:`GpuPool`). Of the jobs that could start, collections go
    first, then trainings, then evaluations, so that a suite's last datasets are not
    collected behind the evaluations of its first policies. Returns {"done": [ids], "failed": {id:
    message}, "skipped": [ids whose dependency failed]}.

    ``progress``: a bar per job kind. With ``epochs`` (``job -> (epochs finished, most
    epochs)`` of a train job, :func:`mv_bench.harness.jobs.train_progress`) the train
    bar counts epochs, read every ``poll_s`` seconds while training jobs run (a job that
    ends, early stopped or failed, counts all of its epochs), and says how many of its
    jobs are done."""
    from tqdm import tqdm

    if any(job.gpus > 0 for job in todo) and gpus < 1:
        raise RunError("jobs ask for GPUs (train.gpus) but there are none to give them")
    pool = GpuPool(gpus)
    assigned = {}
    done, failed, skipped = set(finished), {}, []
    # train job id -> [epochs finished, most epochs], when the train bar counts epochs
    train_epochs = {j.id: list(epochs(j)) for j in todo if j.kind == "train"} if epochs and progress else {}
    bars = _progress_bars(todo, train_epochs, progress)
    ended = dict.fromkeys(KINDS, 0)

    def count(job) -> None:
        _count_ended(job, bars, ended, train_epochs, failed)

    waiting, running, free = list(todo), {}, cpus
    try:
        while waiting or running:
            # a ready collection before a training before an evaluation: the ones that
            # unblock the most work start first (a stable sort: todo order within a kind)
            for job in sorted(waiting, key=lambda j: KINDS.index(j.kind)):
                if any(dep in failed or dep in skipped for dep in job.deps):
                    waiting.remove(job)
                    skipped.append(job.id)
                    count(job)
                    continue
                if all(dep in done for dep in job.deps) and (job.cpus <= free or not running):
                    gpu = pool.take(job.gpus) if job.gpus > 0 else None
                    if job.gpus > 0 and gpu is None:
                        continue
                    waiting.remove(job)
                    future = backend.submit(job, gpu)
                    running[future], assigned[future] = job, gpu
                    free -= job.cpus
            if not running:
                if waiting:
                    raise RuntimeError(f"jobs wait on jobs that are not in this run: {[j.id for j in waiting]}")
                continue
            training = [job for job in running.values() if job.id in train_epochs]
            finished_now, _ = concurrent.futures.wait(list(running), timeout=poll_s if training else None,
                                                      return_when=concurrent.futures.FIRST_COMPLETED)
            if training:  # the epochs the running training jobs have finished
                for job in training:
                    train_epochs[job.id][0] = epochs(job)[0]
                bars["train"].n = sum(n for n, _ in train_epochs.values())
                bars["train"].refresh()
            for future in finished_now:
                job, gpu = running.pop(future), assigned.pop(future)
                free += job.cpus
                if gpu is not None:
                    pool.give(gpu, job.gpus)
                try:
                    future.result()
                    done.add(job.id)
                except Exception as err:  # noqa: BLE001  (a failed job does not stop the others)
                    failed[job.id] = str(err)
                    tqdm.write(f"{PROG}: {err}", file=sys.stderr)
                count(job)
    finally:
        for bar in bars.values():
            bar.close()
    return {"done": sorted(done - set(finished)), "failed": failed, "skipped": skipped}


def add_arguments(parser) -> None:
    parser.add_argument("--suite", required=True, help="suite file (configs/suites/quick.json)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a suite key, e.g. --set train.init=conv1.npy (repeatable)")
    parser.add_argument("--resume", action="store_true", help="finish an earlier run: skip the jobs with records")
    parser.add_argument("--rerun-stale", action="store_true",
                        help="with --resume: run again the jobs whose records other code made (the old records "
                             "are kept in RESULTS/superseded)")
    parser.add_argument("--backend", choices=BACKENDS, default="local", help="where jobs run (default local)")
    parser.add_argument("--address", default=None, help="Ray cluster address (--backend ray; default: start one)")
    parser.add_argument("--cpus", type=int, default=None, help="cores to use (default: all of this machine's)")
    parser.add_argument("--gpus", type=int, default=None,
                        help="GPUs to use (default: the CUDA GPUs this process sees; with --backend ray, the cluster's)")
    parser.add_argument("--results", default="results", help="results folder: records in RESULTS/runs (results)")
    parser.add_argument("--work", default=None, help="datasets, checkpoints and logs (default data/suites/<suite>)")
    parser.add_argument("--dry-run", action="store_true", help="print the jobs and what would run, run nothing")
    parser.add_argument("--no-report", action="store_true", help="do not write the report at the end")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--storage", default=None, metavar="URI",
                        help="s3://BUCKET/PREFIX, gs://..., file:///...: jobs stage their inputs from it and upload "
                             "their outputs and records to it, so nodes need no shared disk (docs/cluster.md)")


def run(args, write_report=None) -> int:
    """``mv-bench run`` with parsed ``args``: 0 ok, 1 some jobs failed, 2 bad input or
    the results or work folder in use by another run (:mod:`mv_bench.harness.lock`:
    held from before the records are read until this returns, however it ends).

    ``write_report(runs_dir, out_dir, suite=NAME)`` (returning a dict with
    ``leaderboard_md``) writes the report when the jobs are done, unless
    ``args.no_report``; None: no report."""
    with contextlib.ExitStack() as held:
        return _run(args, held, None if args.no_report else write_report)


def _run(args, held: contextlib.ExitStack, write_report) -> int:
    start = time.perf_counter()
    try:
        suite = load_suite(args.suite, args.set)
        cpus = args.cpus or os.cpu_count() or 1
        if cpus < 1:
            raise RunError("--cpus must be at least 1")
        if args.address and args.backend != "ray":
            raise RunError("--address needs --backend ray")
        paths = Paths(suite=suite.name, work=os.path.abspath(args.work or os.path.join("data", "suites", suite.name)),
                      results=os.path.abspath(args.results))
        if args.gpus is not None and args.gpus < 0:
            raise RunError("--gpus must be at least 0")
        if not args.dry_run:  # one run per folder; a dry run only reads
            try:
                held.enter_context(lock.hold({paths.results: ("results folder", "--results"),
                                              paths.work: ("work folder", "--work")},
                                             " ".join(shlex.quote(a) for a in [PROG.split()[0], *sys.argv[1:]]),
                                             on_take_over=_took_over))
            except lock.LockError as err:
                raise RunError(str(err)) from None
        jobs = expand(suite)
        if args.rerun_stale and not args.resume:
            raise RunError("--rerun-stale goes with --resume (it re-runs the stale jobs of a run being finished)")
        store = None
        if getattr(args, "storage", None) and not args.dry_run:
            store = staging.prepare_run(args.storage, paths, held, " ".join([PROG.split()[0], *sys.argv[1:]]),
                                        args.rerun_stale, on_take_over=_took_over)
        todo, finished, stale = plan(jobs, paths, args.resume, args.rerun_stale,
                                     **({"artifact_exists": staging.artifact_exists(store, paths)} if store else {}))
        if store is not None:
            staging.upload_inputs(store, todo)
        gpu_ids = local_gpu_ids(args.gpus) if args.backend == "local" else []
        if args.backend == "local":
            check_gpus(todo, len(gpu_ids), "this machine (the local backend)")
    except (SuiteError, RunError, records.RecordError, storage.StorageError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    counts = count_jobs(jobs)
    where = f"{cpus} cores" + (f", {len(gpu_ids)} GPU{'s' if len(gpu_ids) != 1 else ''}" if gpu_ids else "")
    print(f"{PROG}: suite {suite.name}: " + ", ".join(f"{n} {k}" for k, n in counts.items())
          + f" jobs; {len(finished)} finished, {len(todo)} to run on {args.backend} ({where})"
          + (f", {len(stale)} of them stale (made by other code)" if stale else ""))
    if args.dry_run:
        for job in todo:
            print(f"  {job.id}  ({job.cpus} core{'s' if job.cpus > 1 else ''}"
                  + (f", {job.gpus:g} GPU" if job.gpus else "") + ")")
        return 0
    if stale:
        try:
            moved = supersede(stale, paths)
        except (OSError, RunError) as err:
            print(f"{PROG}: error: {err}", file=sys.stderr)
            return 2
        print(f"{PROG}: {len(stale)} stale record{'s' if len(stale) != 1 else ''} moved to {', '.join(moved)}")
    try:
        backend, gpus = _start_backend(args, paths, cpus, gpu_ids, todo)
    except RunError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    if gpus and any(job.kind == "train" and not job.gpus for job in todo):
        print(f"{PROG}: note: {gpus} GPU{'s' if gpus != 1 else ''} here, but train.gpus is 0: training runs on the "
              f"CPU (--set train.gpus=0.25 puts four training jobs on each GPU)")
    try:
        outcome = schedule(todo, finished, backend, cpus, gpus=gpus, progress=not args.quiet,
                           epochs=lambda job: train_progress(job, paths))
    finally:
        backend.shutdown()
    if write_report is not None:
        report = write_report(paths.runs, paths.results, suite=suite.name)
        print(report["leaderboard_md"])
    _print_outcome(suite.name, outcome, len(finished), paths, time.perf_counter() - start, write_report is not None)
    return 1 if outcome["failed"] or outcome["skipped"] else 0


def _start_backend(args, paths: Paths, cpus: int, gpu_ids: list, todo: list):
    """(the backend the run's jobs go to, the number of GPUs it has); RunError when the
    jobs' GPU shares do not fit on a Ray cluster's GPUs."""
    storage = getattr(args, "storage", None)
    if args.backend == "local":
        return LocalBackend(paths, args.resume, cpus, gpu_ids, storage=storage), len(gpu_ids)
    backend = RayBackend(paths, args.resume, args.address, cpus, args.gpus, storage=storage)
    try:
        check_gpus(todo, backend.gpu_count(), "the Ray cluster")
    except RunError:
        backend.shutdown()
        raise
    return backend, backend.gpu_count()


def _print_outcome(suite: str, outcome: dict, skipped: int, paths: Paths, seconds: float, reported: bool) -> None:
    """The run's last line (jobs run, skipped, failed, not run; minutes; where the records
    and report are), then one line on stderr per failed job."""
    print(f"{PROG}: suite {suite}: {len(outcome['done'])} jobs run, {skipped} skipped (finished before), "
          f"{len(outcome['failed'])} failed, {len(outcome['skipped'])} not run (a dependency failed) in "
          f"{seconds / 60:.1f} min; records in {os.path.join(paths.runs, suite)}"
          + (f"; report {os.path.join(paths.results, 'index.html')}" if reported else ""))
    for message in outcome["failed"].values():
        print(f"{PROG}: failed: {message}", file=sys.stderr)


def _took_over(folder: str, holder: dict) -> None:
    print(f"{PROG}: note: {folder} was locked by a run that is gone (pid {holder['pid']}); taking it over")


def _job_main(argv=None) -> int:
    """The local backend's job process: run one job and write its record."""
    parser = argparse.ArgumentParser(prog="python -m mv_bench.harness.runner")
    parser.add_argument("--job", required=True)
    parser.add_argument("--paths", required=True)
    parser.add_argument("--resume-job", action="store_true")
    parser.add_argument("--storage", default=None)
    args = parser.parse_args(argv)
    job, paths = Job.from_dict(json.loads(args.job)), Paths(**json.loads(args.paths))
    prepare_process(job)
    if args.storage:  # staged in a node-local folder; the record is in storage, a copy here
        record = staging.run_staged(job, paths.suite, args.storage, resume=args.resume_job, progress=True,
                                    log=paths.log(job))
    else:
        record = execute(job, paths, resume=args.resume_job, progress=True)
    records.write_record(paths.record(job), record)
    print(f"{job.id}: record {paths.record(job)}")
    return 0


if __name__ == "__main__":
    sys.exit(_job_main())
