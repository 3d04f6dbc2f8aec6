"""How large the task object and the gripper are in the base camera's 64x48 image.

    python benchmarks/framing.py [--tasks door lift] [--reset-seeds 8] [--episodes 20] [--out FILE.md]

Per task and base-pose condition (the fixed view; the multiview arc; the paper's two
out-of-distribution extremes, yaw offsets in [-0.8, -0.7] and [0.3, 0.4] rad):

* the median pixel count of the task object and of the gripper (hand and fingers) at
  reset, over ``--reset-seeds`` seeded resets;
* over ``--episodes`` scripted-expert episodes, the fraction of frames in which the
  gripper is visible (>= 10 px) and in which the task object is (>= 5 px; for the table
  tasks only the frames before the gripper grasps it, for the door and drawer handles
  every frame).

The targets it checks (``PASS``/``FAIL`` per row): object median >= 20 px, gripper
median >= 40 px, both visible fractions >= 90 %. Counts come from MuJoCo's segmentation
render of the policy's own image (``mv_bench.analysis.framing``).
"""
import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import mv_bench  # noqa: E402,F401
from mv_bench.analysis.framing import expert_episode_framing, pixel_counts, visible_fractions  # noqa: E402
from mv_bench.tasks import TASKS, make_env  # noqa: E402

#: (name, view, base_yaw_range)
CONDITIONS = (
    ("fixed", "fixed", None),
    ("arc", "multiview", None),
    ("ood -0.8", "multiview", (-0.8, -0.7)),
    ("ood +0.4", "multiview", (0.3, 0.4)),
)
TARGETS = dict(object_px=20, gripper_px=40, gripper_visible=0.9, object_visible=0.9)
#: tasks whose task object is grasped (the object's visibility counts until the grasp)
GRASPED = ("lift", "stack", "pick_and_insert")


def measure(task, view, yaw_range, reset_seeds, episodes):
    env = make_env(task, view=view, base_yaw_range=yaw_range, seed=0)
    at_reset = []
    for s in range(reset_seeds):
        env.reset(seed=s)
        at_reset.append(pixel_counts(env))
    runs = [expert_episode_framing(env, seed=1000 + i, expert_seed=10_000 + i, track_grasp=task in GRASPED)
            for i in range(episodes)]
    env.close()
    obj, grip = np.median(np.array(at_reset), axis=0)
    row = dict(object_px=float(obj), gripper_px=float(grip))
    if runs:
        row["gripper_visible"], row["object_visible"] = visible_fractions(runs, object_until_grasp=task in GRASPED)
        row["expert_success"] = float(np.mean([r.success for r in runs]))
    return row


def passes(row):
    return all(row.get(k, np.inf) >= v for k, v in TARGETS.items())


def table(rows):
    lines = ["| task | base poses | object px (median at reset) | gripper px (median at reset) | gripper visible "
             "(expert frames) | object visible (expert frames) | expert success | targets |",
             "|---|---|---|---|---|---|---|---|"]
    for (task, cond), r in rows.items():
        frac = lambda k: f"{r[k]:.0%}" if k in r else "-"  # noqa: E731
        lines.append(f"| {task} | {cond} | {r['object_px']:.0f} | {r['gripper_px']:.0f} | {frac('gripper_visible')} | "
                     f"{frac('object_visible')} | {frac('expert_success')} | {'PASS' if passes(r) else 'FAIL'} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="*", default=sorted(TASKS))
    parser.add_argument("--reset-seeds", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=20, help="expert episodes per (task, condition)")
    parser.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = parser.parse_args()
    start, rows = time.time(), {}
    for task in tqdm(args.tasks, desc="tasks"):
        for name, view, yaw_range in CONDITIONS:
            rows[(task, name)] = measure(task, view, yaw_range, args.reset_seeds, args.episodes)
    text = table(rows)
    print(text)
    print(f"\n{sum(map(passes, rows.values()))}/{len(rows)} rows meet every target "
          f"({args.reset_seeds} resets, {args.episodes} expert episodes each; {time.time() - start:.0f} s)")
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
