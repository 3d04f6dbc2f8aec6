"""Collect scripted-expert demonstrations into a robomimic dataset.

Attempt k (k = 0, 1, 2, ...) of a collection with seed s resets the env with seed
``s * 1_000_003 + k`` and gives the expert the generator ``default_rng([s, k])``, so an
attempt is a pure function of (task, view, s, k). Workers run attempts in parallel; the
main process keeps the successful ones in attempt order until it has the number asked
for, so the dataset does not depend on the number of workers. Failed attempts are
counted and reported, never written.

An attempt runs within the task's demo horizon (``demo_horizon``, shorter than the
horizon policies are scored with) unless ``env_kwargs`` sets a ``horizon``; the dataset's
env metadata records the task's own horizon, the one its policies play with.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import shutil
import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from mv_bench.data.dataset import DEMO_COUNTS, DatasetError, DatasetWriter, env_meta, finished_collection

_WORKER = {}


@dataclass
class CollectReport:
    demos: int
    attempts: int
    failures: int
    steps: int
    seconds: float

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds if self.seconds > 0 else float("nan")


def attempt_seeds(seed: int, attempt: int):
    """(env seed, expert generator seed) of attempt ``attempt``."""
    return seed * 1_000_003 + attempt, [seed, attempt]


def _init_worker(task, view, env_kwargs, noise):
    import mv_bench  # noqa: F401
    from mv_bench.tasks import make_env

    _WORKER["env"] = make_env(task, view=view, **env_kwargs)
    _WORKER["noise"] = noise


def _run_attempt(args):
    from mv_bench.experts import make_expert, run_episode

    seed, attempt = args
    env = _WORKER["env"]
    env_seed, expert_seed = attempt_seeds(seed, attempt)
    expert = make_expert(env, np.random.default_rng(expert_seed), _WORKER["noise"])
    success, steps, episode = run_episode(env, expert, seed=env_seed, record=True)
    if success:
        episode["seed"] = env_seed
    return attempt, success, steps, episode if success else None


def collect(task: str, view: str, episodes: int, out: str, seed: int = 0, workers: int = 1, noise=None,
            resume: bool = False, counts=DEMO_COUNTS, max_attempts_factor: float = 3.0, env_kwargs=None,
            progress: bool = True) -> CollectReport:
    """Collect ``episodes`` successful expert demos of ``task`` in ``view`` into ``out``.

    Raises ``RuntimeError`` if more than ``max_attempts_factor * episodes`` attempts are
    needed (a broken expert), leaving the parts resumable. With ``resume``, a finished
    dataset of the same settings at ``out`` is kept as it is and reported (a collection
    killed after its dataset was written); one of other settings is a DatasetError."""
    import mv_bench  # noqa: F401
    from mv_bench.experts import expert_class
    from mv_bench.tasks import make_env

    expert_class(task)  # NoExpertError before anything is written
    env_kwargs = dict(env_kwargs or {})
    attrs = {"task": task, "view": view, "dart_sigma": getattr(noise, "sigma", 0.0)}
    probe = make_env(task, view=view, **env_kwargs)
    try:
        meta = env_meta(probe)
        attempt_kwargs = {"horizon": probe.demo_horizon, **env_kwargs}
    finally:
        probe.close()
    if resume and os.path.exists(out):
        finished = finished_collection(out, meta, seed, counts, attrs)
        if finished is None or finished["demos"] != episodes:
            raise DatasetError(f"{out} exists and holds another collection; choose another path or remove it")
        shutil.rmtree(out + ".parts", ignore_errors=True)  # killed between the merge and the parts' removal
        return CollectReport(demos=finished["demos"], attempts=finished["demos"] + finished["failures"],
                             failures=finished["failures"], steps=finished["steps"], seconds=0.0)
    writer = DatasetWriter(out, meta, resume=resume)
    done = writer.done_attempts()
    next_attempt = done[-1] + 1 if done else 0
    have = len(done)
    failures = next_attempt - have
    max_attempts = int(max_attempts_factor * episodes) + 10
    steps, start = 0, time.perf_counter()
    bar = tqdm(total=episodes, initial=have, desc=f"collect {task}/{view}", disable=not progress)
    ctx = mp.get_context("spawn")
    pool = (ctx.Pool(workers, initializer=_init_worker, initargs=(task, view, attempt_kwargs, noise))
            if workers > 1 else None)
    if pool is None:
        _init_worker(task, view, attempt_kwargs, noise)
    try:
        while have < episodes:
            if next_attempt >= max_attempts:
                raise RuntimeError(f"{task}/{view}: only {have} successes in {next_attempt} attempts; the expert is failing")
            batch = [(seed, k) for k in range(next_attempt, next_attempt + max(workers * 2, episodes - have))]
            results = pool.imap(_run_attempt, batch) if pool else map(_run_attempt, batch)
            for attempt, success, n, episode in results:
                next_attempt = attempt + 1
                steps += n
                if success:
                    writer.add(attempt, episode)
                    have += 1
                    bar.update(1)
                    if have >= episodes:
                        break
                else:
                    failures += 1
                bar.set_postfix(failed=failures)
    except BaseException:
        writer.remove_if_empty()  # stopped before its first demo: nothing to resume
        raise
    finally:
        bar.close()
        if pool is not None:
            pool.terminate()
            pool.join()
        else:
            _WORKER.pop("env").close()
    n = writer.finalize(seed, counts=counts, extra_attrs={**attrs, "failures": failures})
    return CollectReport(demos=n, attempts=have + failures, failures=failures, steps=steps,
                         seconds=time.perf_counter() - start)
