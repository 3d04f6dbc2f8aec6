"""Check a dataset against mv_bench's robomimic layout (``mv_bench.data.dataset``).

``validate(path)`` returns a report: the defects found (empty when the file is good) and
a few facts. It checks that the file is HDF5 and readable, that ``env_args`` parses and
names an mv_bench task, every demo's keys, shapes, dtypes, counts and finite values against
the env that ``env_args`` builds (a demo with no samples, a NaN or an inf is a defect), the
filter keys (nested subsets, disjoint train/valid), and replays the first demos without
defects from their first state through their actions. Every defect found is reported,
not only the first.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import h5py
import numpy as np

from mv_bench.data.dataset import DatasetError

#: largest state difference (max abs over the flattened state) accepted in replay
REPLAY_TOLERANCE = 1e-5


@dataclass
class Report:
    path: str
    defects: list = field(default_factory=list)
    facts: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.defects

    def text(self) -> str:
        lines = [f"{self.path}: {'OK' if self.ok else f'{len(self.defects)} defect(s)'}"]
        lines += [f"  {k}: {v}" for k, v in self.facts.items()]
        lines += [f"  DEFECT: {d}" for d in self.defects]
        return "\n".join(lines)


def open_dataset(path: str) -> h5py.File:
    """Open an mv_bench/robomimic dataset for reading, with one-line errors for a missing
    file, a file that is not HDF5, and a truncated or corrupt one."""
    if not os.path.exists(path):
        raise DatasetError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise DatasetError(f"{path}: not an HDF5 file")
    try:
        f = h5py.File(path, "r")
        list(f.keys())
        return f
    except OSError as err:
        raise DatasetError(f"{path}: cannot read the HDF5 file (truncated or corrupt: {str(err).splitlines()[0]})")


def read_env_meta(f, path="dataset") -> dict:
    """``env_args`` of an open dataset, checked to name an mv_bench task."""
    from mv_bench.tasks import TASKS

    if "data" not in f or "env_args" not in f["data"].attrs:
        raise DatasetError(f"{path}: no data/env_args: not a robomimic dataset")
    try:
        meta = json.loads(f["data"].attrs["env_args"])
    except (TypeError, ValueError):
        raise DatasetError(f"{path}: data/env_args is not valid JSON")
    name = meta.get("env_name")
    if name not in TASKS.values():
        raise DatasetError(f"{path}: a dataset of env {name!r}, not of an mv_bench task ({', '.join(sorted(TASKS.values()))})")
    return meta


def validate(path: str, replay_demos: int = 2) -> Report:
    """Validate ``path``; raises ``DatasetError`` when the file cannot be read as an
    mv_bench dataset at all, and returns a report of defects otherwise."""
    import robosuite

    import mv_bench  # noqa: F401

    report = Report(path)
    with open_dataset(path) as f:
        meta = read_env_meta(f, path)
        data = f["data"]
        demos = sorted((k for k in data.keys() if k.startswith("demo_")), key=lambda k: int(k[5:]))
        report.facts.update(env=meta["env_name"], view=meta["env_kwargs"].get("view"), demos=len(demos))
        if not demos:
            report.defects.append("no demos under data/")
            return report
        try:
            env = robosuite.make(meta["env_name"], **meta["env_kwargs"])
        except Exception as err:  # the env_kwargs are the dataset's: report, don't crash
            report.defects.append(f"env_args do not build the env: {type(err).__name__}: {err}")
            return report
        spec = env.reset()
        state_dim = env.sim.get_state().flatten().shape[0]
        total, readable = 0, []
        for name in demos:
            before = len(report.defects)
            try:
                total += _check_demo(data[name], name, spec, env.action_dim, state_dim, report.defects)
            except OSError as err:  # a truncated or corrupt file: this demo's data cannot be read
                report.defects.append(f"{name}: cannot be read ({str(err).splitlines()[0]})")
            if len(report.defects) == before:
                readable.append(name)
        if data.attrs.get("total") != total:
            report.defects.append(f"data.attrs['total'] = {data.attrs.get('total')} but the demos hold {total} samples")
        report.facts["samples"] = total
        _check_filter_keys(f, demos, report)
        # replay the first demos without defects: a defect (a NaN action, a wrong shape) is reported already
        drifts = {name: _replay(env, data[name]) for name in readable[:replay_demos]}
        report.facts["replay drift"] = ", ".join(f"{n} {d:.1e}" for n, d in drifts.items()) or "none replayed"
        for name, drift in drifts.items():
            if drift > REPLAY_TOLERANCE:
                report.defects.append(f"{name}: replaying its actions drifts {drift:.2e} from its states (> {REPLAY_TOLERANCE})")
        env.close()
    return report


def _non_finite(ds) -> int:
    """How many entries of a floating-point dataset are NaN or infinite (0 for others)."""
    if ds.dtype.kind != "f":
        return 0
    return int(np.size(ds) - np.count_nonzero(np.isfinite(ds[()])))


def _check_demo(group, name, spec, action_dim, state_dim, defects) -> int:
    T = int(group.attrs.get("num_samples", -1))
    for attr in ("num_samples", "model_file"):
        if attr not in group.attrs:
            defects.append(f"{name}: missing attribute {attr}")
    if T == 0:
        defects.append(f"{name}: holds no samples")
    expected = {"actions": (T, action_dim), "rewards": (T,), "dones": (T,), "states": (T, state_dim)}
    if "executed_actions" in group:
        expected["executed_actions"] = (T, action_dim)
    for key, shape in expected.items():
        if key not in group:
            defects.append(f"{name}: missing {key}")
            continue
        if group[key].shape != shape:
            defects.append(f"{name}/{key}: shape {group[key].shape}, expected {shape}")
        if bad := _non_finite(group[key]):
            defects.append(f"{name}/{key}: {bad} non-finite (NaN or inf) entries")
    for which in ("obs", "next_obs"):
        if which not in group:
            defects.append(f"{name}: missing {which}/")
            continue
        for key, value in spec.items():
            value = np.asarray(value)
            if key not in group[which]:
                defects.append(f"{name}/{which}: missing key {key}")
                continue
            ds = group[which][key]
            if ds.shape != (T,) + value.shape:
                defects.append(f"{name}/{which}/{key}: shape {ds.shape}, expected {(T,) + value.shape}")
            if ds.dtype != value.dtype:
                defects.append(f"{name}/{which}/{key}: dtype {ds.dtype}, expected {value.dtype}")
            elif bad := _non_finite(ds):
                defects.append(f"{name}/{which}/{key}: {bad} non-finite (NaN or inf) entries")
    return max(T, 0)


def _check_filter_keys(f, demos, report) -> None:
    if "mask" not in f:
        report.defects.append("no filter keys (mask/)")
        return
    mask = {k: [d.decode() for d in np.asarray(f["mask"][k])] for k in f["mask"]}
    report.facts["filter keys"] = ", ".join(sorted(mask, key=lambda k: (int(k.split("_")[0]), k)))
    known = set(demos)
    for key, names in mask.items():
        if not set(names) <= known:
            report.defects.append(f"mask/{key} names demos that do not exist: {sorted(set(names) - known)[:3]}")
    counts = sorted(int(k.split("_")[0]) for k in mask if k.endswith("_demos"))
    for small, large in zip(counts, counts[1:]):
        if not set(mask[f"{small}_demos"]) <= set(mask[f"{large}_demos"]):
            report.defects.append(f"mask/{small}_demos is not a subset of mask/{large}_demos")
    for n in counts:
        train, valid = set(mask.get(f"{n}_demos_train", [])), set(mask.get(f"{n}_demos_valid", []))
        if train & valid or train | valid != set(mask[f"{n}_demos"]) or len(mask[f"{n}_demos"]) != n:
            report.defects.append(f"mask/{n}_demos_train/_valid do not split mask/{n}_demos ({n} demos)")


def _replay(env, group) -> float:
    """Max state drift replaying a demo's executed actions from its first state."""
    from mv_bench.data.replay import resync_controllers

    states = np.asarray(group["states"])
    actions = np.asarray(group["executed_actions"] if "executed_actions" in group else group["actions"])
    env.reset()
    env.sim.set_state_from_flattened(states[0])
    env.sim.forward()
    resync_controllers(env)
    drift = 0.0
    for t in range(len(actions) - 1):
        env.step(actions[t])
        drift = max(drift, float(np.abs(env.sim.get_state().flatten() - states[t + 1]).max()))
    return drift
