"""Tests for the scripted MVLift and MVStack experts (mv_bench.experts.lift / .stack):
success in both views within the horizon, action bounds, reproducibility from the
expert's own generator, DART noise (clean actions recorded, noisy ones executed), varied
per-episode style, and closed-loop recovery when an object is moved under the expert."""
import numpy as np
import pytest

from mv_bench.experts import DARTNoise, make_expert, run_episode
from mv_bench.experts.lift import LiftExpert
from mv_bench.experts.stack import StackExpert
from mv_bench.tasks import scene as S
from mv_bench.tasks import make_env

TASKS = ("lift", "stack")
VIEWS = ("fixed", "multiview")


@pytest.fixture(scope="module")
def envs():
    made = {(t, v): make_env(t, view=v, seed=0) for t in TASKS for v in VIEWS}
    yield made
    for e in made.values():
        e.close()


def logged(expert):
    """Wrap ``expert.act`` to keep every (executed, clean) pair it returns."""
    log, act = [], expert.act

    def wrapped(obs):
        executed, clean = act(obs)
        log.append((np.array(executed, copy=True), np.array(clean, copy=True)))
        return executed, clean

    expert.act = wrapped
    return log


def expert_for(env, seed, noise=None):
    return make_expert(env, np.random.default_rng(10_000 + seed), noise)


# --- success -----------------------------------------------------------------------------------
@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("task", TASKS)
def test_five_seeded_episodes_succeed_within_horizon(envs, task, view):
    env = envs[(task, view)]
    lengths = []
    for seed in range(5):
        expert = expert_for(env, seed)
        assert isinstance(expert, LiftExpert if task == "lift" else StackExpert)
        log = logged(expert)
        success, steps, _ = run_episode(env, expert, seed=seed)
        assert success, (task, view, seed, expert.phase)
        # MVEnv ends an episode once success has held 0.5 s, so a success inside the
        # horizon ends it early; the hold is included in ``steps``
        assert steps < env.horizon and env.done
        assert env._check_success()
        executed, clean = (np.array(x) for x in zip(*log))
        assert executed.shape == clean.shape == (steps, env.action_dim)
        assert np.all(np.abs(executed) <= 1.0) and np.all(np.abs(clean) <= 1.0)
        assert set(np.unique(clean[:, -1])) == {-1.0, 1.0}  # opened and closed
        np.testing.assert_array_equal(executed, clean)  # no noise asked for
        lengths.append(steps)
    assert len(set(lengths)) > 1  # per-episode speed and pauses vary the timing


def test_stack_expert_lets_go_before_success(envs):
    """Success needs blue on green with the gripper off it: the expert must release."""
    env = envs[("stack", "multiview")]
    expert = expert_for(env, 7)
    success, _, _ = run_episode(env, expert, seed=7)
    assert success and expert.phase in ("release", "retreat")
    assert not env.check_contact(env.robots[0].gripper["right"], env.blue)
    blue, green = env.sim.data.body_xpos[env.blue_body_id], env.sim.data.body_xpos[env.green_body_id]
    assert np.linalg.norm(blue[:2] - green[:2]) < 0.012  # set down near green's centre


@pytest.mark.parametrize("seed", [3, 8, 11])
def test_stack_expert_opens_within_its_drop_height_above_green_and_centred(envs, seed):
    """The release starts where blue's bottom is less than the episode's drop height
    (at most 12 mm) above green's top, or rests on it, within 6 mm of the placing spot."""
    env = envs[("stack", "fixed")]
    expert = expert_for(env, seed)
    plan = expert._plan
    at_release = []

    def watched(obs):
        before = expert.phase
        out = plan(obs)
        if before == "lower" and expert.phase == "release":
            blue, green = env.sim.data.body_xpos[env.blue_body_id], env.sim.data.body_xpos[env.green_body_id]
            at_release.append(((blue[2] - S.BLOCK_HALF) - (green[2] + S.BLOCK_HALF), np.linalg.norm(blue[:2] - green[:2])))
        return out

    expert._plan = watched
    success, _, _ = run_episode(env, expert, seed=seed)
    assert success and len(at_release) == 1
    drop, off = at_release[0]
    assert -0.003 < drop < expert.drop_height <= 0.012 and off < 0.006 + 0.003  # the spot is within 3 mm of green's centre


# --- reproducibility and style -----------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_same_seeds_give_identical_actions(envs, task):
    env = envs[(task, "multiview")]
    runs = []
    for global_seed, expert_seed in ((0, 3), (12345, 3), (0, 4)):
        np.random.seed(global_seed)  # the experts must not draw from the global generator
        expert = make_expert(env, np.random.default_rng(expert_seed))
        log = logged(expert)
        run_episode(env, expert, seed=3)
        runs.append(np.array([clean for _, clean in log]))
    assert runs[0].shape == runs[1].shape
    np.testing.assert_array_equal(runs[0], runs[1])
    # another expert seed, same episode: a different demonstration
    assert runs[0].shape != runs[2].shape or not np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("task", TASKS)
def test_style_is_drawn_per_episode(envs, task):
    env = envs[(task, "fixed")]
    styles = []
    for seed in range(6):
        expert = expert_for(env, seed)
        expert.reset(env.reset(seed=seed))
        styles.append((expert.speed, expert.hover, expert.offset_across, expert.grasp_depth,
                       expert.hesitate, expert.close_pause))
    speeds, hovers, across, depth, hesitate, pause = (np.array(s) for s in zip(*styles))
    assert np.all((speeds >= 0.6) & (speeds <= 1.0)) and np.ptp(speeds) > 0.05
    assert np.ptp(hovers) > 0.005 and np.ptp(across) > 0.002 and np.ptp(depth) > 0.001
    assert np.all(np.abs(across) <= 0.005) and np.all((depth > -0.004) & (depth < 0.005))
    assert len(set(pause)) > 1 or len(set(hesitate)) > 1


def test_lift_waits_a_varied_time_after_closing(envs):
    """Between the first close command and the lift-off the expert holds still for the
    fingers to settle plus a random pause."""
    env = envs[("lift", "fixed")]
    waits = []
    for seed in range(5):
        expert = expert_for(env, seed)
        obs, done, t, closed_at = env.reset(seed=seed), False, 0, None
        expert.reset(obs)
        while not done:
            executed, clean = expert.act(obs)
            obs, _, done, _ = env.step(executed)
            t += 1
            if closed_at is None and clean[-1] > 0:
                closed_at = t
            if obs["block_pos"][2] > S.BLOCK_REST_Z + 0.005:
                break
        waits.append(t - closed_at)
    assert min(waits) >= 4 and len(set(waits)) > 1


# --- DART noise ---------------------------------------------------------------------------------
@pytest.mark.parametrize("task", TASKS)
def test_dart_records_clean_actions_and_still_succeeds(envs, task):
    env = envs[(task, "multiview")]
    expert = expert_for(env, 1, DARTNoise(sigma=0.1))
    log = logged(expert)
    success, steps, episode = run_episode(env, expert, seed=1, record=True)
    assert success and steps < env.horizon
    executed, clean = (np.array(x) for x in zip(*log))
    np.testing.assert_array_equal(np.array(episode["actions"]), clean)  # the dataset gets the clean ones
    assert np.all(np.abs(executed) <= 1.0) and np.all(np.abs(clean) <= 1.0)
    np.testing.assert_array_equal(executed[:, -1], clean[:, -1])  # gripper not perturbed
    diff = executed[:, :-1] - clean[:, :-1]
    assert np.all(np.any(diff != 0.0, axis=1))  # prob=1: every step perturbed
    inside = np.abs(executed[:, :-1]) < 1.0  # not clipped
    assert 0.07 < diff[inside].std() < 0.13


# --- closed loop ----------------------------------------------------------------------------------
def run_disturbed(env, expert, seed, disturb):
    """One episode in which ``disturb(obs, t)`` may move things before the expert acts
    (returning True when it did). Returns (last info, last obs, steps)."""
    obs, done, t = env.reset(seed=seed), False, 0
    expert.reset(obs)
    while not done:
        if disturb(obs, t):
            env.sim.forward()
            obs = env._get_observations(force_update=True)
        executed, _ = expert.act(obs)
        obs, _, done, info = env.step(executed)
        t += 1
    return info, obs, t


def test_lift_expert_follows_a_moved_block(envs):
    env = envs[("lift", "multiview")]
    moved = []

    def disturb(obs, t):
        if t == 6:  # mid-reach, the block jumps 4 cm sideways and turns
            moved.append(obs["block_pos"][:2] + np.array([0.03, -0.03]))
            S.set_block_pose(env.sim, env.block, moved[0], 0.7)
        return t == 6

    info, obs, t = run_disturbed(env, expert_for(env, 2), 2, disturb)
    assert info["success"] and t < env.horizon
    assert np.linalg.norm(obs["block_pos"][:2] - moved[0]) < 0.02  # lifted where it was moved to


def test_stack_expert_follows_a_moved_green_block(envs):
    env = envs[("stack", "fixed")]
    expert = expert_for(env, 2)
    moved = []

    def disturb(obs, t):
        if expert.phase == "carry" and not moved:  # blue in the hand: green moves 3 cm
            g, b = obs["green_block_pos"][:2], obs["blue_block_pos"][:2]
            away = (g - b) / np.linalg.norm(g - b)
            moved.append(g + 0.03 * away)
            S.set_block_pose(env.sim, env.green, moved[0], 0.3)
            return True
        return False

    info, obs, t = run_disturbed(env, expert, 2, disturb)
    moved = moved[0] if moved else None
    assert moved is not None and info["success"] and t < env.horizon
    assert np.linalg.norm(obs["green_block_pos"][:2] - moved) < 0.005
    assert np.linalg.norm(obs["blue_block_pos"][:2] - moved) < 0.012
