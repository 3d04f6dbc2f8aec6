"""The LeRobot v3.0 layout an export writes (its paths, file sizes and chunks) and its
``meta/`` files: ``info.json``, ``stats.json``, ``tasks.parquet`` and the rows of
``meta/episodes`` (see :mod:`mv_bench.export.lerobot` for what each holds)."""
from __future__ import annotations

import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from mv_bench.export import stats as S

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"


class Rolling:
    """Chunk/file indices of a sequence of files that roll over at ``limit_mb``."""

    def __init__(self, limit_mb: float):
        self.limit = int(limit_mb * 1024 * 1024)
        self.chunk, self.file = 0, 0

    def advance(self):
        self.file += 1
        if self.file >= CHUNKS_SIZE:
            self.chunk, self.file = self.chunk + 1, 0


def write_tasks(path: str, tasks: list) -> None:
    """``meta/tasks.parquet`` as pandas writes a frame indexed by ``task`` (LeRobot reads it
    with pandas), without needing pandas."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table({"task_index": pa.array(range(len(tasks)), type=pa.int64()), "task": pa.array(tasks)})
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), path)


def world_from_base(base_pose) -> np.ndarray:
    x, y, z, yaw = (float(v) for v in base_pose[:4])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, z], [0, 0, 0, 1]], dtype=np.float64)


def episode_row(episode_index: int, name: str, demo, task: str, T: int, index: int, fps: int, files: dict,
                video_start: float, per_episode: dict, camera: dict, image_key: str) -> dict:
    """Episode ``episode_index``'s row of ``meta/episodes``: its length, where its frames
    are (``files``: {"data": Rolling, "video": Rolling}; the video from ``video_start``
    seconds), its statistics ``per_episode`` ({feature: stats}) and mv_bench's columns
    (the HDF5 group ``name``, seed, base pose, camera intrinsics and poses, depth range)."""
    row = {
        "episode_index": episode_index, "tasks": [task], "length": T,
        "data/chunk_index": files["data"].chunk, "data/file_index": files["data"].file,
        "dataset_from_index": index, "dataset_to_index": index + T,
        f"videos/{image_key}/chunk_index": files["video"].chunk, f"videos/{image_key}/file_index": files["video"].file,
        f"videos/{image_key}/from_timestamp": video_start, f"videos/{image_key}/to_timestamp": video_start + T / fps,
        "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
    }
    for key, st in per_episode.items():
        for stat, value in S.to_json(st).items():
            row[f"stats/{key}/{stat}"] = value
    K = camera.get("intrinsics")
    T_base_camera = np.asarray(camera.get("T_base_camera", np.eye(4)), dtype=np.float64)
    base_pose = np.asarray(demo.attrs.get("base_pose", np.zeros(4)), dtype=np.float64)
    row.update({
        "mv_bench/demo": name,
        "mv_bench/seed": int(demo.attrs.get("seed", -1)),
        "mv_bench/base_pose": base_pose.tolist(),
        "mv_bench/camera_intrinsics": np.asarray(K, dtype=np.float64).reshape(-1).tolist() if K else [],
        "mv_bench/T_base_camera": T_base_camera.reshape(-1).tolist(),
        "mv_bench/T_world_camera": (world_from_base(base_pose) @ T_base_camera).reshape(-1).tolist(),
        "mv_bench/depth_near": float(camera.get("depth_near", float("nan"))),
        "mv_bench/depth_far": float(camera.get("depth_far", float("nan"))),
    })
    return row


def write_meta(root: str, info: dict, stats: dict, tasks: list) -> None:
    """``meta/info.json`` (``info``), ``meta/stats.json`` (``stats``) and ``meta/tasks.parquet``."""
    os.makedirs(os.path.join(root, "meta"), exist_ok=True)
    with open(os.path.join(root, "meta", "info.json"), "w") as fh:
        json.dump(info, fh, indent=4)
    with open(os.path.join(root, "meta", "stats.json"), "w") as fh:
        json.dump(stats, fh, indent=4)
    write_tasks(os.path.join(root, "meta", "tasks.parquet"), tasks)


class EpisodeRows:
    """``meta/episodes`` rows, written ``batch`` at a time (one row group each), so that
    memory holds at most ``batch`` episodes' metadata."""

    def __init__(self, path: str, batch: int = 256):
        self.path, self.batch = path, batch
        self.rows, self.writer = [], None

    def append(self, row: dict) -> None:
        self.rows.append(row)
        if len(self.rows) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if not self.rows:
            return
        table = pa.Table.from_pylist(self.rows)
        if self.writer is None:
            os.makedirs(os.path.dirname(self.path), exist_ok=True)
            self.writer = pq.ParquetWriter(self.path, table.schema)
        else:
            table = table.cast(self.writer.schema)
        self.writer.write_table(table)
        self.rows = []

    def close(self) -> None:
        self.flush()
        if self.writer is not None:
            self.writer.close()
            self.writer = None


__all__ = ["CODEBASE_VERSION", "CHUNKS_SIZE", "DATA_FILE_MB", "VIDEO_FILE_MB", "DATA_PATH", "VIDEO_PATH", "EPISODES_PATH",
           "Rolling", "write_tasks", "world_from_base", "episode_row", "write_meta", "EpisodeRows"]
