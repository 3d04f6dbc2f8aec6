"""Training throughput of the paper's BC policy: one member, five sequential members, and the
five-member ensemble trained as one batched model (``mv_bench.training.ensemble``).

    python benchmarks/train_throughput.py [--device cpu|cuda] [--batch 64] [--steps 5] [--rounds 3]

The network is ``configs/bc_paper.json``'s (48x64 RGB-D, early fusion, FC 512-512; the
first layer initialised orthogonally, which does not change the cost) on synthetic data
held in memory like ``mv-bench train`` holds a dataset. A training step is what
``mv-bench train`` does per step: gather the batch, process the images, forward, MSE,
backward, Adam.

* one member: a plain robomimic ActorNetwork with its own Adam (a separate run);
* five sequential: five such networks stepped one after another (five separate runs);
* batched ensemble: one ``EnsembleActor`` of five, each member on its own batch.

samples/s counts member-samples (a batched step of 5 x 64 is 320). The modes are
measured in interleaved rounds, in this one process; each mode's best round is reported
(as ``timeit`` does: on a shared machine the slower rounds measure the other jobs), with
the median beside it, and the ratio is taken between best rounds. Target: batched >= 3x
five sequential.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

SHAPES = {  # dataset layout (mv_bench.tasks.base)
    "basecam_image": ((48, 64, 3), "uint8"),
    "basecam_depth": ((48, 64, 1), "float32"),
    "robot0_base_to_eef_pos": ((3,), "float32"),
    "robot0_base_to_eef_quat": ((4,), "float32"),
    "robot0_gripper_qpos_history": ((6,), "float32"),
}
NET_SHAPES = {"basecam_image": [3, 48, 64], "basecam_depth": [1, 48, 64], "robot0_base_to_eef_pos": [3],
              "robot0_base_to_eef_quat": [4], "robot0_gripper_qpos_history": [6]}
ACTION_DIM = 7


def synthetic_data(n, seed=0):
    import torch

    rng = np.random.default_rng(seed)
    obs = {}
    for key, (shape, dtype) in SHAPES.items():
        if dtype == "uint8":
            obs[key] = torch.from_numpy(rng.integers(0, 256, (n, *shape), dtype=np.uint8))
        else:
            obs[key] = torch.from_numpy(rng.random((n, *shape), dtype=np.float32))
    actions = torch.from_numpy(rng.uniform(-1, 1, (n, ACTION_DIM)).astype(np.float32))
    return {"obs": obs, "actions": actions}


def setup(members, batch, device, data):
    """(trainer, plain single networks with optimisers) for the bc_paper architecture."""
    from collections import OrderedDict

    import robomimic.utils.obs_utils as ObsUtils
    from robomimic.algo import algo_factory

    from mv_bench.training import train as T
    from mv_bench.training.ensemble import build_members

    config = T.load_config(os.path.join(ROOT, "configs", "bc_paper.json"), max(members, 2), init="orthogonal")
    with config.values_unlocked():
        config.algo.ensemble.n = members
    ObsUtils.initialize_obs_utils_with_config(config)
    shapes = OrderedDict((k, NET_SHAPES[k]) for k in sorted(NET_SHAPES))
    algo = algo_factory("bc_ensemble", config, obs_key_shapes=shapes, ac_dim=ACTION_DIM, device=device)
    modalities = T.obs_modalities(config)
    trainer = T.EnsembleTrainer(algo, data, None, batch, seed=0, modalities=modalities)
    singles = []
    for net in build_members(algo, members, seed=1):
        net = net.to(device)
        singles.append((net, T.make_optimizer(algo.optim_params.policy, net.parameters())))
    return trainer, singles, modalities


def single_step(net, opt, data, idx, modalities, device):
    from mv_bench.training import train as T

    obs = T.process_obs({k: v[idx].to(device) for k, v in data["obs"].items()}, modalities)
    actions = data["actions"][idx].to(device)
    loss = ((net(obs) - actions) ** 2).mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss


def measure(fn, steps, device):
    import torch

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize()

    sync()
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(steps):
        fn()
    sync()
    return time.perf_counter() - start, time.process_time() - cpu


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="cpu or cuda (default: cuda if available)")
    parser.add_argument("--batch", type=int, default=64, help="batch per member (the paper: 64)")
    parser.add_argument("--members", type=int, default=5)
    parser.add_argument("--steps", type=int, default=3, help="steps per mode per round")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--samples", type=int, default=4096, help="synthetic dataset size")
    parser.add_argument("--json", default=None, help="also write the numbers to this file")
    args = parser.parse_args(argv)

    import torch

    from mv_bench.compat import robomimic as compat
    from mv_bench import training

    compat.apply()
    training.register()
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    data = synthetic_data(args.samples)
    trainer, singles, modalities = setup(args.members, args.batch, device, data)
    n, b = args.members, args.batch
    gen = torch.Generator().manual_seed(0)

    def idx_single():
        return torch.randint(0, args.samples, (b,), generator=gen)

    def one():
        net, opt = singles[0]
        single_step(net, opt, data, idx_single(), modalities, device)

    def sequential():
        for net, opt in singles:
            single_step(net, opt, data, idx_single(), modalities, device)

    def batched():
        trainer.step(torch.randint(0, args.samples, (n, b), generator=gen))

    modes = {"one member": (one, b), f"{n} sequential members": (sequential, n * b),
             f"batched ensemble of {n}": (batched, n * b)}
    for fn, _ in modes.values():
        for _ in range(args.warmup):
            fn()
    rates = {name: [] for name in modes}
    cpu_rates = {name: [] for name in modes}
    for _ in range(args.rounds):
        for name, (fn, samples) in modes.items():
            wall, cpu = measure(fn, args.steps, device)
            rates[name].append(samples * args.steps / wall)
            cpu_rates[name].append(samples * args.steps / cpu)
    best = {name: max(r) for name, r in rates.items()}
    median = {name: statistics.median(r) for name, r in rates.items()}
    cpu_best = {name: max(r) for name, r in cpu_rates.items()}
    seq_name, bat_name = f"{n} sequential members", f"batched ensemble of {n}"
    ratio = best[bat_name] / best[seq_name]
    median_ratio = median[bat_name] / median[seq_name]
    cpu_ratio = cpu_best[bat_name] / cpu_best[seq_name]

    dev = torch.cuda.get_device_name(device) if device.type == "cuda" else \
        f"cpu ({torch.get_num_threads()} threads, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    print(f"train_throughput: bc_paper network, batch {b} per member, {args.rounds} rounds x {args.steps} steps, "
          f"device {dev}, torch {torch.__version__}")
    print(f"{'mode':28s}{'samples/s':>11s}{'(median)':>10s}{'per CPU-s':>11s}   samples/s of each round")
    for name in modes:
        print(f"{name:28s}{best[name]:11.1f}{median[name]:10.1f}{cpu_best[name]:11.1f}   "
              + " ".join(f"{r:.1f}" for r in rates[name]))
    print(f"speed-up of the batched ensemble over {n} sequential members: {ratio:.2f}x "
          f"(medians: {median_ratio:.2f}x; per CPU-second: {cpu_ratio:.2f}x); target >= 3x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": dev, "batch": b, "members": n, "samples_per_s": best, "median_samples_per_s": median,
                       "samples_per_cpu_s": cpu_best, "rounds": rates, "ratio": ratio, "median_ratio": median_ratio,
                       "cpu_ratio": cpu_ratio}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
