"""A suite's policies: the named training configs (architecture and hyperparameters) it
trains in every training view, each scored in every evaluation condition.

Suite key ``policies`` (default ``["bc"]``): a list of built-in names, or an object
{name: settings} whose settings are laid over the built-in one of that name (or of its
``like``)::

    "policies": ["bc", "bc_rnn"]
    "policies": {"bc": {}, "bc_rnn": {"overrides": {"algo": {"rnn": {"hidden_dim": 200}}}},
                 "bc_gru": {"like": "bc_rnn", "overrides": {"algo": {"rnn": {"rnn_type": "GRU"}}}}}

The built-in policies (:data:`POLICIES`):

* ``bc``: the paper's BC, trained by ``mv-bench train`` (:mod:`mv_bench.training.train`)
  from the suite's ``train`` settings as they are (``config``, ``ensemble``,
  ``snapshot_ensemble``, ``patience``, ``init``, ``overrides``);
* ``bc_rnn``: robomimic's BC-RNN (``configs/bc_rnn.json``: the same MVRGBDCore encoder,
  an LSTM over sequences of 10 steps), trained by robomimic's own loop
  (:mod:`mv_bench.compat.train`). It takes the suite's ``train.init`` and
  ``train.overrides`` (the same epoch budget and batch size as BC); robomimic's loop has
  no ensembles, snapshot ensembles or early stopping, so those keys do not apply to it.

A policy's settings may name ``config`` (relative to the suite file), ``init`` and
``overrides`` (merged over ``train.overrides``), and for ``mv-bench train`` policies
``ensemble``, ``snapshot_ensemble`` and ``patience``; ``gpus`` stays the suite's
``train.gpus``. A name is lower-case letters, digits and ``_``; it is part of the
policies' names (``<name>_<view>``: ``bc_rnn_multiview``), job ids and file names.
The default policy ``bc`` keeps the ids, names, files and config hashes a suite had before
it had this key; any other policy adds its name to them (:func:`job_fields`).
"""
from __future__ import annotations

import copy
import json
import os
import re

from mv_bench.harness.suite import SuiteError

#: the policy a suite trains unless it says otherwise; its jobs carry no policy name
DEFAULT_POLICY = "bc"
#: the built-in policies: their trainer and the settings they lay over the suite's ``train``
POLICIES = {
    "bc": {"trainer": "mv_bench"},
    "bc_rnn": {"trainer": "robomimic", "config": "../bc_rnn.json"},
}
#: each trainer's settings, taken from the suite's ``train`` unless the policy gives them
TRAINER_KEYS = {
    "mv_bench": ("config", "ensemble", "snapshot_ensemble", "patience", "init", "overrides"),
    "robomimic": ("config", "init", "overrides"),
}
#: a policy's name
POLICY_NAME = re.compile(r"[a-z][a-z0-9_]*")


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = _merge(out[key], value) if nested else copy.deepcopy(value)
    return out


def _entries(path: str, given) -> dict:
    """{name: settings given} of the suite key ``policies`` (a list of names or an object)."""
    if isinstance(given, list) and all(isinstance(name, str) for name in given):
        if len(set(given)) != len(given):
            raise SuiteError(f"{path}: 'policies' names a policy twice")
        given = {name: {} for name in given}
    if not isinstance(given, dict) or not given or not all(isinstance(v, dict) for v in given.values()):
        raise SuiteError(f"{path}: 'policies' must be a non-empty list of policy names or an object {{name: {{...}}}}")
    return given


def _settings(path: str, name: str, entry: dict, train: dict) -> dict:
    """One policy's trainer and settings: the suite's ``train``, the built-in's, ``entry``."""
    if not POLICY_NAME.fullmatch(name):
        raise SuiteError(f"{path}: policy name {name!r} must be lower-case letters, digits and '_', starting with a letter")
    like = entry.get("like", name)
    if like not in POLICIES:
        raise SuiteError(f"{path}: unknown policy {like!r} (known: {', '.join(POLICIES)}; a new name takes "
                         f"\"like\": one of them)")
    builtin = POLICIES[like]
    trainer = builtin["trainer"]
    for key in entry:
        if key != "like" and key not in TRAINER_KEYS[trainer]:
            raise SuiteError(f"{path}: policy {name!r} ({trainer} training) has no setting {key!r} "
                             f"(it takes: {', '.join(TRAINER_KEYS[trainer])})")
    out = {key: copy.deepcopy(train[key]) for key in TRAINER_KEYS[trainer]}
    out.update({k: v for k, v in builtin.items() if k != "trainer"})
    for key, value in entry.items():
        if key == "overrides":
            if not isinstance(value, dict):
                raise SuiteError(f"{path}: policy {name!r}: 'overrides' must be an object")
            out[key] = _merge(out[key], value)
        elif key != "like":
            out[key] = copy.deepcopy(value)
    out["config"] = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(path)), out["config"]))
    if not os.path.isfile(out["config"]):
        raise SuiteError(f"{path}: policy {name!r}: config {out['config']} does not exist")
    return {"trainer": trainer, **out}


def resolve(spec: dict, path: str) -> dict:
    """{name: settings} of a merged suite ``spec`` (file ``path``), in the suite's order;
    each settings dict has ``trainer`` and its trainer's :data:`TRAINER_KEYS` (``config``
    an absolute path). :class:`SuiteError` (one line) for an unknown policy or setting."""
    return {name: _settings(path, name, entry, spec["train"]) for name, entry in _entries(path, spec["policies"]).items()}


def training_config(settings: dict) -> dict:
    """A policy's robomimic config: its config file with its overrides merged in."""
    with open(settings["config"]) as f:
        return _merge(json.load(f), settings["overrides"])


def check(path: str, name: str, settings: dict) -> None:
    """:class:`SuiteError` unless policy ``name``'s config is valid JSON its trainer can
    train: for ``mv-bench train``, a snapshot ensemble the config's epochs and saving allow;
    for robomimic's loop, keys robomimic's BC config (or our encoder) has."""
    from mv_bench.training.config import TrainError

    try:
        config = training_config(settings)
    except ValueError as err:
        raise SuiteError(f"{path}: policy {name!r}: config {settings['config']} is not valid JSON ({err})") from None
    try:
        if settings["trainer"] == "robomimic":
            from mv_bench.compat.train import check_config

            check_config(config, f"policy {name!r} config {settings['config']}")
        else:
            _check_snapshot_ensemble(config, settings["snapshot_ensemble"])
    except TrainError as err:
        raise SuiteError(f"{path}: {err}" if settings["trainer"] == "robomimic"
                         else f"{path}: policy {name!r}: snapshot_ensemble: {err}") from None


def _check_snapshot_ensemble(config: dict, epochs) -> None:
    from robomimic.config import config_factory

    from mv_bench.training.config import check_snapshot_ensemble

    default = config_factory("bc")
    num_epochs = config.get("train", {}).get("num_epochs", default.train.num_epochs)
    keep_best = config.get("experiment", {}).get("save", {}).get("on_best_validation",
                                                                 default.experiment.save.on_best_validation)
    check_snapshot_ensemble(epochs, num_epochs, bool(keep_best))


def job_fields(name: str, settings: dict) -> dict:
    """The train job parameters of policy ``name`` beyond the view, demos and seed: its
    trainer's settings (``snapshot_ensemble`` only when there is one), and for a policy
    other than :data:`DEFAULT_POLICY` its name (``architecture``) and, when it is not
    ``mv-bench train``, its ``trainer``: a setting left at what a job did before it existed
    adds no parameter, so those jobs' parameters and hashes stay as they were."""
    fields = {key: copy.deepcopy(settings[key]) for key in TRAINER_KEYS[settings["trainer"]]
              if not (key == "snapshot_ensemble" and settings[key] is None)}
    if name != DEFAULT_POLICY:
        fields["architecture"] = name
    if settings["trainer"] != "mv_bench":
        fields["trainer"] = settings["trainer"]
    return fields


def architecture(params: dict) -> str:
    """The policy (architecture) name of a train or eval job's ``params``."""
    return params.get("architecture", DEFAULT_POLICY)


__all__ = ["DEFAULT_POLICY", "POLICIES", "TRAINER_KEYS", "POLICY_NAME", "resolve", "training_config", "check",
           "job_fields", "architecture"]
