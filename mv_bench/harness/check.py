"""The check of an install (``mv-bench check``: every task in both views, a small expert
dataset, the views) and the images of the tasks' views (``mv-bench render-views``).

Nothing either prints is a policy result.
"""
from __future__ import annotations

import os
import time

#: yaw offsets (radians) of the three views that render-views shows: both ends and the
#: middle of the multiview range (-3pi/16, pi/16)
DEFAULT_YAWS = (-0.59, -0.2, 0.196)


def render_views(tasks, yaws, out_dir, size=(256, 192)) -> list:
    """Save basecam images of each task at each base yaw offset (noise off), at the
    policy's 64x48 and larger for people, one montage per task (a row of yaws, each a
    large view beside the policy's 64x48 image scaled up to the same size, pixel for
    pixel) and one of all tasks (``montage.png``). Returns the paths."""
    import imageio
    import numpy as np

    from mv_bench.tasks import make_env

    os.makedirs(out_dir, exist_ok=True)
    written, rows = [], []
    for task in tasks:
        row = []
        for yaw in yaws:
            env = make_env(task, view="fixed", base_yaw_range=(yaw, yaw), seed=0)
            obs = env.reset()
            big, _ = env.render_basecam(*size)
            env.close()
            stem = os.path.join(out_dir, f"{task}_yaw{yaw:+.2f}")
            imageio.imwrite(stem + "_64x48.png", obs["basecam_image"])
            imageio.imwrite(stem + ".png", big)
            written += [stem + "_64x48.png", stem + ".png"]
            scale = (size[1] // obs["basecam_image"].shape[0], size[0] // obs["basecam_image"].shape[1])
            policy_view = np.repeat(np.repeat(obs["basecam_image"], scale[0], axis=0), scale[1], axis=1)
            row.append(np.concatenate([big, policy_view], axis=1))
        montage = os.path.join(out_dir, f"{task}_views.png")
        imageio.imwrite(montage, np.concatenate(row, axis=1))
        written.append(montage)
        rows.append(np.concatenate(row, axis=1))
    montage = os.path.join(out_dir, "montage.png")
    imageio.imwrite(montage, np.concatenate(rows, axis=0))
    written.append(montage)
    return written


def check(out_dir: str, steps: int = 30, demos: int = 4) -> None:
    """A quick check of an install: build every task in both views and measure its step
    rate, collect a small expert dataset of Door in multiview, validate it (replay
    included), and save the views. Nothing printed here is a policy result."""
    import shutil

    import numpy as np

    from mv_bench.data.collect import collect
    from mv_bench.data.validate import validate
    from mv_bench.tasks import TASKS, VIEWS, make_env

    os.makedirs(out_dir, exist_ok=True)
    print("mv-bench check 1/3: environments")
    print(f"{'task':18s}{'view':11s}{'obs keys':>9s}{'act dim':>9s}{'steps/s':>10s}")
    for task in sorted(TASKS):
        for view in VIEWS:
            env = make_env(task, view=view, seed=0)
            obs = env.reset()
            rng = np.random.default_rng(0)
            low, high = env.action_spec
            start = time.perf_counter()
            for _ in range(steps):
                _, _, done, _ = env.step(rng.uniform(low, high))
                if done:
                    env.reset()
            rate = steps / (time.perf_counter() - start)
            print(f"{task:18s}{view:11s}{len(obs):9d}{env.action_dim:9d}{rate:10.1f}")
            env.close()
    print(f"mv-bench check 2/3: {demos} expert demos of door/multiview")
    dataset = os.path.join(out_dir, "door_multiview.hdf5")
    for stale in (dataset, dataset + ".parts"):
        if os.path.isdir(stale):
            shutil.rmtree(stale)
        elif os.path.exists(stale):
            os.remove(stale)
    report = collect("door", "multiview", demos, dataset, seed=0, workers=min(2, os.cpu_count() or 1), counts=())
    print(f"{dataset}: {report.demos} demos, {report.failures} failed attempts, {report.steps_per_second:.0f} steps/s")
    print(validate(dataset).text())
    print("mv-bench check 3/3: views")
    paths = render_views(sorted(TASKS), DEFAULT_YAWS, os.path.join(out_dir, "views"))
    print(f"{len(paths)} images in {os.path.join(out_dir, 'views')}")
