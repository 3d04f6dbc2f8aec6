"""Training throughput of the paper's BC policy: one member, five sequential members, and the
five-member ensemble trained as one batched model (``mv_bench.training.ensemble``), with
its members batched by ``vmap`` and by ``loop``.

    python benchmarks/train_throughput.py [--device cpu|cuda] [--batch 64] [--steps 5] [--rounds 3]

The network is ``configs/bc_paper.json``'s (48x64 RGB-D, early fusion, FC 512-512; the
first layer initialised orthogonally, which does not change the cost) on synthetic data
held in memory like ``mv-bench train`` holds a dataset. A training step is what
``mv-bench train`` does per step: gather the batch, process the images, forward, MSE,
backward, Adam.

* one member: a plain robomimic ActorNetwork with its own Adam (a separate run);
* five sequential: five such networks stepped one after another (five separate runs);
* batched ensemble (vmap / loop): one ``EnsembleActor`` of five, each member on its own
  batch, one optimizer step; ``algo.ensemble.batching`` ``"vmap"`` (one grouped call) and
  ``"loop"`` (the members in turn). ``mv-bench train``'s default, ``"auto"``, is the
  loop on a CPU and vmap elsewhere; its ratio is the headline.

samples/s counts member-samples (a batched step of 5 x 64 is 320). The modes are
measured in interleaved rounds, in this one process; each mode's best round is reported
(as ``timeit`` does: on a shared machine the slower rounds measure the other jobs), with
the median beside it, and the ratio is taken between best rounds. Target: batched >= 3x
five sequential.

On a CPU the last line bounds what any batching can gain: a step's floating-point
operations (counted by ``torch.utils.flop_counter``) at the rate five sequential members
reach, against the rate of one large float32 matmul on the same threads, measured in the
same run. Batching saves per-call overhead, not arithmetic, so where that ratio is near 1
no scheme reaches 3x.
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

    from mv_bench.training.config import load_config
    from mv_bench.training.data import obs_modalities
    from mv_bench.training.ensemble import build_members
    from mv_bench.training.loop import EnsembleTrainer, make_optimizer

    config = load_config(os.path.join(ROOT, "configs", "bc_paper.json"), max(members, 2), init="orthogonal")
    with config.values_unlocked():
        config.algo.ensemble.n = members
    ObsUtils.initialize_obs_utils_with_config(config)
    shapes = OrderedDict((k, NET_SHAPES[k]) for k in sorted(NET_SHAPES))
    algo = algo_factory("bc_ensemble", config, obs_key_shapes=shapes, ac_dim=ACTION_DIM, device=device)
    modalities = obs_modalities(config)
    trainer = EnsembleTrainer(algo, data, None, batch, seed=0, modalities=modalities)
    singles = []
    for net in build_members(algo, members, seed=1):
        net = net.to(device)
        singles.append((net, make_optimizer(algo.optim_params.policy, net.parameters())))
    return trainer, singles, modalities


def single_step(net, opt, data, idx, modalities, device):
    from mv_bench.training.data import process_obs

    obs = process_obs({k: v[idx].to(device) for k, v in data["obs"].items()}, modalities)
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

    from mv_bench import compat

    compat.apply()
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    from mv_bench.training.data import place_split

    data = place_split(synthetic_data(args.samples), device)  # on a GPU, where mv-bench train keeps it
    trainer, singles, modalities = setup(args.members, args.batch, device, data)
    actor = trainer.policy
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

    def batched(batching):
        def step():
            actor.batching = batching
            trainer.step(torch.randint(0, args.samples, (n, b), generator=gen))
        return step

    seq_name = f"{n} sequential members"
    batched_names = {mode: f"batched of {n}, {mode}" for mode in ("vmap", "loop")}
    modes = {"one member": (one, b), seq_name: (sequential, n * b)}
    modes.update({name: (batched(mode), n * b) for mode, name in batched_names.items()})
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
    actor.batching = "auto"
    auto = actor.resolved_batching()
    ratios = {mode: best[name] / best[seq_name] for mode, name in batched_names.items()}
    median_ratios = {mode: median[name] / median[seq_name] for mode, name in batched_names.items()}
    cpu_ratios = {mode: cpu_best[name] / cpu_best[seq_name] for mode, name in batched_names.items()}
    ceiling = compute_ceiling(singles[0], data, modalities, device, b, best[seq_name]) if device.type == "cpu" else None

    dev = torch.cuda.get_device_name(device) if device.type == "cuda" else \
        f"cpu ({torch.get_num_threads()} threads, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    print(f"train_throughput: bc_paper network, batch {b} per member, {args.rounds} rounds x {args.steps} steps, "
          f"device {dev}, torch {torch.__version__}")
    print(f"{'mode':28s}{'samples/s':>11s}{'(median)':>10s}{'per CPU-s':>11s}   samples/s of each round")
    for name in modes:
        print(f"{name:28s}{best[name]:11.1f}{median[name]:10.1f}{cpu_best[name]:11.1f}   "
              + " ".join(f"{r:.1f}" for r in rates[name]))
    for mode in batched_names:
        print(f"speed-up of the batched ensemble ({mode}) over {n} sequential members: {ratios[mode]:.2f}x "
              f"(medians: {median_ratios[mode]:.2f}x; per CPU-second: {cpu_ratios[mode]:.2f}x)")
    print(f"mv-bench train's default on {device.type} (batching auto = {auto}): {ratios[auto]:.2f}x; target >= 3x")
    if ceiling:
        print(f"compute ceiling: {ceiling['mflop_per_sample']:.1f} MFLOP per member-sample (convolutions and "
              f"matmuls, forward and backward); five sequential members run at {ceiling['achieved_gflops']:.0f} "
              f"GFLOP/s, a {ceiling['matmul_size']}^2 matmul at {ceiling['matmul_gflops']:.0f} GFLOP/s: no batching "
              f"can exceed {ceiling['max_ratio']:.2f}x here")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": dev, "batch": b, "members": n, "samples_per_s": best, "median_samples_per_s": median,
                       "samples_per_cpu_s": cpu_best, "rounds": rates, "ratios": ratios,
                       "median_ratios": median_ratios, "cpu_ratios": cpu_ratios, "auto_batching": auto,
                       "ratio": ratios[auto], "compute_ceiling": ceiling}, f, indent=1)
    return 0


def compute_ceiling(single, data, modalities, device, batch, sequential_rate, size=2048, repeats=10):
    """The most any batching can speed training up on this CPU: (peak matmul FLOP/s) /
    (FLOP/s five sequential members achieve), with the step's FLOPs counted."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    net, opt = single
    with FlopCounterMode(display=False) as counter:
        single_step(net, opt, data, torch.arange(batch), modalities, device)
    per_sample = counter.get_total_flops() / batch
    a, b = torch.randn(size, size), torch.randn(size, size)
    for _ in range(3):
        a @ b
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeats):
            a @ b
        best = min(best, time.perf_counter() - start)
    matmul = 2 * size ** 3 * repeats / best
    achieved = per_sample * sequential_rate
    return {"mflop_per_sample": per_sample / 1e6, "achieved_gflops": achieved / 1e9, "matmul_gflops": matmul / 1e9,
            "matmul_size": size, "max_ratio": matmul / achieved}


if __name__ == "__main__":
    sys.exit(main())
