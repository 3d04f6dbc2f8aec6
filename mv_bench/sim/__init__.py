"""The simulation layer under ``mv_bench.robots`` and ``mv_bench.tasks``: what makes a
control step fast, each piece giving robosuite's results bit for bit.

Modules (each one's public names in its ``__all__``):

* ``fused_step``: :class:`FusedStepMixin`, an env's physics substeps in one compiled loop.
* ``fast_osc``: :class:`FastOSC`, robosuite's operational-space arm controller with
  compiled kernels (``osc_kernels``); ``use_fast_osc`` installs it on a robot.
* ``fast_grip``: the gripper's command at a policy step without robosuite's call layers.
* ``policy_buffers``: :class:`DeferredPolicyBuffers`, a robot's proprioceptive buffers
  with the policy step's pushes applied when read.
* ``observations``: :class:`StepEndObservations`, the observations built once per step.
* ``render``, ``depth``: the offscreen render of a camera and its depth images.
* ``gl_contexts``: robosuite's render contexts freed in their own GL context.
* ``contacts``: :class:`ContactQueries`, robosuite's contact tests on geom masks.

This package imports robosuite, MuJoCo, numba (llvmlite) and numpy only: nothing of
``mv_bench.robots``, ``mv_bench.tasks`` or above. What it needs of a robot or an env is
named in the docstrings of the mixins that need it.
"""
