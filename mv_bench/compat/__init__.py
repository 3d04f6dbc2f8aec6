"""The one boundary between mv_bench and robomimic 0.3.0: every adaptation lives here.

:func:`apply` makes all of them, once per process; mv_bench's entry points (the CLI, the
``python -m mv_bench.robomimic_scripts`` launcher, training, checkpoint loading) call it before
robomimic builds an env or a policy.

* :mod:`mv_bench.compat.robomimic`: fixes for robosuite 1.5 / mujoco 3 / torch >= 2.6
  (env wrapper, checkpoint loading, prompts), and running robomimic's ``train`` script
  so that a failed run is noticed.
* :mod:`mv_bench.compat.models`: mv_bench's encoder parts and ensemble policies made
  known to robomimic.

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


def load_checkpoint(path: str, map_location=None) -> dict:
    """A checkpoint written by mv_bench or robomimic (see
    :func:`mv_bench.compat.robomimic.load_checkpoint`)."""
    from mv_bench.compat import robomimic

    return robomimic.load_checkpoint(path, map_location=map_location)


__all__ = ["apply", "load_checkpoint"]
