"""Shared by the tasks' tests: the OOD sweeps' extreme base yaws, making a task's env, a
module-scoped ``env`` fixture, the seeded-determinism check, and registering a task module
for a test only (``registered_task_module``, ``forget_task``)."""
import contextlib
import gc
import sys

import numpy as np
import pytest
import robosuite

#: the ends of the OOD base-yaw sweeps (radians)
EXTREME_YAWS = (-0.8, 0.4)


def make_task(env_name, view="fixed", **kw):
    """``env_name`` on the MVPanda in ``view``; seed 0 unless ``seed`` is given."""
    kw.setdefault("seed", 0)
    return robosuite.make(env_name, robots="MVPanda", view=view, **kw)


def module_env(make, *args, **kw):
    """A module-scoped fixture ``env``: ``make(*args, **kw)``, closed after the module's tests."""
    @pytest.fixture(scope="module", name="env")
    def env():
        """The module's shared env (one ``make`` of it, closed after the module's tests)."""
        e = make(*args, **kw)
        yield e
        e.close()
    return env


def check_seeded_determinism(make, seeds, same, moved=(), changed=()):
    """Two multiview envs of seed ``seeds[0]`` reset alike, twice over (every key in ``same``
    equal); one of seed ``seeds[1]`` differs: each key in ``moved`` not even close, each key in
    ``changed`` not equal."""
    a, b, c = (make("multiview", seed=s) for s in (seeds[0], seeds[0], seeds[1]))
    for _ in range(2):
        oa, ob, oc = a.reset(), b.reset(), c.reset()
        for key in same:
            np.testing.assert_array_equal(oa[key], ob[key])
        for key in moved:
            assert not np.allclose(oa[key], oc[key]), key
        for key in changed:
            assert not np.array_equal(oa[key], oc[key]), key
    for e in (a, b, c):
        e.close()


def forget_task(task_name, cls_name):
    """Undo a task's registration: out of ``TASKS`` and ``EXPERTS`` (if still there),
    robosuite's ``REGISTERED_ENVS`` and gymnasium's registry."""
    import gymnasium
    from robosuite.environments.base import REGISTERED_ENVS

    from mv_bench.tasks import TASKS, registry

    if task_name in TASKS:
        registry.unregister(task_name)
    REGISTERED_ENVS.pop(cls_name, None)
    for key in [k for k in gymnasium.registry
                if k.startswith("mv_bench/") and gymnasium.registry[k].kwargs.get("task") == task_name]:
        del gymnasium.registry[key]


@contextlib.contextmanager
def registered_task_module(module_name, cls_name, also_imported=()):
    """Import the task module ``module_name`` (one that ``mv_bench.tasks`` does not import,
    such as the template ``mv_bench.tasks.template_push``), which registers its class
    ``cls_name``; yield the class; then forget the task, the module and the modules named
    in ``also_imported`` (its expert's, which import it), and collect the class, so that no
    later test finds it among ``MVEnv``'s subclasses."""
    import importlib

    def drop_modules():
        for name in (module_name, *also_imported):
            sys.modules.pop(name, None)
            parent, _, child = name.rpartition(".")
            if parent in sys.modules and hasattr(sys.modules[parent], child):
                delattr(sys.modules[parent], child)

    drop_modules()
    cls = getattr(importlib.import_module(module_name), cls_name)
    task_name = cls.task_name
    try:
        yield cls
    finally:
        forget_task(task_name, cls_name)
        drop_modules()
        del cls
        gc.collect()
