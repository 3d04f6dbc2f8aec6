"""``mv-bench train``'s data: the demo split, the whole split loaded into memory, network inputs.

The observation keys the config names are loaded for the chosen demos (raw dataset
dtypes) and processed per batch as robomimic processes them.
"""
from __future__ import annotations

import os

import numpy as np

from mv_bench.training.config import TrainError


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


def _read(dataset: str, group, key: str, demo: str) -> np.ndarray:
    try:
        return group[key][()]
    except OSError as err:  # a truncated or corrupt file
        raise TrainError(f"dataset {dataset}: data/{demo}/{key} cannot be read ({str(err).splitlines()[0]})") from None


def load_split(dataset: str, demos, obs_keys) -> dict:
    """{"obs": {key: tensor (N, ...)}, "actions": float tensor (N, A)}, raw dataset dtypes;
    :class:`TrainError` for a demo with no samples, a non-finite value or data that cannot
    be read."""
    import h5py
    import torch

    obs = {k: [] for k in obs_keys}
    actions = []
    with h5py.File(dataset, "r") as f:
        for demo in demos:
            group = f["data"][demo]
            arrays = {f"obs/{k}": _read(dataset, group["obs"], k, demo) for k in obs_keys}
            arrays["actions"] = _read(dataset, group, "actions", demo)
            for name, array in arrays.items():
                if len(array) == 0:
                    raise TrainError(f"dataset {dataset}: data/{demo} holds no samples")
                if array.dtype.kind == "f" and not np.isfinite(array).all():
                    raise TrainError(f"dataset {dataset}: data/{demo}/{name} has "
                                     f"{array.size - np.count_nonzero(np.isfinite(array))} non-finite (NaN or inf) "
                                     "entries (mv-bench validate lists every defect)")
            for k in obs_keys:
                obs[k].append(arrays[f"obs/{k}"])
            actions.append(arrays["actions"])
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
