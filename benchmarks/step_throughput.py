"""Control steps per second with 64x48 RGB-D observations: mv_bench's tasks against stock
robosuite, measured in the same run.

Baseline: robosuite's ``Door`` with ``Panda``, one 64x48 RGB-D camera (``agentview``), at
the same 10 Hz control rate, stock settings otherwise (its visual meshes, shadows and
multisampling). Ours: every registered mv_bench task, in the multiview variant (the base
camera's 64x48 RGB-D image every step). Both take uniform random actions in [-1, 1].

    python benchmarks/step_throughput.py [--steps 200] [--tasks lift door ...]

Prints one line per env and the ratio of each to the baseline. Target: ratio >= 10.
"""
import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import robosuite  # noqa: E402

import mv_bench  # noqa: E402,F401  (registers the robot and tasks)
from mv_bench.tasks import TASKS, make_env  # noqa: E402


def steps_per_second(env, steps: int, seed: int = 0) -> float:
    """Mean control-step rate over ``steps`` random actions, after one warm-up reset.
    Episode ends inside the window are followed by a reset, which is counted."""
    rng = np.random.default_rng(seed)
    low, high = env.action_spec
    env.reset()
    start = time.perf_counter()
    for _ in range(steps):
        _, _, done, _ = env.step(rng.uniform(low, high))
        if done:
            env.reset()
    return steps / (time.perf_counter() - start)


def stock_door():
    return robosuite.make(
        "Door", robots="Panda", control_freq=10, has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=True, camera_names="agentview", camera_widths=64, camera_heights=48, camera_depths=True,
        seed=0,
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=200, help="control steps per env (default 200)")
    parser.add_argument("--tasks", nargs="*", default=sorted(TASKS), help="mv_bench tasks to measure")
    args = parser.parse_args()

    base_env = stock_door()
    baseline = steps_per_second(base_env, max(args.steps // 4, 20))
    base_env.close()
    print(f"{'robosuite Door / Panda, 64x48 RGB-D (baseline)':52s} {baseline:8.1f} steps/s")
    for task in args.tasks:
        env = make_env(task, view="multiview", seed=0)
        rate = steps_per_second(env, args.steps)
        env.close()
        print(f"{'mv_bench ' + task + ' multiview, basecam 64x48 RGB-D':52s} {rate:8.1f} steps/s   ratio {rate / baseline:5.1f}x")


if __name__ == "__main__":
    main()
