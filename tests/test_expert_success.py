"""Every task's scripted expert succeeds in at least 95 % of 50 seeded episodes, in both
views, without noise and with the benchmark's collection DART noise: a collection of N
demos then needs about N attempts, and the task is one the expert solves. Each episode
runs within the task's demo horizon, as a collection runs it."""
import pytest

from mv_bench.experts import EXPERTS, DARTNoise, success_rate
from mv_bench.harness.suite import DEFAULTS
from mv_bench.tasks import TASKS, VIEWS


@pytest.mark.slow
@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "dart"])
@pytest.mark.parametrize("task", [t for t in TASKS if TASKS[t] in EXPERTS])
def test_expert_succeeds_in_95_percent_of_50_episodes(task, view, noisy):
    sigma = DEFAULTS["collect"]["dart_sigma"]
    noise = DARTNoise(sigma=sigma) if noisy and sigma > 0 else None
    rate, _ = success_rate(task, view, 50, noise)
    assert rate >= 0.95, f"{task}/{view}, DART sigma {sigma if noise else 0}: {rate:.0%} of 50"
