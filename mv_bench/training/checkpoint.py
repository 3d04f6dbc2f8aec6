"""``mv-bench train``'s files on disk: ``model_best.pth`` in robomimic's checkpoint layout
(:func:`save_checkpoint`; a snapshot ensemble's, :func:`save_snapshot_ensemble`) and
``resume.pth``, the whole training state after an epoch (:class:`TrainState`), which
only the run with the same fingerprint may continue; and :func:`load_checkpoint`, which
reads either (and robomimic's own checkpoints).
"""
from __future__ import annotations

import hashlib
import json
import os
import random

import numpy as np

from mv_bench.io import torch_save
from mv_bench.training.config import TrainError
from mv_bench.training.loop import BestWeights


def save_checkpoint(path, algo, config, env_meta, shape_meta, extra: dict) -> None:
    """robomimic's checkpoint layout (``TrainUtils.save_model``) plus an ``mv_bench``
    entry. A one-member BCEnsemble is written as a plain robomimic ``bc`` checkpoint."""
    import torch
    from robomimic.algo import algo_factory

    from mv_bench.training.encoder import skip_pretrained_init

    policy = algo.nets["policy"]
    if policy.n == 1:
        with skip_pretrained_init():
            plain = algo_factory("bc", config, obs_key_shapes=shape_meta["all_shapes"],
                                 ac_dim=shape_meta["ac_dim"], device=torch.device("cpu"))
        plain.nets["policy"].load_state_dict(policy.member_state_dict(0))
        model = plain.serialize()
    else:
        model = {k: v.detach().cpu() for k, v in algo.serialize().items()}
    params = dict(model=model, config=config.dump(), algo_name=config.algo_name,
                  env_metadata=env_meta, shape_metadata=shape_meta, mv_bench=extra)
    torch_save(params, path)


def save_snapshot_ensemble(path, config, snapshots, env_meta, shape_meta, extra: dict) -> None:
    """A ``bc_ensemble`` checkpoint whose members are every member of each snapshot in
    ``snapshots`` (EnsembleActor state dicts, each with a leading member dimension n): an
    ensemble of n * len(snapshots) members, whose action is their mean. ``config``: the
    run's config (``bc`` or ``bc_ensemble``)."""
    import torch
    from robomimic.algo import algo_factory

    from mv_bench.training.encoder import skip_pretrained_init
    from mv_bench.training.ensemble import ensemble_config

    state = {k: torch.cat([snap[k].cpu() for snap in snapshots]) for k in snapshots[0]}
    members = next(iter(state.values())).shape[0]
    ens = ensemble_config(config, members)
    with skip_pretrained_init():
        algo = algo_factory(ens.algo_name, ens, obs_key_shapes=shape_meta["all_shapes"], ac_dim=shape_meta["ac_dim"],
                            device=torch.device("cpu"))
    algo.nets["policy"].load_state_dict(state)
    save_checkpoint(path, algo, ens, env_meta, shape_meta, extra)


def checkpoint_globals() -> list:
    """What a checkpoint may hold beyond what torch's restricted unpickler allows: numpy
    arrays and scalars (observation normalisation stats, numpy's random state in a
    ``resume.pth``)."""
    from numpy.core import multiarray

    dtypes = [getattr(np.dtypes, name) for name in dir(np.dtypes) if name.endswith("DType")]
    return [multiarray._reconstruct, multiarray.scalar, np.ndarray, np.dtype, *dtypes]


def load_checkpoint(path: str, map_location=None) -> dict:
    """``torch.load`` of a checkpoint written by mv_bench or robomimic.

    torch >= 2.6 defaults to ``weights_only=True``, which refuses numpy arrays. Rather than
    unpickling anything (a checkpoint can then run code), this keeps torch's restricted
    unpickler and allows numpy's array and scalar types for this one load only
    (``torch.serialization.safe_globals``): torch's default stays as it is for every other
    ``torch.load`` in the process."""
    import torch

    with torch.serialization.safe_globals(checkpoint_globals()):
        return torch.load(os.path.expanduser(path), map_location=map_location, weights_only=True)


def run_fingerprint(config, train_demos, valid_demos, patience: int, snapshot_epochs=()) -> str:
    """What makes two runs the same run (a saved state of one continues the other): the
    full config (seed, dataset and output paths included), the demo split, the patience
    and the snapshot ensemble's epochs (when there are any)."""
    run = {"config": json.loads(config.dump()), "train_demos": list(train_demos), "valid_demos": list(valid_demos),
           "patience": patience}
    if snapshot_epochs:
        run["snapshot_epochs"] = list(snapshot_epochs)
    text = json.dumps(run, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class TrainState:
    """``DIR/resume.pth``: everything a run needs to go on after its last finished epoch
    as if it had not stopped: the stacked parameters, the optimizer's state, each member's
    best weights, the snapshot ensemble's weights kept so far (``snapshots``, {epoch:
    state dict}), the early-stopping counters and history, and every random generator
    (the members' shuffles, torch's, numpy's and Python's). Written atomically after
    every epoch; removed when the run has finished."""

    FILE = "resume.pth"

    def __init__(self, output: str, fingerprint: str, trainer, best: BestWeights):
        self.path = os.path.join(output, self.FILE)
        self.fingerprint, self.trainer, self.best = fingerprint, trainer, best
        self.snapshots = {}

    def save(self, loop: dict) -> None:
        import torch

        t = self.trainer
        state = {"fingerprint": self.fingerprint, "loop": loop, "policy": t.policy.state_dict(),
                 "optimizer": t.optimizer.state_dict(), "best": self.best.state, "snapshots": self.snapshots,
                 "generators": [g.get_state() for g in t.generators],
                 "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}}
        torch_save(state, self.path)

    def load(self) -> dict | None:
        """Restore the saved state into the trainer; returns the loop state (for
        :func:`fit`'s ``start``), or None when there is no saved state."""
        import torch

        if not os.path.exists(self.path):
            return None
        try:
            state = load_checkpoint(self.path, map_location=self.trainer.device)
        except Exception as err:  # noqa: BLE001  (a truncated or foreign file)
            raise TrainError(f"cannot read the saved training state {self.path} ({type(err).__name__}); "
                             "remove it to start over") from None
        if not isinstance(state, dict) or state.get("fingerprint") != self.fingerprint:
            raise TrainError(f"{self.path} is the state of another run (its config, demos or patience differ); "
                             "remove it to start over, or choose another --output")
        t = self.trainer
        t.policy.load_state_dict(state["policy"])
        t.optimizer.load_state_dict(state["optimizer"])
        self.best.state = {k: v.to(t.device) for k, v in state["best"].items()}
        self.snapshots = state.get("snapshots", {})
        for g, g_state in zip(t.generators, state["generators"]):
            g.set_state(g_state)
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        return state["loop"]

    def remove(self) -> None:
        if os.path.exists(self.path):
            os.remove(self.path)
