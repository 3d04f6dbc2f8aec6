"""Evaluation throughput: episodes per minute of ``mv_bench.harness.evaluate`` with 1 and
2 workers on a real BC checkpoint, and the 2-worker scaling efficiency rate2 / (2 rate1).

    python benchmarks/eval_throughput.py [--episodes 16] [--repeats 3]

The checkpoint is built here, in a temporary folder: 4 MVDoor (multiview) expert demos
(``mv_bench.data.collect``), then ``bc`` (``configs/bc_quick.json``, one member) trained
for one epoch. It rarely opens the door, so most episodes run the full horizon (120
steps). Each repeat times one evaluation per worker count, in alternating order, of the
same episodes (seed 100); a rate is episodes / the call's wall time (policy loading, worker
start-up and env building included), and the reported rate is the median over repeats.
Both evaluations must give the same per-episode results; the script checks that too.
"""
import argparse
import functools
import os
import statistics
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

# Only light imports at the top: evaluate's spawned workers re-import this module (as
# __mp_main__), and each would otherwise load torch and robomimic for nothing.

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(ROOT, "configs", "bc_quick.json")
TASK, VIEW, DEMOS, ENV_SEED = "door", "multiview", 4, 100
PER_EPISODE = ("episode_success", "episode_returns", "episode_steps", "episode_base_yaw")


def build_checkpoint(folder: str) -> str:
    """Collect the demos and train the checkpoint in ``folder``; returns its path."""
    from mv_bench.data.collect import collect
    from mv_bench.training import train as T

    data = os.path.join(folder, "door.hdf5")
    report = collect(TASK, VIEW, DEMOS, data, seed=0, workers=1, counts=(), progress=False)
    print(f"collected {report.demos} {TASK}/{VIEW} demos ({report.steps} steps, {report.seconds:.1f} s)")
    config = T.load_config(QUICK, 1)
    with config.values_unlocked():
        config.train.num_epochs = 1
    summary = T.train(config, data, os.path.join(folder, "bc"), seed=0, demos=DEMOS, device=None, log=lambda *a: None)
    print(f"trained bc for {summary['epochs']} epoch: {summary['checkpoint']}")
    return summary["checkpoint"]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=16, help="episodes per evaluation (default 16)")
    parser.add_argument("--repeats", type=int, default=3, help="timed evaluations per worker count (default 3)")
    args = parser.parse_args()
    from mv_bench import compat
    from mv_bench.harness.evaluate import evaluate
    from mv_bench.training.policy import CheckpointPolicy

    compat.apply()  # robomimic's fixes and mv_bench's models, before training and loading

    rates = {1: [], 2: []}
    with tempfile.TemporaryDirectory() as tmp:
        factory = functools.partial(CheckpointPolicy, build_checkpoint(tmp))
        for repeat in range(args.repeats):
            results = {}
            for workers in ((1, 2) if repeat % 2 == 0 else (2, 1)):
                res = evaluate(factory, TASK, VIEW, args.episodes, env_seed=ENV_SEED, workers=workers, progress=False)
                results[workers] = res
                rate = 60.0 * res["episodes"] / res["wall_time_s"]
                rates[workers].append(rate)
                print(f"repeat {repeat + 1}, {workers} worker(s): {res['episodes']} episodes, {res['steps']} steps, "
                      f"{res['successes']} successes in {res['wall_time_s']:.1f} s: {rate:.1f} ep/min, "
                      f"{res['steps'] / res['wall_time_s']:.0f} steps/s")
            if any(results[1][key] != results[2][key] for key in PER_EPISODE):
                raise SystemExit("per-episode results differ between 1 and 2 workers")
    rate1, rate2 = statistics.median(rates[1]), statistics.median(rates[2])
    print(f"eval throughput: 1 worker {rate1:.1f} ep/min, 2 workers {rate2:.1f} ep/min, "
          f"scaling efficiency {rate2 / (2 * rate1):.2f}")


if __name__ == "__main__":
    main()
