"""Export an mv_bench dataset (robomimic HDF5) to LeRobot's dataset format, codebase v3.0.

Written with pyarrow and PyAV only (LeRobot itself needs Python >= 3.12 and numpy 2)::

    meta/info.json                          codebase_version "v3.0", fps, features, totals
    meta/stats.json                         dataset statistics per feature (mv_bench.export.stats)
    meta/tasks.parquet                      one row per task: index ``task`` (the instruction),
                                            column ``task_index``
    meta/episodes/chunk-000/file-000.parquet  one row per episode: where its rows and video
                                            frames are, its statistics, and mv_bench's
                                            per-episode metadata (camera, base pose, seed)
    data/chunk-CCC/file-FFF.parquet         one row per frame, one row group per episode
    videos/observation.images.basecam/chunk-CCC/file-FFF.mp4   the episodes' RGB frames,
                                            one after another

Files roll over at LeRobot's sizes (data 100 MB, video 200 MB; 1000 files per chunk).

Features (frame t of an episode; names in ``info.json``):

* ``observation.images.basecam``: video (48, 64, 3) RGB, H.264 4:4:4 (mv_bench.export.video:
  at most ``RGB_ROUND_TRIP_ERROR`` per channel from the HDF5's ``obs/basecam_image``).
* ``observation.depth.basecam``: float32 (48, 64, 1), metres along the optical axis, the
  HDF5's ``obs/basecam_depth`` bit for bit (parquet is lossless).
* ``observation.state``: float32 (13,): ``robot0_base_to_eef_pos`` (3, metres, base frame),
  ``robot0_base_to_eef_quat`` (4, xyzw, base frame), ``robot0_gripper_qpos_history`` (6,
  metres: both fingers now, one and two steps ago), each cast to float32.
* ``action``: float32 (D,), the clean expert actions (``actions``), cast to float32.
* ``next.reward`` float32, ``next.done`` bool (the HDF5's ``rewards``, ``dones``);
  ``next.success`` bool: true on the last frame (mv_bench keeps only successful demos, and
  an episode ends once its success has held).
* ``timestamp`` float32 = frame_index / fps (seconds), ``frame_index``, ``episode_index``
  (the order of ``demo_<i>`` in the file), ``index`` (global frame), ``task_index``.

Per-episode columns of ``meta/episodes`` beside LeRobot's: ``mv_bench/demo`` (the HDF5
group), ``mv_bench/seed``, ``mv_bench/base_pose`` (x, y, z metres, yaw radians of the
base in the world), ``mv_bench/camera_intrinsics`` (3x3 K, row-major, pixels),
``mv_bench/T_base_camera`` and ``mv_bench/T_world_camera`` (4x4 row-major camera poses
in the base and world frames, MuJoCo camera axes: x right, y up, looking along -z),
``mv_bench/depth_near`` and ``mv_bench/depth_far`` (metres).

The export streams: one episode at a time is in memory, so memory does not grow with the
number of episodes. It writes into a temporary folder beside ``out`` and renames it when
complete; an existing ``out`` is never touched.
"""
from __future__ import annotations

import json
import os
import shutil

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from mv_bench.export import lerobot_meta as M
from mv_bench.export import stats as S
from mv_bench.export.lerobot_meta import DATA_FILE_MB, VIDEO_FILE_MB
from mv_bench.export.video import RGB_ROUND_TRIP_ERROR, VideoWriter, probe


IMAGE_KEY = "observation.images.basecam"
DEPTH_KEY = "observation.depth.basecam"
STATE_KEY = "observation.state"
ACTION_KEY = "action"

#: the HDF5 observation keys concatenated into ``observation.state``, with their axis names
STATE_PARTS = (
    ("robot0_base_to_eef_pos", ("eef_pos_x", "eef_pos_y", "eef_pos_z")),
    ("robot0_base_to_eef_quat", ("eef_quat_x", "eef_quat_y", "eef_quat_z", "eef_quat_w")),
    ("robot0_gripper_qpos_history", ("finger1_t0", "finger2_t0", "finger1_t-1", "finger2_t-1",
                                     "finger1_t-2", "finger2_t-2")),  # the gripper's two finger joints
)
#: action axis names by action size: OSC_POSE deltas in the base frame (metres and radians,
#: scaled to [-1, 1]) then the gripper (-1 open, +1 closed); OSC_POSITION without rotation
ACTION_NAMES = {
    7: ("delta_x", "delta_y", "delta_z", "delta_rx", "delta_ry", "delta_rz", "gripper"),
    4: ("delta_x", "delta_y", "delta_z", "gripper"),
}
#: the instruction LeRobot stores as each task's ``task`` string, by robosuite env name
INSTRUCTIONS = {
    "MVLift": "lift the red block",
    "MVStack": "stack the blue block on the green block",
    "MVPickAndInsert": "insert the peg into the hole",
    "MVDoor": "open the door",
    "MVDrawer": "open the drawer",
}


class ExportError(Exception):
    """An input or output the export cannot use (message is one line)."""


def _open_dataset(path: str):
    """The HDF5 file, its demo names in order, env_args and mv_bench attributes."""
    if not os.path.isfile(path):
        raise ExportError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise ExportError(f"{path} is not an HDF5 file")
    f = h5py.File(path, "r")
    data = f.get("data")
    if not isinstance(data, h5py.Group) or "env_args" not in data.attrs or "mv_bench" not in data.attrs:
        f.close()
        raise ExportError(f"{path} is not an mv_bench dataset (no data/ group with env_args and mv_bench attributes)")
    demos = sorted((k for k in data.keys() if k.startswith("demo_")), key=lambda k: int(k[5:]))
    if not demos:
        f.close()
        raise ExportError(f"{path} holds no demos")
    needed = ["basecam_image", "basecam_depth"] + [key for key, _ in STATE_PARTS]
    missing = [k for k in needed if f"obs/{k}" not in data[demos[0]]]
    if missing or "actions" not in data[demos[0]]:
        f.close()
        raise ExportError(f"{path} is not an mv_bench dataset: {demos[0]} lacks {', '.join(missing) or 'actions'}")
    return f, demos, json.loads(data.attrs["env_args"]), json.loads(data.attrs["mv_bench"])


def _state(demo) -> np.ndarray:
    return np.concatenate([demo["obs"][key][:].astype(np.float32) for key, _ in STATE_PARTS], axis=1)


def _ranges(f, demos):
    """A cheap first pass over the low-dimensional arrays: each one's (min, max) per axis,
    and the episode lengths (for the quantile histograms' ranges)."""
    lows, highs, lengths = {}, {}, []
    for name in demos:
        demo = f["data"][name]
        lengths.append(int(demo["actions"].shape[0]))
        for key, rows in ((STATE_KEY, _state(demo)), (ACTION_KEY, demo["actions"][:].astype(np.float32)),
                          ("next.reward", demo["rewards"][:].astype(np.float32)[:, None])):
            rows = rows.astype(np.float64)
            lows[key] = np.minimum(lows.get(key, np.inf), rows.min(axis=0))
            highs[key] = np.maximum(highs.get(key, -np.inf), rows.max(axis=0))
    return lows, highs, lengths


def _features(fps, image_shape, depth_shape, action_dim) -> dict:
    action_names = ACTION_NAMES.get(action_dim, tuple(f"action_{i}" for i in range(action_dim)))
    state_names = [n for _, names in STATE_PARTS for n in names]
    return {
        IMAGE_KEY: {"dtype": "video", "shape": list(image_shape), "names": ["height", "width", "channels"],
                    "info": None},
        DEPTH_KEY: {"dtype": "float32", "shape": list(depth_shape), "names": ["height", "width", "channels"]},
        STATE_KEY: {"dtype": "float32", "shape": [len(state_names)], "names": state_names},
        ACTION_KEY: {"dtype": "float32", "shape": [action_dim], "names": list(action_names)},
        "next.reward": {"dtype": "float32", "shape": [1], "names": None},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
        "next.success": {"dtype": "bool", "shape": [1], "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }


def _hf_feature(ft: dict) -> dict:
    """The Hugging Face ``datasets`` feature (as its JSON) that LeRobot builds for ``ft``."""
    if tuple(ft["shape"]) == (1,):
        return {"dtype": ft["dtype"], "_type": "Value"}
    if len(ft["shape"]) == 1:
        return {"feature": {"dtype": ft["dtype"], "_type": "Value"}, "length": ft["shape"][0], "_type": "List"}
    return {"shape": list(ft["shape"]), "dtype": ft["dtype"], "_type": f"Array{len(ft['shape'])}D"}


def _data_schema(features: dict):
    arrow = {"float32": pa.float32(), "int64": pa.int64(), "bool": pa.bool_()}
    fields = []
    for key, ft in features.items():
        if ft["dtype"] == "video":
            continue
        base = arrow[ft["dtype"]]
        if tuple(ft["shape"]) == (1,):
            fields.append(pa.field(key, base))
        elif len(ft["shape"]) == 1:
            fields.append(pa.field(key, pa.list_(base, ft["shape"][0])))
        else:  # an ArrayND's storage: nested variable-size lists
            t = base
            for _ in ft["shape"]:
                t = pa.list_(t)
            fields.append(pa.field(key, t))
    hf = {"info": {"features": {k: _hf_feature(ft) for k, ft in features.items() if ft["dtype"] != "video"}}}
    return pa.schema(fields, metadata={"huggingface": json.dumps(hf)})


def _nested(array: np.ndarray):
    """(N, ...) array -> nested arrow lists (N rows of ndim-1 levels), without copying rows
    into Python."""
    out = pa.array(np.ascontiguousarray(array).reshape(-1))
    for size in reversed(array.shape[1:]):
        count = len(out) // size
        out = pa.ListArray.from_arrays(pa.array(np.arange(count + 1, dtype=np.int32) * size), out)
    return out


def _frame_table(schema, columns: dict):
    arrays = []
    for field in schema:
        value = columns[field.name]
        if pa.types.is_fixed_size_list(field.type):
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(value.reshape(-1)), field.type.list_size))
        elif pa.types.is_list(field.type):
            arrays.append(_nested(value))
        else:
            arrays.append(pa.array(value, type=field.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def export_lerobot(dataset: str, out: str, repo_id: str | None = None, progress: bool = True) -> dict:
    """Write ``dataset`` (an mv_bench HDF5 file) as a LeRobot v3.0 dataset in the new
    folder ``out``. Returns a summary: ``episodes``, ``frames``, ``out``, ``repo_id``."""
    out = os.path.abspath(out)
    if os.path.exists(out):
        raise ExportError(f"{out} exists; choose another --out or remove it")
    f, demos, env_args, mv_meta = _open_dataset(dataset)
    tmp = os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.tmp-{os.getpid()}")
    try:
        os.makedirs(os.path.dirname(out), exist_ok=True)
        os.makedirs(tmp)
    except OSError as err:
        f.close()
        raise ExportError(f"--out {out}: cannot write there ({err.strerror or err})") from None
    try:
        summary = _export(f, demos, env_args, mv_meta, tmp, progress)
        if os.path.exists(out):
            raise ExportError(f"{out} appeared during the export; the export is left in {tmp}")
        os.rename(tmp, out)
    except BaseException:
        f.close()
        if os.path.isdir(tmp) and not os.path.exists(out):
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    f.close()
    summary.update(out=out, repo_id=repo_id or f"mv_bench/{os.path.basename(out)}")
    return summary


def _running_stats(lows: dict, highs: dict, lengths: list, fps: int, depth_far: float) -> dict:
    """The dataset's statistics accumulators, one per feature, over the value ranges of
    :func:`_ranges` (histogram bounds; ``depth_far`` metres for depth)."""
    total, n = sum(lengths), len(lengths)
    return {
        IMAGE_KEY: S.RunningStats(None, None, integers=True),
        DEPTH_KEY: S.RunningStats([0.0], [depth_far]),
        STATE_KEY: S.RunningStats(lows[STATE_KEY], highs[STATE_KEY]),
        ACTION_KEY: S.RunningStats(lows[ACTION_KEY], highs[ACTION_KEY]),
        "next.reward": S.RunningStats(lows["next.reward"], highs["next.reward"]),
        "next.done": S.RunningStats([0.0], [1.0], bins=2),
        "next.success": S.RunningStats([0.0], [1.0], bins=2),
        "timestamp": S.RunningStats([0.0], [max(lengths) / fps]),
        "frame_index": S.RunningStats([0.0], [float(max(lengths))], bins=max(lengths)),
        "episode_index": S.RunningStats([0.0], [float(n)], bins=n),
        "index": S.RunningStats([0.0], [float(total)], bins=min(total, 1 << 16)),
        "task_index": S.RunningStats([0.0], [1.0], bins=1),
    }


def _episode_columns(demo, T: int, fps: int, episode_index: int, index: int) -> dict:
    """Episode ``episode_index``'s per-frame columns (every feature but the video), its
    first frame being the dataset's frame ``index``."""
    dones = demo["dones"][:].astype(bool) if "dones" in demo else np.arange(T) == T - 1
    return {
        DEPTH_KEY: demo["obs/basecam_depth"][:].astype(np.float32, copy=False),
        STATE_KEY: _state(demo),
        ACTION_KEY: demo["actions"][:].astype(np.float32),
        "next.reward": demo["rewards"][:].astype(np.float32),
        "next.done": dones,
        "next.success": np.arange(T) == T - 1,
        "timestamp": (np.arange(T) / fps).astype(np.float32),
        "frame_index": np.arange(T, dtype=np.int64),
        "episode_index": np.full(T, episode_index, dtype=np.int64),
        "index": np.arange(index, index + T, dtype=np.int64),
        "task_index": np.zeros(T, dtype=np.int64),
    }


def _episode_stats(images, columns: dict, T: int, depth_far: float, running: dict) -> dict:
    """The episode's statistics per feature (images and depth from per-episode histograms),
    each merged into the dataset's accumulators ``running``."""
    image_stats, depth_stats = S.RunningStats(None, None, integers=True), S.RunningStats([0.0], [depth_far])
    image_stats.update(images.reshape(-1, images.shape[-1]))
    depth = columns[DEPTH_KEY]
    depth_stats.update(depth.reshape(-1, depth.shape[-1]))
    per_episode = {IMAGE_KEY: S.as_image_stats(image_stats.result(), 255.0),
                   DEPTH_KEY: S.as_image_stats(depth_stats.result())}
    per_episode[IMAGE_KEY]["count"] = per_episode[DEPTH_KEY]["count"] = np.array([T])
    running[IMAGE_KEY].merge(image_stats)
    running[DEPTH_KEY].merge(depth_stats)
    for key, value in columns.items():
        if key != DEPTH_KEY:
            rows = value.reshape(T, -1).astype(np.float64)
            running[key].update(rows)
            per_episode[key] = S.exact_stats(rows)
    return per_episode


class _Files:
    """The data parquet and video files being written, each rolling over to the next file
    past its size (:data:`DATA_FILE_MB`, :data:`VIDEO_FILE_MB`, read when made: tests
    lower them)."""

    def __init__(self, root: str, schema, fps: int, image_shape):
        self.root, self.schema, self.fps, self.image_shape = root, schema, fps, image_shape
        self.rolling = {"data": M.Rolling(DATA_FILE_MB), "video": M.Rolling(VIDEO_FILE_MB)}
        self.writer = self.video = None

    def write_data(self, columns: dict) -> None:
        """The episode's frames as one row group, in a new file past the size limit."""
        data = self.rolling["data"]
        if self.writer is not None and os.path.getsize(self.writer.where) >= data.limit:
            self.writer.close()
            self.writer = None
            data.advance()
        if self.writer is None:
            path = os.path.join(self.root, M.DATA_PATH.format(chunk_index=data.chunk, file_index=data.file))
            os.makedirs(os.path.dirname(path), exist_ok=True)
            self.writer = pq.ParquetWriter(path, self.schema, use_dictionary=False, compression="zstd")
        self.writer.write_table(_frame_table(self.schema, columns))

    def write_video(self, images) -> float:
        """The episode's frames after the file's earlier ones; returns their first timestamp (s)."""
        video = self.rolling["video"]
        if self.video is not None and self.video.size_bytes() >= video.limit:
            self.video.close()
            self.video = None
            video.advance()
        if self.video is None:
            path = os.path.join(self.root, M.VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=video.chunk,
                                                              file_index=video.file))
            os.makedirs(os.path.dirname(path), exist_ok=True)
            self.video = VideoWriter(path, self.fps, self.image_shape[1], self.image_shape[0])
        return self.video.append(images)

    def close(self) -> None:
        for handle in (self.writer, self.video):
            if handle is not None:
                handle.close()


def _export(f, demos, env_args, mv_meta, root, progress) -> dict:
    camera = mv_meta.get("camera", {})
    env_kwargs = env_args.get("env_kwargs", {})
    fps = int(env_kwargs.get("control_freq", 10))
    first = f["data"][demos[0]]
    image_shape = first["obs/basecam_image"].shape[1:]
    features = _features(fps, image_shape, first["obs/basecam_depth"].shape[1:], first["actions"].shape[1])
    task = INSTRUCTIONS.get(env_args.get("env_name"), f"complete the {mv_meta.get('task', 'task')} task")
    lows, highs, lengths = _ranges(f, demos)
    total = sum(lengths)
    depth_far = float(camera.get("depth_far", 1.0))
    running = _running_stats(lows, highs, lengths, fps, depth_far)
    files = _Files(root, _data_schema(features), fps, image_shape)
    episodes = M.EpisodeRows(os.path.join(root, M.EPISODES_PATH))
    index = 0
    try:
        for episode_index, name in enumerate(tqdm(demos, desc="export lerobot", unit="episode",
                                                  disable=not progress)):
            demo, T = f["data"][name], lengths[episode_index]
            images = demo["obs/basecam_image"][:]
            columns = _episode_columns(demo, T, fps, episode_index, index)
            files.write_data(columns)
            start = files.write_video(images)
            per_episode = _episode_stats(images, columns, T, depth_far, running)
            episodes.append(M.episode_row(episode_index, name, demo, task, T, index, fps, files.rolling, start,
                                          per_episode, camera, IMAGE_KEY))
            index += T
    finally:
        files.close()
        episodes.close()
    features[IMAGE_KEY]["info"] = probe(os.path.join(root, M.VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0,
                                                                              file_index=0)))
    stats = {}
    for key, acc in running.items():
        result = acc.result()
        if key in (IMAGE_KEY, DEPTH_KEY):  # LeRobot counts an image feature's frames, not pixels
            result = S.as_image_stats(result, 255.0 if key == IMAGE_KEY else 1.0)
            result["count"] = np.array([total])
        stats[key] = S.to_json(result)
    info = {
        "codebase_version": M.CODEBASE_VERSION, "robot_type": env_kwargs.get("robots", "MVPanda"),
        "total_episodes": len(demos), "total_frames": total, "total_tasks": 1, "chunks_size": M.CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB, "video_files_size_in_mb": VIDEO_FILE_MB, "fps": fps,
        "splits": {"train": f"0:{len(demos)}"}, "data_path": M.DATA_PATH, "video_path": M.VIDEO_PATH,
        "features": features,
    }
    M.write_meta(root, info, stats, [task])
    return {"episodes": len(demos), "frames": total, "image_error_bound": RGB_ROUND_TRIP_ERROR}


