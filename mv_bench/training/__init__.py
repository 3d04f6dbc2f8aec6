"""Policy training: the paper's BC policy on robomimic, with batched ensembles and early stopping.

* :mod:`mv_bench.training.encoder`: the paper's CNN + spatial soft-argmax as robomimic
  parts (``MVPaperConv``, ``MVSpatialSoftArgmax``, ``MVRGBDCore``), early RGB-D fusion.
* :mod:`mv_bench.training.ensemble`: ``EnsembleActor`` (members stacked, one vmapped
  model), the ``bc_ensemble`` robomimic algo and ``EnsemblePolicy``.
* :mod:`mv_bench.training.train`: ``mv-bench train`` (the CLI and the run), with
  :mod:`~mv_bench.training.config` (the checked robomimic config),
  :mod:`~mv_bench.training.data` (demo split, in-memory splits),
  :mod:`~mv_bench.training.loop` (batched steps, early stopping, best weights) and
  :mod:`~mv_bench.training.checkpoint` (``model_best.pth``, ``resume.pth``).
* :mod:`mv_bench.training.policy`: the evaluation policy interface.

Importing this package imports neither torch nor robomimic. robomimic learns mv_bench's
models through :func:`mv_bench.compat.apply`, which imports this package (never the other
way round): training and building policies from checkpoints need robomimic adapted, and
the entry points that call into this package (the command line, the harness's job
processes) adapt it first.
"""
