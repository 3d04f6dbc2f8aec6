"""Tests for mv_bench.harness.evaluate (the evaluation engine) and batched inference in
mv_bench.training.policy.

Fixtures built here: a 4-demo MVDoor dataset of 10-step scripted reaches, a ``bc`` and a
2-member ``bc_ensemble`` checkpoint trained on it for one epoch (they fail the task: what
is tested is the plumbing, not the policy), and two recorded episodes of the Door expert,
which a stateful callable policy replays to succeed.
"""
import json
import multiprocessing as mp
import os
import signal

import numpy as np
import pytest

from demo_helpers import write_reach_dataset
from mv_bench.harness.evaluate import CONSTRUCTION_SEED, episode_seeds, evaluate
from mv_bench.data.collect import attempt_seeds
from mv_bench.tasks import make_env
from mv_bench.training import train as T
from mv_bench.training.policy import CallablePolicy, CheckpointPolicy, act_batch

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
QUICK = os.path.join(REPO_ROOT, "configs", "bc_quick.json")
DEMOS, DEMO_STEPS = 4, 10
#: evaluation seed of the replay tests: the Door expert (generator [seed, k]) succeeds in
#: episodes 1 (81 steps) and 2 (79 steps) within REPLAY_HORIZON, so episode 2 ends first
REPLAY_SEED, REPLAY_HORIZON, REPLAYED = 103, 100, (1, 2)


def base_key(obs):
    """An episode's identity from its first observation: its (privileged) base pose."""
    return tuple(np.round(np.asarray(obs["base_pose"], float), 9))


# --------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def door_dataset(tmp_path_factory):
    """4 MVDoor multiview demos of 10 steps: a proportional reach to a base-frame point."""
    return write_reach_dataset(str(tmp_path_factory.mktemp("data") / "door.hdf5"), DEMOS, DEMO_STEPS)


@pytest.fixture(scope="module")
def checkpoints(door_dataset, tmp_path_factory):
    """{"bc": path, "ensemble": path}: bc_quick for one epoch, 1 and 2 members."""
    out = {}
    for name, members in (("bc", 1), ("ensemble", 2)):
        config = T.load_config(QUICK, members)
        with config.values_unlocked():
            config.train.num_epochs = 1
        folder = str(tmp_path_factory.mktemp(name))
        out[name] = T.train(config, door_dataset, folder, seed=0, demos=DEMOS, device="cpu", log=lambda *a: None)[
            "checkpoint"]
    return out


@pytest.fixture(scope="module")
def expert_replays():
    """{base pose key: (actions, steps, return)} of the Door expert's episodes REPLAYED of
    the evaluation seeded REPLAY_SEED, in an env built as evaluate builds its envs."""
    from mv_bench.experts import make_expert, run_episode

    env = make_env("door", view="multiview", horizon=REPLAY_HORIZON, seed=CONSTRUCTION_SEED)
    seeds = episode_seeds(REPLAY_SEED, max(REPLAYED) + 1)
    table = {}
    for k in REPLAYED:
        expert = make_expert(env, np.random.default_rng([REPLAY_SEED, k]))
        success, steps, episode = run_episode(env, expert, seed=seeds[k], record=True)
        assert success, f"the Door expert failed episode {k}; pick another REPLAY_SEED"
        table[base_key(episode["obs"][0])] = (np.array(episode["executed_actions"]), steps, sum(episode["rewards"]),
                                              episode["obs"][0]["basecam_image"])
    env.close()
    return table


class Replay:
    """A stateful policy: plays back the recorded actions of the episode whose base pose
    it sees at its first step (zeros for any other episode: a failure). ``t`` is only
    valid after ``reset()``."""

    def __init__(self, table):
        self.table = table
        self.resets = 0
        self.t = None
        self.actions = None

    def reset(self):
        self.resets += 1
        self.t = 0
        self.actions = None

    def __call__(self, obs):
        if self.t == 0:
            entry = self.table.get(base_key(obs))
            self.actions = None if entry is None else entry[0]
        action = self.actions[self.t] if self.actions is not None and self.t < len(self.actions) else np.zeros(7)
        self.t += 1
        return action


PER_EPISODE = ("episode_seeds", "episode_success", "episode_returns", "episode_steps", "episode_base_yaw")


# --------------------------------------------------------------------------------------
# seeds and batched inference
# --------------------------------------------------------------------------------------
def test_episode_seeds_are_the_collection_attempt_seeds_and_never_meet_collection_seed_0():
    assert episode_seeds(100, 3) == [100_000_300, 100_000_301, 100_000_302]
    assert episode_seeds(7, 5) == [attempt_seeds(7, k)[0] for k in range(5)]
    assert not set(episode_seeds(100, 1000)) & set(episode_seeds(0, 100_000))


@pytest.mark.parametrize("name", ["bc", "ensemble"])
def test_act_batch_equals_one_call_per_observation(checkpoints, name):
    policy = CheckpointPolicy(checkpoints[name])
    env = make_env("door", view="multiview", horizon=20)
    observations = [env.reset(seed=s) for s in (1, 2, 3)]
    observations.append(env.step(np.full(7, 0.5))[0])
    env.close()
    policy.reset()
    one_by_one = np.stack([policy(obs) for obs in observations])
    batch = policy.act_batch(observations)
    assert batch.shape == (4, 7) and batch.dtype == np.float64
    np.testing.assert_allclose(batch, one_by_one, atol=1e-6, rtol=0)
    assert not np.allclose(batch[0], batch[1])  # rows are their own observations' actions
    np.testing.assert_array_equal(act_batch(policy, observations), batch)
    if name == "ensemble":
        np.testing.assert_allclose(policy.last_spreads, policy.spreads, atol=1e-6, rtol=0)
        assert policy.rollout_policy.last_member_actions.shape == (2, 4, 7)
        assert len(policy.spreads) == 4  # act_batch leaves the episode's spreads alone
    else:
        assert policy.last_spreads is None
    # the helper's fallback: one call per observation
    fn = CallablePolicy(lambda obs: obs["robot0_base_to_eef_pos"].sum() * np.ones(7))
    np.testing.assert_array_equal(act_batch(fn, observations), np.stack([fn(o) for o in observations]))


def test_the_mean_of_checkpoints_acts_with_their_mean_action_and_is_scored_from_the_command_line(
        checkpoints, tmp_path, capsys):
    from mv_bench.cli import main
    from mv_bench.training.policy import MeanPolicy

    paths = [checkpoints["bc"], checkpoints["ensemble"]]
    members = [CheckpointPolicy(p) for p in paths]
    mean = MeanPolicy([CheckpointPolicy(p) for p in paths])
    env = make_env("door", view="multiview", horizon=20)
    observations = [env.reset(seed=s) for s in (1, 2)]
    env.close()
    mean.reset()
    expected = np.mean([np.stack([m(o) for o in observations]) for m in members], axis=0)
    np.testing.assert_allclose(np.stack([mean(o) for o in observations]), expected, atol=1e-6, rtol=0)
    np.testing.assert_allclose(mean.act_batch(observations), expected, atol=1e-6, rtol=0)
    capsys.readouterr()
    assert main(["eval", "--policy", ",".join(paths), "--task", "door", "--view", "fixed", "--episodes", "2",
                 "--results", str(tmp_path), "--quiet"]) == 0
    name = os.path.basename(os.path.dirname(paths[0])) + "_mean2"
    with open(tmp_path / "runs" / "outside" / "eval" / name / "door" / "fixed.json") as f:
        record = json.load(f)
    assert record["policy_source"] == ",".join(paths) and record["episodes"] == 2
    assert main(["eval", "--policy", paths[0] + ",missing.pth", "--task", "door", "--view", "fixed",
                 "--name", "broken", "--results", str(tmp_path)]) == 2
    assert "missing.pth does not exist" in capsys.readouterr().err


# --------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------
def test_results_do_not_depend_on_the_worker_count(checkpoints):
    def factory():
        return CheckpointPolicy(checkpoints["bc"])

    kwargs = dict(env_seed=100, env_kwargs={"horizon": 12}, lanes=3, progress=False)
    one = evaluate(factory, "door", "multiview", 5, workers=1, **kwargs)
    two = evaluate(factory, "door", "multiview", 5, workers=2, **kwargs)
    for key in PER_EPISODE:
        assert one[key] == two[key], key
    assert one["episode_seeds"] == episode_seeds(100, 5)
    assert one["episode_steps"] == [12] * 5 and one["steps"] == 60
    assert one["episodes"] == 5 and one["successes"] == sum(one["episode_success"])
    assert one["success_rate"] == one["successes"] / 5
    assert len(set(one["episode_base_yaw"])) == 5 and max(map(abs, one["episode_base_yaw"])) < 1.0
    assert one["mean_base_yaw"] == pytest.approx(np.mean(one["episode_base_yaw"]))
    assert len(set(one["episode_returns"])) == 5
    assert (one["workers"], two["workers"], one["lanes"]) == (1, 2, 3)
    assert one["videos"] == {} and "mean_spread" not in one and one["wall_time_s"] > 0


def test_ensemble_evaluation_reports_the_member_spread(checkpoints):
    res = evaluate(lambda: CheckpointPolicy(checkpoints["ensemble"]), "door", "fixed", 3, workers=1,
                   env_kwargs={"horizon": 4}, progress=False)
    assert len(res["episode_spread"]) == 3 and all(0 < s < 1 for s in res["episode_spread"])
    assert res["mean_spread"] == pytest.approx(np.mean(res["episode_spread"]))  # equal-length episodes
    assert res["episode_base_yaw"] == [res["episode_base_yaw"][0]] * 3  # fixed view: one base pose


def test_stateful_policies_are_one_per_lane_reset_per_episode_and_videos_are_the_first_of_each(
        expert_replays, tmp_path):
    """Episodes 1 and 2 are replayed expert successes, 0 and 3 failures; with 3 lanes,
    episode 2 ends before episode 1, and episode 3 goes to the lane that frees first."""
    import imageio.v3 as iio

    results, built = {}, {}
    for workers in (1, 2):
        built[workers] = []

        def factory():
            built[workers].append(Replay(expert_replays))
            return built[workers][-1]

        results[workers] = evaluate(factory, "door", "multiview", 4, env_seed=REPLAY_SEED, workers=workers,
                                    env_kwargs={"horizon": REPLAY_HORIZON}, lanes=3, progress=False,
                                    video_dir=str(tmp_path / f"w{workers}"), video_stem="door")
    one, two = results[1], results[2]
    for key in PER_EPISODE:
        assert one[key] == two[key], key
    assert one["episode_success"] == [False, True, True, False]
    # a replay reproduces its recording exactly, in this process or a worker's
    recorded = {steps: ret for _, steps, ret, _ in expert_replays.values()}
    for k in REPLAYED:
        assert one["episode_returns"][k] == recorded[one["episode_steps"][k]]
    assert one["episode_steps"][0] == one["episode_steps"][3] == REPLAY_HORIZON
    assert one["episode_steps"][2] < one["episode_steps"][1]
    for workers in (1, 2):
        assert len(built[workers]) == 3 and sum(p.resets for p in built[workers]) == 4
    # videos: the first success (episode 1, though episode 2 ended first) and failure (0)
    assert set(one["videos"]) == {"success", "failure"}
    assert one["videos"]["success"] == str(tmp_path / "w1" / "door_success.gif")
    for outcome in ("success", "failure"):
        with open(one["videos"][outcome], "rb") as a, open(two["videos"][outcome], "rb") as b:
            assert a.read() == b.read()
    frames = iio.imread(one["videos"]["success"], index=None)
    assert frames.shape[1:] == (192, 256, 3) and 1 < len(frames) <= one["episode_steps"][1] + 1
    first_images = {steps: image for _, steps, _, image in expert_replays.values()}

    def distance(image):
        big = np.repeat(np.repeat(image, 4, axis=0), 4, axis=1).astype(float)
        return np.abs(frames[0].astype(float) - big).mean()

    assert distance(first_images[one["episode_steps"][1]]) < 0.5 * distance(first_images[one["episode_steps"][2]])
    failure = iio.imread(one["videos"]["failure"], index=None)
    assert failure.shape[1:] == (192, 256, 3) and len(failure) <= REPLAY_HORIZON + 1


def eval_workers():
    return [p for p in mp.active_children() if p.name.startswith("mv_bench-eval")]


def test_a_dying_worker_is_a_runtime_error_and_ctrl_c_stops_every_worker():
    calls = []

    def kill_a_worker(obs):
        calls.append(1)
        if len(calls) == 3:
            os.kill(next(p for p in eval_workers() if p.name == "mv_bench-eval-0").pid, signal.SIGKILL)
        return np.zeros(7)

    with pytest.raises(RuntimeError, match=r"evaluation worker 0 \(pid \d+\) died \(killed by SIGKILL\)"):
        evaluate(lambda: kill_a_worker, "door", "multiview", 4, workers=2, env_kwargs={"horizon": 20}, progress=False)
    assert eval_workers() == []

    def interrupt(obs):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        evaluate(lambda: interrupt, "door", "multiview", 2, workers=2, progress=False)
    assert eval_workers() == []


def test_a_worker_error_is_a_runtime_error_with_its_traceback():
    with pytest.raises(RuntimeError, match=r"(?s)evaluation worker \d \(pid \d+\) failed:.*horizonn"):
        evaluate(lambda: (lambda obs: np.zeros(7)), "door", "multiview", 2, workers=2,
                 env_kwargs={"horizonn": 5}, progress=False)
    assert eval_workers() == []
    with pytest.raises(ValueError, match="episodes"):
        evaluate(lambda: (lambda obs: np.zeros(7)), "door", "multiview", 0)


# --------------------------------------------------------------------------------------
# what the policy is given, and actions that are not finite
# --------------------------------------------------------------------------------------
class KeyRecorder:
    """A stateless policy with ``act_batch`` that records the keys of what it is given."""

    def __init__(self):
        self.seen = set()

    def reset(self):
        pass

    def __call__(self, obs):
        return self.act_batch([obs])[0]

    def act_batch(self, obs_list):
        for obs in obs_list:
            self.seen.update(obs)
        return np.zeros((len(obs_list), 7))


def test_policy_keys_filter_what_the_policy_is_given_and_the_result_lists_them(tmp_path):
    from mv_bench.harness.records import eval_result_fields
    from mv_bench.tasks import POLICY_KEYS

    for keys in (POLICY_KEYS, None):
        for batched in (True, False):
            recorder = KeyRecorder()
            policy = recorder if batched else CallablePolicy(recorder)
            res = evaluate(lambda: policy, "door", "multiview", 2, env_kwargs={"horizon": 2}, progress=False,
                           lanes=2, policy_keys=keys)
            assert res["observation_keys"] == sorted(recorder.seen)
            fields = eval_result_fields(res, str(tmp_path))
            assert fields["observation_keys"] == res["observation_keys"]
            if keys is not None:
                assert recorder.seen == set(POLICY_KEYS) and fields["privileged"] is False
            else:
                assert {"base_pose", *POLICY_KEYS} <= recorder.seen and fields["privileged"] is True
            assert res["episode_failure_reason"] == [None, None]
            assert not np.isnan(res["episode_base_yaw"]).any()  # read from the whole observation either way


class Poisoned:
    """Policy i of an evaluation (one per lane) acts with a NaN (policy 0) or an inf
    (policy 1) entry at step 2 of its first episode; zeros otherwise."""

    def __init__(self, i):
        self.i, self.episodes, self.t = i, 0, 0

    def reset(self):
        self.episodes += 1
        self.t = 0

    def __call__(self, obs):
        self.t += 1
        action = np.zeros(7)
        if self.episodes == 1 and self.t == 3:
            action[3 + self.i] = np.nan if self.i == 0 else np.inf
        return action


def test_a_non_finite_action_fails_its_episode_and_the_evaluation_goes_on(capsys):
    from mv_bench.harness.evaluate import NON_FINITE_ACTION

    results = {}
    for workers in (1, 2):
        made = []

        def factory():
            made.append(Poisoned(len(made)))
            return made[-1]

        results[workers] = evaluate(factory, "door", "multiview", 4, workers=workers, env_kwargs={"horizon": 5},
                                    lanes=2, progress=False)
    one, two = results[1], results[2]
    for key in PER_EPISODE + ("episode_failure_reason",):
        assert one[key] == two[key], key
    # episodes 0 and 1 (lanes 0 and 1) end at their third action, after 2 steps; 2 and 3 run to the horizon
    assert one["episode_failure_reason"] == [NON_FINITE_ACTION, NON_FINITE_ACTION, None, None]
    assert one["episode_steps"] == [2, 2, 5, 5] and one["episode_success"] == [False] * 4
    assert one["successes"] == 0 and one["episodes"] == 4
    err = capsys.readouterr().err
    assert "episode 0" in err and "non-finite action: entry 3 is nan (of 7)" in err
    assert "episode 1" in err and "entry 4 is inf" in err
