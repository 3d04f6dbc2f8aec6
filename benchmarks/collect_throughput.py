"""Collection throughput: demo steps per second per worker, and the speed-up with 2
workers, measured in the same run on the same attempts.

    python benchmarks/collect_throughput.py [--task lift] [--view multiview] [--episodes 20]
"""
import argparse
import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

from mv_bench.data.collect import collect  # noqa: E402


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="lift")
    parser.add_argument("--view", default="multiview")
    parser.add_argument("--episodes", type=int, default=20)
    args = parser.parse_args()
    rates = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            out = os.path.join(tmp, f"w{workers}.hdf5")
            report = collect(args.task, args.view, args.episodes, out, seed=0, workers=workers, counts=(), progress=False)
            rates[workers] = report.steps_per_second
            print(f"{args.task}/{args.view} workers={workers}: {report.demos} demos, {report.steps} steps in "
                  f"{report.seconds:.1f} s: {report.steps_per_second:.1f} demo steps/s "
                  f"({report.steps_per_second / workers:.1f} per worker)")
    print(f"speed-up with 2 workers: {rates[2] / rates[1]:.2f}x")


if __name__ == "__main__":
    main()
