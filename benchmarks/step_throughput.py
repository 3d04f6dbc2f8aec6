"""Control steps per second with 64x48 RGB-D observations: mv_bench's tasks against stock
robosuite, measured in the same run.

Baseline: robosuite's ``Door`` with ``Panda``, one 64x48 RGB-D camera (``agentview``), at
the same 10 Hz control rate, stock settings otherwise (its visual meshes, shadows and
multisampling). Ours: every registered mv_bench task, in the multiview variant (the base
camera's 64x48 RGB-D image every step). Both take uniform random actions in [-1, 1].

    python benchmarks/step_throughput.py [--steps 200] [--tasks lift door ...]

The floor. Alongside each of our control steps, on the same state, the script times what
robosuite's step cannot avoid: the physics alone (``mj_step`` x the substeps of a control
step, on a copy of the env's MjData, the controls held, sensors at every substep; our loop
evaluates them at the last substep only, so it does a little less than this) and the base
camera's render and readback alone (``mv_bench.sim.render.render_camera``: poses, scene
update, render, one RGB-D readback). The floor is their sum; our step is reported as a
multiple of it.

Two loops of ours. The ratio to stock compares like with like: both envs stepping in a
plain loop (``Stepper.rate``), as the baseline always is (and as our side was measured
until the floor was added). The floor multiple compares our step with its floor on the
same states, so it comes from a second loop, in which each step is followed by the
floor's two timings (``Stepper.rate_and_floor``). That work evicts the step's code and
data from the caches, so a step there is slower than in the plain loop; the ratio of
that loop's rate to stock is printed too ("beside the floor").

Prints two lines per task, one per clock (wall time; this process's CPU time, all threads,
which load from other processes barely changes): our rate in the plain loop, the
baseline's in the same rounds, the median ratio (and the ratio beside the floor), then the
floor's parts (median ms per control step) and our step as a multiple of the floor.
Targets: ratio >= 25, floor multiple <= 1.5.
"""
import argparse
import copy
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import robosuite  # noqa: E402

import mv_bench  # noqa: E402,F401  (registers the robot and tasks)
from mv_bench.sim.render import render_camera  # noqa: E402
from mv_bench.tasks import TASKS, make_env  # noqa: E402


CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}


def _clocks():
    return np.array([clock() for clock in CLOCKS.values()])


class Stepper:
    """Steps an env with uniform random actions in [-1, 1], resetting at episode ends
    (resets are counted: they are part of what a rollout costs). Every time is taken on
    two clocks: wall time, and this process's CPU time (all its threads: the renderer's
    too), which other processes on a busy machine barely change."""

    def __init__(self, env, seed=0):
        self.env, self.rng = env, np.random.default_rng(seed)
        self.low, self.high = env.action_spec
        env.reset()

    def rate(self, steps: int) -> np.ndarray:
        """Steps per second over ``steps`` steps, per clock."""
        # robosuite makes an env's GL context current only when it creates it; with two
        # envs in one process, the stock one would otherwise render in the other's context
        self.env.sim._render_context_offscreen.gl_ctx.make_current()
        start = _clocks()
        for _ in range(steps):
            _, _, done, _ = self.env.step(self.rng.uniform(self.low, self.high))
            if done:
                self.env.reset()
        return steps / (_clocks() - start)

    def rate_and_floor(self, steps: int) -> np.ndarray:
        """Rows steps/s, median s per step, median physics-only s, median render-only s;
        one column per clock. Each of ``steps`` control steps is timed alone (with the
        reset, when it ends an episode), then the floor's parts on the state it left."""
        env = self.env
        env.sim._render_context_offscreen.gl_ctx.make_current()
        m, substeps = env.sim.model._model, int(env.control_timestep / env.model_timestep)
        width, height = env.camera_metadata()["width"], env.camera_metadata()["height"]
        camera = env.robots[0].camera_name
        step_s, physics_s, render_s = [], [], []
        for _ in range(steps):
            start = _clocks()
            _, _, done, _ = env.step(self.rng.uniform(self.low, self.high))
            step_s.append(_clocks() - start)
            scratch = copy.copy(env.sim.data._data)
            start = _clocks()
            mujoco.mj_step(m, scratch, nstep=substeps)
            physics_s.append(_clocks() - start)
            start = _clocks()
            render_camera(env.sim, camera, width, height)
            render_s.append(_clocks() - start)
            if done:
                start = _clocks()
                env.reset()
                step_s[-1] = step_s[-1] + _clocks() - start  # a rollout's cost, as in rate()
        return np.array([1.0 / np.mean(step_s, axis=0), np.median(step_s, axis=0), np.median(physics_s, axis=0),
                         np.median(render_s, axis=0)])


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

    # The baseline and each task are measured in alternating rounds (the baseline's plain
    # loop, ours, then ours beside the floor), and each figure is the median of the
    # per-round figures, so that load from other processes on a shared machine affects
    # both sides of each ratio alike; the floor's parts are timed step by step alongside
    # ours, for the same reason.
    baseline = Stepper(stock_door())
    base_steps = max(args.steps // 10, 5)
    for task in args.tasks:
        ours = Stepper(make_env(task, view="multiview", seed=0))
        ours.rate(5)  # warm-up (compiled kernels loaded, first renders)
        rounds = []
        for _ in range(args.rounds):
            base = baseline.rate(base_steps)
            plain = ours.rate(args.steps // args.rounds)
            rounds.append(np.vstack([base, plain, ours.rate_and_floor(args.steps // args.rounds)]))
        ours.env.close()
        # (round, [base rate, rate, rate beside the floor, step, physics, render], clock)
        rounds = np.array(rounds)
        base_rate, rate, _, step_s, physics_s, render_s = np.median(rounds, axis=0)
        ratio = np.median(rounds[:, 1] / rounds[:, 0], axis=0)
        ratio_beside = np.median(rounds[:, 2] / rounds[:, 0], axis=0)
        multiple = np.median(rounds[:, 3] / (rounds[:, 4] + rounds[:, 5]), axis=0)
        for c, clock in enumerate(CLOCKS):
            print(f"{task:16s} {clock:4s} multiview {rate[c]:7.1f} steps/s | robosuite Door/Panda RGB-D "
                  f"{base_rate[c]:5.1f} steps/s | ratio {ratio[c]:5.1f}x ({ratio_beside[c]:4.1f}x beside the floor) "
                  f"| floor: physics {1e3 * physics_s[c]:5.2f} + render {1e3 * render_s[c]:5.2f} "
                  f"= {1e3 * (physics_s[c] + render_s[c]):5.2f} ms, "
                  f"step {1e3 * step_s[c]:5.2f} ms = {multiple[c]:4.2f}x floor", flush=True)
    baseline.env.close()


if __name__ == "__main__":
    main()
