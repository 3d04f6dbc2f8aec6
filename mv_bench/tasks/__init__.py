"""The mv_bench tasks. Importing this package registers them with robosuite.

Importing it also makes robosuite free a render context in its own GL context
(``mv_bench.sim.gl_contexts``).

Each task exists in two variants with identical observation and action spaces,
``view="fixed"`` and ``view="multiview"`` (see ``mv_bench.tasks.base``).
"""
from mv_bench.sim import gl_contexts
from mv_bench.tasks.base import POLICY_KEYS, VIEWS, MVEnv, NonFiniteActionError
from mv_bench.tasks.registry import TASKS

# Defining a task class registers it (``mv_bench.tasks.registry``): TASKS, the short task
# name -> robosuite env name, lists them in this order.
from mv_bench.tasks.lift import MVLift  # noqa: E402,F401
from mv_bench.tasks.stack import MVStack  # noqa: E402,F401
from mv_bench.tasks.door import MVDoor  # noqa: E402,F401
from mv_bench.tasks.drawer import MVDrawer  # noqa: E402,F401
from mv_bench.tasks.pick_and_insert import MVPickAndInsert  # noqa: E402,F401

# with several envs in one process, closing one must not break another's rendering
gl_contexts.install()


class UnknownTaskError(ValueError):
    """A task name that mv_bench does not know."""


def env_name(task: str) -> str:
    """The robosuite env name of a task given by its short name (``"door"``) or its env
    name (``"MVDoor"``)."""
    if task in TASKS:
        return TASKS[task]
    if task in TASKS.values():
        return task
    raise UnknownTaskError(f"unknown task {task!r}; known tasks: {', '.join(sorted(TASKS))}")


def task_class(task: str) -> type:
    """The ``MVEnv`` subclass of a task given by its short or env name."""
    from robosuite.environments.base import REGISTERED_ENVS

    return REGISTERED_ENVS[env_name(task)]


def make_env(task: str, view: str = "multiview", **kwargs):
    """``robosuite.make`` for an mv_bench task, with the MVPanda robot."""
    import robosuite

    return robosuite.make(env_name(task), robots="MVPanda", view=view, **kwargs)


__all__ = ["TASKS", "VIEWS", "POLICY_KEYS", "MVEnv", "NonFiniteActionError", "UnknownTaskError", "env_name",
           "task_class", "make_env"]
