"""``mv-bench export --format lerobot``: the LeRobot v3.0 layout checked against its spec
without LeRobot (files, schemas, counts, video frames within the codec's stated error,
depth bit for bit, statistics against numpy's), and bad input refused in one line.
LeRobot's own check is scripts/check_lerobot_export.sh (opt-in)."""
import json
import os
import shutil

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import mv_bench  # noqa: F401
from mv_bench.cli import main
from mv_bench.data.collect import collect
from mv_bench.export import stats as S
from mv_bench.export.lerobot import (ACTION_KEY, DEPTH_KEY, IMAGE_KEY, STATE_KEY, STATE_PARTS, ExportError,
                                     export_lerobot)
from mv_bench.export.video import RGB_ROUND_TRIP_ERROR, read_frames

DEMOS = 3


@pytest.fixture(scope="module")
def door(tmp_path_factory):
    """A 3-demo Door multiview dataset, its LeRobot export, and the HDF5's arrays."""
    root = tmp_path_factory.mktemp("lerobot")
    dataset = str(root / "door_multiview.hdf5")
    collect("door", "multiview", DEMOS, dataset, seed=0, workers=1, counts=(), progress=False)
    out = str(root / "export")
    summary = export_lerobot(dataset, out, progress=False)
    with h5py.File(dataset, "r") as f:
        demos = [f["data"][f"demo_{i}"] for i in range(DEMOS)]
        hdf5 = {
            "lengths": [int(d.attrs["num_samples"]) for d in demos],
            "image": np.concatenate([d["obs/basecam_image"][:] for d in demos]),
            "depth": np.concatenate([d["obs/basecam_depth"][:] for d in demos]),
            "state": np.concatenate([np.concatenate([d["obs"][k][:].astype(np.float32) for k, _ in STATE_PARTS], 1)
                                     for d in demos]),
            "action": np.concatenate([d["actions"][:] for d in demos]).astype(np.float32),
            "reward": np.concatenate([d["rewards"][:] for d in demos]).astype(np.float32),
            "done": np.concatenate([d["dones"][:] for d in demos]).astype(bool),
            "base_pose": [d.attrs["base_pose"][:] for d in demos],
            "camera": json.loads(f["data"].attrs["mv_bench"])["camera"],
        }
    return dataset, out, summary, hdf5


def _json(out, name):
    with open(os.path.join(out, "meta", name)) as fh:
        return json.load(fh)


def _data(out):
    return pq.read_table(os.path.join(out, "data/chunk-000/file-000.parquet"))


def _episodes(out):
    return pq.read_table(os.path.join(out, "meta/episodes/chunk-000/file-000.parquet")).to_pylist()


def test_every_file_exists_with_the_v3_layout_and_schema(door):
    _, out, summary, hdf5 = door
    for rel in ("meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/episodes/chunk-000/file-000.parquet",
                "data/chunk-000/file-000.parquet", f"videos/{IMAGE_KEY}/chunk-000/file-000.mp4"):
        assert os.path.isfile(os.path.join(out, rel)), rel
    info = _json(out, "info.json")
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["robot_type"] == "MVPanda"
    assert info["total_episodes"] == DEMOS == summary["episodes"] and info["total_tasks"] == 1
    assert info["total_frames"] == sum(hdf5["lengths"]) == summary["frames"]
    assert info["splits"] == {"train": f"0:{DEMOS}"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    ft = info["features"]
    assert ft[IMAGE_KEY]["dtype"] == "video" and ft[IMAGE_KEY]["shape"] == [48, 64, 3]
    assert ft[IMAGE_KEY]["names"] == ["height", "width", "channels"]
    video = ft[IMAGE_KEY]["info"]
    assert (video["video.codec"], video["video.pix_fmt"], video["video.fps"]) == ("h264", "yuv444p", 10)
    assert (video["video.height"], video["video.width"], video["has_audio"]) == (48, 64, False)
    assert video["is_depth_map"] is False
    assert ft[DEPTH_KEY] == {"dtype": "float32", "shape": [48, 64, 1], "names": ["height", "width", "channels"]}
    assert ft[STATE_KEY]["shape"] == [13] and len(ft[STATE_KEY]["names"]) == 13
    assert ft[STATE_KEY]["names"][:4] == ["eef_pos_x", "eef_pos_y", "eef_pos_z", "eef_quat_x"]
    assert ft[ACTION_KEY]["shape"] == [7] and ft[ACTION_KEY]["names"][-1] == "gripper"
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64"), ("next.done", "bool"),
                       ("next.success", "bool"), ("next.reward", "float32")):
        assert ft[key] == {"dtype": dtype, "shape": [1], "names": None}, key
    # the data parquet: every non-video feature, typed as Hugging Face datasets stores them
    table = _data(out)
    assert set(table.column_names) == {k for k, v in ft.items() if v["dtype"] != "video"}
    state_type = table.schema.field(STATE_KEY).type
    assert pa.types.is_fixed_size_list(state_type) and state_type.list_size == 13
    assert state_type.value_type == pa.float32()
    depth_type = table.schema.field(DEPTH_KEY).type  # Array3D's storage: three levels of lists
    for _ in range(3):
        assert pa.types.is_list(depth_type)
        depth_type = depth_type.value_type
    assert depth_type == pa.float32()
    hf = json.loads(table.schema.metadata[b"huggingface"])["info"]["features"]
    assert hf[DEPTH_KEY] == {"shape": [48, 64, 1], "dtype": "float32", "_type": "Array3D"}
    assert hf["timestamp"] == {"dtype": "float32", "_type": "Value"}
    assert pq.ParquetFile(os.path.join(out, "data/chunk-000/file-000.parquet")).num_row_groups == DEMOS
    # tasks: indexed by the task string, as pandas reads it back
    tasks = pq.read_table(os.path.join(out, "meta/tasks.parquet"))
    assert tasks.to_pydict() == {"task_index": [0], "task": ["open the door"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_frame_counts_and_episode_pointers_match_the_hdf5(door):
    _, out, _, hdf5 = door
    table = _data(out).to_pydict()
    lengths = hdf5["lengths"]
    assert len(table["index"]) == sum(lengths) and table["index"] == list(range(sum(lengths)))
    starts = np.cumsum([0] + lengths)
    for e, row in enumerate(_episodes(out)):
        T = lengths[e]
        assert row["episode_index"] == e and row["length"] == T and row["tasks"] == ["open the door"]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (starts[e], starts[e + 1])
        assert (row["data/chunk_index"], row["data/file_index"]) == (0, 0)
        # the episode's place in the concatenated video, in seconds at 10 fps
        assert row[f"videos/{IMAGE_KEY}/from_timestamp"] == pytest.approx(starts[e] / 10, abs=1e-9)
        assert row[f"videos/{IMAGE_KEY}/to_timestamp"] == pytest.approx(starts[e + 1] / 10, abs=1e-9)
        sl = slice(starts[e], starts[e + 1])
        assert table["episode_index"][sl] == [e] * T and table["frame_index"][sl] == list(range(T))
        assert np.array_equal(table["timestamp"][sl], (np.arange(T) / 10).astype(np.float32))
        assert table["next.success"][sl] == [False] * (T - 1) + [True]
        # mv_bench's per-episode metadata
        assert row["mv_bench/demo"] == f"demo_{e}"
        assert np.array_equal(row["mv_bench/base_pose"], hdf5["base_pose"][e])
        assert np.allclose(np.reshape(row["mv_bench/camera_intrinsics"], (3, 3)), hdf5["camera"]["intrinsics"])
        T_bc = np.reshape(row["mv_bench/T_base_camera"], (4, 4))
        assert np.allclose(T_bc, hdf5["camera"]["T_base_camera"])
        x, y, z, yaw = hdf5["base_pose"][e]
        camera_in_world = np.reshape(row["mv_bench/T_world_camera"], (4, 4))[:3, 3]
        rotated = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ T_bc[:3, 3]
        assert np.allclose(camera_in_world, rotated + [x, y, z])
    assert len(read_frames(os.path.join(out, f"videos/{IMAGE_KEY}/chunk-000/file-000.mp4"))) == sum(lengths)


def test_decoded_video_frames_match_the_hdf5_images_within_the_codec_error(door):
    _, out, _, hdf5 = door
    frames = read_frames(os.path.join(out, f"videos/{IMAGE_KEY}/chunk-000/file-000.mp4"))
    assert frames.shape == hdf5["image"].shape and frames.dtype == np.uint8
    error = np.abs(frames.astype(int) - hdf5["image"].astype(int))
    assert error.max() <= RGB_ROUND_TRIP_ERROR, error.max()
    assert error.mean() < 1.0  # a lossless YUV stream: the errors are rounding, not blur


def test_depth_state_and_action_round_trip_exactly(door):
    _, out, _, hdf5 = door
    table = _data(out)
    depth = np.array(table.column(DEPTH_KEY).to_pylist(), dtype=np.float32)
    assert depth.shape == hdf5["depth"].shape and depth.tobytes() == hdf5["depth"].tobytes()
    state = np.array(table.column(STATE_KEY).to_pylist(), dtype=np.float32)
    assert np.array_equal(state, hdf5["state"])
    assert np.array_equal(np.array(table.column(ACTION_KEY).to_pylist(), dtype=np.float32), hdf5["action"])
    assert np.array_equal(table.column("next.reward").to_numpy(), hdf5["reward"])
    assert np.array_equal(table.column("next.done").to_numpy(zero_copy_only=False), hdf5["done"])


def _assert_stats(got, rows, quantile_tolerance):
    want = S.exact_stats(rows)
    for key in ("min", "max", "mean", "std"):
        assert np.allclose(np.ravel(got[key]), want[key], rtol=1e-9, atol=1e-12), key
    for key in S.QUANTILE_KEYS:
        assert np.all(np.abs(np.ravel(got[key]) - want[key]) <= quantile_tolerance + 1e-12), key


def test_stats_match_numpys_over_the_data(door):
    _, out, _, hdf5 = door
    stats = _json(out, "stats.json")
    info = _json(out, "info.json")
    assert set(stats) == set(info["features"])
    for key in stats:
        assert set(stats[key]) == {"min", "max", "mean", "std", "count", *S.QUANTILE_KEYS}
    # images: per channel, (3, 1, 1), scaled to 0..1, quantiles exact (uint8 histograms)
    assert np.shape(stats[IMAGE_KEY]["mean"]) == (3, 1, 1)
    _assert_stats(stats[IMAGE_KEY], hdf5["image"].reshape(-1, 3) / 255.0, 0.0)
    assert stats[IMAGE_KEY]["count"] == [sum(hdf5["lengths"])]  # frames, as LeRobot counts images
    # depth: per channel (1, 1, 1), metres, quantiles within one histogram bin
    far = hdf5["camera"]["depth_far"]
    depth_rows = hdf5["depth"].reshape(-1, 1).astype(np.float64)
    _assert_stats(stats[DEPTH_KEY], depth_rows, far / (1 << 16))
    assert stats[DEPTH_KEY]["count"] == [sum(hdf5["lengths"])]
    # vectors: per axis; quantile bins span each axis's range
    for key, rows in ((STATE_KEY, hdf5["state"]), (ACTION_KEY, hdf5["action"]), ("next.reward", hdf5["reward"])):
        rows = rows.reshape(len(rows), -1).astype(np.float64)
        _assert_stats(stats[key], rows, (rows.max(0) - rows.min(0)) / (1 << 16))
        assert stats[key]["count"] == [len(rows)]
    _assert_stats(stats["frame_index"], np.concatenate([np.arange(T) for T in hdf5["lengths"]])[:, None], 1.0)


def test_running_stats_merge_equals_one_pass_and_integer_quantiles_are_exact():
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 256, size=(5000, 3)).astype(np.uint8)
    whole, a, b = (S.RunningStats(None, None, integers=True) for _ in range(3))
    whole.update(pixels)
    a.update(pixels[:1234])
    b.update(pixels[1234:])
    a.merge(b)
    want = S.exact_stats(pixels)
    for got in (whole.result(), a.result()):
        for key, value in want.items():
            assert np.allclose(got[key], value, rtol=1e-12, atol=1e-12), key
    values = rng.normal(size=(4000, 2))
    run = S.RunningStats(values.min(0), values.max(0), bins=1000)
    run.update(values[:100])
    run.update(values[100:])
    got, want = run.result(), S.exact_stats(values)
    for key in ("min", "max", "mean", "std"):
        assert np.allclose(got[key], want[key], rtol=1e-12), key
    for key in S.QUANTILE_KEYS:
        assert np.all(np.abs(got[key] - want[key]) <= run.bin_width()), key


def _one_line_error(capsys, argv, message):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("mv-bench: error:") and message in err and "\n" not in err, err


def test_bad_input_is_a_one_line_error(door, tmp_path, capsys):
    dataset, out, _, _ = door
    text = tmp_path / "notes.hdf5"
    text.write_text("not a dataset\n")
    _one_line_error(capsys, ["export", str(text), "--format", "lerobot", "--out", str(tmp_path / "a")],
                    "is not an HDF5 file")
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    _one_line_error(capsys, ["export", str(other), "--format", "lerobot", "--out", str(tmp_path / "b")],
                    "is not an mv_bench dataset")
    before = sorted(os.listdir(out))
    _one_line_error(capsys, ["export", dataset, "--format", "lerobot", "--out", out], "exists")
    assert sorted(os.listdir(out)) == before  # refused, untouched
    _one_line_error(capsys, ["export", dataset, "--format", "rlds", "--out", str(tmp_path / "c")],
                    "unknown --format 'rlds'")
    _one_line_error(capsys, ["export", "--format", "lerobot", "--out", str(tmp_path / "d")], "--suite")
    assert not any(os.path.exists(tmp_path / n) for n in "abcd")
    assert not [n for n in os.listdir(tmp_path) if ".tmp-" in n]
    with pytest.raises(ExportError, match="no such file"):
        export_lerobot(str(tmp_path / "missing.hdf5"), str(tmp_path / "e"))


def test_suite_export_writes_each_collected_dataset(door, tmp_path, capsys):
    dataset, _, _, _ = door
    suite = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs/suites/smoke.json")
    work = tmp_path / "work"
    _one_line_error(capsys, ["export", "--suite", suite, "--work", str(work), "--format", "lerobot",
                             "--out", str(tmp_path / "none")], "does not exist")
    (work / "data").mkdir(parents=True)
    for view in ("multiview", "fixed"):  # the smoke suite: Door in both views
        shutil.copyfile(dataset, work / "data" / f"door_{view}.hdf5")
    out = tmp_path / "exports"
    assert main(["export", "--suite", suite, "--work", str(work), "--format", "lerobot", "--out", str(out),
                 "--no-progress"]) == 0
    assert sorted(os.listdir(out)) == ["door_fixed", "door_multiview"]
    for name in os.listdir(out):
        assert _json(str(out / name), "info.json")["total_episodes"] == DEMOS


def test_files_roll_over_past_their_size_limit_and_episodes_point_into_them(door, tmp_path, monkeypatch):
    import mv_bench.export.lerobot as lerobot

    dataset, _, _, hdf5 = door
    monkeypatch.setattr(lerobot, "DATA_FILE_MB", 1e-6)  # every episode starts a new file
    monkeypatch.setattr(lerobot, "VIDEO_FILE_MB", 1e-6)
    out = str(tmp_path / "rolled")
    export_lerobot(dataset, out, progress=False)
    starts = np.cumsum([0] + hdf5["lengths"])
    for e, row in enumerate(_episodes(out)):
        assert (row["data/chunk_index"], row["data/file_index"]) == (0, e)
        assert row[f"videos/{IMAGE_KEY}/file_index"] == e and row[f"videos/{IMAGE_KEY}/from_timestamp"] == 0.0
        assert row[f"videos/{IMAGE_KEY}/to_timestamp"] == pytest.approx(hdf5["lengths"][e] / 10)
        table = pq.read_table(os.path.join(out, f"data/chunk-000/file-{e:03d}.parquet"))
        assert table.column("index").to_pylist() == list(range(starts[e], starts[e + 1]))
        frames = read_frames(os.path.join(out, f"videos/{IMAGE_KEY}/chunk-000/file-{e:03d}.mp4"))
        error = np.abs(frames.astype(int) - hdf5["image"][starts[e]:starts[e + 1]].astype(int))
        assert error.max() <= RGB_ROUND_TRIP_ERROR
