"""Several envs in one process: freeing one env's render context (closing the env, or a
hard reset rebuilding its sim) leaves every other env's images as they were, and the GL
context that was current stays current (``mv_bench.sim.gl_contexts``)."""
import gc
import subprocess
import sys
import threading
import weakref

import numpy as np
from mujoco.egl import egl_ext as EGL

from mv_bench.tasks import make_env


def _images(env):
    rgb, depth = env.render_basecam()
    return rgb.tobytes() + depth.tobytes()


def _robosuite_render(env):
    """robosuite's own render path, which renders in whatever GL context is current."""
    return env.sim.render(camera_name=env.robots[0].camera_name, width=64, height=48, depth=True)


def _current_context():
    current = EGL.eglGetCurrentContext()
    return current.address if current else None


def _own_context(env):
    return env.sim._render_context_offscreen.gl_ctx._context.address


def test_envs_rendered_in_turns_each_render_in_their_own_context():
    first, second = make_env("lift", view="fixed", seed=0), make_env("door", view="fixed", seed=0)
    first.reset(), second.reset()
    alone = {}
    for env in (first, second):
        alone[id(env)] = _images(env)
        assert _current_context() == _own_context(env)
    for env in (first, second, second, first, second):
        assert _images(env) == alone[id(env)]
        assert _current_context() == _own_context(env)
    first.close(), second.close()


def test_closing_an_env_leaves_the_last_rendered_envs_images_alone():
    first, second = make_env("lift", view="fixed", seed=0), make_env("door", view="fixed", seed=0)
    first.reset(), second.reset()
    before, before_robosuite = _images(second), _robosuite_render(second)
    first.close()  # with the second env's context current
    after_robosuite = _robosuite_render(second)  # the second env's context is still current
    for a, b in zip(before_robosuite, after_robosuite):
        np.testing.assert_array_equal(a, b)
    assert _images(second) == before
    second.close()


def test_a_garbage_collected_render_context_leaves_the_current_envs_images_alone():
    """A hard reset drops the old sim, whose render context the garbage collector frees
    later, at whatever moment (with another env's context current, here)."""
    rebuilt, other = make_env("lift", view="fixed", seed=0, hard_reset=True), make_env("door", view="fixed", seed=0)
    other.reset()
    dropped = weakref.ref(rebuilt.sim._render_context_offscreen)
    rebuilt.reset()  # a new sim and render context
    rebuilt_images, other_images = _images(rebuilt), _images(other)  # the other env's context is current
    gc.collect()
    assert dropped() is None, "the old render context was not freed"
    assert _images(other) == other_images
    assert _images(rebuilt) == rebuilt_images
    other.close(), rebuilt.close()


def test_closing_an_env_in_another_thread_raises_nothing(monkeypatch):
    """EGL will not make a context current in a thread while it is current in another:
    the destructor then frees as robosuite does, and raises nothing."""
    unraisable = []
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    closed, other = make_env("lift", view="fixed", seed=0), make_env("door", view="fixed", seed=0)
    closed.reset(), other.reset()
    before = _images(other)
    _images(closed)  # current in this thread
    thread = threading.Thread(target=closed.close)
    thread.start(), thread.join()
    gc.collect()
    assert not unraisable, [str(u.exc_value) for u in unraisable]
    assert _images(other) == before
    other.close()


_ALIVE_AT_EXIT = """
import numpy as np
from mv_bench.tasks import make_env
env = make_env("door", view="fixed", seed=0)
env.reset(seed=1)
env.step(np.zeros(env.action_dim))
context = env.sim._render_context_offscreen  # still referenced when the interpreter exits
{close}
"""


def test_a_render_context_alive_at_interpreter_exit_is_freed_without_an_error():
    """At exit the interpreter may clear this package's module globals before it collects a
    render context still referenced from ``__main__``: the destructor then frees as
    robosuite does, and prints nothing."""
    for close in ("env.close()", ""):
        proc = subprocess.run([sys.executable, "-c", _ALIVE_AT_EXIT.format(close=close)], capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-2000:]
