"""The evaluation engine: a policy's episodes in an mv_bench task, on several envs at once,
optionally in worker processes, with batched policy inference.

**Episodes.** Episode k of an evaluation with seed ``env_seed`` resets its env with
:func:`episode_seeds` ``(env_seed, n)[k]`` (``env_seed * 1_000_003 + k``, the reset seed of
collection attempt k, so evaluation seeds such as 100 never meet collection seed 0's). An
mv_bench episode is a function of its reset seed, its actions and (in the last bits) the
env's construction seed, which is why every env here is built with
:data:`CONSTRUCTION_SEED`. It runs until the env says it is done (success held, or the
horizon).

**Lanes.** The envs are ``lanes`` slots (:data:`LANES` by default, no more than there are
episodes) stepped in lockstep: at each step the policy acts for every lane with an
episode in progress, then every such lane steps. A lane whose episode ends takes the next
episode of the queue (lanes in order, when several end at once) and resets for it at the
next step. With ``workers=1`` every lane's env lives in this process; with ``workers=W``
they live in W spawn-context worker processes (lane j in worker ``j % W``), each holding
its lanes' envs and answering over a pipe; the policy stays in this process.

**Observations.** With ``policy_keys`` (a tuple of observation keys: the policy
observations, ``mv_bench.tasks.POLICY_KEYS``, for every policy the benchmark scores) a
policy is given only those keys of each observation; without it (None, the default) the
whole observation, privileged keys included. The result lists the keys the policy was
given (``observation_keys``).

**Non-finite actions.** An action with a NaN or infinite entry is refused by the env
(``mv_bench.tasks.NonFiniteActionError``, before anything moves, in this process or in a
worker): its episode ends there as a failure, its ``episode_failure_reason``
``"non-finite action"`` (None for every episode that ran to its end), and the evaluation
goes on with the next episode.

**Policies.** ``policy_factory()`` returns anything :func:`mv_bench.training.policy.as_policy`
accepts. A policy with ``act_batch(obs_list)`` (a :class:`~mv_bench.training.policy.CheckpointPolicy`)
is built once, and at each step runs once on the observations of all lanes in progress,
in lane order (batched inference); it must be stateless across steps (plain BC): its
``reset()`` is called at the start of every episode, of any lane. Any other policy (a
user's callable, which may keep state) and a ``stateful`` one (a BC-RNN checkpoint,
whose hidden state belongs to one episode) is built once per lane and called for its
lane's observation only, its ``reset()`` called before each of the lane's episodes; so
a stateful policy's episodes are the same whatever the number of lanes (tested).

**Same results whatever the worker count.** The lanes, the order in which they take
episodes and the batches the policy sees are set by ``lanes`` and ``episodes``, never by
``workers``, so per-episode success, return and steps are bit-for-bit the same for any
worker count (tested). This is why the batch is built from lanes and not from workers: a
network's output for one observation changes in its last bits with the size of the batch
(and, for some sizes, with its neighbours in it), which a closed-loop episode can
amplify. For the same reason results do depend, in those last bits, on ``lanes`` and on
``episodes``: keep both fixed when comparing runs.

**Workers** are spawned processes: each imports ``mv_bench`` (not torch) and builds its
envs before the first step. Python's spawn also re-imports the calling script's
``__main__`` module in each worker, so a script that calls :func:`evaluate` with workers
should keep heavy imports (torch, robomimic) inside functions.

**Videos.** With ``video_dir``, the first successful and the first failed episode in
episode order (the same ones whatever the worker count) are written as GIFs,
``{video_stem}_success.gif`` and ``{video_stem}_failure.gif``: the policy's
``basecam_image`` of every observation of the episode (from the reset to the last step:
steps + 1 frames, 10 per second as at the control rate; Pillow merges identical
consecutive frames), upscaled 4x nearest-neighbour to 256x192. Frames are kept only
while the episode could still be one of the two.

Ctrl-C, an exception or a worker that fails stops every worker; a worker that dies
raises RuntimeError naming it and its exit status.

The envs and workers are :mod:`mv_bench.harness.envs`; here are the lanes' schedule
(:class:`_Schedule`), each episode's bookkeeping (:class:`_Episodes`) and the result.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from mv_bench.harness.envs import CONSTRUCTION_SEED, Refused, open_lanes

#: default number of lanes (env slots stepped in lockstep); results depend on it in the
#: last bits of the policy's batched inference, so keep it fixed when comparing runs
LANES = 8
#: video upscaling factor (nearest-neighbour) and frame time (seconds: the 10 Hz control rate)
VIDEO_SCALE = 4
VIDEO_FRAME_S = 0.1

OUTCOMES = ("success", "failure")
#: ``episode_failure_reason`` of an episode ended by an action with a NaN or inf entry
NON_FINITE_ACTION = "non-finite action"


def episode_seeds(env_seed: int, n: int) -> list[int]:
    """The reset seeds of evaluation episodes 0..n-1 with seed ``env_seed``: those of
    collection attempts 0..n-1 (``mv_bench.data.collect.attempt_seeds``), i.e.
    ``env_seed * 1_000_003 + k``."""
    from mv_bench.data.collect import attempt_seeds

    return [attempt_seeds(env_seed, k)[0] for k in range(n)]


# --------------------------------------------------------------------------------------
# episode bookkeeping
# --------------------------------------------------------------------------------------
class _Episode:
    """The running totals of one episode."""

    def __init__(self, index, record):
        self.index = index
        self.steps = 0
        self.ret = 0.0
        self.success = False
        self.base_yaw = float("nan")
        self.failure_reason = None
        self.spreads = []
        self.frames = [] if record else None


class _Episodes:
    """Every episode's outcome by index, the observation keys the policy was given, and
    the lowest-index finished episode of each outcome whose frames were kept (videos)."""

    def __init__(self, n: int, video_dir: str | None):
        self.n, self.video_dir = n, video_dir
        self.success, self.returns, self.steps, self.yaws, self.spreads, self.reasons = ([None] * n for _ in range(6))
        self.best = dict.fromkeys(OUTCOMES)
        self.received = set()

    def wanted(self, index: int) -> bool:
        """Whether episode ``index`` could still be one of the videos."""
        return self.video_dir is not None and any(
            self.best[o] is None or self.best[o].index > index for o in OUTCOMES)

    def start(self, index: int) -> _Episode:
        return _Episode(index, self.wanted(index))

    def observe(self, ep: _Episode, obs) -> None:
        """Keep ``obs``'s image while ``ep`` could still be a video."""
        if ep.frames is not None and obs is not None:
            if self.wanted(ep.index):
                ep.frames.append(np.array(obs["basecam_image"]))
            else:
                ep.frames = None  # a lower-index episode already has both videos

    def finish(self, ep: _Episode) -> None:
        k = ep.index
        self.success[k], self.returns[k], self.steps[k], self.yaws[k] = ep.success, ep.ret, ep.steps, ep.base_yaw
        self.reasons[k] = ep.failure_reason
        self.spreads[k] = float(np.mean(ep.spreads)) if ep.spreads else None
        outcome = OUTCOMES[0] if ep.success else OUTCOMES[1]
        if ep.frames is not None and (self.best[outcome] is None or self.best[outcome].index > k):
            self.best[outcome] = ep

    @property
    def successes(self) -> int:
        return sum(bool(s) for s in self.success)

    def write_videos(self, stem: str) -> dict:
        """{outcome: GIF path} of the videos written (none without a video folder)."""
        videos = {}
        if self.video_dir is not None:
            os.makedirs(self.video_dir, exist_ok=True)
            for outcome in OUTCOMES:
                if self.best[outcome] is not None:
                    videos[outcome] = os.path.join(self.video_dir, f"{stem}_{outcome}.gif")
                    _write_gif(videos[outcome], self.best[outcome].frames)
        return videos

    def result(self, seeds: list, **run) -> dict:
        """:func:`evaluate`'s result: the per-episode and total fields, the ``run``'s own
        (wall time, videos, workers, lanes), then the ensemble spreads if there are any."""
        n_success = int(sum(self.success))
        out = {
            "episode_seeds": seeds,
            "episode_success": [bool(s) for s in self.success],
            "episode_returns": [float(r) for r in self.returns],
            "episode_steps": [int(s) for s in self.steps],
            "episode_base_yaw": [float(y) for y in self.yaws],
            "episode_failure_reason": self.reasons,
            "observation_keys": sorted(self.received),
            "successes": n_success,
            "episodes": self.n,
            "success_rate": n_success / self.n,
            "mean_base_yaw": float(np.mean(self.yaws)),
            "steps": int(sum(self.steps)),
            **run,
        }
        if all(s is not None for s in self.spreads):
            out["episode_spread"] = [float(s) for s in self.spreads]
            totals = [s * n for s, n in zip(self.spreads, self.steps)]
            out["mean_spread"] = float(sum(totals) / sum(self.steps))
        return out


def _write_gif(path: str, frames) -> None:
    import imageio.v3 as iio

    big = [np.repeat(np.repeat(f, VIDEO_SCALE, axis=0), VIDEO_SCALE, axis=1) for f in frames]
    iio.imwrite(path, np.stack(big), extension=".gif", duration=int(VIDEO_FRAME_S * 1000), loop=0)


# --------------------------------------------------------------------------------------
# lanes
# --------------------------------------------------------------------------------------
class _Schedule:
    """Which lane runs which episode: a lane without an episode takes the next one of the
    queue (lanes in order) and is reset for it at the next step."""

    def __init__(self, seeds: list, lanes: list, episodes: _Episodes):
        self.seeds, self.lanes, self.episodes = seeds, lanes, episodes
        self.running = {}  # lane -> _Episode
        self.next_index = 0

    def resets(self) -> dict:
        """{lane: ("reset", seed)} for every idle lane that gets an episode."""
        requests = {}
        for lane in self.lanes:
            if lane not in self.running and self.next_index < len(self.seeds):
                requests[lane] = ("reset", self.seeds[self.next_index])
                self.running[lane] = self.episodes.start(self.next_index)
                self.next_index += 1
        return requests


def _outcome(ep: _Episode, op: str, result, policy, label: str, seed: int):
    """(observation or None, done) of one lane's env answer, ``ep`` updated."""
    from tqdm import tqdm

    if op == "reset":
        ep.base_yaw = float(np.asarray(result["base_pose"])[3])
        policy.reset()
        return result, False
    if isinstance(result, Refused):  # the action had a NaN or inf entry
        ep.failure_reason, ep.success = NON_FINITE_ACTION, False
        tqdm.write(f"{label}: episode {ep.index} (seed {seed}) failed: {result.message}", file=sys.stderr)
        return None, True
    obs, reward, done, ok = result
    ep.steps += 1
    ep.ret += reward
    ep.success = ep.success or ok
    return obs, done


def _advance(schedule: _Schedule, requests: dict, results: dict, policies: list, policy_keys, bar, label: str):
    """Book every lane's answer; returns (lanes to act for, their observations), lane order."""
    episodes = schedule.episodes
    acting, observations = [], []
    for lane in schedule.lanes:
        if lane not in results:
            continue
        ep = schedule.running[lane]
        obs, done = _outcome(ep, requests[lane][0], results[lane], policies[lane], label, schedule.seeds[ep.index])
        episodes.observe(ep, obs)
        if done:
            episodes.finish(ep)
            bar.update(1)
            bar.set_postfix(success=episodes.successes)
            del schedule.running[lane]
            continue
        if policy_keys is not None:
            obs = {key: obs[key] for key in policy_keys if key in obs}
        episodes.received.update(obs)
        acting.append(lane)
        observations.append(obs)
    return acting, observations


def _act(first, batched: bool, policies: list, acting: list, observations: list, running: dict) -> list:
    """The actions for the ``acting`` lanes: one batch through ``first``, or each lane's own policy."""
    from mv_bench.training.policy import act_batch

    if not batched:
        return [np.asarray(policies[lane](obs), dtype=np.float64) for lane, obs in zip(acting, observations)]
    actions = act_batch(first, observations)
    if len(actions) != len(acting):
        raise ValueError(f"the policy's act_batch returned {len(actions)} actions for {len(acting)} observations")
    row_spreads = getattr(first, "last_spreads", None)
    if row_spreads is not None:
        for lane, spread in zip(acting, row_spreads):
            running[lane].spreads.append(float(spread))
    return actions


# --------------------------------------------------------------------------------------
# evaluation
# --------------------------------------------------------------------------------------
def evaluate(policy_factory, task: str, view: str, episodes: int, env_seed: int = 100, workers: int = 1,
             env_kwargs: dict | None = None, video_dir: str | None = None, video_stem: str = "rollout",
             progress: bool = True, desc: str | None = None, lanes: int = LANES, policy_keys=None) -> dict:
    """Evaluate a policy on ``episodes`` episodes of ``task`` in ``view`` (see the module
    docstring).

    Args:
        policy_factory: zero-argument callable returning a policy (see the module docstring).
        task, view: as ``mv_bench.tasks.make_env``; ``env_kwargs`` go to it too
            (``base_yaw_range=(lo, hi)`` for OOD sweeps, ``horizon=``, ...).
        episodes: how many episodes (>= 1); ``env_seed``: their seeds (:func:`episode_seeds`).
        workers: 1 (envs in this process) or the number of worker processes; no more than
            ``min(lanes, episodes)`` are started. Results do not depend on it.
        video_dir, video_stem: where and under which names to write the GIFs (optional).
        progress, desc: the tqdm bar over episodes and its label.
        lanes: env slots stepped together (:data:`LANES`); results depend on it in the
            policy's float rounding.
        policy_keys: the observation keys the policy is given (None: all of them).

    Returns a dict: ``episode_seeds``, ``episode_success`` [bool], ``episode_returns``
    [float], ``episode_steps`` [int] (control steps), ``episode_base_yaw`` [float] (radians,
    world yaw of the base from the privileged ``base_pose`` observation at reset),
    ``successes``, ``episodes``, ``success_rate``, ``mean_base_yaw`` (radians), ``steps``
    (total control steps), ``wall_time_s`` (seconds, worker start-up included), ``videos``
    ({"success": path, "failure": path}, those written), ``workers`` and ``lanes`` (as
    used), ``episode_failure_reason`` [str or None] (``"non-finite action"``, or None),
    ``observation_keys`` (sorted: the keys the policy was given), ``horizon`` (the
    episodes' step limit: the task's, unless ``env_kwargs`` sets one); for a policy that
    reports per-row ``last_spreads`` from ``act_batch`` (an ensemble checkpoint) also
    ``episode_spread`` [float] (each episode's mean member spread over its steps) and
    ``mean_spread`` (over all steps).
    """
    from tqdm import tqdm

    from mv_bench.tasks import task_class
    from mv_bench.training.policy import as_policy

    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    if workers < 1 or lanes < 1:
        raise ValueError(f"workers and lanes must be at least 1, got workers={workers}, lanes={lanes}")
    if (env_kwargs or {}).get("ignore_done"):
        raise ValueError("env_kwargs ignore_done=True: episodes would never end (evaluate ends them when the env is done)")
    start = time.perf_counter()
    env_kwargs = dict(env_kwargs or {})
    seeds = episode_seeds(env_seed, episodes)
    n_lanes = min(lanes, episodes)
    workers = min(workers, n_lanes)
    first = as_policy(policy_factory())
    batched = hasattr(first, "act_batch") and not getattr(first, "stateful", False)
    # one policy for all lanes when it takes batches, else one per lane
    policies = [first] * n_lanes if batched else [first] + [as_policy(policy_factory()) for _ in range(n_lanes - 1)]

    label = desc or f"eval {task}/{view}"
    book = _Episodes(episodes, video_dir)
    schedule = _Schedule(seeds, list(range(n_lanes)), book)
    bar = tqdm(total=episodes, desc=label, unit="ep", disable=not progress)
    envs = None
    finished = False
    try:
        envs = open_lanes(task, view, env_kwargs, schedule.lanes, workers)
        requests = schedule.resets()
        while requests:
            results = envs.run(requests)
            acting, observations = _advance(schedule, requests, results, policies, policy_keys, bar, label)
            requests = schedule.resets()
            if acting:
                actions = _act(first, batched, policies, acting, observations, schedule.running)
                requests.update((lane, ("step", action)) for lane, action in zip(acting, actions))
        finished = True
    finally:
        bar.close()
        if envs is not None:
            envs.close(force=not finished)

    videos = book.write_videos(video_stem)
    horizon = env_kwargs.get("horizon", task_class(task).default_horizon)
    return book.result(seeds, wall_time_s=time.perf_counter() - start, videos=videos, workers=workers, lanes=n_lanes,
                       horizon=horizon)


__all__ = ["LANES", "CONSTRUCTION_SEED", "NON_FINITE_ACTION", "episode_seeds", "evaluate"]
