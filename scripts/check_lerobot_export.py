"""Load an ``mv-bench export --format lerobot`` folder with LeRobot itself and compare
every frame with the HDF5 it came from. Runs in a Python >= 3.12 environment with
``lerobot[dataset]`` and h5py (scripts/check_lerobot_export.sh makes one); not in the
test suite.

    python scripts/check_lerobot_export.py --export DIR --hdf5 DATASET.hdf5 [--repo-id NAME]

Images must lie within the exporter's stated codec error (3 of 255 per channel); depth,
state, action, rewards, flags, indices and timestamps must be equal. Exit 0 when all match.
"""
import argparse
import json
import os
import sys

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import h5py  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

IMAGE_ERROR = 3
STATE = ("robot0_base_to_eef_pos", "robot0_base_to_eef_quat", "robot0_gripper_qpos_history")


def expected_frames(path):
    """Per demo of the HDF5, in export order: its name, the fps, its base pose, and per frame
    what each LeRobot feature must hold."""
    with h5py.File(path, "r") as f:
        demos = sorted((k for k in f["data"] if k.startswith("demo_")), key=lambda k: int(k[5:]))
        fps = json.loads(f["data"].attrs["env_args"])["env_kwargs"]["control_freq"]
        index = 0
        for e, name in enumerate(demos):
            d = f["data"][name]
            T = d["actions"].shape[0]
            state = np.concatenate([d["obs"][k][:].astype(np.float32) for k in STATE], axis=1)
            yield name, fps, d.attrs["base_pose"][:], {
                "image": d["obs/basecam_image"][:],
                "depth": d["obs/basecam_depth"][:],
                "state": state,
                "action": d["actions"][:].astype(np.float32),
                "reward": d["rewards"][:].astype(np.float32),
                "done": d["dones"][:].astype(bool),
                "success": np.arange(T) == T - 1,
                "task_index": np.zeros(T, dtype=np.int64),
                "episode_index": np.full(T, e),
                "frame_index": np.arange(T),
                "index": np.arange(index, index + T),
                "timestamp": (np.arange(T) / fps).astype(np.float32),
            }
            index += T


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--export", required=True)
    parser.add_argument("--hdf5", required=True)
    parser.add_argument("--repo-id", default=None)
    parser.add_argument("--video-backend", default=None, help="LeRobot's decoder (default: LeRobot's choice)")
    parser.add_argument("--batch-size", type=int, default=64)
    args = parser.parse_args()

    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    repo_id = args.repo_id or f"mv_bench/{os.path.basename(os.path.abspath(args.export))}"
    ds = LeRobotDataset(repo_id, root=args.export, video_backend=args.video_backend)
    print(f"lerobot {lerobot.__version__ if hasattr(lerobot, '__version__') else '?'}: {repo_id} "
          f"codebase {ds.meta.info.codebase_version}, {ds.num_episodes} episodes, {ds.num_frames} frames, "
          f"fps {ds.fps}, video backend {ds.video_backend if hasattr(ds, 'video_backend') else ds._video_backend}")
    print(f"features: {sorted(ds.features)}")
    print(f"tasks: {list(ds.meta.tasks.index)}; camera keys: {ds.meta.camera_keys}")
    (task,) = list(ds.meta.tasks.index)
    stats = ds.meta.stats
    assert np.shape(stats["observation.images.basecam"]["mean"]) == (3, 1, 1), "image stats are not per channel"
    assert np.shape(stats["observation.state"]["std"]) == tuple(ds.features["observation.state"]["shape"])
    assert np.shape(stats["action"]["q99"]) == tuple(ds.features["action"]["shape"])
    loader = torch.utils.data.DataLoader(ds, batch_size=args.batch_size, shuffle=False, num_workers=0)

    want = {k: [] for k in ("image", "depth", "state", "action", "reward", "done", "success", "task_index",
                            "episode_index", "frame_index", "index", "timestamp")}
    episodes, fps = 0, None
    for name, fps, base_pose, frames in expected_frames(args.hdf5):
        row = ds.meta.episodes[episodes]
        assert row["mv_bench/demo"] == name and np.array_equal(row["mv_bench/base_pose"], base_pose), name
        assert row["length"] == len(frames["index"]), name
        episodes += 1
        for k, v in frames.items():
            want[k].append(v)
    want = {k: np.concatenate(v) for k, v in want.items()}
    total = len(want["index"])
    assert ds.num_frames == total, f"frames: LeRobot {ds.num_frames}, HDF5 {total}"
    assert ds.num_episodes == episodes, f"episodes: LeRobot {ds.num_episodes}, HDF5 {episodes}"
    assert ds.fps == fps, f"fps: LeRobot {ds.fps}, HDF5 {fps}"

    seen, worst_image, image_sum = 0, 0, 0.0
    for batch in loader:
        n = len(batch["index"])
        sl = slice(seen, seen + n)
        image = batch["observation.images.basecam"]  # (B, 3, H, W) float in [0, 1]
        assert image.dtype == torch.float32 and tuple(image.shape[1:]) == (3, 48, 64), image.shape
        decoded = (image.permute(0, 2, 3, 1).numpy() * 255.0).round().astype(int)
        err = np.abs(decoded - want["image"][sl].astype(int))
        worst_image = max(worst_image, int(err.max()))
        image_sum += float(err.mean()) * n
        exact = {
            "observation.depth.basecam": want["depth"][sl],
            "observation.state": want["state"][sl],
            "action": want["action"][sl],
            "next.reward": want["reward"][sl],
            "next.done": want["done"][sl],
            "next.success": want["success"][sl],
            "task_index": want["task_index"][sl],
            "episode_index": want["episode_index"][sl],
            "frame_index": want["frame_index"][sl],
            "index": want["index"][sl],
            "timestamp": want["timestamp"][sl],
        }
        for key, value in exact.items():
            got = batch[key].numpy()
            assert got.shape == value.shape and np.array_equal(got, value), \
                f"{key} differs at frames {seen}..{seen + n}: {got.shape} vs {value.shape}"
        assert list(batch["task"]) == [task] * n, batch["task"][:3]
        seen += n
    assert seen == total, f"the DataLoader gave {seen} of {total} frames"
    assert worst_image <= IMAGE_ERROR, f"an image differs by {worst_image} > {IMAGE_ERROR}"
    print(f"OK: {seen} frames of {episodes} episodes through a DataLoader; images within {worst_image}/255 "
          f"(mean {image_sum / seen:.3f}), depth, state, action, reward, done, success, task, indices and timestamps equal")
    return 0


if __name__ == "__main__":
    sys.exit(main())
