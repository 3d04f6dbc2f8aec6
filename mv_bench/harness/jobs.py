"""What each kind of benchmark job does: :func:`execute` runs one and returns its record.

Where things go (``paths``: :class:`Paths`)::

    <work>/data/<task>_<view>.hdf5                          collect: the expert dataset
    <work>/train/<task>_<view>_<N>demos_seed<S>/            train: mv-bench train's output
    <results>/runs/<suite>/<job id>.json                    every job: its record
    <results>/policies/<suite>/<task>_<view>_<N>demos_seed<S>.pth   train: a copy of the
                                                            checkpoint, named by its record
    <work>/logs/<job id, '/' as '_'>.log                    every job: its output
    <results>/videos/<suite>/<job id, '/' as '_'>_{success,failure}.gif   eval rollouts

A policy other than the suite's default ``bc`` (:mod:`mv_bench.harness.policies`) has
``<view>-<policy>`` where these names have ``<view>`` (``door_multiview-bc_rnn_200demos_seed1``;
``-`` is in no view or policy name). A train job runs its policy's trainer: ``mv-bench
train`` (:func:`mv_bench.training.train.train`) or robomimic's own loop
(:func:`mv_bench.compat.train.train_with_robomimic`); both leave ``model_best.pth``,
``log.jsonl`` and ``summary.json`` in the job's folder.

Datasets are large and stay in the work folder (``data/suites/<suite>`` by default, not
in git); records, videos and the policies (1-2 MB a member) are the results: a results
folder holds what ``mv-bench verify`` needs to re-score every record in it. A collect
record carries per-demo digests of the dataset's actions and states instead of the data
(:func:`mv_bench.data.dataset.episode_digests`).
"""
from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time

from mv_bench.harness import records
from mv_bench.harness.policies import DEFAULT_POLICY, architecture, training_config
from mv_bench.harness.suite import Job, policy_name
from mv_bench.io import atomic_path, file_sha256


@dataclasses.dataclass(frozen=True)
class Paths:
    """The suite's folders: ``work`` for datasets and checkpoints, ``results`` for records
    (``results/runs``), videos and the report."""

    suite: str
    work: str
    results: str

    @property
    def runs(self) -> str:
        return os.path.join(self.results, "runs")

    def record(self, job: Job) -> str:
        return records.record_path(self.runs, self.suite, job.id)

    def log(self, job: Job) -> str:
        return os.path.join(self.work, "logs", job.id.replace("/", "_") + ".log")

    def dataset(self, task: str, view: str) -> str:
        return os.path.join(self.work, "data", f"{task}_{view}.hdf5")

    @staticmethod
    def run_name(task: str, view: str, demos: int, seed: int, policy: str = DEFAULT_POLICY) -> str:
        """A training run's file name: ``door_multiview_200demos_seed1``, with
        ``multiview-<policy>`` for a policy other than the default."""
        view_part = view if policy == DEFAULT_POLICY else f"{view}-{policy}"
        return f"{task}_{view_part}_{demos}demos_seed{seed}"

    @staticmethod
    def trained(job: Job) -> tuple:
        """(task, training view, demos, seed, policy) of a train job, or of the policy an
        eval job scores: the arguments of :meth:`train_dir`, :meth:`checkpoint`, :meth:`policy`."""
        p = job.params
        return job.task, p["view"] if job.kind == "train" else p["train_view"], p["demos"], p["seed"], architecture(p)

    def train_dir(self, task: str, view: str, demos: int, seed: int, policy: str = DEFAULT_POLICY) -> str:
        return os.path.join(self.work, "train", self.run_name(task, view, demos, seed, policy))

    def checkpoint(self, task: str, view: str, demos: int, seed: int, policy: str = DEFAULT_POLICY) -> str:
        return os.path.join(self.train_dir(task, view, demos, seed, policy), "model_best.pth")

    def policy(self, task: str, view: str, demos: int, seed: int, policy: str = DEFAULT_POLICY) -> str:
        """The results folder's copy of a train job's checkpoint."""
        return os.path.join(self.results, "policies", self.suite, self.run_name(task, view, demos, seed, policy) + ".pth")

    def artifact(self, job: Job) -> str | None:
        """The file later jobs read from ``job`` (None for eval jobs)."""
        p = job.params
        if job.kind == "collect":
            return self.dataset(job.task, p["view"])
        if job.kind == "train":
            return self.checkpoint(*self.trained(job))
        return None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def collect_dataset(task: str, params: dict, out: str, episodes: int, workers: int = 1, resume: bool = False,
                    progress: bool = True):
    """Collect ``episodes`` demos of ``task`` into ``out`` as a collect job with ``params``
    does (its view or view set, seed, DART noise, filter-key counts up to ``episodes``);
    returns :func:`mv_bench.data.collect.collect`'s report. The first k demos do not
    depend on ``episodes`` or ``workers``."""
    from mv_bench.data.collect import collect
    from mv_bench.experts import DARTNoise

    noise = DARTNoise(params["dart_sigma"]) if params["dart_sigma"] else None
    # a view set (suite key view_sets) is collected in its env view with its base yaws
    base_yaws = params.get("base_yaws")
    env_kwargs = None if base_yaws is None else {"base_yaws": tuple(base_yaws)}
    counts = [c for c in params["counts"] if c <= episodes] or [episodes]
    return collect(task, params.get("env_view", params["view"]), episodes, out, seed=params["seed"], workers=workers,
                   noise=noise, resume=resume, counts=counts, progress=progress, env_kwargs=env_kwargs)


def run_collect(job: Job, paths: Paths, resume: bool, progress: bool) -> dict:
    from mv_bench.data.dataset import episode_digests

    p = job.params
    out = paths.dataset(job.task, p["view"])
    os.makedirs(os.path.dirname(out), exist_ok=True)
    if os.path.exists(out):  # a finished dataset whose record was not written: redo it from scratch
        os.remove(out)
    report = collect_dataset(job.task, p, out, p["episodes"], workers=p["workers"], resume=resume, progress=progress)
    fields = {"view": p["view"], "dataset": os.path.abspath(out), "demos": report.demos, "attempts": report.attempts,
              "failures": report.failures, "steps": report.steps, "episode_digests": episode_digests(out)}
    if p.get("base_yaws") is not None:
        fields["base_yaws"] = list(p["base_yaws"])
    return fields


def train_device(job: Job) -> str:
    """Where a training job trains: ``"cuda"`` (the GPU its backend gave it) when it asks
    for a GPU share, else ``"cpu"``, whatever the robomimic config's ``train.cuda`` says."""
    return "cuda" if job.gpus > 0 else "cpu"


def train_config(job: Job) -> dict:
    """A train job's robomimic config: its policy's config file with the job's overrides."""
    return training_config(job.params)


def train_progress(job: Job, paths: Paths) -> tuple:
    """(epochs finished, most epochs) of train job ``job``: the lines of its
    ``log.jsonl`` (``mv-bench train`` writes one per finished epoch) and its config's
    ``train.num_epochs`` (early stopping may end it sooner)."""
    try:
        with open(os.path.join(paths.train_dir(*paths.trained(job)), "log.jsonl"), "rb") as f:
            done = f.read().count(b"\n")
    except OSError:
        done = 0
    most = train_config(job).get("train", {}).get("num_epochs")
    if most is None:  # robomimic's default
        from robomimic.config import config_factory

        most = config_factory("bc").train.num_epochs
    return min(done, int(most)), int(most)


def _train_mv_bench(job: Job, out: str, dataset: str, resume: bool, log) -> dict:
    """``mv-bench train`` of a train job's config (with its overrides) into ``out``; its summary."""
    from mv_bench.training.train import load_config, train

    p = job.params
    config_path = os.path.join(out, "suite_config.json")
    with open(config_path, "w") as f:
        json.dump(train_config(job), f, indent=1)
    config = load_config(config_path, p["ensemble"], init=p["init"])
    return train(config, dataset, out, p["seed"], patience=p["patience"], demos=p["demos"], device=train_device(job),
                 log=log, resume=resume, snapshot_ensemble=p.get("snapshot_ensemble"))


def _train_robomimic(job: Job, out: str, dataset: str, resume: bool, log) -> dict:
    """robomimic's own training loop on a train job's config (with its overrides) into ``out``; its summary."""
    from mv_bench.compat.train import train_with_robomimic

    p = job.params
    return train_with_robomimic(train_config(job), dataset, out, p["seed"], p["demos"], device=train_device(job),
                                init=p["init"], resume=resume, log=log)


#: a train job's ``trainer`` parameter (absent: ``mv_bench``) -> the function that trains it
TRAINERS = {"mv_bench": _train_mv_bench, "robomimic": _train_robomimic}


def run_train(job: Job, paths: Paths, resume: bool, progress: bool) -> dict:
    import torch

    p = job.params
    torch.set_num_threads(job.cpus)
    out = paths.train_dir(*paths.trained(job))
    os.makedirs(out, exist_ok=True)
    summary = TRAINERS[p.get("trainer", "mv_bench")](job, out, paths.dataset(job.task, p["view"]), resume,
                                                     print if progress else (lambda *a: None))
    policy = paths.policy(*paths.trained(job))
    os.makedirs(os.path.dirname(policy), exist_ok=True)
    with atomic_path(policy) as tmp:
        shutil.copyfile(summary["checkpoint"], tmp)
    return {"train_view": p["view"], "policy": policy_name(p["view"], architecture(p)), "architecture": architecture(p),
            "demos": p["demos"], "seed": p["seed"],
            "members": summary["members"], "snapshot_ensemble": summary["snapshot_ensemble"],
            "policy_members": summary["policy_members"], "checkpoint": summary["checkpoint"],
            "epochs": summary["epochs"], "best_epochs": summary["best_epochs"],
            "stopped_early": summary["stopped_early"], "valid_loss": summary["valid_loss"], "device": summary["device"],
            "policy_file": os.path.relpath(policy, paths.results), "policy_sha256": file_sha256(policy)}


#: what a scored policy is given: ``"policy"``, the policy observations
#: (``mv_bench.tasks.POLICY_KEYS``), or ``"all"``, privileged keys included (research; the
#: record is marked ``privileged``)
OBSERVATIONS = ("policy", "all")


def evaluate_condition(policy_factory, task: str, eval_view: str, yaw_range, episodes: int, env_seed: int,
                       workers: int, lanes: int, results: str, suite: str, job_id: str, videos: bool,
                       progress: bool, observations: str = "policy") -> dict:
    """Evaluate ``policy_factory()``'s policy in one condition (``eval_view``, and base yaws
    in ``yaw_range`` [lo, hi] radians unless None) with :func:`mv_bench.harness.evaluate.evaluate`,
    giving it the ``observations`` (:data:`OBSERVATIONS`), its GIFs (``videos``) in
    ``<results>/videos/<suite>/``; returns the record's result fields
    (:func:`records.eval_result_fields`)."""
    from mv_bench.harness.evaluate import evaluate
    from mv_bench.tasks import POLICY_KEYS

    if observations not in OBSERVATIONS:
        raise ValueError(f"observations must be one of {OBSERVATIONS}, got {observations!r}")
    env_kwargs = {} if yaw_range is None else {"base_yaw_range": tuple(yaw_range)}
    video_dir = os.path.join(results, "videos", suite) if videos else None
    result = evaluate(policy_factory, task, eval_view, episodes, env_seed=env_seed, workers=workers,
                      env_kwargs=env_kwargs, video_dir=video_dir, video_stem=job_id.replace("/", "_"),
                      progress=progress, desc=job_id, lanes=lanes,
                      policy_keys=POLICY_KEYS if observations == "policy" else None)
    return records.eval_result_fields(result, results)


def run_eval(job: Job, paths: Paths, progress: bool) -> dict:
    import torch

    from mv_bench.training.policy import CheckpointPolicy

    p = job.params
    torch.set_num_threads(1)
    checkpoint = paths.checkpoint(*paths.trained(job))
    if not os.path.isfile(checkpoint):
        raise FileNotFoundError(f"checkpoint {checkpoint} does not exist (its train job has not run)")
    fields = {k: p[k] for k in ("policy", "train_view", "train_yaw_range", "demos", "seed", "eval_view", "yaw_range",
                                "env_seed")}
    fields["architecture"] = architecture(p)
    if "train_yaws" in p:  # a view set's policy
        fields["train_yaws"] = p["train_yaws"]
    fields["policy_source"] = os.path.abspath(checkpoint)
    fields["policy_sha256"] = file_sha256(checkpoint)
    fields.update(evaluate_condition(lambda: CheckpointPolicy(checkpoint, device="cpu"), job.task, p["eval_view"],
                                     p["yaw_range"], p["episodes"], p["env_seed"], p["workers"], p["lanes"],
                                     paths.results, paths.suite, job.id, p["videos"], progress))
    return fields


#: the job kinds that build robomimic policies (a collect job needs no robomimic)
ROBOMIMIC_KINDS = ("train", "eval")


def prepare_process(job: Job) -> None:
    """Make this process ready to run ``job``: register mv_bench's robot and tasks with
    robosuite (importing :mod:`mv_bench`) and, for a train or eval job, adapt robomimic
    (:func:`mv_bench.compat.apply`, idempotent). The job processes call it before
    :func:`execute`: the local backend's (``python -m mv_bench.harness.runner``) and the
    Ray backend's workers."""
    import mv_bench  # noqa: F401  (registers the robot and tasks)

    if job.kind in ROBOMIMIC_KINDS:
        from mv_bench import compat

        compat.apply()


def execute(job: Job, paths: Paths, resume: bool = False, progress: bool = True) -> dict:
    """Run ``job`` and return its record (not written: the caller writes it)."""
    start = time.perf_counter()
    if job.kind == "collect":
        fields = run_collect(job, paths, resume, progress)
    elif job.kind == "train":
        fields = run_train(job, paths, resume, progress)
    elif job.kind == "eval":
        fields = run_eval(job, paths, progress)
    else:
        raise ValueError(f"unknown job kind {job.kind!r}")
    return records.make_record(job.kind, paths.suite, job.id, job.task, job.config_hash,
                               time.perf_counter() - start, params=job.params, **fields)


__all__ = ["Paths", "OBSERVATIONS", "execute", "collect_dataset", "evaluate_condition", "train_config",
           "train_progress", "train_device"]
