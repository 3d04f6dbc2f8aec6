"""``mv-bench eval``: score any policy on a task, into the leaderboard.

    mv-bench eval --policy my_module:make_policy --task door --view multiview \\
        [--name NAME] [--episodes 50] [--env-seed 100] [--workers 1] [--yaw-range LO HI] \\
        [--results results] [--videos] [--observations policy|all]

``--policy`` is ``module:function`` (``function()`` returns a policy: anything with
``reset()`` and ``__call__(obs) -> action``, see ``mv_bench.training.policy``; ``module``
is imported with the current folder on the path), a robomimic checkpoint ``.pth``, or
several checkpoints separated by commas (``a.pth,b.pth``: their mean action,
``mv_bench.training.policy.MeanPolicy``; e.g. one training's snapshots). The
policy sees the same initial conditions as the suites' policies (env seed 100 by
default). The record goes to ``<results>/runs/outside/eval/<name>/<task>/<view>.json``
(suite ``outside``), and ``mv-bench report`` lists it under ``NAME``. An existing record
of the same name and condition is an error, never overwritten.

The policy is given only the policy observations (``mv_bench.tasks.POLICY_KEYS``, the
gymnasium wrapper's keys). ``--observations all`` gives it every key, privileged state
included, for research: its record and its leaderboard row are marked ``privileged``.
The record lists the keys the policy was given (``observation_keys``). A checkpoint is
refused when it was trained on another task; in another view it is scored (that is the
benchmark's question), and its record's ``train_view`` names the view it was trained in.
"""
from __future__ import annotations

import importlib
import os
import re
import sys
import time

from mv_bench.harness import records
from mv_bench.harness.jobs import OBSERVATIONS

PROG = "mv-bench eval"
SUITE = "outside"


class ScoreError(Exception):
    """Bad input to ``mv-bench eval`` (one-line message)."""


def checkpoint_paths(spec: str) -> list | None:
    """The checkpoint files a policy spec names (one ``.pth``, or several joined by commas),
    or None for a ``module:function`` spec."""
    parts = spec.split(",")
    return [os.path.abspath(p) for p in parts] if all(p.endswith(".pth") for p in parts) else None


def policy_factory(spec: str):
    """A zero-argument callable making the policy ``spec`` names (see module docstring)."""
    paths = checkpoint_paths(spec)
    if paths is not None:
        for path in paths:
            if not os.path.isfile(path):
                raise ScoreError(f"checkpoint {path} does not exist")
        from mv_bench.training.policy import CheckpointPolicy, MeanPolicy

        if len(paths) == 1:
            return lambda: CheckpointPolicy(paths[0], device="cpu")
        return lambda: MeanPolicy([CheckpointPolicy(path, device="cpu") for path in paths])
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ScoreError(f"--policy {spec!r}: expected module:function or a .pth checkpoint")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ScoreError(f"--policy {spec!r}: cannot import {module_name!r} ({err})") from None
    except Exception as err:  # noqa: BLE001  (the module's own code failed: a SyntaxError, its own exception)
        raise ScoreError(f"--policy {spec!r}: importing {module_name!r} failed ({type(err).__name__}: "
                         f"{str(err).splitlines()[0] if str(err) else ''})") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ScoreError(f"--policy {spec!r}: {module_name} has no callable {attr!r}")
    return factory


def default_name(spec: str) -> str:
    """A record-friendly name for a policy spec: the function name, or the (first)
    checkpoint's folder, with ``_mean<N>`` for the mean of N checkpoints."""
    paths = checkpoint_paths(spec)
    if paths is not None:
        name = os.path.basename(os.path.dirname(paths[0])) or "checkpoint"
        return name if len(paths) == 1 else f"{name}_mean{len(paths)}"
    return spec.partition(":")[2]


def score(spec: str, task: str, view: str, name: str | None = None, episodes: int = 50, env_seed: int = 100,
          workers: int = 1, yaw_range=None, results: str = "results", videos: bool = False,
          progress: bool = True, observations: str = "policy") -> dict:
    """Evaluate policy ``spec`` and write its record; returns the record. The policy is
    given the ``observations`` of :data:`mv_bench.harness.jobs.OBSERVATIONS`: the policy
    observations only (``"policy"``), or all of them (``"all"``; the record is marked
    ``privileged``)."""
    from mv_bench.harness.evaluate import LANES
    from mv_bench.harness.jobs import evaluate_condition
    from mv_bench.harness.suite import condition_name, config_hash
    from mv_bench.tasks import VIEWS, UnknownTaskError, env_name

    try:
        env_name(task)
    except UnknownTaskError as err:
        raise ScoreError(str(err)) from None
    if view not in VIEWS:
        raise ScoreError(f"unknown view {view!r} (views: {', '.join(VIEWS)})")
    if episodes < 1 or workers < 1:
        raise ScoreError("--episodes and --workers must be at least 1")
    if observations not in OBSERVATIONS:
        raise ScoreError(f"--observations {observations!r}: use one of {', '.join(OBSERVATIONS)}")
    name = name or default_name(spec)
    if not re.fullmatch(r"[A-Za-z0-9_.+-]+", name):
        raise ScoreError(f"--name {name!r}: use letters, digits and _.+- only")
    job = f"eval/{name}/{task}/{condition_name(view, yaw_range)}"
    path = records.record_path(os.path.join(results, "runs"), SUITE, job)
    if os.path.exists(path):
        raise ScoreError(f"{path} exists: policy {name!r} was scored on this condition; choose another --name")
    factory = policy_factory(spec)
    train_view = None
    if checkpoint_paths(spec):  # load them once here: a damaged or another task's checkpoint is refused up front
        from mv_bench.training.policy import CheckpointError, CheckpointPolicy

        try:
            probes = [CheckpointPolicy(path, device="cpu") for path in checkpoint_paths(spec)]
            for probe in probes:
                probe.check_task(env_name(task))
        except CheckpointError as err:
            raise ScoreError(str(err)) from None
        probe = probes[0]
        # scored in another view than it was trained in, on purpose: the record says which
        train_view = ((probe.ckpt.get("env_metadata") or {}).get("env_kwargs") or {}).get("view")
    start = time.perf_counter()
    settings = {"policy_source": spec, "task": task, "eval_view": view, "yaw_range": yaw_range, "episodes": episodes,
                "env_seed": env_seed, "observations": observations}
    fields = {"policy": name, "policy_source": spec, "train_view": train_view, "train_yaw_range": None, "demos": None,
              "seed": None, "eval_view": view, "yaw_range": list(yaw_range) if yaw_range is not None else None,
              "env_seed": env_seed}
    fields.update(evaluate_condition(factory, task, view, yaw_range, episodes, env_seed, workers, LANES, results,
                                     SUITE, job, videos, progress, observations))
    record = records.make_record("eval", SUITE, job, task, config_hash(settings), time.perf_counter() - start,
                                 **fields)
    records.write_record(path, record)
    record["_path"] = path
    return record


def add_arguments(parser) -> None:
    parser.add_argument("--policy", required=True, help="module:function (returns a policy), a checkpoint .pth, or several joined by commas (their mean action)")
    parser.add_argument("--task", required=True, help="task name (mv-bench tasks)")
    parser.add_argument("--view", required=True, help="multiview or fixed")
    parser.add_argument("--name", default=None, help="the policy's name in the leaderboard (default: from --policy)")
    parser.add_argument("--episodes", type=int, default=50, help="episodes (default 50, the paper's)")
    parser.add_argument("--env-seed", type=int, default=100, help="evaluation seed (default 100, the suites')")
    parser.add_argument("--workers", type=int, default=1, help="env worker processes (default 1)")
    parser.add_argument("--yaw-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                        help="base yaws in [LO, HI] radians (an out-of-distribution condition)")
    parser.add_argument("--results", default="results", help="results folder (default results)")
    parser.add_argument("--videos", action="store_true", help="save one success and one failure GIF")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--observations", choices=OBSERVATIONS, default="policy",
                        help="what the policy is given: the policy observations (default), or all of them, "
                             "privileged state included (research: the record and its leaderboard row are marked "
                             "privileged)")


def run(args) -> int:
    from mv_bench.harness.evaluate import NON_FINITE_ACTION

    try:
        record = score(args.policy, args.task, args.view, name=args.name, episodes=args.episodes,
                       env_seed=args.env_seed, workers=args.workers, yaw_range=args.yaw_range, results=args.results,
                       videos=args.videos, progress=not args.quiet, observations=args.observations)
    except ScoreError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    print(f"{PROG}: {record['policy']} on {record['task']}/{record['eval_view']}: {record['successes']}/"
          f"{record['episodes']} successes ({100 * record['success_rate']:.0f}%)"
          + (" with privileged observations" if record["privileged"] else "")
          + (f", {cut} ended by a non-finite action" if (cut := record["episode_failure_reason"].count(NON_FINITE_ACTION))
             else "") + f"; record {record['_path']}")
    return 0


__all__ = ["ScoreError", "policy_factory", "default_name", "score", "add_arguments", "run"]
