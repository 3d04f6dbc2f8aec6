"""Run one of robomimic's own scripts on this stack: ``python -m mv_bench.robomimic_scripts SCRIPT [ARGS]``.

The launcher imports :mod:`mv_bench` (registering its robots and tasks with robosuite),
applies :func:`mv_bench.compat.apply` (robomimic's fixes, mv_bench's models), and runs
``robomimic.scripts.SCRIPT`` unchanged as ``__main__`` with ``sys.argv`` set to
``[SCRIPT, *ARGS]`` (``train`` through :func:`mv_bench.compat.robomimic.run_train_script`,
which notices when its training raised).

Exit codes: 2 for an unknown SCRIPT or an input path (``--dataset``, ``--agent``,
``--config``) that does not exist, with a one-line message on stderr; 1 when ``train``
reports a failed run (robomimic itself would exit 0); otherwise whatever the script does.
"""
import os
import runpy
import sys

SCRIPTS = ("train", "get_dataset_info", "playback_dataset", "run_trained_agent", "dataset_states_to_obs")
INPUT_PATH_OPTIONS = ("--dataset", "--agent", "--config")
USAGE = "usage: python -m mv_bench.robomimic_scripts {%s} [ARGS]" % ",".join(SCRIPTS)


def missing_input_path(args):
    """First ``--option PATH`` / ``--option=PATH`` among :data:`INPUT_PATH_OPTIONS` whose PATH is absent."""
    for i, arg in enumerate(args):
        option, has_value, value = arg.partition("=")
        if option not in INPUT_PATH_OPTIONS:
            continue
        if not has_value:
            value = args[i + 1] if i + 1 < len(args) else None
        if value and not value.startswith("-") and not os.path.exists(os.path.expanduser(value)):
            return option, value
    return None


def main(argv=None):
    """Launch the robomimic script named in ``argv`` (default ``sys.argv[1:]``); return an exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in SCRIPTS:
        problem = "unknown robomimic script %r" % argv[0] if argv else "no robomimic script given"
        print("mv_bench.robomimic_scripts: error: %s; %s" % (problem, USAGE), file=sys.stderr)
        return 2
    script, args = argv[0], argv[1:]
    missing = missing_input_path(args)
    if missing:
        print("mv_bench.robomimic_scripts: error: %s %s does not exist" % missing, file=sys.stderr)
        return 2

    import mv_bench  # noqa: F401  (registers mv_bench robots and tasks with robosuite)
    from mv_bench import compat
    from mv_bench.compat.robomimic import run_train_script

    compat.apply()
    if script == "train":
        return 1 if run_train_script(args) else 0
    sys.argv = [script, *args]
    runpy.run_module("robomimic.scripts." + script, run_name="__main__", alter_sys=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
