"""The policy axis of suites (suite key ``policies``, mv_bench.harness.policies): the
default BC keeps its ids, names and hashes, BC-RNN gets its own; robomimic's own loop
trains BC-RNN into the harness's layout; a stateful (RNN) policy is evaluated one per
lane, so its episodes do not depend on the lanes; the report names each row's
architecture; and (slow) the smoke_policies suite end to end.
"""
import json
import os
import subprocess
import sys

import pytest

from demo_helpers import write_reach_dataset
from mv_bench.harness import records
from mv_bench.harness.evaluate import evaluate
from mv_bench.harness.jobs import Paths
from mv_bench.harness.suite import SuiteError, expand, load_suite
from mv_bench.report import model
from mv_bench.training.policy import CheckpointPolicy, act_batch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMOKE = os.path.join(ROOT, "configs", "suites", "smoke_policies.json")
BC_RNN = os.path.join(ROOT, "configs", "bc_rnn.json")
PER_EPISODE = ("episode_seeds", "episode_success", "episode_returns", "episode_steps", "episode_base_yaw")


def jobs_of(*overrides) -> dict:
    return {j.id: j for j in expand(load_suite(SMOKE, list(overrides)))}


# --------------------------------------------------------------------------------------
# suites
# --------------------------------------------------------------------------------------
def test_each_policy_trains_in_every_view_and_the_default_keeps_its_ids_and_hashes():
    both = jobs_of()
    bc_only = jobs_of('policies=["bc"]')
    assert sorted(both) == sorted([*bc_only, "train/door/multiview/bc_rnn/4demos/seed1",
                                   "eval/door/multiview/bc_rnn/4demos/seed1/multiview"])
    assert all(both[i].config_hash == job.config_hash and both[i].params == job.params for i, job in bc_only.items())
    train = both["train/door/multiview/bc_rnn/4demos/seed1"]
    assert train.params["config"] == BC_RNN and train.params["trainer"] == "robomimic"
    assert train.params["overrides"] == {"train": {"num_epochs": 1, "batch_size": 16}}  # the suite's train.overrides
    assert "ensemble" not in train.params and "patience" not in train.params  # robomimic's loop has neither
    evals = {j.params["policy"]: j for j in both.values() if j.kind == "eval"}
    assert set(evals) == {"bc_multiview", "bc_rnn_multiview"}
    assert evals["bc_rnn_multiview"].deps == [train.id] and evals["bc_rnn_multiview"].params["architecture"] == "bc_rnn"
    paths = Paths(suite="smoke_policies", work="/w", results="/r")
    assert paths.train_dir(*paths.trained(train)) == "/w/train/door_multiview-bc_rnn_4demos_seed1"
    assert paths.checkpoint(*paths.trained(evals["bc_rnn_multiview"])) == paths.artifact(train)
    assert paths.policy(*paths.trained(evals["bc_multiview"])) == "/r/policies/smoke_policies/door_multiview_4demos_seed1.pth"
    # a policy's own settings change its jobs' hashes, and no other's
    wider = jobs_of('policies={"bc": {}, "bc_rnn": {"overrides": {"algo": {"rnn": {"hidden_dim": 100}}}}}')
    changed = {i for i in both if wider[i].config_hash != both[i].config_hash}
    assert changed == {i for i in both if "/bc_rnn/" in i}


def test_a_policy_like_a_built_in_one_is_a_new_name():
    jobs = jobs_of('policies={"bc_gru": {"like": "bc_rnn", "overrides": {"algo": {"rnn": {"rnn_type": "GRU"}}}}}')
    assert sorted(i for i in jobs if i.startswith("train/")) == ["train/door/multiview/bc_gru/4demos/seed1"]
    train = jobs["train/door/multiview/bc_gru/4demos/seed1"]
    assert train.params["trainer"] == "robomimic" and train.params["overrides"]["algo"]["rnn"]["rnn_type"] == "GRU"


@pytest.mark.parametrize("value, message", [
    ('["bc", "gpt"]', "unknown policy 'gpt' (known: bc, bc_rnn"),
    ('[]', "'policies' must be a non-empty list"),
    ('["bc", "bc"]', "names a policy twice"),
    ('{"Bc": {}}', "policy name 'Bc' must be lower-case"),
    ('{"bc_rnn": {"ensemble": 2}}', "policy 'bc_rnn' (robomimic training) has no setting 'ensemble'"),
    ('{"bc": {"epochs": 2}}', "policy 'bc' (mv_bench training) has no setting 'epochs'"),
    ('{"mine": {"like": "bc_rnn", "config": "nope.json"}}', "policy 'mine': config"),
    ('{"bc_rnn": {"overrides": {"algo": {"rnn": {"hiden_dim": 3}}}}}', "algo.rnn.hiden_dim"),
])
def test_bad_policies_are_one_line_errors(value, message):
    with pytest.raises(SuiteError) as err:
        load_suite(SMOKE, [f"policies={value}"])
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_policy_names_of_policies_and_view_sets_must_differ():
    with pytest.raises(SuiteError, match="give two policies the name 'bc_rnn_multiview'"):
        load_suite(SMOKE, ['view_sets={"rnn_multiview": [0.1]}'])


# --------------------------------------------------------------------------------------
# training with robomimic's loop, and evaluating a stateful policy
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rnn_run(tmp_path_factory):
    """BC-RNN (configs/bc_rnn.json) trained for one epoch by robomimic's own loop on 4
    MVDoor demos of 10 steps, as a bc_rnn train job trains it."""
    from mv_bench.compat.train import train_with_robomimic
    from mv_bench.harness.policies import training_config

    dataset = write_reach_dataset(str(tmp_path_factory.mktemp("data") / "door.hdf5"), 4, 10)
    out = str(tmp_path_factory.mktemp("bc_rnn"))
    config = training_config({"config": BC_RNN, "overrides": {"train": {"num_epochs": 1, "batch_size": 8}}})
    summary = train_with_robomimic(config, dataset, out, seed=0, demos=4, log=lambda *a: None)
    return out, summary


def test_robomimic_trains_bc_rnn_into_the_harness_layout(rnn_run):
    out, summary = rnn_run
    assert summary["checkpoint"] == os.path.join(out, "model_best.pth") and os.path.isfile(summary["checkpoint"])
    with open(os.path.join(out, "log.jsonl")) as f:
        lines = [json.loads(line) for line in f]
    assert [line["epoch"] for line in lines] == [1] and summary["valid_loss"] == lines[0]["valid_loss"]
    assert summary["trainer"] == "robomimic" and summary["best_epochs"] == [1] and summary["members"] == 1
    policy = CheckpointPolicy(summary["checkpoint"], device="cpu")
    assert policy.stateful and not policy.is_ensemble
    assert type(policy.rollout_policy.policy).__name__ == "BC_RNN"
    with pytest.raises(ValueError, match="stateful"):
        act_batch(policy, [{}, {}])


def test_a_stateful_policy_gives_the_same_episodes_with_several_lanes_as_with_one(rnn_run):
    _, summary = rnn_run
    built = []

    def factory():
        built.append(CheckpointPolicy(summary["checkpoint"], device="cpu"))
        return built[-1]

    results = {lanes: evaluate(factory, "door", "multiview", 3, env_seed=100, lanes=lanes, progress=False,
                               env_kwargs={"horizon": 12}) for lanes in (1, 3)}
    assert len(built) == 1 + 3  # one policy per lane: none serves two episodes at once
    for key in PER_EPISODE:
        assert results[1][key] == results[3][key], key
    assert results[3]["lanes"] == 3


# --------------------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------------------
def eval_record(policy, seed=1):
    return {"suite": "s", "task": "door", "policy": policy, "train_view": "multiview", "eval_view": "multiview",
            "demos": 4, "seed": seed, "episodes": 2, "successes": 1, "yaw_range": None}


def test_report_rows_name_the_policy_architecture():
    rows = model.leaderboard([eval_record(p) for p in ("bc_rnn_multiview", "bc_fixed", "bc_multiview", "bc_rnn_fixed")])
    assert [(w["policy"], w["label"]) for w in rows] == [
        ("bc_multiview", "π_m"), ("bc_fixed", "π_f"), ("bc_rnn_multiview", "π_m (BC-RNN)"),
        ("bc_rnn_fixed", "π_f (BC-RNN)")]
    trains = model.training([{"suite": "s", "task": "door", "train_view": "fixed", "architecture": "bc_rnn"},
                             {"suite": "s", "task": "door", "train_view": "multiview"}])  # an older record: BC
    assert [(w["policy"], w["label"]) for w in trains] == [("bc_multiview", "π_m"), ("bc_rnn_fixed", "π_f (BC-RNN)")]


# --------------------------------------------------------------------------------------
# end to end
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_the_smoke_policies_suite_trains_and_scores_bc_and_bc_rnn(tmp_path):
    """Minutes: collecting 4 Door demos, two trainings and two evaluations of 2 episodes."""
    results = str(tmp_path / "results")
    run = subprocess.run([sys.executable, "-m", "mv_bench.cli", "run", "--suite", SMOKE, "--results", results,
                          "--work", str(tmp_path / "work"), "--quiet"], cwd=ROOT, capture_output=True, text=True,
                         timeout=1800)
    assert run.returncode == 0, run.stderr[-3000:]
    evals = records.load_records(os.path.join(results, "runs"), kind="eval", suite="smoke_policies")
    assert sorted((r["policy"], r["architecture"]) for r in evals) == [("bc_multiview", "bc"),
                                                                        ("bc_rnn_multiview", "bc_rnn")]
    assert all(r["episodes"] == 2 for r in evals)
    trains = records.load_records(os.path.join(results, "runs"), kind="train", suite="smoke_policies")
    assert sorted(r["job"] for r in trains) == ["train/door/multiview/4demos/seed1",
                                                "train/door/multiview/bc_rnn/4demos/seed1"]
    assert "π_m (BC-RNN)" in run.stdout  # the leaderboard names the architecture
