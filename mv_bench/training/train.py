"""``mv-bench train``: the paper's BC training on a robomimic config, with what robomimic lacks.

    mv-bench train --config configs/bc_paper.json --dataset data/door_multiview.hdf5 \\
        [--seed 0] [--output DIR] [--ensemble 5] [--demos 200] [--resample-demos] \\
        [--patience 30] [--init SOURCE] [--snapshot-ensemble 30,40,50] [--device cpu|cuda] \\
        [--batching auto|vmap|loop] [--resume]

The config is robomimic's ``config_factory("bc")`` JSON (``configs/bc_paper.json``); the
same file trains with robomimic's own loop (``python -m mv_bench.robomimic_scripts train``). What
this trainer adds:

* **Ensembles** (``--ensemble N``, default 5 as in the paper), trained as one batched model
  (:class:`mv_bench.training.ensemble.EnsembleActor`): member m starts from its own
  initialisation (seed ``member_seed(seed, m, 0)``, orthogonal weights, the pretrained
  first layer shared) and draws its own shuffle of the training set every epoch
  (``member_seed(seed, m, 1)``). ``--ensemble 1`` trains a single policy. ``--batching``
  (``algo.ensemble.batching``) picks how the members' forward pass is batched: one
  vmapped call (``vmap``, for GPUs) or a loop over members (``loop``, faster on CPUs);
  ``auto``, the default, picks by device (:mod:`mv_bench.training.ensemble`).
* **Early stopping**: per member, on its validation loss; a member's best weights are
  kept, and training stops when no member has improved for ``--patience`` (30) epochs,
  or after ``train.num_epochs`` (the paper: 200). The checkpoint holds every member's
  best weights; with ``experiment.save.on_best_validation`` false, training runs all
  ``train.num_epochs`` and the checkpoint holds the last epoch's weights instead.
* **Seeding**: ``--seed`` (default: the config's ``train.seed``) is set before anything
  random happens and fixes the shuffles and the initialisation, and, with
  ``--resample-demos``, the demo subset: N demos drawn from the whole dataset with this
  seed and split 80/20 by demo (the paper drew its subsets before setting the seed, so
  they were not reproducible). Without it the subset is the dataset's filter keys
  ``N_demos_train`` / ``N_demos_valid`` (``--demos N``, or the config's
  ``train.hdf5_filter_key`` / ``hdf5_validation_filter_key``): nested subsets fixed when
  the dataset was collected, the same for every training seed.
* **Resuming** (``--resume``): after every epoch the whole training state is saved to
  ``DIR/resume.pth`` (:class:`TrainState`), so a run that was stopped goes on from its
  last finished epoch and ends with the weights an uninterrupted run would have had
  (bit for bit on the same machine). Without ``--resume`` a folder with an unfinished
  run is an error; a finished run is not redone.
* **Snapshots**: with ``experiment.save.every_n_epochs`` N, the weights after every N-th
  epoch are also written as ``DIR/model_epoch_<epoch>.pth`` (the same layout as the
  final checkpoint), so one run gives the own-view success along its epochs.
* **Snapshot ensembles** (``--snapshot-ensemble E1,E2,...``; a suite's
  ``train.snapshot_ensemble``): the policy written as ``model_best.pth`` is the mean
  action of the weights after each of those epochs, as one ``bc_ensemble`` checkpoint of
  (members x epochs) members. It costs no training, only one forward pass per member
  when acting. The epochs' weights are kept in memory and in ``resume.pth``; the run
  must keep the last epoch's weights (``experiment.save.on_best_validation`` false) and
  reach every epoch.
* **Checkpoints** robomimic can load: ``DIR/model_best.pth``, written with robomimic's
  checkpoint layout; algo ``bc`` for a single policy, ``bc_ensemble`` for an ensemble
  (``python -m mv_bench.robomimic_scripts run_trained_agent --agent DIR/model_best.pth`` rolls
  either out). ``DIR/config.json`` is the run's full config (with the first-layer init
  source), ``DIR/log.jsonl`` one line per epoch (train/validation losses, the
  members' validation spread), ``DIR/summary.json`` the result.

An epoch is one pass over the training set (``N // batch`` steps, each member its own
batches; ``train.batch_size``). Whole-dataset in-memory loading: the observation keys the
config names, for the chosen demos. Supported: plain BC (MSE/L1/cosine weights of
``algo.loss``, Adam/AdamW/SGD, L2), ``seq_length = frame_stack = 1``, no goals, no
observation normalisation.

Errors in the inputs (a config key that robomimic's BC config or our encoder does not
have, a dataset without an observation key or filter key the config uses) print one line
and exit 2.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys

import numpy as np

from mv_bench.io import write_json
from mv_bench.training.checkpoint import TrainState, run_fingerprint, save_checkpoint, save_snapshot_ensemble
from mv_bench.training.config import DEFAULT_PATIENCE, TrainError, check_snapshot_ensemble, load_config
from mv_bench.training.data import (check_dataset_file, check_dataset_keys, load_split, obs_modalities, place_split,
                                    select_demos)
from mv_bench.training.loop import BestWeights, EnsembleTrainer, fit

PROG = "mv-bench train"


def seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def build_algo(config, shape_meta, device):
    from robomimic.algo import algo_factory

    if config.algo_name == "bc":
        # a single policy trains as a one-member ensemble (same code path)
        from mv_bench.training.ensemble import ensemble_config

        config = ensemble_config(config, 1)
    from mv_bench.training.encoder import EncoderConfigError
    from mv_bench.training.first_layer import InitSourceError

    try:
        return algo_factory(config.algo_name, config, obs_key_shapes=shape_meta["all_shapes"],
                            ac_dim=shape_meta["ac_dim"], device=device)
    except (EncoderConfigError, InitSourceError) as err:
        raise TrainError(str(err)) from None


def resolve_device(config, device: str | None):
    """The torch device to train on: ``device``, or CUDA when the config asks for it and
    there is one; TrainError for a name torch does not know or CUDA that is not there."""
    import torch

    if device is None:
        device = "cuda" if (config.train.cuda and torch.cuda.is_available()) else "cpu"
    try:
        device = torch.device(device)
    except RuntimeError:
        raise TrainError(f"--device {device!r} is not a torch device") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda: CUDA is not available here")
    return device


def finished_summary(output: str, fingerprint: str) -> dict | None:
    """The summary of a finished run of this fingerprint in ``output`` (its checkpoint
    still there, no unfinished state beside it), else None."""
    summary_path = os.path.join(output, "summary.json")
    if os.path.exists(os.path.join(output, TrainState.FILE)) or not os.path.exists(summary_path):
        return None
    with open(summary_path) as f:
        finished = json.load(f)
    if finished.get("fingerprint") == fingerprint and os.path.exists(finished.get("checkpoint", "")):
        return finished
    return None


def epoch_logger(log_file, log, members: int):
    """``fit``'s per-epoch callback: one JSON line in ``log.jsonl`` and one line for people."""
    def log_epoch(record):
        log_file.write(json.dumps(record) + "\n")
        log_file.flush()
        spread = f", spread {record['spread']:.4f}" if members > 1 else ""
        log(f"epoch {record['epoch']:4d}: train {record['train_loss']:.5f}, valid {record['valid_loss']:.5f}"
            f"{spread} ({record['seconds']:.1f} s){' *' if any(record['improved']) else ''}")

    return log_epoch


def epoch_saver(saved: TrainState, every, output: str, write_checkpoint, keep_epochs=()):
    """``fit``'s per-epoch callback: the resumable state after every epoch, and with
    ``every`` (epochs; None or 0: never) the policy's current weights as
    ``output/model_epoch_<epoch>.pth`` via ``write_checkpoint(path, extra)``. After each
    epoch of ``keep_epochs`` the policy's weights are kept in ``saved.snapshots`` (the
    snapshot ensemble's members) before the state is saved."""
    import torch

    def epoch_done(loop):
        if loop["epoch"] in keep_epochs:
            saved.snapshots[loop["epoch"]] = {k: v.detach().cpu().clone()
                                              for k, v in saved.trainer.policy.state_dict().items()}
        saved.save(loop)
        if every and loop["epoch"] % every == 0:
            with torch.random.fork_rng(devices=[]):  # building the plain copy draws initial weights
                write_checkpoint(os.path.join(output, f"model_epoch_{loop['epoch']}.pth"),
                                 {"snapshot_epoch": loop["epoch"], "fingerprint": saved.fingerprint})

    return epoch_done


def make_summary(run: dict, result: dict, final: dict, device) -> dict:
    """``summary.json`` (see the module docstring) from the run's settings ``run``, fit's
    ``result`` and the final validation ``final``."""
    import torch

    from mv_bench.training.ensemble import member_seed

    seed, members, output = run["seed"], run["members"], run["output"]
    return {
        "members": members, "seed": seed, "member_init_seeds": [member_seed(seed, m, 0) for m in range(members)],
        "member_shuffle_seeds": [member_seed(seed, m, 1) for m in range(members)],
        "demos": run["subset"], "train_demos": list(run["train_demos"]), "valid_demos": list(run["valid_demos"]),
        "patience": run["patience"], "epochs": result["epochs"], "stopped_early": result["stopped_early"],
        "best_epochs": result["best_epochs"], "best_valid_losses": result["best_valid_losses"],
        "weights": "snapshot_mean" if run["snapshot_epochs"] else result["weights"],
        "snapshot_ensemble": run["snapshot_epochs"] or None,
        "policy_members": members * max(1, len(run["snapshot_epochs"])),
        "valid_loss": float(np.mean(final["member_losses"])), "valid_ensemble_loss": final["ensemble_loss"],
        "valid_spread": final["spread"], "first_train_loss": result["history"][0]["train_loss"],
        "last_train_loss": result["history"][-1]["train_loss"], "dataset": os.path.abspath(run["dataset"]),
        "device": str(device) if device.type != "cuda" else f"cuda ({torch.cuda.get_device_name(device)})",
        "checkpoint": os.path.abspath(os.path.join(output, "model_best.pth")),
        "resumed_after_epoch": run["start"]["epoch"] if run["start"] else None, "fingerprint": run["fingerprint"],
    }


def train(config, dataset: str, output: str, seed: int, patience: int = DEFAULT_PATIENCE, demos=None,
          resample_demos: bool = False, device: str | None = None, log=print, resume: bool = False,
          progress: bool = False, snapshot_ensemble=None) -> dict:
    """Train; write ``output/{model_best.pth, config.json, log.jsonl, summary.json}``.
    Returns the summary (see module docstring).

    ``snapshot_ensemble``: epochs whose weights make the policy written (their mean
    action; module docstring), or None for the weights the run ends with.

    ``resume``: go on from ``output/resume.pth`` (:class:`TrainState`) where an earlier
    run of the same settings stopped, or return its summary if it finished; without it a
    run starts from scratch. ``progress``: a tqdm bar over the epochs.

    robomimic must have been adapted in this process (:func:`mv_bench.compat.apply`, which
    the entry points call)."""
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils

    check_dataset_file(dataset)
    snapshot_epochs = check_snapshot_ensemble(snapshot_ensemble, config.train.num_epochs,
                                              bool(config.experiment.save.on_best_validation))
    with config.values_unlocked():
        config.train.seed = seed
        config.train.data = os.path.abspath(dataset)
        config.train.output_dir = os.path.abspath(output)
    seed_everything(seed)
    ObsUtils.initialize_obs_utils_with_config(config)
    modalities = obs_modalities(config)
    train_demos, valid_demos, subset = select_demos(dataset, config, demos, resample_demos, seed)
    obs_keys = list(modalities)
    check_dataset_keys(dataset, train_demos + valid_demos, obs_keys)
    env_meta = FileUtils.get_env_metadata_from_dataset(dataset_path=dataset)
    shape_meta = FileUtils.get_shape_metadata_from_dataset(dataset_path=dataset, all_obs_keys=config.all_obs_keys)
    device = resolve_device(config, device)

    fingerprint = run_fingerprint(config, train_demos, valid_demos, patience, snapshot_epochs)
    finished = finished_summary(output, fingerprint) if resume else None
    if finished is not None:
        log(f"{PROG}: {output} holds this run, finished; nothing to do")
        return finished

    algo = build_algo(config, shape_meta, device)
    members = algo.nets["policy"].n
    train_split = place_split(load_split(dataset, train_demos, obs_keys), device)
    valid_split = place_split(load_split(dataset, valid_demos, obs_keys), device)
    trainer = EnsembleTrainer(algo, train_split, valid_split, config.train.batch_size, seed, modalities)
    best = BestWeights(trainer.policy)
    saved = TrainState(output, fingerprint, trainer, best)
    start = saved.load() if resume else None
    os.makedirs(output, exist_ok=True)
    with open(os.path.join(output, "config.json"), "w") as f:
        f.write(config.dump())
    run = dict(seed=seed, members=members, output=output, subset=subset, train_demos=train_demos,
               valid_demos=valid_demos, patience=patience, dataset=dataset, start=start, fingerprint=fingerprint,
               snapshot_epochs=snapshot_epochs)
    log(start_line(run, trainer, algo, config, len(valid_split["actions"]), device))

    with open(os.path.join(output, "log.jsonl"), "w") as log_file:
        for record in start["history"] if start else ():
            log_file.write(json.dumps(record) + "\n")
        result = fit(trainer.train_epoch, trainer.validate, best, config.train.num_epochs, patience, members,
                     log=epoch_logger(log_file, log, members), start=start, progress=progress,
                     epoch_done=epoch_saver(saved, config.experiment.save.every_n_epochs, output,
                                            lambda path, extra: save_checkpoint(path, algo, config, env_meta,
                                                                                shape_meta, extra),
                                            keep_epochs=snapshot_epochs),
                     keep_best=bool(config.experiment.save.on_best_validation))

    summary = make_summary(run, result, trainer.validate(), device)
    if snapshot_epochs:
        save_snapshot_ensemble(summary["checkpoint"], config, [saved.snapshots[e] for e in snapshot_epochs],
                               env_meta, shape_meta, summary)
    else:
        save_checkpoint(summary["checkpoint"], algo, config, env_meta, shape_meta, summary)
    write_json(os.path.join(output, "summary.json"), summary)
    saved.remove()
    log(f"{PROG}: stopped after epoch {result['epochs']} ({'early' if result['stopped_early'] else 'max epochs'}), "
        f"best epochs {result['best_epochs']}; checkpoint {summary['checkpoint']}" + weights_note(summary))
    return summary


def start_line(run: dict, trainer, algo, config, n_valid: int, device) -> str:
    """The line a run starts with: members, seed, demos and samples, batches, epochs."""
    members, start = run["members"], run["start"]
    return (f"{PROG}: {members} member(s), seed {run['seed']}, {run['subset']}: {len(run['train_demos'])} train / "
            f"{len(run['valid_demos'])} valid demos ({trainer.n_train} / {n_valid} samples), batch "
            f"{trainer.batch_size}, {trainer.steps_per_epoch} steps/epoch, <= {config.train.num_epochs} epochs, "
            f"patience {run['patience']}, device {device}"
            + (f", batching {algo.nets['policy'].resolved_batching()}" if members > 1 else "")
            + (f"; resumed after epoch {start['epoch']}" if start else ""))


def weights_note(summary: dict) -> str:
    """What the written policy's weights are, for the run's last line."""
    if summary["weights"] == "snapshot_mean":
        return f" (the mean of the weights after epochs {summary['snapshot_ensemble']})"
    return " (the last epoch's weights)" if summary["weights"] == "last" else ""


def epoch_list(text: str) -> list:
    """``"30,40,50"`` -> [30, 40, 50] (argparse type of ``--snapshot-ensemble``)."""
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of epochs: {text!r}") from None


def parse_args(argv):
    parser = argparse.ArgumentParser(prog=PROG, description="Train the paper's BC policy (ensemble, early stopping)")
    add_arguments(parser)
    return parser.parse_args(argv)


def add_arguments(parser) -> None:
    """The ``mv-bench train`` options (for a parser or a CLI subparser)."""
    parser.add_argument("--config", required=True, help="robomimic bc config JSON (e.g. configs/bc_paper.json)")
    parser.add_argument("--dataset", required=True, help="mv_bench robomimic HDF5 dataset")
    parser.add_argument("--seed", type=int, default=None, help="run seed (default: the config's train.seed)")
    parser.add_argument("--output", default=None, help="output folder (default: <train.output_dir>/<name>/seed<S>)")
    parser.add_argument("--ensemble", type=int, default=5,
                        help="ensemble members (default 5, the paper's; 1: one policy)")
    parser.add_argument("--demos", type=int, default=None, help="use the filter keys N_demos_train / N_demos_valid")
    parser.add_argument("--resample-demos", action="store_true",
                        help="draw the demo subset (N of --demos, or all) from --seed instead of the filter keys")
    parser.add_argument("--patience", type=int, default=DEFAULT_PATIENCE, help="early-stopping patience, epochs (30)")
    parser.add_argument("--init", default=None,
                        help="first-layer init: torchvision[:arch], a .npy/.pth path, or orthogonal "
                             "(default: the config's)")
    parser.add_argument("--snapshot-ensemble", default=None, type=epoch_list, metavar="E1,E2,...",
                        help="write the policy as the mean action of the weights after these epochs (e.g. "
                             "30,40,50; needs experiment.save.on_best_validation false)")
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available and train.cuda)")
    parser.add_argument("--resume", action="store_true",
                        help="go on from where an interrupted run in --output stopped (its resume.pth)")
    parser.add_argument("--batching", default="auto", choices=("auto", "vmap", "loop"),
                        help="how an ensemble's members are batched: vmap (one call; GPUs), loop (CPUs), or auto "
                             "(by device; the default)")


def run(args) -> int:
    """Run parsed ``args``; one-line error and exit 2 on bad inputs."""
    try:
        if args.ensemble < 1:
            raise TrainError("--ensemble must be at least 1")
        if args.patience < 1:
            raise TrainError("--patience must be at least 1")
        if args.demos is not None and args.demos < 1:
            raise TrainError("--demos must be at least 1")
        check_dataset_file(args.dataset)
        config = load_config(args.config, args.ensemble, init=args.init, batching=args.batching)
        seed = config.train.seed if args.seed is None else args.seed
        output = args.output or os.path.join(config.train.output_dir, config.experiment.name, f"seed{seed}")
        if not args.resume and os.path.exists(os.path.join(output, TrainState.FILE)):
            raise TrainError(f"{output} holds an unfinished run ({TrainState.FILE}): pass --resume to go on with it, "
                             "or choose another --output")
        from tqdm import tqdm

        train(config, args.dataset, output, seed, patience=args.patience, demos=args.demos,
              resample_demos=args.resample_demos, device=args.device, resume=args.resume, progress=True,
              log=tqdm.write, snapshot_ensemble=args.snapshot_ensemble)  # lines above the epoch bar, not through it
    except TrainError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    """``mv-bench train`` (see module docstring); returns the exit code."""
    return run(parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
