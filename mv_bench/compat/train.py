"""Training with robomimic's own loop (``scripts/train.py``) into the folder layout ``mv-bench train`` writes.

A suite's policy whose trainer is ``"robomimic"`` (the BC-RNN baseline,
``configs/bc_rnn.json``) is trained by :func:`train_with_robomimic`: robomimic's
training script, unchanged, run in this process by
:func:`mv_bench.compat.robomimic.run_train_script` on the job's config. What it adds
around the script:

* the run's settings go into the config: ``train.seed``, ``train.data``, the demo
  subset (the dataset's filter keys ``N_demos_train`` / ``N_demos_valid``), ``train.cuda``
  from the device, validation on, rollouts off, and the last epoch always saved
  (``experiment.save.epochs``);
* every epoch's train and validation losses are noted (robomimic's ``run_epoch``,
  wrapped) and written to ``DIR/log.jsonl``, one line per finished epoch as ``mv-bench
  train`` writes them (the harness's epoch bar reads it);
* the policy is copied to ``DIR/model_best.pth``: the last epoch's checkpoint, or with
  ``experiment.save.on_best_validation`` the one of the last epoch whose validation loss
  was the lowest so far (robomimic saves those as ``model_epoch_<E>_best_validation_<L>``);
  ``DIR/summary.json`` holds the summary fields ``mv-bench train`` writes that apply.

robomimic's loop has no early stopping, ensembles or resuming: a run that was stopped
starts over (``DIR/robomimic/`` is removed first); a finished run with the same
fingerprint is not redone when ``resume`` is set. The checkpoint is robomimic's own
(algo ``bc`` with ``algo.rnn.enabled`` for BC-RNN), which
:class:`mv_bench.training.policy.CheckpointPolicy` plays.
"""
from __future__ import annotations

import contextlib
import glob
import hashlib
import json
import os
import re
import shutil
from unittest import mock

from mv_bench.io import atomic_path, write_json
from mv_bench.training.config import TrainError, check_config_keys, check_encoder_kwargs

#: robomimic's experiment folder and name inside a run's folder
RUN_FOLDER, EXPERIMENT = "robomimic", "run"
_CHECKPOINT_NAME = re.compile(r"model_epoch_(\d+)(?:_best_validation_(.+))?\.pth")


def check_config(config: dict, where: str) -> None:
    """TrainError (one line, naming ``where``) unless ``config`` is a robomimic ``bc``
    config whose every key robomimic's BC config or our encoder classes have."""
    from robomimic.config import config_factory

    if config.get("algo_name") != "bc":
        raise TrainError(f"{where}: algo_name must be 'bc' (got {config.get('algo_name')!r})")
    try:
        check_config_keys(config, config_factory("bc"))
        check_encoder_kwargs(config)
    except TrainError as err:
        raise TrainError(f"{where}: {err}") from None


def run_config(config: dict, dataset: str, output: str, seed: int, demos: int, device: str, init=None) -> dict:
    """The config robomimic's script runs: ``config`` with the run's settings (module docstring)."""
    from robomimic.config import config_factory

    base = config_factory("bc")
    with base.values_unlocked():
        base.update({k: v for k, v in config.items() if k != "algo_name"})
    out = json.loads(base.dump())
    out["algo_name"] = "bc"
    train, experiment = out["train"], out["experiment"]
    train.update(seed=seed, data=os.path.abspath(dataset), output_dir=os.path.abspath(os.path.join(output, RUN_FOLDER)),
                 hdf5_filter_key=f"{demos}_demos_train", hdf5_validation_filter_key=f"{demos}_demos_valid",
                 cuda=device == "cuda")
    experiment.update(name=EXPERIMENT, validate=True)
    experiment["rollout"]["enabled"] = False
    experiment["logging"].update(log_tb=False, log_wandb=False)
    experiment["save"]["enabled"] = True
    experiment["save"]["epochs"] = sorted(set(experiment["save"]["epochs"]) | {train["num_epochs"]})
    if init is not None:
        rgb = out["observation"]["encoder"]["rgb"]
        if rgb.get("core_class") != "MVRGBDCore":
            raise TrainError("init needs observation.encoder.rgb.core_class 'MVRGBDCore'")
        rgb.setdefault("core_kwargs", {}).setdefault("backbone_kwargs", {})["init"] = init
    return out


@contextlib.contextmanager
def noting_epochs(log_file):
    """robomimic's ``TrainUtils.run_epoch`` wrapped to write one ``log.jsonl`` line per
    validated epoch (``epoch``, ``train_loss``, ``valid_loss``) to ``log_file``; yields
    the list of those lines' dicts."""
    import robomimic.utils.train_utils as TrainUtils

    original, history, train_loss = TrainUtils.run_epoch, [], {}

    def run_epoch(*args, **kwargs):
        step_log = original(*args, **kwargs)
        epoch = kwargs.get("epoch")
        if not kwargs.get("validate"):
            train_loss[epoch] = float(step_log["Loss"])
        else:
            history.append({"epoch": epoch, "train_loss": train_loss.get(epoch), "valid_loss": float(step_log["Loss"])})
            log_file.write(json.dumps(history[-1]) + "\n")
            log_file.flush()
        return step_log

    with mock.patch.object(TrainUtils, "run_epoch", run_epoch):
        yield history


def chosen_checkpoint(models: str, num_epochs: int, on_best_validation: bool) -> tuple:
    """(path, epoch) of the policy among robomimic's checkpoints in ``models``: the last
    epoch's, or the latest best-validation one (module docstring)."""
    found = {}
    for path in glob.glob(os.path.join(models, "model_epoch_*.pth")):
        match = _CHECKPOINT_NAME.fullmatch(os.path.basename(path))
        if match:
            found[int(match.group(1))] = (path, match.group(2) is not None)
    best = [e for e, (_, is_best) in found.items() if is_best]
    epoch = max(best) if on_best_validation and best else num_epochs
    if epoch not in found:
        raise TrainError(f"robomimic's training wrote no checkpoint of epoch {epoch} in {models}")
    return found[epoch][0], epoch


def train_with_robomimic(config: dict, dataset: str, output: str, seed: int, demos: int, device: str = "cpu",
                         init=None, resume: bool = False, log=print) -> dict:
    """Train ``config`` (a robomimic ``bc`` config dict, e.g. BC-RNN) on the ``demos``
    demo subset of ``dataset`` with robomimic's own loop, into ``output`` (module
    docstring); returns the summary (also ``output/summary.json``). TrainError when the
    config is not robomimic's or the run fails (its output says why).

    robomimic must have been adapted in this process (:func:`mv_bench.compat.apply`)."""
    from mv_bench.compat.robomimic import run_train_script

    check_config(config, "config")
    settings = run_config(config, dataset, output, seed, demos, device, init)
    fingerprint = hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:16]
    summary_path = os.path.join(output, "summary.json")
    if resume and os.path.exists(summary_path):
        with open(summary_path) as f:
            finished = json.load(f)
        if finished.get("fingerprint") == fingerprint and os.path.exists(finished.get("checkpoint", "")):
            log(f"robomimic train: {output} holds this run, finished; nothing to do")
            return finished
    shutil.rmtree(os.path.join(output, RUN_FOLDER), ignore_errors=True)
    os.makedirs(output, exist_ok=True)
    config_path = os.path.join(output, "config.json")
    write_json(config_path, settings)
    with open(os.path.join(output, "log.jsonl"), "w") as log_file, noting_epochs(log_file) as history:
        if run_train_script(["--config", config_path, "--dataset", os.path.abspath(dataset)]):
            raise TrainError(f"robomimic's training of {config_path} failed (its output above says why)")
    models = glob.glob(os.path.join(output, RUN_FOLDER, EXPERIMENT, "*", "models"))
    if len(models) != 1:
        raise TrainError(f"robomimic's training left {len(models)} run folders in {os.path.join(output, RUN_FOLDER)}")
    num_epochs = settings["train"]["num_epochs"]
    keep_best = bool(settings["experiment"]["save"]["on_best_validation"])
    source, epoch = chosen_checkpoint(models[0], num_epochs, keep_best)
    checkpoint = os.path.abspath(os.path.join(output, "model_best.pth"))
    with atomic_path(checkpoint) as tmp:
        shutil.copyfile(source, tmp)
    valid = {h["epoch"]: h["valid_loss"] for h in history}
    summary = {"trainer": "robomimic", "members": 1, "seed": seed, "demos": f"{demos} demos (filter keys)",
               "epochs": len(history), "stopped_early": False, "best_epochs": [epoch], "snapshot_ensemble": None,
               "policy_members": 1, "weights": "best" if keep_best else "last",
               "valid_loss": valid.get(epoch), "device": device, "dataset": os.path.abspath(dataset),
               "checkpoint": checkpoint, "robomimic_checkpoint": os.path.abspath(source), "fingerprint": fingerprint}
    write_json(summary_path, summary)
    log(f"robomimic train: {len(history)} epochs; checkpoint {checkpoint} (epoch {epoch})")
    return summary


__all__ = ["train_with_robomimic", "check_config", "run_config", "chosen_checkpoint", "RUN_FOLDER", "EXPERIMENT"]
