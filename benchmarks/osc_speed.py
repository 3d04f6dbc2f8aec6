"""env.step rate of robosuite's stock OSC_POSE vs FastOSC, in the same process.

    python benchmarks/osc_speed.py [--steps 50] [--repeats 8] [--profile]

Lift / Panda, control_freq 10 (50 substeps of 2 ms per step), no renderer, no camera.
Prints, for stock and FastOSC:
  * env.step rate (steps/s): ``--repeats`` timed chunks of ``--steps`` steps with uniformly
    random actions, stock and fast chunks interleaved, each after an (untimed) reset; best
    and median, and the ratio fast/stock;
  * the per-substep time of the pieces of a substep, measured in a separate pass with
    timers around them: mj_step1/2, robot.control and inside it the arm controller's
    ``set_goal`` (amortised over the step's substeps) and ``run_controller`` (which includes
    ``update``), the composite's ``update_state`` (base-frame read, twice per substep), the
    gripper controller; and the observables update;
  * with ``--profile``: a cProfile breakdown of one run (time per substep by function).
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402
import robosuite  # noqa: E402
from robosuite.controllers.parts.arm.osc import OperationalSpaceController  # noqa: E402

from mv_bench.robots.fast_osc import FastOSC, use_fast_osc_env  # noqa: E402


def make_env(fast: bool, seed: int = 0):
    env = robosuite.make(
        "Lift",
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=10,
        horizon=100000,
        seed=seed,
    )
    if fast:
        use_fast_osc_env(env)
    env.reset()
    ctrl = env.robots[0].composite_controller.part_controllers["right"]
    expected = FastOSC if fast else OperationalSpaceController
    assert type(ctrl) is expected, (type(ctrl), expected)
    return env


def substeps_per_step(env) -> int:
    return int(round(env.control_timestep / env.model_timestep))


def timed_run(env, actions) -> float:
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t


# Timed pieces of a substep: (label, getter of the object, attribute name).
_PIECES = [
    ("mj_step1", lambda env: env.sim, "step1"),
    ("mj_step2", lambda env: env.sim, "step2"),
    ("robot.control (all)", lambda env: env.robots[0], "control"),
    ("  arm set_goal", lambda env: env.robots[0].composite_controller.part_controllers["right"], "set_goal"),
    ("  arm run_controller", lambda env: env.robots[0].composite_controller.part_controllers["right"], "run_controller"),
    ("  base pose (update_state x2)", lambda env: env.robots[0].composite_controller, "update_state"),
    ("  gripper run_controller", lambda env: env.robots[0].composite_controller.part_controllers["right_gripper"],
     "run_controller"),
    ("observables", lambda env: env, "_update_observables"),
]


class _Timers:
    """perf_counter accumulators around the _PIECES of one env (instance attributes, so
    nothing global is touched); ``remove`` restores the instances."""

    def __init__(self, env):
        self.t = {label: 0.0 for label, _, _ in _PIECES}
        self._saved = []
        for label, get, name in _PIECES:
            obj = get(env)
            had = name in obj.__dict__
            self._saved.append((obj, name, had, obj.__dict__.get(name)))
            setattr(obj, name, self._wrap(getattr(obj, name), label))

    def _wrap(self, fn, key):
        t = self.t
        clock = time.perf_counter

        def wrapped(*args, **kwargs):
            t0 = clock()
            out = fn(*args, **kwargs)
            t[key] += clock() - t0
            return out

        return wrapped

    def remove(self):
        for obj, name, had, value in reversed(self._saved):
            if had:
                setattr(obj, name, value)
            else:
                del obj.__dict__[name]


def controller_times(env, actions):
    """Per-substep µs of each piece in _PIECES, plus the whole env.step."""
    timers = _Timers(env)
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    total = time.perf_counter() - t0
    timers.remove()
    n_sub = len(actions) * substeps_per_step(env)
    per = {k: v / n_sub * 1e6 for k, v in timers.t.items()}
    per["env.step (all, with timers)"] = total / n_sub * 1e6
    return per


def profile_breakdown(env, actions, label, top=25):
    n_sub = len(actions) * substeps_per_step(env)
    pr = cProfile.Profile()
    pr.enable()
    for a in actions:
        env.step(a)
    pr.disable()
    st = pstats.Stats(pr)
    rows = []
    for (fname, line, func), (cc, nc, tt, ct, callers) in st.stats.items():
        short = f"{os.path.basename(fname)}:{line}({func})" if line else func
        rows.append((ct, tt, nc, short))
    rows.sort(reverse=True)
    total = max(r[0] for r in rows)
    print(f"\n--- cProfile, {label}: {total / n_sub * 1e6:.1f} us per substep under the profiler ---")
    print(f"{'cum us/sub':>10} {'self us/sub':>11} {'calls/sub':>9}  function")
    for ct, tt, nc, short in rows[:top]:
        print(f"{ct / n_sub * 1e6:10.1f} {tt / n_sub * 1e6:11.1f} {nc / n_sub:9.2f}  {short}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=50, help="steps per timed chunk")
    p.add_argument("--repeats", type=int, default=8, help="timed chunks per variant (interleaved)")
    p.add_argument("--profile", action="store_true")
    args = p.parse_args(argv)

    envs = {"stock": make_env(False), "fast": make_env(True)}
    n_sub = substeps_per_step(envs["stock"])
    rng = np.random.default_rng(0)
    low, high = envs["stock"].action_spec
    actions = rng.uniform(low, high, size=(args.steps, len(low)))

    for env in envs.values():  # warm-up (numba kernels, caches)
        timed_run(env, actions[:20])

    # Interleaved chunks; the machine may be shared, so report the best and the median.
    times = {k: [] for k in envs}
    ctrl = {k: [] for k in envs}
    for _ in range(args.repeats):
        for name, env in envs.items():
            env.reset()
            times[name].append(timed_run(env, actions))
            env.reset()
            ctrl[name].append(controller_times(env, actions))

    print(
        f"Lift/Panda, OSC_POSE (delta, base frame), control_freq 10 ({n_sub} substeps/step), no camera; "
        f"{args.repeats} interleaved chunks of {args.steps} steps"
    )
    print(f"  {'':5s}  {'steps/s best':>12} {'median':>8}  {'us/substep best':>15}")
    best_rate = {}
    for name in envs:
        t = np.array(times[name])
        best_rate[name] = args.steps / t.min()
        print(
            f"  {name:5s}  {best_rate[name]:12.1f} {args.steps / np.median(t):8.1f}  "
            f"{t.min() / args.steps / n_sub * 1e6:15.1f}"
        )
    med = {k: args.steps / np.median(v) for k, v in times.items()}
    print(f"  ratio fast/stock: {best_rate['fast'] / best_rate['stock']:.2f}x (best), "
          f"{med['fast'] / med['stock']:.2f}x (median)")

    print("Per-substep time by piece, us (separate pass with timers; min over chunks):")
    labels = list(ctrl["stock"][0])
    print(f"  {'':32s} {'stock':>8} {'fast':>8}")
    for label in labels:
        vals = [min(c[label] for c in ctrl[name]) for name in envs]
        print(f"  {label:32s} {vals[0]:8.2f} {vals[1]:8.2f}")
    arm = {name: min(c["  arm set_goal"] + c["  arm run_controller"] for c in ctrl[name]) for name in envs}
    print(f"  {'arm controller (set_goal+run)':32s} {arm['stock']:8.2f} {arm['fast']:8.2f}   "
          f"({arm['stock'] / arm['fast']:.1f}x less)")
    print("  (arm set_goal runs once per step, amortised per substep; arm run_controller includes")
    print("   update(); base pose = CompositeController.update_state, called twice per substep)")

    if args.profile:
        prof_actions = rng.uniform(low, high, size=(200, len(low)))
        for name, env in envs.items():
            env.reset()
            profile_breakdown(env, prof_actions, name)


if __name__ == "__main__":
    main()
