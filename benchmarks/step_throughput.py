"""Control steps per second with 64x48 RGB-D observations: mv_bench's tasks against stock
robosuite, measured in the same run.

Baseline: robosuite's ``Door`` with ``Panda``, one 64x48 RGB-D camera (``agentview``), at
the same 10 Hz control rate, stock settings otherwise (its visual meshes, shadows and
multisampling). Ours: every registered mv_bench task, in the multiview variant (the base
camera's 64x48 RGB-D image every step). Both take uniform random actions in [-1, 1].

    python benchmarks/step_throughput.py [--steps 200] [--tasks lift door ...]

Prints one line per task: its rate, the baseline's in the same rounds, and the median
ratio. Target: ratio >= 10.
"""
import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import robosuite  # noqa: E402

import mv_bench  # noqa: E402,F401  (registers the robot and tasks)
from mv_bench.tasks import TASKS, make_env  # noqa: E402


class Stepper:
    """Steps an env with uniform random actions in [-1, 1], resetting at episode ends
    (resets are counted: they are part of what a rollout costs)."""

    def __init__(self, env, seed=0):
        self.env, self.rng = env, np.random.default_rng(seed)
        self.low, self.high = env.action_spec
        env.reset()

    def rate(self, steps: int) -> float:
        # robosuite makes an env's GL context current only when it creates it; with two
        # envs in one process, the stock one would otherwise render in the other's context
        self.env.sim._render_context_offscreen.gl_ctx.make_current()
        start = time.perf_counter()
        for _ in range(steps):
            _, _, done, _ = self.env.step(self.rng.uniform(self.low, self.high))
            if done:
                self.env.reset()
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
    parser.add_argument("--rounds", type=int, default=4, help="interleaved measurement rounds (default 4)")
    parser.add_argument("--tasks", nargs="*", default=sorted(TASKS), help="mv_bench tasks to measure")
    args = parser.parse_args()

    # The baseline and each task are measured in alternating rounds, and the ratio is the
    # median of the per-round ratios, so that load from other processes on a shared
    # machine affects both sides of each ratio alike.
    baseline = Stepper(stock_door())
    base_steps = max(args.steps // 10, 5)
    for task in args.tasks:
        ours = Stepper(make_env(task, view="multiview", seed=0))
        pairs = [(baseline.rate(base_steps), ours.rate(args.steps // args.rounds)) for _ in range(args.rounds)]
        ours.env.close()
        base_rate = float(np.median([b for b, _ in pairs]))
        rate = float(np.median([o for _, o in pairs]))
        ratio = float(np.median([o / b for b, o in pairs]))
        print(f"{task:16s} multiview {rate:7.1f} steps/s | robosuite Door/Panda RGB-D {base_rate:5.1f} steps/s | ratio {ratio:5.1f}x")
    baseline.env.close()


if __name__ == "__main__":
    main()
