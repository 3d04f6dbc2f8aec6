"""Shared by the tasks' tests: the OOD sweeps' extreme base yaws, making a task's env, a
module-scoped ``env`` fixture, and the seeded-determinism check."""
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
