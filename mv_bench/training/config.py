"""``mv-bench train``'s config: robomimic's BC config JSON, checked key by key, as a robomimic config.

:func:`load_config` refuses what :mod:`mv_bench.training.train` does not implement (RNN,
GMM, goals, observation normalisation, learning-rate schedules) and keys that neither
robomimic's BC config nor our encoder classes have (robomimic would ignore them).
"""
from __future__ import annotations

import json
import os

from mv_bench.training.first_layer import INIT_SOURCES

#: epochs without a member improving before training stops
DEFAULT_PATIENCE = 30


class TrainError(Exception):
    """A problem with the inputs of a training run (message is one line)."""


def check_config_keys(ext: dict, ref, path="") -> None:
    """Raise TrainError for the first key of ``ext`` (nested dicts) that robomimic's
    config ``ref`` does not have; free-form sub-configs (robomimic's ``do_not_lock_keys``
    ones, e.g. ``core_kwargs``) accept any key."""
    from robomimic.config.config import Config

    for key, value in ext.items():
        where = f"{path}.{key}" if path else key
        if key not in ref:
            raise TrainError(f"config key {where!r} does not exist in robomimic's bc config")
        sub = ref[key]
        if isinstance(value, dict) and isinstance(sub, Config) and sub.key_lockable:
            check_config_keys(value, sub, where)


def check_encoder_kwargs(ext: dict) -> None:
    """Check the keyword arguments given to our encoder classes (robomimic would drop
    unknown ones silently)."""
    import inspect

    from mv_bench.training import encoder as Encoder

    def check(cls, kwargs, where):
        params = set(inspect.signature(cls.__init__).parameters) - {"self", "input_shape", "input_channel"}
        for key in kwargs or {}:
            if key not in params:
                raise TrainError(f"config key {where}.{key!r} does not exist ({cls.__name__} takes: "
                                 f"{', '.join(sorted(params))})")

    encoders = ext.get("observation", {}).get("encoder", {})
    for modality, enc in encoders.items():
        if not isinstance(enc, dict) or enc.get("core_class") != "MVRGBDCore":
            continue
        where = f"observation.encoder.{modality}.core_kwargs"
        kwargs = enc.get("core_kwargs") or {}
        check(Encoder.MVRGBDCore, kwargs, where)
        for part, default in (("backbone", "MVPaperConv"), ("pool", "MVSpatialSoftArgmax")):
            name = kwargs.get(f"{part}_class", default)
            if name is None:
                continue
            try:
                cls = Encoder.resolve_class(name)
            except Encoder.EncoderConfigError as err:
                raise TrainError(f"{where}.{part}_class: {err}") from None
            if cls in (Encoder.MVPaperConv, Encoder.MVSpatialSoftArgmax):
                check(cls, kwargs.get(f"{part}_kwargs"), f"{where}.{part}_kwargs")


def check_snapshot_ensemble(epochs, num_epochs: int, keep_best: bool) -> list:
    """The epochs of a snapshot ensemble (the policy is the mean action of the weights
    after each of them), sorted; TrainError unless they are distinct positive integers no
    later than ``num_epochs`` in a run that keeps the last epoch's weights (``keep_best``
    False: a run that stops early might never reach them). None or empty: no snapshot
    ensemble, ``[]``."""
    if not epochs:
        return []
    if (not isinstance(epochs, (list, tuple)) or len(set(epochs)) != len(epochs)
            or not all(isinstance(e, int) and not isinstance(e, bool) and e >= 1 for e in epochs)):
        raise TrainError(f"the snapshot ensemble's epochs must be distinct positive integers, got {epochs!r}")
    if max(epochs) > num_epochs:
        raise TrainError(f"snapshot ensemble epoch {max(epochs)} is after the run's last (train.num_epochs "
                         f"{num_epochs})")
    if keep_best:
        raise TrainError("a snapshot ensemble needs experiment.save.on_best_validation false (a run that stops "
                         "early might not reach its epochs)")
    return sorted(epochs)


def load_config(path: str, members: int, init: str | None = None, batching: str = "auto"):
    """robomimic config from the bc JSON at ``path``: ``bc_ensemble`` (with
    ``algo.ensemble.n = members`` and ``algo.ensemble.batching = batching``) when
    ``members > 1``, else ``bc``."""
    from robomimic.config import config_factory

    try:
        with open(path) as f:
            ext = json.load(f)
    except OSError as err:
        raise TrainError(f"cannot read config {path}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise TrainError(f"config {path} is not valid JSON: {err}") from None
    if ext.get("algo_name") != "bc":
        raise TrainError(f"config {path}: algo_name must be 'bc' (got {ext.get('algo_name')!r})")
    check_config_keys(ext, config_factory("bc"))
    check_encoder_kwargs(ext)
    if init is not None:
        rgb = ext.setdefault("observation", {}).setdefault("encoder", {}).setdefault("rgb", {})
        if rgb.get("core_class") != "MVRGBDCore":
            raise TrainError("--init needs observation.encoder.rgb.core_class 'MVRGBDCore'")
        rgb.setdefault("core_kwargs", {}).setdefault("backbone_kwargs", {})["init"] = init
    # record a local init file by its absolute path
    for enc in ext.get("observation", {}).get("encoder", {}).values():
        bk = ((enc or {}).get("core_kwargs") or {}).get("backbone_kwargs") or {}
        source = bk.get("init")
        if isinstance(source, str) and source not in INIT_SOURCES and not source.startswith("torchvision:"):
            bk["init"] = os.path.abspath(os.path.expanduser(source))
    algo_name = "bc_ensemble" if members > 1 else "bc"
    config = config_factory(algo_name)
    with config.values_unlocked():
        config.update({k: v for k, v in ext.items() if k != "algo_name"})
        if members > 1:
            config.algo.ensemble.n = members
            config.algo.ensemble.batching = batching
    algo = config.algo
    for part in ("gaussian", "gmm", "vae", "rnn", "transformer"):
        if algo[part].enabled:
            raise TrainError(f"mv-bench train trains plain BC: algo.{part}.enabled must be false")
    if config.train.seq_length != 1 or config.train.frame_stack != 1:
        raise TrainError("mv-bench train needs train.seq_length = 1 and train.frame_stack = 1")
    if config.train.goal_mode is not None:
        raise TrainError("mv-bench train does not support goals (train.goal_mode must be null)")
    if config.train.hdf5_normalize_obs:
        raise TrainError("mv-bench train does not normalise observations (train.hdf5_normalize_obs must be false)")
    rate = algo.optim_params.policy.learning_rate
    if any(not isinstance(e, int) or e < 1 for e in rate.epoch_schedule) or not 0 < rate.decay_factor <= 1:
        raise TrainError("algo.optim_params.policy.learning_rate: epoch_schedule must list epochs >= 1 and "
                         "decay_factor lie in (0, 1]")
    return config
