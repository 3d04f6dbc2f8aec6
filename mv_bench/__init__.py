"""mv_bench: multiview manipulation benchmark.

Importing the package registers the ``MVPanda`` robot and the ``MV*`` tasks with
robosuite, so ``robosuite.make("MVDoor", robots="MVPanda", view="multiview")`` works.

Headless rendering: when ``MUJOCO_GL`` is unset we default it to ``egl`` (Mesa's EGL
works on machines without a display). Set it yourself before importing to override.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

__version__ = "0.1.0"

from mv_bench.robots import mv_panda  # noqa: E402,F401  (registers MVPanda with robosuite)
from mv_bench import tasks  # noqa: E402,F401  (registers the MV* tasks with robosuite)
