"""Success rates of the scripted experts over seeded episodes, per (task, view).

    python benchmarks/expert_success.py [--episodes 100] [--tasks lift stack] [--dart-sigma 0.1] [--out docs/experts.md]

Episode i of a (task, view) pair is ``env.reset(seed=i)`` with expert seed 10_000 + i, within
the task's demo horizon (``mv_bench.experts.success_rate``), so the numbers are reproducible. Writes a Markdown table (with hardware and date) when --out is given.
"""
import argparse
import datetime
import os
import platform
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mv_bench  # noqa: E402,F401
from mv_bench.experts import EXPERTS, DARTNoise, success_rate  # noqa: E402
from mv_bench.tasks import TASKS, VIEWS  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--tasks", nargs="*", default=[t for t in sorted(TASKS) if TASKS[t] in EXPERTS])
    parser.add_argument("--dart-sigma", type=float, default=0.0, help="DART noise on executed actions (0: off)")
    parser.add_argument("--out", default=None, help="write (or, with DART, append) a Markdown table here")
    args = parser.parse_args()
    rows = []
    for task in args.tasks:
        for view in VIEWS:
            start = time.time()
            noise = DARTNoise(sigma=args.dart_sigma) if args.dart_sigma > 0 else None
            rate, mean_steps = success_rate(task, view, args.episodes, noise, progress=True)
            rows.append((task, view, rate, mean_steps, time.time() - start))
            print(f"{task:18s}{view:11s} success {rate:6.1%}  mean episode {mean_steps:5.1f} steps  ({rows[-1][-1]:.0f} s)")
    if args.out:
        dart = f", DART noise sigma {args.dart_sigma} on the executed actions" if args.dart_sigma > 0 else ""
        with open(args.out, "a" if args.dart_sigma > 0 else "w") as f:
            if not args.dart_sigma > 0:
                f.write("# Scripted expert success rates\n")
            f.write(f"\n{args.episodes} seeded episodes per (task, view){dart}; measured {datetime.date.today()} on "
                    f"{platform.processor() or platform.machine()} ({os.cpu_count()} cores) by "
                    f"`python benchmarks/expert_success.py --episodes {args.episodes}"
                    f"{f' --dart-sigma {args.dart_sigma}' if args.dart_sigma > 0 else ''}`.\n\n")
            f.write("| task | view | success | mean episode length (steps) |\n|---|---|---|---|\n")
            for task, view, rate, mean_steps, _ in rows:
                f.write(f"| {task} | {view} | {rate:.0%} | {mean_steps:.1f} |\n")


if __name__ == "__main__":
    main()
