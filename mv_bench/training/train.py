"""``mv-bench train``: the paper's BC training on a robomimic config, with what robomimic lacks.

    mv-bench train --config configs/bc_paper.json --dataset data/door_multiview.hdf5 \\
        [--seed 0] [--output DIR] [--ensemble 5] [--demos 200] [--resample-demos] \\
        [--patience 30] [--init SOURCE] [--device cpu|cuda] [--batching auto|vmap|loop] [--resume]

The config is robomimic's ``config_factory("bc")`` JSON (``configs/bc_paper.json``); the
same file trains with robomimic's own loop (``python -m mv_bench.robomimic train``). What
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
  best weights.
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
* **Checkpoints** robomimic can load: ``DIR/model_best.pth``, written with robomimic's
  checkpoint layout; algo ``bc`` for a single policy, ``bc_ensemble`` for an ensemble
  (``python -m mv_bench.robomimic run_trained_agent --agent DIR/model_best.pth`` rolls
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
import hashlib
import json
import os
import random
import sys
import time

import numpy as np

PROG = "mv-bench train"
DEFAULT_PATIENCE = 30


class TrainError(Exception):
    """A problem with the inputs of a training run (message is one line)."""


# --------------------------------------------------------------------------------------
# config
# --------------------------------------------------------------------------------------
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


def load_config(path: str, members: int, init: str | None = None, batching: str = "auto"):
    """robomimic config from the bc JSON at ``path``: ``bc_ensemble`` (with
    ``algo.ensemble.n = members`` and ``algo.ensemble.batching = batching``) when
    ``members > 1``, else ``bc``."""
    from robomimic.config import config_factory

    from mv_bench import training

    training.register()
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
        if isinstance(source, str) and source not in ("orthogonal",) and not source.startswith("torchvision"):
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
    if algo.optim_params.policy.learning_rate.epoch_schedule:
        raise TrainError("mv-bench train uses a constant learning rate (learning_rate.epoch_schedule must be [])")
    return config


# --------------------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------------------
def select_demos(dataset: str, config, demos: int | None, resample: bool, seed: int):
    """(train demo names, valid demo names) and a description of where they came from."""
    import h5py

    from mv_bench.data.dataset import filter_keys

    with h5py.File(dataset, "r") as f:
        masks = {k: [d.decode() for d in f["mask"][k][:]] for k in f.get("mask", {})}
        all_demos = sorted(f["data"].keys(), key=lambda d: int(d.split("_")[-1]) if d.split("_")[-1].isdigit() else d)
    if resample:
        n = demos if demos is not None else len(all_demos)
        if n > len(all_demos):
            raise TrainError(f"--demos {n}: dataset {dataset} has only {len(all_demos)} demos")
        if n < 2:
            raise TrainError("--resample-demos needs at least 2 demos (one for validation)")
        keys = filter_keys(all_demos, [n], seed)
        return keys[f"{n}_demos_train"], keys[f"{n}_demos_valid"], f"{n} demos drawn with seed {seed}"
    if demos is not None:
        train_key, valid_key = f"{demos}_demos_train", f"{demos}_demos_valid"
    else:
        train_key, valid_key = config.train.hdf5_filter_key, config.train.hdf5_validation_filter_key
    if train_key is None or valid_key is None:
        raise TrainError("early stopping needs a validation set: set train.hdf5_filter_key and "
                         "train.hdf5_validation_filter_key (or pass --demos N)")
    for key in (train_key, valid_key):
        if key not in masks:
            known = ", ".join(sorted(masks)) or "none"
            raise TrainError(f"dataset {dataset} has no filter key {key!r} (it has: {known})")
    if not masks[train_key] or not masks[valid_key]:
        raise TrainError(f"filter keys {train_key!r}/{valid_key!r} of {dataset} must both hold demos")
    return masks[train_key], masks[valid_key], f"filter keys {train_key} / {valid_key}"


def check_dataset_file(dataset: str) -> None:
    """TrainError unless ``dataset`` is an HDF5 file with robomimic's ``data`` group."""
    import h5py

    if not os.path.isfile(dataset):
        raise TrainError(f"dataset {dataset} does not exist")
    if not h5py.is_hdf5(dataset):
        raise TrainError(f"dataset {dataset} is not an HDF5 file (mv-bench collect makes one)")
    try:
        with h5py.File(dataset, "r") as f:
            has_data = isinstance(f.get("data"), h5py.Group)
    except OSError as err:
        raise TrainError(f"dataset {dataset} cannot be read as HDF5 ({err})") from None
    if not has_data:
        raise TrainError(f"dataset {dataset} has no 'data' group: not a robomimic dataset")


def check_dataset_keys(dataset: str, demos, obs_keys) -> None:
    import h5py

    with h5py.File(dataset, "r") as f:
        for demo in demos:
            if demo not in f["data"]:
                raise TrainError(f"dataset {dataset} has no demo {demo!r}")
            obs = f["data"][demo].get("obs", {})
            for key in obs_keys:
                if key not in obs:
                    raise TrainError(f"dataset {dataset} has no observation key {key!r} (data/{demo}/obs), "
                                     "which the config uses")
            if "actions" not in f["data"][demo]:
                raise TrainError(f"dataset {dataset} has no actions in data/{demo}")


def load_split(dataset: str, demos, obs_keys) -> dict:
    """{"obs": {key: tensor (N, ...)}, "actions": float tensor (N, A)}, raw dataset dtypes."""
    import h5py
    import torch

    obs = {k: [] for k in obs_keys}
    actions = []
    with h5py.File(dataset, "r") as f:
        for demo in demos:
            group = f["data"][demo]
            for k in obs_keys:
                obs[k].append(group["obs"][k][()])
            actions.append(group["actions"][()])
    return {
        "obs": {k: torch.from_numpy(np.concatenate(v)) for k, v in obs.items()},
        "actions": torch.from_numpy(np.concatenate(actions).astype(np.float32)),
    }


def place_split(split: dict, device, share: float = 0.5) -> dict:
    """``split`` (from :func:`load_split`) moved to ``device`` when that is a GPU with room
    for it (at most ``share`` of its free memory), so that a training step gathers its
    batch there instead of copying it from the host every step; else ``split`` as it is.
    Batches are gathered with CPU index tensors either way."""
    import torch

    if device.type != "cuda":
        return split
    tensors = list(split["obs"].values()) + [split["actions"]]
    size = sum(t.numel() * t.element_size() for t in tensors)
    free, _ = torch.cuda.mem_get_info(device)
    if size > share * free:
        return split
    return {"obs": {k: v.to(device) for k, v in split["obs"].items()}, "actions": split["actions"].to(device)}


def process_obs(obs: dict, modalities: dict) -> dict:
    """Dataset observations (any leading dims) -> network inputs, as robomimic processes
    them (rgb uint8 HWC -> float CHW in [0, 1]; depth HWC -> CHW; low-dim -> float)."""
    import robomimic.utils.obs_utils as ObsUtils

    out = {}
    for k, v in obs.items():
        modality = modalities[k]
        out[k] = ObsUtils.process_obs(v, obs_modality=modality) if modality in ("rgb", "depth") else v.float()
    return out


def obs_modalities(config) -> dict:
    """{obs key: modality} of the config's ``observation.modalities.obs``."""
    return {k: m for m, keys in config.observation.modalities.obs.items() for k in keys}


# --------------------------------------------------------------------------------------
# the batched trainer
# --------------------------------------------------------------------------------------
class EnsembleTrainer:
    """One optimiser step moves every member of ``algo`` (a BCEnsemble) on its own batch.

    Args:
        algo: the BCEnsemble.
        train, valid: splits from :func:`load_split`.
        batch_size: per member.
        seed: run seed; member m shuffles with ``member_seed(seed, m, 1)``.
    """

    def __init__(self, algo, train: dict, valid: dict | None, batch_size: int, seed: int, modalities: dict):
        import torch

        from mv_bench.training.ensemble import member_seed

        self.algo = algo
        self.policy = algo.nets["policy"]
        self.device = algo.device
        self.n = self.policy.n
        self.train_data = train
        self.valid_data = valid
        self.modalities = modalities
        self.n_train = len(train["actions"])
        self.batch_size = min(batch_size, self.n_train)
        self.steps_per_epoch = max(1, self.n_train // self.batch_size)
        self.generators = [torch.Generator().manual_seed(member_seed(seed, m, 1)) for m in range(self.n)]
        self.optimizer = make_optimizer(algo.optim_params.policy, self.policy.parameters())

    def epoch_indices(self):
        """(steps, n, batch) sample indices: each member's own permutation, batched."""
        import torch

        steps, b = self.steps_per_epoch, self.batch_size
        perms = [torch.randperm(self.n_train, generator=g)[: steps * b] for g in self.generators]
        return torch.stack(perms).reshape(self.n, steps, b).transpose(0, 1)

    def batch(self, data: dict, idx):
        """Network inputs for indices ``idx`` ((n, B) per member, or (B,) shared)."""
        obs = {k: v[idx].to(self.device, non_blocking=True) for k, v in data["obs"].items()}
        return process_obs(obs, self.modalities), data["actions"][idx].to(self.device)

    def step(self, idx) -> float:
        """One optimiser step on per-member indices (n, B); returns the members' mean loss."""
        obs, actions = self.batch(self.train_data, idx)
        predictions = self.policy(obs, shared=False)
        losses = self.algo.member_losses(predictions, actions)
        self.optimizer.zero_grad(set_to_none=True)
        losses.sum().backward()
        self.optimizer.step()
        return float(losses.detach().mean())

    def train_epoch(self, epoch: int) -> float:
        self.algo.set_train()
        losses = [self.step(idx) for idx in self.epoch_indices()]
        return float(np.mean(losses))

    def validate(self, epoch: int = 0, chunk: int = 512) -> dict:
        """Per-member validation losses (n,), the ensemble-mean action's loss and the
        members' spread (std across members, mean over samples and action dims)."""
        import torch

        self.algo.set_eval()
        data = self.valid_data
        n_valid = len(data["actions"])
        member_sum = torch.zeros(self.n)
        mean_sum, spread_sum = 0.0, 0.0
        with torch.no_grad():
            for start in range(0, n_valid, chunk):
                idx = torch.arange(start, min(start + chunk, n_valid))
                obs, actions = self.batch(data, idx)
                predictions = self.policy(obs, shared=True)
                member_sum += self.algo.member_losses(predictions, actions).cpu() * len(idx)
                mean = predictions.mean(dim=0, keepdim=True)
                mean_sum += float(self.algo.member_losses(mean, actions)[0]) * len(idx)
                if self.n > 1:
                    spread_sum += float(predictions.std(dim=0).mean()) * len(idx)
        return {"member_losses": (member_sum / n_valid).numpy(), "ensemble_loss": mean_sum / n_valid,
                "spread": spread_sum / n_valid}


def make_optimizer(optim_params, parameters):
    import torch

    lr = optim_params.learning_rate.initial
    l2 = optim_params.regularization.L2
    kind = optim_params.get("optimizer_type", "adam")
    if kind == "adam":
        return torch.optim.Adam(parameters, lr=lr, weight_decay=l2)
    if kind == "adamw":
        return torch.optim.AdamW(parameters, lr=lr, weight_decay=l2)
    if kind == "sgd":
        return torch.optim.SGD(parameters, lr=lr, weight_decay=l2)
    raise TrainError(f"algo.optim_params.policy.optimizer_type {kind!r} is not supported (adam, adamw, sgd)")


# --------------------------------------------------------------------------------------
# early stopping
# --------------------------------------------------------------------------------------
class EarlyStopping:
    """Per-member early stopping on validation losses.

    ``update(epoch, losses)`` takes the members' losses (a scalar for one model) and
    returns the boolean mask of members that improved (strictly below their best so
    far). ``done`` is True once every member has gone ``patience`` epochs without
    improving: with one member whose best epoch is b, after epoch b + patience.
    """

    def __init__(self, patience: int = DEFAULT_PATIENCE, members: int = 1):
        if patience < 1:
            raise ValueError("patience must be at least 1")
        self.patience = patience
        self.best = np.full(members, np.inf)
        self.best_epoch = np.zeros(members, dtype=int)
        self.epoch = 0

    def update(self, epoch: int, losses) -> np.ndarray:
        losses = np.broadcast_to(np.asarray(losses, dtype=float), self.best.shape)
        improved = losses < self.best
        self.best = np.where(improved, losses, self.best)
        self.best_epoch = np.where(improved, epoch, self.best_epoch)
        self.epoch = epoch
        return improved

    @property
    def done(self) -> bool:
        return bool(np.all(self.epoch - self.best_epoch >= self.patience))


class BestWeights:
    """Keeps each member's best parameters and buffers of an EnsembleActor (or any module
    whose tensors all have a leading member dimension)."""

    def __init__(self, module):
        self.module = module
        self.state = {k: v.detach().clone() for k, v in module.state_dict().items()}

    def update(self, improved) -> None:
        import torch

        mask = torch.as_tensor(np.asarray(improved, dtype=bool))
        if not mask.any():
            return
        for k, v in self.module.state_dict().items():
            m = mask.to(v.device).reshape(-1, *([1] * (v.dim() - 1)))
            self.state[k] = torch.where(m, v.detach(), self.state[k])

    def restore(self) -> None:
        self.module.load_state_dict(self.state)


def fit(train_epoch, validate, best: BestWeights, max_epochs: int, patience: int, members: int, log=None,
        start=None, epoch_done=None, progress: bool = False):
    """The training loop: ``train_epoch(epoch) -> train loss``, ``validate(epoch) ->
    {"member_losses": (n,), ...}``; keeps each member's best weights in ``best``, stops
    early (:class:`EarlyStopping`), restores the best weights. Returns a summary dict.

    ``start``: the loop's state after an earlier run's last finished epoch
    (``{"epoch", "best", "best_epoch", "history"}``, as ``epoch_done`` receives it), to go
    on from; ``epoch_done(state)`` is called after every epoch, before ``log``.
    ``progress``: a tqdm bar over the epochs (shown on a terminal)."""
    from tqdm import tqdm

    stopper = EarlyStopping(patience, members)
    history, epoch = [], 0
    if start is not None:
        epoch, history = start["epoch"], list(start["history"])
        stopper.best, stopper.best_epoch = np.array(start["best"], dtype=float), np.array(start["best_epoch"], dtype=int)
        stopper.epoch = epoch
    bar = tqdm(total=max_epochs, initial=epoch, desc="epochs", unit="epoch", disable=None if progress else True)
    for epoch in range(epoch + 1, max_epochs + 1) if not stopper.done else ():
        start_time = time.perf_counter()
        train_loss = train_epoch(epoch)
        result = validate(epoch)
        improved = stopper.update(epoch, result["member_losses"])
        best.update(improved)
        record = {"epoch": epoch, "train_loss": train_loss,
                  "valid_loss": float(np.mean(result["member_losses"])),
                  "valid_member_losses": [float(x) for x in np.atleast_1d(result["member_losses"])],
                  **{k: float(v) for k, v in result.items() if k != "member_losses"},
                  "improved": [bool(x) for x in improved], "seconds": time.perf_counter() - start_time}
        history.append(record)
        if epoch_done is not None:
            epoch_done({"epoch": epoch, "best": stopper.best.tolist(), "best_epoch": stopper.best_epoch.tolist(),
                        "history": history})
        if log is not None:
            log(record)
        bar.update(1)
        bar.set_postfix(valid=f"{record['valid_loss']:.4f}")
        if stopper.done:
            break
    bar.close()
    best.restore()
    return {"epochs": epoch, "stopped_early": stopper.done, "best_epochs": stopper.best_epoch.tolist(),
            "best_valid_losses": stopper.best.tolist(), "history": history}


# --------------------------------------------------------------------------------------
# checkpoints
# --------------------------------------------------------------------------------------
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
    atomic_torch_save(params, path)


def atomic_torch_save(obj, path: str) -> None:
    """``torch.save`` through a temporary file and a rename: never half a file."""
    import torch

    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------------------
def seed_everything(seed: int) -> None:
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def build_algo(config, shape_meta, device):
    from robomimic.algo import algo_factory

    if config.algo_name == "bc":
        # a single policy trains as a one-member ensemble (same code path)
        from robomimic.config import config_factory

        ens = config_factory("bc_ensemble")
        with ens.values_unlocked():
            ens.update({k: v for k, v in json.loads(config.dump()).items() if k != "algo_name"})
            ens.algo.ensemble.n = 1
        config = ens
    from mv_bench.training.encoder import EncoderConfigError

    try:
        return algo_factory(config.algo_name, config, obs_key_shapes=shape_meta["all_shapes"],
                            ac_dim=shape_meta["ac_dim"], device=device)
    except EncoderConfigError as err:
        raise TrainError(str(err)) from None


def run_fingerprint(config, train_demos, valid_demos, patience: int) -> str:
    """What makes two runs the same run (a saved state of one continues the other): the
    full config (seed, dataset and output paths included), the demo split, the patience."""
    text = json.dumps({"config": json.loads(config.dump()), "train_demos": list(train_demos),
                       "valid_demos": list(valid_demos), "patience": patience}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class TrainState:
    """``DIR/resume.pth``: everything a run needs to go on after its last finished epoch
    as if it had not stopped: the stacked parameters, the optimizer's state, each member's
    best weights, the early-stopping counters and history, and every random generator
    (the members' shuffles, torch's, numpy's and Python's). Written atomically after
    every epoch; removed when the run has finished."""

    FILE = "resume.pth"

    def __init__(self, output: str, fingerprint: str, trainer, best: BestWeights):
        self.path = os.path.join(output, self.FILE)
        self.fingerprint, self.trainer, self.best = fingerprint, trainer, best

    def save(self, loop: dict) -> None:
        import torch

        t = self.trainer
        state = {"fingerprint": self.fingerprint, "loop": loop, "policy": t.policy.state_dict(),
                 "optimizer": t.optimizer.state_dict(), "best": self.best.state,
                 "generators": [g.get_state() for g in t.generators],
                 "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}}
        atomic_torch_save(state, self.path)

    def load(self) -> dict | None:
        """Restore the saved state into the trainer; returns the loop state (for
        :func:`fit`'s ``start``), or None when there is no saved state."""
        import torch

        if not os.path.exists(self.path):
            return None
        try:
            state = torch.load(self.path, map_location=self.trainer.device, weights_only=False)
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
        for g, g_state in zip(t.generators, state["generators"]):
            g.set_state(g_state)
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])
        return state["loop"]

    def remove(self) -> None:
        if os.path.exists(self.path):
            os.remove(self.path)


def train(config, dataset: str, output: str, seed: int, patience: int = DEFAULT_PATIENCE, demos=None,
          resample_demos: bool = False, device: str | None = None, log=print, resume: bool = False,
          progress: bool = False) -> dict:
    """Train; write ``output/{model_best.pth, config.json, log.jsonl, summary.json}``.
    Returns the summary (see module docstring).

    ``resume``: go on from ``output/resume.pth`` (:class:`TrainState`) where an earlier
    run of the same settings stopped, or return its summary if it finished; without it a
    run starts from scratch. ``progress``: a tqdm bar over the epochs."""
    import torch
    import robomimic.utils.file_utils as FileUtils
    import robomimic.utils.obs_utils as ObsUtils

    from mv_bench.compat import robomimic as compat
    from mv_bench.data.dataset import atomic_write_text
    from mv_bench.training.ensemble import member_seed

    compat.apply()
    check_dataset_file(dataset)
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
    if device is None:
        device = "cuda" if (config.train.cuda and torch.cuda.is_available()) else "cpu"
    try:
        device = torch.device(device)
    except RuntimeError:
        raise TrainError(f"--device {device!r} is not a torch device") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise TrainError("--device cuda: CUDA is not available here")

    fingerprint = run_fingerprint(config, train_demos, valid_demos, patience)
    summary_path = os.path.join(output, "summary.json")
    if resume and not os.path.exists(os.path.join(output, TrainState.FILE)) and os.path.exists(summary_path):
        with open(summary_path) as f:
            finished = json.load(f)
        if finished.get("fingerprint") == fingerprint and os.path.exists(finished.get("checkpoint", "")):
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
    log_path = os.path.join(output, "log.jsonl")
    log(f"{PROG}: {members} member(s), seed {seed}, {subset}: {len(train_demos)} train / {len(valid_demos)} "
        f"valid demos ({trainer.n_train} / {len(valid_split['actions'])} samples), batch {trainer.batch_size}, "
        f"{trainer.steps_per_epoch} steps/epoch, <= {config.train.num_epochs} epochs, patience {patience}, "
        f"device {device}" + (f", batching {algo.nets['policy'].resolved_batching()}" if members > 1 else "")
        + (f"; resumed after epoch {start['epoch']}" if start else ""))

    with open(log_path, "w") as log_file:
        for record in start["history"] if start else ():
            log_file.write(json.dumps(record) + "\n")
        def log_epoch(record):
            log_file.write(json.dumps(record) + "\n")
            log_file.flush()
            spread = f", spread {record['spread']:.4f}" if members > 1 else ""
            log(f"epoch {record['epoch']:4d}: train {record['train_loss']:.5f}, valid {record['valid_loss']:.5f}"
                f"{spread} ({record['seconds']:.1f} s){' *' if any(record['improved']) else ''}")

        result = fit(trainer.train_epoch, trainer.validate, best, config.train.num_epochs, patience, members,
                     log=log_epoch, start=start, epoch_done=saved.save, progress=progress)

    final = trainer.validate()
    summary = {
        "members": members, "seed": seed, "member_init_seeds": [member_seed(seed, m, 0) for m in range(members)],
        "member_shuffle_seeds": [member_seed(seed, m, 1) for m in range(members)],
        "demos": subset, "train_demos": list(train_demos), "valid_demos": list(valid_demos),
        "patience": patience, "epochs": result["epochs"], "stopped_early": result["stopped_early"],
        "best_epochs": result["best_epochs"], "best_valid_losses": result["best_valid_losses"],
        "valid_loss": float(np.mean(final["member_losses"])), "valid_ensemble_loss": final["ensemble_loss"],
        "valid_spread": final["spread"], "first_train_loss": result["history"][0]["train_loss"],
        "last_train_loss": result["history"][-1]["train_loss"], "dataset": os.path.abspath(dataset),
        "device": str(device) if device.type != "cuda" else f"cuda ({torch.cuda.get_device_name(device)})",
        "checkpoint": os.path.abspath(os.path.join(output, "model_best.pth")),
        "resumed_after_epoch": start["epoch"] if start else None, "fingerprint": fingerprint,
    }
    save_checkpoint(summary["checkpoint"], algo, config, env_meta, shape_meta, summary)
    atomic_write_text(summary_path, json.dumps(summary, indent=1))
    saved.remove()
    log(f"{PROG}: stopped after epoch {result['epochs']} ({'early' if result['stopped_early'] else 'max epochs'}), "
        f"best epochs {result['best_epochs']}; checkpoint {summary['checkpoint']}")
    return summary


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
              log=tqdm.write)  # lines above the epoch bar, not through it
    except TrainError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    return 0


def main(argv=None) -> int:
    """``mv-bench train`` (see module docstring); returns the exit code."""
    return run(parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
