"""mv_bench: multiview manipulation benchmark.

Importing the package registers the ``MVPanda`` robot and the ``MV*`` tasks with
robosuite, so ``robosuite.make("MVDoor", robots="MVPanda", view="multiview")`` works.

Headless rendering: when ``MUJOCO_GL`` is unset we default it to ``egl`` (Mesa's EGL
works on machines without a display). Set it yourself before importing to override.
robosuite picks its EGL device from ``CUDA_VISIBLE_DEVICES`` and fails when it is set
to ``""`` (which is what Ray gives a task that asks for no GPU, and what ``mv-bench
run`` gives its CPU jobs); there, unless ``MUJOCO_EGL_DEVICE_ID`` is set, we set it to 0:
EGL device 0, which is what robosuite renders on when the variable is unset.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if os.environ.get("CUDA_VISIBLE_DEVICES") == "":
        os.environ.setdefault("MUJOCO_EGL_DEVICE_ID", "0")

__version__ = "0.1.0"

import logging  # noqa: E402

# robosuite logs at INFO to the console and warns on every import about optional packages
# we do not use (a private macro file, robosuite_models, mink). Keep its real warnings.
_ROBOSUITE_NOISE = ("private macro file", "setup_macros.py", "robosuite_models", "mink-based whole-body IK")


def _robosuite_log_filter(record: logging.LogRecord) -> bool:
    if record.levelno < logging.WARNING:
        return False
    return not any(text in record.getMessage() for text in _ROBOSUITE_NOISE)


if not os.environ.get("MV_BENCH_ROBOSUITE_LOGS"):
    logging.getLogger("robosuite_logs").addFilter(_robosuite_log_filter)

# torch's CUDA build brings triton, which torch's compiler stack imports (torchvision and
# robomimic import that). triton loading after a MuJoCo EGL context exists (Mesa's
# llvmpipe brings its own LLVM) crashes the process with SIGSEGV, so load it first.
try:
    import triton  # noqa: E402,F401
except ImportError:
    pass

from mv_bench.robots import mv_panda  # noqa: E402,F401  (registers MVPanda with robosuite)
from mv_bench import tasks  # noqa: E402,F401  (registers the MV* tasks with robosuite)
