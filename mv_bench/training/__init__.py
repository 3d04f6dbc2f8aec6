"""Policy training: the paper's BC policy on robomimic, with batched ensembles and early stopping.

* :mod:`mv_bench.training.encoder`: the paper's CNN + spatial soft-argmax as robomimic
  parts (``MVPaperConv``, ``MVSpatialSoftArgmax``, ``MVRGBDCore``), early RGB-D fusion.
* :mod:`mv_bench.training.ensemble`: ``EnsembleActor`` (members stacked, one vmapped
  model), the ``bc_ensemble`` robomimic algo and ``EnsemblePolicy``.
* :mod:`mv_bench.training.train`: ``mv-bench train`` (seeding, per-member shuffles, early
  stopping, robomimic checkpoints).
* :mod:`mv_bench.training.policy`: the evaluation policy interface.

Importing this package imports neither torch nor robomimic; :func:`register` does.
"""

_registered = False


def register() -> None:
    """Make mv_bench's models known to robomimic in this process (idempotent): the
    backbone, pool and encoder core names that configs use, the ``bc_ensemble`` algo and
    config, and the ``policy_from_checkpoint`` wrapper that loads our checkpoints (see
    :func:`mv_bench.training.encoder.register` and :func:`mv_bench.training.ensemble.register`).
    Call it before robomimic builds or loads a policy that uses them; the
    ``python -m mv_bench.robomimic`` launcher does (through ``compat.apply()``)."""
    global _registered
    if _registered:
        return
    from mv_bench.training import encoder, ensemble

    encoder.register()
    ensemble.register()
    _registered = True


__all__ = ["register"]
