"""``mv-bench export``: write mv_bench datasets in other libraries' formats.

    mv-bench export DATASET.hdf5 --format lerobot --out DIR [--repo-id NAME]
    mv-bench export --suite SUITE.json --format lerobot --out DIR [--work WORK]

With ``--suite``, every (task, view) dataset the suite's collect jobs wrote (in
``WORK/data/<task>_<view>.hdf5``, WORK defaulting to ``data/suites/<suite>`` as for
``mv-bench run``) goes to ``DIR/<task>_<view>``. Formats: ``lerobot`` (LeRobot's codebase
v3.0, see :mod:`mv_bench.export.lerobot`).
"""
from __future__ import annotations

import os
import sys

FORMATS = ("lerobot",)


def add_arguments(parser) -> None:
    parser.add_argument("dataset", nargs="?", default=None, help="an mv_bench .hdf5 dataset")
    parser.add_argument("--suite", default=None, help="export every dataset this suite collected instead")
    parser.add_argument("--work", default=None, help="the suite's work folder (default data/suites/<suite>)")
    parser.add_argument("--format", required=True, help=f"output format: {', '.join(FORMATS)}")
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument("--repo-id", default=None, help="the LeRobot repo id to load it by (default mv_bench/<out name>)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def suite_datasets(suite_path: str, work: str | None = None) -> list:
    """``(task, view, path)`` of every dataset the suite's collect jobs write."""
    from mv_bench.harness.jobs import Paths
    from mv_bench.harness.suite import expand, load_suite

    suite = load_suite(suite_path)
    paths = Paths(suite=suite.name, work=os.path.abspath(work or os.path.join("data", "suites", suite.name)),
                  results="results")
    return [(job.task, job.params["view"], paths.dataset(job.task, job.params["view"]))
            for job in expand(suite) if job.kind == "collect"]


def run(args) -> int:
    from mv_bench.harness.suite import SuiteError
    from mv_bench.export.lerobot import ExportError, export_lerobot

    try:
        if args.format not in FORMATS:
            raise ExportError(f"unknown --format {args.format!r}; known: {', '.join(FORMATS)}")
        if (args.dataset is None) == (args.suite is None):
            raise ExportError("give either a DATASET or --suite SUITE.json")
        if os.path.exists(args.out):
            raise ExportError(f"{os.path.abspath(args.out)} exists; choose another --out or remove it")
        if args.dataset is not None:
            jobs = [(args.dataset, args.out, args.repo_id)]
        else:
            if args.repo_id:
                raise ExportError("--repo-id names one dataset; with --suite each is mv_bench/<task>_<view>")
            found = suite_datasets(args.suite, args.work)
            absent = [path for _, _, path in found if not os.path.isfile(path)]
            if absent:
                raise ExportError(f"the suite's dataset {absent[0]} does not exist (run `mv-bench run --suite "
                                  f"{args.suite}` first){f' and {len(absent) - 1} more' if len(absent) > 1 else ''}")
            jobs = [(path, os.path.join(args.out, f"{task}_{view}"), None) for task, view, path in found]
        for dataset, out, repo_id in jobs:
            summary = export_lerobot(dataset, out, repo_id=repo_id, progress=not args.no_progress)
            print(f"{summary['out']}: {summary['episodes']} episodes, {summary['frames']} frames "
                  f"(LeRobot v3.0; load with LeRobotDataset({summary['repo_id']!r}, root={summary['out']!r}))")
    except (ExportError, SuiteError) as err:
        print(f"mv-bench: error: {err}", file=sys.stderr)
        return 2
    return 0
