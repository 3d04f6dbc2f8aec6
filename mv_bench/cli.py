"""The ``mv-bench`` command line.

    mv-bench run --suite configs/suites/quick.json [--resume] [--backend ray]   # the main job
    mv-bench report [--runs results/runs] [--out results]
    mv-bench eval --policy my_module:make_policy --task door --view multiview [--name NAME]
    mv-bench verify results/reference/quick [--sample N]   # re-score a results folder's records here
    mv-bench analyze-features --policy-m CKPT_M --policy-f CKPT_F --task door [--episodes 5]
    mv-bench check                      # a 15-second check of the install: envs, a dataset, views
    mv-bench tasks                      # list the tasks
    mv-bench render-views [--tasks ...] [--yaws ...] [--out DIR]
    mv-bench collect --task door --view multiview --episodes 200 --out data/door_multiview.hdf5 --workers 2 --seed 0
    mv-bench validate DATASET
    mv-bench export DATASET --format lerobot --out DIR [--repo-id NAME]   # or --suite SUITE.json
    mv-bench train --config configs/bc_paper.json --dataset data/door_multiview.hdf5 [--seed 0] [--output DIR]
    mv-bench teleop --task door --view multiview --out data/door_teleop.hdf5 [--device keyboard]

This module is an entry point and only that: it parses the command line, adapts robomimic
(:func:`mv_bench.compat.apply`) for the commands that build its policies, and hands each
command to the layer that does it (:mod:`mv_bench.harness`, :mod:`mv_bench.report`,
:mod:`mv_bench.data`, :mod:`mv_bench.training`, :mod:`mv_bench.analysis`,
:mod:`mv_bench.export`).

Bad input (an unknown task, a bad value, a damaged file, a full disk) gets a one-line
error and exit code 2. An unexpected error (a bug) gets one line and exit code 1;
``mv-bench --debug COMMAND ...`` shows its traceback.
"""
from __future__ import annotations

import argparse
import os
import sys

#: the commands that build robomimic policies: :func:`main` adapts robomimic
#: (:func:`mv_bench.compat.apply`) before it runs them; the others stay light
ROBOMIMIC_COMMANDS = ("train", "eval", "verify", "analyze-features")


def _tasks(names):
    from mv_bench.tasks import TASKS, env_name

    names = names or sorted(TASKS)
    for name in names:
        env_name(name)  # raises UnknownTaskError with the list of known tasks
    return names


def _collect(args) -> int:
    from mv_bench.data.collect import collect
    from mv_bench.data.dataset import DEMO_COUNTS
    from mv_bench.experts import DARTNoise
    from mv_bench.tasks import env_name

    env_name(args.task)
    if args.episodes < 1 or args.workers < 1:
        raise BadArgument("--episodes and --workers must be at least 1")
    folder = os.path.dirname(os.path.abspath(args.out))
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        raise BadArgument(f"--out {args.out}: cannot make its folder {folder} ({err.strerror or err})") from None
    noise = DARTNoise(sigma=args.dart_sigma) if args.dart_sigma > 0 else None
    report = collect(args.task, args.view, args.episodes, args.out, seed=args.seed, workers=args.workers,
                     noise=noise, resume=args.resume, counts=args.demo_counts or DEMO_COUNTS)
    print(f"{args.out}: {report.demos} demos from {report.attempts} attempts ({report.failures} failed), "
          f"{report.steps} steps in {report.seconds:.0f} s ({report.steps_per_second:.1f} steps/s)")
    return 0


def _teleop(args) -> int:
    """Interactive: needs a display (the robosuite viewer) and the device."""
    from robosuite.devices.keyboard import Keyboard
    from robosuite.devices.spacemouse import SpaceMouse

    from mv_bench.data.teleop import record_teleop
    from mv_bench.tasks import make_env

    env = make_env(args.task, view=args.view, has_renderer=True, renderer="mjviewer", seed=args.seed)
    device = Keyboard(env=env) if args.device == "keyboard" else SpaceMouse(env=env)
    print("teleop: move with the device, toggle the gripper, reset to discard an episode; "
          "successful episodes are kept")
    counts = record_teleop(env, device, args.out, args.episodes, seed=args.seed, on_step=lambda e: e.render())
    env.close()
    print(f"{args.out}: kept {counts['kept']}, discarded {counts['discarded']}")
    return 0


class BadArgument(ValueError):
    """A bad command-line value (one-line error, exit 2)."""


def _check(args) -> int:
    from mv_bench.harness.check import check

    check(args.out)
    return 0


def _list_tasks(args) -> int:
    from mv_bench.tasks import TASKS

    for name in sorted(TASKS):
        print(f"{name:18s}{TASKS[name]}")
    return 0


def _render_views(args) -> int:
    from mv_bench.harness.check import render_views

    for path in render_views(_tasks(args.tasks), args.yaws, args.out):
        print(path)
    return 0


def _train(args) -> int:
    from mv_bench.training.train import run

    return run(args)


def _validate(args) -> int:
    from mv_bench.data.validate import validate

    report = validate(args.dataset, replay_demos=args.replay)
    print(report.text())
    return 0 if report.ok else 1


def _add_data_commands(sub) -> None:
    """``collect``, ``teleop`` and ``validate``."""
    p = sub.add_parser("collect", help="collect scripted-expert demonstrations into a robomimic HDF5 file")
    p.add_argument("--task", required=True)
    p.add_argument("--view", choices=["fixed", "multiview"], required=True)
    p.add_argument("--episodes", type=int, required=True, help="successful demos to keep")
    p.add_argument("--out", required=True, help="output .hdf5 path")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--dart-sigma", type=float, default=0.0, help="DART noise on executed actions (0: off)")
    p.add_argument("--demo-counts", type=int, nargs="*", default=None, help="filter-key demo counts (default 25..200)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    p.set_defaults(handler=_collect)
    p = sub.add_parser("teleop", help="record demonstrations from a person (appends to --out)")
    p.add_argument("--task", required=True)
    p.add_argument("--view", choices=["fixed", "multiview"], required=True)
    p.add_argument("--out", required=True, help=".hdf5 path; created, or appended to")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--device", choices=["keyboard", "spacemouse"], default="keyboard")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(handler=_teleop)
    p = sub.add_parser("validate", help="check a dataset against the mv_bench format")
    p.add_argument("dataset")
    p.add_argument("--replay", type=int, default=2, help="demos to replay (default 2)")
    p.set_defaults(handler=_validate)


def build_parser() -> argparse.ArgumentParser:
    """The ``mv-bench`` parser: every command sets ``handler``, a function of the parsed
    arguments that returns the exit code."""
    from mv_bench import export
    from mv_bench.analysis import features
    from mv_bench.harness import runner, score, verify
    from mv_bench.harness.check import DEFAULT_YAWS
    from mv_bench.report import write as report
    from mv_bench.training.train import add_arguments as add_train_arguments

    parser = argparse.ArgumentParser(prog="mv-bench", description="mv_bench: multiview manipulation benchmark")
    parser.add_argument("--debug", action="store_true", help="show the Python traceback of an unexpected error")
    sub = parser.add_subparsers(dest="command", required=True)
    # the harness runs a suite's jobs and hands the records to the report's writer
    run_suite = lambda args: runner.run(args, write_report=report.write_report)  # noqa: E731
    for name, module, handler, text in (
            ("run", runner, run_suite, "run a benchmark suite (collect, train, evaluate, report)"),
            ("report", report, report.run, "leaderboard, plots and results/index.html from the run records"),
            ("eval", score, score.run, "score a policy (module:function or checkpoint) into the leaderboard"),
            ("verify", verify, verify.run, "re-make a results folder's records here and compare them"),
            ("analyze-features", features, features.run, "where two policies' spatial-softmax features land in 3D")):
        p = sub.add_parser(name, help=text)
        module.add_arguments(p)
        p.set_defaults(handler=handler)
    p = sub.add_parser("check", help="a quick check of the install (envs, a small dataset, views)")
    p.add_argument("--out", default="results/check", help="output folder")
    p.set_defaults(handler=_check)
    sub.add_parser("tasks", help="list the tasks").set_defaults(handler=_list_tasks)
    p = sub.add_parser("render-views", help="save base-camera images of tasks at several base yaws")
    p.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    p.add_argument("--yaws", nargs="*", type=float, default=list(DEFAULT_YAWS), help="base yaw offsets, radians")
    p.add_argument("--out", default="docs/views", help="output folder")
    p.set_defaults(handler=_render_views)
    _add_data_commands(sub)
    p = sub.add_parser("export", help="write a dataset (or a suite's datasets) in LeRobot's v3.0 format")
    export.add_arguments(p)
    p.set_defaults(handler=export.run)
    p = sub.add_parser("train", help="train the paper's BC policy (5-member ensemble, early stopping)")
    add_train_arguments(p)
    p.set_defaults(handler=_train)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    import mv_bench  # noqa: F401  (registers robot and tasks)
    from mv_bench.data.dataset import DatasetError
    from mv_bench.experts import NoExpertError
    from mv_bench.tasks import UnknownTaskError

    from mv_bench.training.policy import CheckpointError

    try:
        if args.command in ROBOMIMIC_COMMANDS:
            from mv_bench import compat

            compat.apply()
        return args.handler(args)
    except (UnknownTaskError, NoExpertError, BadArgument, DatasetError, CheckpointError) as err:
        print(f"mv-bench: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a disk that is full, a folder that cannot be written
        if args.debug:
            raise
        where = f"{err.filename}: " if err.filename else ""
        print(f"mv-bench: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001  (a bug: one line here, the traceback with --debug)
        if args.debug:
            raise
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        print(f"mv-bench: internal error: {type(err).__name__}: {first} (run again with --debug for the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
