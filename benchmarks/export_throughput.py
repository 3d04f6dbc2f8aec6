"""LeRobot export throughput and memory, against collection measured in the same run.

    python benchmarks/export_throughput.py [--dataset PATH.hdf5] [--task door] [--view multiview] [--episodes 5]

Collects ``--episodes`` expert demos of the task (one worker) and times it: the collection
cost per demo step. Then exports, each in a fresh process (the figures include its start
and imports), the collected dataset and, given ``--dataset``, that one too (e.g. 200 demos
of the same task and view), and prints each export's wall time, its peak resident memory
(the process's VmHWM) and the ratio of the export time to the time collecting that many
demo steps takes at the measured rate. The default run is small (5 demos). So few demos
spread the env's construction over few steps: a slower collection rate, so a flattering ratio
for a large ``--dataset`` (measure with ``--episodes 40`` or more); the small export's own
ratio is mostly process start.
"""
import argparse
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import h5py  # noqa: E402

from mv_bench.data.collect import collect  # noqa: E402

# the child reports its own peak RSS (VmHWM): a forked child's ru_maxrss would start from
# this process's, which holds MuJoCo and a collection
EXPORT = ("import sys; from mv_bench.export.lerobot import export_lerobot; "
          "export_lerobot(sys.argv[1], sys.argv[2], progress=False); "
          "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])")


def export_in_child(dataset: str, out: str):
    """Export in a new process; returns (wall seconds, that process's peak RSS in MiB)."""
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", EXPORT, dataset, out], capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"export of {dataset} failed: {proc.stderr.strip().splitlines()[-1]}")
    return seconds, int(proc.stdout.split()[-1]) / 1024.0  # VmHWM is in KiB


def steps_of(dataset: str) -> tuple:
    with h5py.File(dataset, "r") as f:
        demos = [k for k in f["data"] if k.startswith("demo_")]
        return len(demos), int(sum(f["data"][k].attrs["num_samples"] for k in demos))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", default=None, help="also export this dataset (of the same task and view)")
    parser.add_argument("--task", default="door")
    parser.add_argument("--view", default="multiview")
    parser.add_argument("--episodes", type=int, default=5, help="demos to collect for the collection rate")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        collected = os.path.join(tmp, "collected.hdf5")
        report = collect(args.task, args.view, args.episodes, collected, seed=0, workers=1, counts=(), progress=False)
        per_step = report.seconds / report.steps  # collect's own clock, as `mv-bench collect` reports it
        print(f"collect {args.task}/{args.view}: {report.demos} demos, {report.steps} steps in {report.seconds:.1f} s "
              f"(1 worker): {1 / per_step:.1f} demo steps/s")
        targets = [collected] + ([args.dataset] if args.dataset else [])
        for i, dataset in enumerate(targets):
            demos, steps = steps_of(dataset)
            seconds, peak = export_in_child(dataset, os.path.join(tmp, f"export{i}"))
            collecting = steps * per_step
            print(f"export {os.path.basename(dataset)}: {demos} demos, {steps} frames in {seconds:.1f} s "
                  f"({steps / seconds:.0f} frames/s), peak memory {peak:.0f} MiB; collecting {steps} steps takes "
                  f"{collecting:.1f} s at the rate above: export/collection = {seconds / collecting:.3f}")


if __name__ == "__main__":
    main()
