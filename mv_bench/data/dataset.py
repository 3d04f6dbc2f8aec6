"""Demonstration datasets in robomimic's HDF5 layout.

Layout (what robomimic's scripts read)::

    data/                      attrs: total, env_args (JSON), mv_bench (JSON: camera, seeds)
      demo_<i>/                attrs: num_samples, model_file, base_pose, seed
        obs/<key>              every observation key of the task, one row per step
        next_obs/<key>
        actions                (T, action_dim) the clean (recorded) actions
        executed_actions       (T, action_dim) only with DART noise: the actions executed,
                               which replay the states (``actions`` do not, then)
        rewards, dones         (T,)
        states                 (T, state_dim) flattened sim state before each action,
                               the base joints included
    mask/<filter key>          demo names, as bytes

Filter keys: for each demo count N, ``N_demos`` holds the first N demos of one seeded
permutation (so smaller sets are subsets of larger ones), and ``N_demos_train`` /
``N_demos_valid`` an 80/20 split of those, by demo. (The paper holds out 20% of
*transitions*; robomimic's filter keys split demos, which keeps whole trajectories out
of training. See docs/data.md.)

Writing is atomic and resumable: every finished demo goes to its own small file in
``<out>.parts/`` (written under a temporary name, then renamed); ``finalize`` merges them
into ``<out>`` through a temporary file and a rename. An interrupted collection therefore
leaves no ``<out>`` and a ``.parts`` folder that ``DatasetWriter(..., resume=True)``
continues from; never a half-written dataset.
"""
from __future__ import annotations

import glob
import hashlib
import io
import json
import os
import shutil

import h5py
import numpy as np

from mv_bench.io import atomic_path, write_json

#: the default demo counts for filter keys: 25, 50, ..., 200 (the paper's grid)
DEMO_COUNTS = tuple(range(25, 201, 25))


class DatasetError(Exception):
    """A dataset that is not what mv_bench expects (message is one line)."""


def env_meta(env) -> dict:
    """robomimic's ``env_args`` for an mv_bench env: ``env_name``, ``type`` (1:
    robosuite) and the ``env_kwargs`` that rebuild it (robot, view, yaw range, controller,
    rates; ``base_yaws`` only for an env with a discrete yaw set), plus mv_bench's camera
    settings under ``camera``."""
    controller = env.robots[0].composite_controller_config
    meta = {
        "env_name": type(env).__name__,
        "type": 1,
        "env_version": _robosuite_version(),
        "env_kwargs": {
            "robots": "MVPanda",
            "view": env.view,
            "base_yaw_range": list(env.base_yaw_range) if env.base_yaw_range is not None else None,
            "controller_configs": _jsonable(controller),
            "control_freq": env.control_freq,
            "horizon": env.horizon,
            "reward_shaping": env.reward_shaping,
            "has_offscreen_renderer": True,
            "use_camera_obs": False,
        },
        "camera": _jsonable(env.camera_metadata()),
    }
    if getattr(env, "base_yaws", None) is not None:  # a training-view set (held-out-view studies)
        meta["env_kwargs"]["base_yaws"] = list(env.base_yaws)
    return meta


def _robosuite_version():
    import robosuite

    return robosuite.__version__


def _jsonable(value):
    return json.loads(json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def filter_keys(demo_names, counts, seed) -> dict:
    """Nested demo subsets and their 80/20 train/valid splits (see module docstring)."""
    order = [demo_names[i] for i in np.random.default_rng(seed).permutation(len(demo_names))]
    keys = {}
    for n in sorted(set(counts)):
        if n > len(order):
            continue
        subset = order[:n]
        n_valid = max(1, int(round(0.2 * n))) if n > 1 else 0
        keys[f"{n}_demos"] = subset
        keys[f"{n}_demos_train"] = subset[: n - n_valid]
        keys[f"{n}_demos_valid"] = subset[n - n_valid:]
    return keys


class DatasetWriter:
    """Writes demos for ``out`` into ``out.parts/`` and merges them on ``finalize``.

    Args:
        out: the dataset path (``.hdf5``).
        meta: ``env_meta(env)``.
        resume: continue an interrupted collection in ``out.parts/`` (its meta must
            match); otherwise an existing ``.parts`` folder is an error.
        append: ``out`` may exist (with the same env_args): ``finalize`` keeps its demos
            and adds the new ones after them (teleoperation sessions). Otherwise an
            existing ``out`` is an error.
    """

    def __init__(self, out: str, meta: dict, resume: bool = False, append: bool = False):
        self.out = out
        self.parts = out + ".parts"
        self.meta = meta
        self.append = append and os.path.exists(out)
        if os.path.exists(out) and not append:
            raise DatasetError(f"{out} exists; choose another path or remove it")
        if self.append:
            with h5py.File(out, "r") as f:
                existing = json.loads(f["data"].attrs["env_args"])
            if existing != _jsonable({k: v for k, v in meta.items() if k != "camera"}):
                raise DatasetError(f"{out} holds demos of other env settings ({existing.get('env_name')}, "
                                   f"{existing.get('env_kwargs', {}).get('view')}); cannot append")
        meta_path = os.path.join(self.parts, "meta.json")
        if os.path.isdir(self.parts):
            if not resume:
                raise DatasetError(f"{self.parts} holds an interrupted collection; pass --resume to continue it")
            with open(meta_path) as f:
                if json.load(f) != _jsonable(meta):
                    raise DatasetError(f"{self.parts} was collected with other settings; cannot resume it")
            for stale in glob.glob(os.path.join(self.parts, "*.tmp")):
                os.remove(stale)
        else:
            try:
                os.makedirs(self.parts)
                write_json(meta_path, _jsonable(meta))
            except OSError as err:
                folder = os.path.dirname(os.path.abspath(out))
                raise DatasetError(f"{out}: cannot write in {folder} ({err.strerror or err})") from None

    @property
    def existing_demos(self) -> int:
        """Demos already in ``out`` that ``finalize`` keeps (append mode), else 0."""
        if not self.append:
            return 0
        with h5py.File(self.out, "r") as f:
            return len([k for k in f["data"].keys() if k.startswith("demo_")])

    def remove_if_empty(self) -> None:
        """Drop the parts folder when it holds no demo (nothing to resume)."""
        if not self.done_attempts():
            shutil.rmtree(self.parts, ignore_errors=True)

    def done_attempts(self) -> list:
        """The attempt indices of the demos written so far, in order."""
        return sorted(int(os.path.basename(p)[5:-5]) for p in glob.glob(os.path.join(self.parts, "demo_*.hdf5")))

    def add(self, attempt: int, episode: dict) -> None:
        """Write one successful episode (``mv_bench.experts.run_episode``'s record),
        identified by its attempt index. The demo's HDF5 file is made in memory and then
        written as plain bytes, so a full disk is an OSError of that write (the part is not
        kept, the earlier ones are), never a half-closed HDF5 file; it is raised as a
        :class:`DatasetError`."""
        image = io.BytesIO()
        with h5py.File(image, "w") as f:
            _write_demo(f.create_group("demo"), episode)
        path = os.path.join(self.parts, f"demo_{attempt:07d}.hdf5")
        try:
            with atomic_path(path) as tmp:
                with open(tmp, "wb") as out:
                    out.write(image.getbuffer())
        except OSError as err:
            raise DatasetError(f"{path}: cannot write the demo ({err.strerror or err}); the {len(self.done_attempts())} "
                               f"demos before it are kept in {self.parts} for --resume") from None

    def _check_space(self, parts: list) -> None:
        """:class:`DatasetError` unless the output's folder has room for the merged file
        (the parts' size, and the existing file's when appending, plus 10 %): HDF5 must
        never meet a full disk mid-write. The parts stay for ``--resume``."""
        need = sum(os.path.getsize(p) for p in parts) + (os.path.getsize(self.out) if self.append else 0)
        need = int(need * 1.1) + (1 << 20)
        free = _free_bytes(os.path.dirname(os.path.abspath(self.out)))
        if free < need:
            raise DatasetError(f"{self.out}: not enough disk space to merge {len(parts)} demos ({need / 2**20:.1f} MB "
                               f"needed, {free / 2**20:.1f} MB free); they are kept in {self.parts} for --resume")

    def finalize(self, seed: int, counts=DEMO_COUNTS, extra_attrs=None) -> int:
        """Merge the parts into ``out`` (atomically), with filter keys; remove the parts.
        Returns the number of demos."""
        parts = sorted(glob.glob(os.path.join(self.parts, "demo_*.hdf5")))
        if not parts:
            raise DatasetError(f"no demos in {self.parts}")
        self._check_space(parts)
        with atomic_path(self.out) as tmp:
            if self.append:
                shutil.copyfile(self.out, tmp)
            with h5py.File(tmp, "a" if self.append else "w") as f:
                data = f.require_group("data")
                first = len([k for k in data.keys() if k.startswith("demo_")])
                for i, part in enumerate(parts):
                    with h5py.File(part, "r") as p:
                        p.copy("demo", data, name=f"demo_{first + i}")
                names = [f"demo_{i}" for i in range(first + len(parts))]
                data.attrs["total"] = sum(int(data[name].attrs["num_samples"]) for name in names)
                data.attrs["env_args"] = json.dumps({k: v for k, v in self.meta.items() if k != "camera"})
                data.attrs["mv_bench"] = json.dumps(dict(camera=self.meta["camera"], seed=seed, **(extra_attrs or {})))
                if "mask" in f:
                    del f["mask"]
                mask = f.create_group("mask")
                for key, demos in filter_keys(names, list(counts) + [len(names)], seed).items():
                    mask.create_dataset(key, data=np.array(demos, dtype="S"))
        shutil.rmtree(self.parts)
        return len(names)


def finished_collection(out: str, meta: dict, seed: int, counts, attrs: dict) -> dict | None:
    """What the dataset at ``out`` holds ({"demos", "steps", "failures"}) if it is the one
    :meth:`DatasetWriter.finalize` writes for these settings: ``meta`` (``env_meta``; the
    camera aside), the seed and filter-key ``counts``, and each of ``attrs`` among its
    ``mv_bench`` attributes (task, view, DART sigma); None if it is not, or cannot be read."""
    try:
        with h5py.File(out, "r") as f:
            data = f["data"]
            names = sorted((k for k in data.keys() if k.startswith("demo_")), key=lambda k: int(k[5:]))
            written = json.loads(data.attrs["mv_bench"])
            same = (json.loads(data.attrs["env_args"]) == _jsonable({k: v for k, v in meta.items() if k != "camera"})
                    and written.get("seed") == seed and all(written.get(k) == v for k, v in attrs.items())
                    and sorted(f["mask"].keys()) == sorted(filter_keys(names, list(counts) + [len(names)], seed)))
            return {"demos": len(names), "steps": int(data.attrs["total"]),
                    "failures": int(written.get("failures", 0))} if same else None
    except (OSError, KeyError, ValueError):
        return None


def _free_bytes(folder: str) -> int:
    stat = os.statvfs(folder)
    return stat.f_bavail * stat.f_frsize


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode() + a.tobytes())
    return h.hexdigest()[:16]


def episode_digests(path: str, demos: int | None = None) -> list:
    """Per demo, in order (``demo_0``, ``demo_1``, ...; the first ``demos`` only, when
    given): ``{"demo", "samples", "actions", "states"}``, the last two 16-hex-digit
    SHA-256 digests of the demo's ``actions`` (with ``executed_actions`` after them, when
    the demo has DART noise) and of its ``states``, dtype and shape included. Two
    collections agree bit for bit on a demo when its digests are equal."""
    out = []
    with h5py.File(path, "r") as f:
        names = sorted((k for k in f["data"].keys() if k.startswith("demo_")), key=lambda k: int(k[5:]))
        for name in names[:demos]:
            demo = f["data"][name]
            actions = [demo["actions"][()]] + ([demo["executed_actions"][()]] if "executed_actions" in demo else [])
            out.append({"demo": name, "samples": int(demo.attrs["num_samples"]), "actions": _digest(*actions),
                        "states": _digest(demo["states"][()])})
    return out


def _write_demo(group, episode: dict) -> None:
    T = len(episode["actions"])
    group.attrs["num_samples"] = T
    group.attrs["model_file"] = episode["model_file"]
    group.attrs["base_pose"] = np.asarray(episode["base_pose"], dtype=np.float64)
    group.attrs["seed"] = int(episode.get("seed", -1))
    actions = np.asarray(episode["actions"], dtype=np.float64)
    group.create_dataset("actions", data=actions)
    executed = np.asarray(episode.get("executed_actions", actions), dtype=np.float64)
    if not np.array_equal(executed, actions):
        group.create_dataset("executed_actions", data=executed)
    group.create_dataset("rewards", data=np.asarray(episode["rewards"], dtype=np.float64))
    group.create_dataset("dones", data=np.asarray(episode["dones"], dtype=np.int64))
    group.create_dataset("states", data=np.asarray(episode["states"], dtype=np.float64))
    for which in ("obs", "next_obs"):
        obs_group = group.create_group(which)
        for key in episode[which][0]:
            stacked = np.stack([np.asarray(o[key]) for o in episode[which]])
            # images (T, H, W, C) compress well with lzf, one chunk per step
            kwargs = {"compression": "lzf", "chunks": (1,) + stacked.shape[1:]} if stacked.ndim == 4 else {}
            obs_group.create_dataset(key, data=stacked, **kwargs)
