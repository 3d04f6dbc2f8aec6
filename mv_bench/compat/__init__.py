"""The one boundary between mv_bench and robomimic 0.3.0: every adaptation lives here.

:func:`apply` makes all of them, once per process. Only mv_bench's entry points call it:
the command line (:mod:`mv_bench.cli`, for the commands that build robomimic policies),
the ``python -m mv_bench.robomimic_scripts`` launcher and the harness's job processes
(:func:`mv_bench.harness.jobs.prepare_process`). Code that calls training or evaluation
functions directly (a test, a benchmark script) calls it first. Nothing in
:mod:`mv_bench.training` or :mod:`mv_bench.data` imports this package; it imports them
(the models it makes known to robomimic are training's, the controller resync after
``reset_to`` is data's, the checkpoint loader is training's).

* :mod:`mv_bench.compat.robomimic`: fixes for robosuite 1.5 / mujoco 3 / torch >= 2.6
  (env wrapper, checkpoint loading, prompts), and running robomimic's ``train`` script
  so that a failed run is noticed.
* :mod:`mv_bench.compat.models`: mv_bench's encoder parts and ensemble policies made
  known to robomimic.
* :mod:`mv_bench.compat.train`: training with robomimic's own loop (a suite's BC-RNN)
  into the folder layout ``mv-bench train`` writes.

Importing this package imports nothing from robomimic; :func:`apply` does.
"""
_applied = False


def apply() -> None:
    """Adapt robomimic in this process (idempotent)."""
    global _applied
    if _applied:
        return
    from mv_bench.compat import models, robomimic

    robomimic.apply()
    models.apply()
    _applied = True


__all__ = ["apply"]
