import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mv_bench  # noqa: E402,F401  (registers the robot and tasks)
from mv_bench import compat  # noqa: E402

# The tests call training, evaluation and the harness's jobs directly, as the entry points
# (the CLI, the harness's job processes) do after adapting robomimic: adapt it once here.
compat.apply()
