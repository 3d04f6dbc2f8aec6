"""Benchmark suites: one JSON file says what to collect, train and evaluate.

A suite file (``configs/suites/quick.json``) names only what differs from
:data:`DEFAULTS`; a key that :data:`DEFAULTS` does not have is an error. Its fields::

    name          the suite's name: records go to <results>/runs/<name>/
    description   free text
    tasks         short task names ("door", ...)
    views         the views datasets are collected and policies trained in; every policy
                  is evaluated in every view of this list (pi_m / pi_f in T_m / T_f)
    view_sets     {name: [yaw, ...]}: training-view sets (held-out-view studies; default
                  none). Each is collected in the multiview task with ``base_yaws`` = its
                  yaw offsets (radians; one drawn per episode, then the multiview noise)
                  and trains its own policies, ``bc_<name>``, which are evaluated like the
                  others in every view of ``views`` and, at ``ood.demos``, in every yaw
                  range of the OOD sweep (whatever ``ood.train_views`` says)
    demo_counts   training set sizes (demos); a dataset holds max(demo_counts) demos
    seeds         training seeds (each fixes shuffles and initialisation)
    collect       {seed, dart_sigma, workers}: expert collection (mv_bench.data.collect);
                  dart_sigma: the standard deviation of the Gaussian noise added to the
                  executed arm actions (normalised action units; the recorded labels stay
                  the clean expert actions)
    train         {config, ensemble, snapshot_ensemble, patience, init, overrides, gpus}: the
                  settings of the default policy ``bc``, which the other ``policies`` start from:
                  ``config`` is a robomimic BC config JSON, relative to the suite file;
                  ``overrides`` a nested dict merged into it (e.g. {"train": {"num_epochs":
                  40}}); ``snapshot_ensemble`` the epochs whose weights make each policy
                  (their mean action; null: the weights training ends with; see
                  mv_bench.training.train);
                  ``gpus`` the share of one CUDA GPU each training job takes (0: train on
                  the CPU; 0.25: four jobs share a GPU; at most 1)
    eval          {episodes, env_seed, workers, lanes, videos}: every policy sees the same
                  ``episodes`` initial conditions, reset seeds episode_seeds(env_seed);
                  ``lanes`` envs are stepped together, their observations one batch for
                  the policy, in ``workers`` processes (see mv_bench.harness.evaluate)
    policies      the training configs (architecture and hyperparameters) trained in every
                  training view: ["bc", "bc_rnn"], or {name: settings}; default ["bc"], the
                  paper's BC from ``train`` (see mv_bench.harness.policies)
    ood           null, or {demos, yaw_ranges, episodes, train_views}: the policies trained
                  on ``demos`` demos are evaluated in the multiview task with base yaws drawn
                  from each [lo, hi] of ``yaw_ranges`` (radians)

:func:`expand` turns a suite into :class:`Job` s (collect -> train -> eval) with their
dependencies. Each job's ``config_hash`` hashes everything that determines its result:
its own parameters, the hashes of the jobs it depends on and, for training, the content
of the robomimic config; so a record made under other settings is never taken for done.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import re

from mv_bench.harness.evaluate import LANES
from mv_bench.harness.records import KINDS


#: every suite key and its default
DEFAULTS = {
    "name": None,
    "description": "",
    "tasks": ["door"],
    "views": ["multiview", "fixed"],
    "view_sets": {},
    "demo_counts": [200],
    "seeds": [1],
    "collect": {"seed": 0, "dart_sigma": 0.1, "workers": 1},
    "train": {"config": "../bc_benchmark.json", "ensemble": 1, "snapshot_ensemble": [30, 40, 50], "patience": 30,
              "init": None, "overrides": {}, "gpus": 0},
    "eval": {"episodes": 50, "env_seed": 100, "workers": 1, "lanes": LANES, "videos": True},
    "policies": ["bc"],
    "ood": None,
}
OOD_DEFAULTS = {"demos": 200, "yaw_ranges": [], "episodes": 50, "train_views": ["multiview", "fixed"]}


class SuiteError(Exception):
    """A suite file that cannot be run as written (one-line message)."""


@dataclasses.dataclass
class Job:
    """One unit of work. ``id`` is unique in the suite and names its record
    (``<runs>/<suite>/<id>.json``); ``params`` are what the executor needs; ``deps`` the
    ids of the jobs whose outputs it reads; ``cpus`` the cores it occupies, ``gpus`` the
    share of one GPU (0 to 1; a job with 0 runs on the CPU and sees no GPU)."""

    id: str
    kind: str
    task: str
    params: dict
    deps: list
    cpus: int = 1
    gpus: float = 0.0
    config_hash: str = ""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Job":
        return cls(**d)


@dataclasses.dataclass
class Suite:
    """A loaded suite: ``spec`` is the merged dict (defaults filled in), ``path`` its file."""

    spec: dict
    path: str

    @property
    def name(self) -> str:
        return self.spec["name"]

    def train_config_path(self) -> str:
        return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(self.path)), self.spec["train"]["config"]))


def _merge(defaults: dict, given: dict, where: str = "") -> dict:
    out = copy.deepcopy(defaults)
    for key, value in given.items():
        name = f"{where}.{key}" if where else key
        if key not in defaults:
            raise SuiteError(f"suite key {name!r} does not exist (known: {', '.join(sorted(defaults))})")
        if key == "ood" and value is not None:
            if not isinstance(value, dict):
                raise SuiteError("suite key 'ood' must be an object or null")
            out[key] = _merge(OOD_DEFAULTS, value, "ood")
        elif isinstance(defaults[key], dict) and key not in ("overrides", "view_sets"):
            if not isinstance(value, dict):
                raise SuiteError(f"suite key {name!r} must be an object")
            out[key] = _merge(defaults[key], value, name)
        else:
            out[key] = copy.deepcopy(value)
    return out


def parse_override(text: str) -> tuple:
    """``"train.init=/w/conv1.npy"`` -> (["train", "init"], "/w/conv1.npy"); the value is
    read as JSON when it parses (numbers, lists, null), else taken as a string."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise SuiteError(f"--set {text!r}: expected KEY=VALUE, e.g. eval.episodes=20")
    try:
        value = json.loads(value)
    except ValueError:
        pass
    return key.split("."), value


def _apply_override(given: dict, keys: list, value) -> None:
    node = given
    for key in keys[:-1]:
        node = node.setdefault(key, {})
        if not isinstance(node, dict):
            raise SuiteError(f"--set {'.'.join(keys)}: {key!r} is not an object")
    node[keys[-1]] = value


def load_suite(path: str, overrides=()) -> Suite:
    """Read and check a suite file, with ``overrides`` (``KEY=VALUE`` strings, dotted
    keys) applied on top; :class:`SuiteError` on any problem."""
    from mv_bench.tasks import VIEWS, UnknownTaskError, env_name

    if not os.path.isfile(path):
        raise SuiteError(f"suite file {path} does not exist")
    try:
        with open(path) as f:
            given = json.load(f)
    except ValueError as err:
        raise SuiteError(f"suite file {path} is not valid JSON ({err})") from None
    if not isinstance(given, dict):
        raise SuiteError(f"suite file {path} must hold a JSON object")
    for text in overrides:
        _apply_override(given, *parse_override(text))
    spec = _merge(DEFAULTS, given)
    if not spec["name"] or not isinstance(spec["name"], str) or "/" in spec["name"]:
        raise SuiteError(f"{path}: the suite needs a 'name' (a string without '/')")
    for task in spec["tasks"]:
        try:
            env_name(task)
        except UnknownTaskError as err:
            raise SuiteError(f"{path}: {err}") from None
    for view in spec["views"]:
        if view not in VIEWS:
            raise SuiteError(f"{path}: unknown view {view!r} (views: {', '.join(VIEWS)})")
    _check_view_sets(path, spec["view_sets"], VIEWS)
    _positive_ints(path, "demo_counts", spec["demo_counts"])
    _positive_ints(path, "eval.episodes", [spec["eval"]["episodes"]])
    if not spec["seeds"] or not all(isinstance(s, int) for s in spec["seeds"]):
        raise SuiteError(f"{path}: 'seeds' must be a non-empty list of integers")
    gpus = spec["train"]["gpus"]
    if isinstance(gpus, bool) or not isinstance(gpus, (int, float)) or not 0 <= gpus <= 1:
        raise SuiteError(f"{path}: train.gpus must be a number from 0 to 1 (a share of one GPU), got {gpus!r}")
    if spec["eval"]["env_seed"] == spec["collect"]["seed"]:
        raise SuiteError(f"{path}: eval.env_seed equals collect.seed: policies would be scored on training scenes")
    ood = spec["ood"]
    if ood is not None:
        _positive_ints(path, "ood.demos", [ood["demos"]])
        if ood["demos"] not in spec["demo_counts"]:
            raise SuiteError(f"{path}: ood.demos ({ood['demos']}) must be one of demo_counts")
        for lo_hi in ood["yaw_ranges"]:
            if not (isinstance(lo_hi, list) and len(lo_hi) == 2 and lo_hi[0] <= lo_hi[1]):
                raise SuiteError(f"{path}: ood.yaw_ranges entries must be [lo, hi] with lo <= hi, got {lo_hi!r}")
        for view in ood["train_views"]:
            if view not in spec["views"]:
                raise SuiteError(f"{path}: ood.train_views has {view!r}, which is not in views")
    suite = Suite(spec=spec, path=path)
    _check_policies(path, spec)
    return suite


def _check_policies(path, spec) -> None:
    """SuiteError unless every policy of the suite resolves, its config fits its trainer,
    and the policies' names (``<policy>_<view>``) are distinct."""
    from mv_bench.harness import policies

    resolved = policies.resolve(spec, path)
    for name, settings in resolved.items():
        policies.check(path, name, settings)
    names = [policy_name(view, name) for name in resolved for view, _ in training_views(spec)]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SuiteError(f"{path}: policies and view sets give two policies the name {twice[0]!r}; rename one")


#: a view set's name: it becomes part of job ids, file names and the policy name bc_<name>
VIEW_SET_NAME = re.compile(r"[a-z][a-z0-9_]*")


def _check_view_sets(path, view_sets, views) -> None:
    if not isinstance(view_sets, dict):
        raise SuiteError(f"{path}: 'view_sets' must be an object {{name: [yaw, ...]}}")
    for name, yaws in view_sets.items():
        if not VIEW_SET_NAME.fullmatch(name) or name in views:
            raise SuiteError(f"{path}: view set name {name!r} must be lower-case letters, digits and '_', "
                             f"starting with a letter, and not a view ({', '.join(views)})")
        if (not isinstance(yaws, list) or not yaws
                or not all(isinstance(y, (int, float)) and not isinstance(y, bool) and math.isfinite(y) for y in yaws)):
            raise SuiteError(f"{path}: view set {name!r} must be a non-empty list of yaw offsets (radians), got {yaws!r}")


def _positive_ints(path, key, values) -> None:
    if not values or not all(isinstance(v, int) and v > 0 for v in values):
        raise SuiteError(f"{path}: {key!r} must hold positive integers")


def config_hash(obj) -> str:
    """A short stable hash of a JSON-able ``obj`` (keys sorted): a record's ``config_hash``."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def policy_name(train_view: str, policy: str = "bc") -> str:
    """The name of a suite's policy ``policy`` (its architecture, e.g. ``"bc"``,
    ``"bc_rnn"``) trained in ``train_view``: ``"bc_multiview"``, ``"bc_fixed"``,
    ``"bc_<name>"`` for a view set, ``"bc_rnn_multiview"``."""
    return f"{policy}_{train_view}"


def condition_name(eval_view: str, yaw_range) -> str:
    """An evaluation condition's part of a job id: the view, or ``yaw-0.80_-0.60`` for a yaw range."""
    return eval_view if yaw_range is None else f"yaw{yaw_range[0]:+.2f}_{yaw_range[1]:+.2f}"


def train_yaw_range(task: str, view: str) -> list:
    """The base yaw offsets (radians) a task's ``view`` dataset is collected in: the task's
    multiview arc (``multiview_yaw_bounds``: Stack has a wider one), or the single nominal
    yaw 0 of the fixed view."""
    from mv_bench.tasks import task_class

    if view == "fixed":
        return [0.0, 0.0]
    return [float(b) for b in task_class(task).multiview_yaw_bounds]


def training_views(spec: dict) -> list:
    """(name, base yaws) of what a suite collects and trains in: each of its ``views``
    with None, then each of its ``view_sets`` with its yaw offsets (floats, radians)."""
    return [(view, None) for view in spec["views"]] + [
        (name, [float(y) for y in yaws]) for name, yaws in spec.get("view_sets", {}).items()]


def run_id(task: str, view: str, demos: int, seed: int, policy: str = "bc") -> str:
    """The part of a train or eval job's id that names its policy's training run:
    ``door/multiview/200demos/seed1`` for the default policy ``bc``, with the policy's name
    after the view for any other (``door/multiview/bc_rnn/200demos/seed1``)."""
    from mv_bench.harness.policies import DEFAULT_POLICY

    return f"{task}/{view}{'' if policy == DEFAULT_POLICY else '/' + policy}/{demos}demos/seed{seed}"


def expand(suite: Suite) -> list:
    """The suite's jobs in dependency order: collect per (task, view or view set), train
    per (task, view or view set, demos, seed, policy), eval per trained policy and
    evaluation condition. A view set's collect job names its env (``env_view``
    "multiview", ``base_yaws``); the jobs of ``views`` have neither, so a suite's view sets
    leave the hashes of its other jobs (and so their records) as they are; so does a
    policy for the default policy's jobs (:func:`mv_bench.harness.policies.job_fields`)."""
    from mv_bench.harness import policies

    spec = suite.spec
    resolved = policies.resolve(spec, suite.path)
    configs = {}
    for settings in resolved.values():
        with open(settings["config"]) as f:
            configs[settings["config"]] = json.load(f)
    jobs = []
    for task in spec["tasks"]:
        for view, yaws in training_views(spec):
            collect = spec["collect"]
            episodes = max(spec["demo_counts"])
            params = {"view": view, "episodes": episodes, "counts": sorted(set(spec["demo_counts"])),
                      "seed": collect["seed"], "dart_sigma": collect["dart_sigma"], "workers": collect["workers"]}
            if yaws is not None:
                params.update(env_view="multiview", base_yaws=yaws)
            cjob = Job(id=f"collect/{task}/{view}", kind="collect", task=task, params=params, deps=[],
                       cpus=max(1, collect["workers"]))
            cjob.config_hash = config_hash({"kind": "collect", "task": task, **{k: v for k, v in params.items() if k != "workers"}})
            jobs.append(cjob)
            for demos in spec["demo_counts"]:
                for seed in spec["seeds"]:
                    for name, settings in resolved.items():
                        tparams = {"view": view, "demos": demos, "seed": seed, **policies.job_fields(name, settings)}
                        tjob = Job(id=f"train/{run_id(task, view, demos, seed, name)}", kind="train", task=task,
                                   params=tparams, deps=[cjob.id], cpus=1, gpus=float(spec["train"]["gpus"]))
                        tjob.config_hash = config_hash({"kind": "train", "dep": cjob.config_hash,
                                                        "config": configs[settings["config"]],
                                                        **{k: v for k, v in tparams.items() if k != "config"}})
                        jobs.append(tjob)
                        jobs += _eval_jobs(spec, task, view, demos, seed, tjob, yaws, name)
    return jobs


def _eval_jobs(spec, task, train_view, demos, seed, tjob, train_yaws=None, policy="bc") -> list:
    ev = spec["eval"]
    conditions = [(view, None) for view in spec["views"]]
    ood = spec["ood"]
    if ood is not None and demos == ood["demos"] and (train_view in ood["train_views"] or train_yaws is not None):
        conditions += [("multiview", [float(lo), float(hi)]) for lo, hi in ood["yaw_ranges"]]
    jobs = []
    for eval_view, yaw_range in conditions:
        episodes = ev["episodes"] if yaw_range is None else ood["episodes"]
        name = condition_name(eval_view, yaw_range)
        params = {"train_view": train_view, "demos": demos, "seed": seed, "eval_view": eval_view,
                  "yaw_range": yaw_range, "episodes": episodes, "env_seed": ev["env_seed"],
                  "workers": ev["workers"], "lanes": ev["lanes"], "videos": ev["videos"],
                  "policy": policy_name(train_view, policy),
                  "train_yaw_range": train_yaw_range(task, train_view)}
        if "architecture" in tjob.params:  # a policy other than the default
            params["architecture"] = tjob.params["architecture"]
        if train_yaws is not None:  # a view set: its yaws, and their hull as the range
            params.update(train_yaw_range=[min(train_yaws), max(train_yaws)], train_yaws=list(train_yaws))
        job = Job(id=f"eval/{run_id(task, train_view, demos, seed, policy)}/{name}", kind="eval", task=task,
                  params=params, deps=[tjob.id], cpus=max(1, ev["workers"]))
        job.config_hash = config_hash({"kind": "eval", "dep": tjob.config_hash,
                                 **{k: v for k, v in params.items() if k not in ("workers", "videos")}})
        jobs.append(job)
    return jobs


def count_jobs(jobs) -> dict:
    """{kind: number of jobs}."""
    return {kind: sum(j.kind == kind for j in jobs) for kind in KINDS}


__all__ = ["training_views", "VIEW_SET_NAME", "DEFAULTS", "OOD_DEFAULTS", "SuiteError", "Job", "Suite", "load_suite", "parse_override", "expand", "count_jobs",
           "config_hash", "policy_name", "run_id", "condition_name", "train_yaw_range"]
