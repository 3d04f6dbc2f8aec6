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
user's callable, which may keep state) is built once per lane and called for its lane's
observation only, its ``reset()`` called before each of the lane's episodes.

**Same results whatever the worker count.** The lanes, the order in which they take
episodes and the batches the policy sees are set by ``lanes`` and ``episodes``, never by
``workers``, so per-episode success, return and steps are bit-for-bit the same for any
worker count (tested). This is why the batch is built from lanes and not from workers: a
network's output for one observation changes in its last bits with the size of the batch
(and, for some sizes, with its neighbours in it), which a closed-loop episode can
amplify. For the same reason results do depend, in those last bits, on ``lanes`` and on
``episodes``: keep both fixed when comparing runs.

**Workers** are spawned processes: each imports ``mv_bench`` (not torch) and builds its
envs, about 2 s before the first step. Python's spawn also re-imports the calling
script's ``__main__`` module in each worker, so a script that calls :func:`evaluate` with
workers should keep heavy imports (torch, robomimic) inside functions.

**Videos.** With ``video_dir``, the first successful and the first failed episode in
episode order (the same ones whatever the worker count) are written as GIFs,
``{video_stem}_success.gif`` and ``{video_stem}_failure.gif``: the policy's
``basecam_image`` of every observation of the episode (from the reset to the last step:
steps + 1 frames, 10 per second as at the control rate; Pillow merges identical
consecutive frames), upscaled 4x nearest-neighbour to 256x192. Frames are kept only
while the episode could still be one of the two.

Ctrl-C, an exception or a worker that fails stops every worker; a worker that dies
raises RuntimeError naming it and its exit status.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import sys
import time
import traceback

import numpy as np

#: default number of lanes (env slots stepped in lockstep); results depend on it in the
#: last bits of the policy's batched inference, so keep it fixed when comparing runs
LANES = 8
#: robosuite's ``seed`` for building every env (unless ``env_kwargs`` give one): the reset
#: inside an env's constructor draws from it. Every episode is reset with its own seed and
#: nothing of that first reset is known to carry over (the cabinet tasks' start IK is solved
#: with the base at the origin), but a seeded construction keeps it so in every process
CONSTRUCTION_SEED = 0
#: video upscaling factor (nearest-neighbour) and frame time (seconds: the 10 Hz control rate)
VIDEO_SCALE = 4
VIDEO_FRAME_S = 0.1
#: seconds to wait for workers to exit after being asked to stop, then for a dead
#: worker's exit status
_JOIN_S = 10.0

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
# envs: in this process, or in worker processes
# --------------------------------------------------------------------------------------
class _Refused:
    """A step the env refused: the action had a NaN or inf entry (its one-line ``message``)."""

    def __init__(self, message: str):
        self.message = message


def _env_op(env, op: str, arg):
    """``("reset", seed)`` -> obs; ``("step", action)`` -> (obs, reward, done, success), or
    :class:`_Refused` for a non-finite action."""
    from mv_bench.tasks import NonFiniteActionError

    if op == "reset":
        return env.reset(seed=arg)
    try:
        obs, reward, done, info = env.step(arg)
    except NonFiniteActionError as err:
        return _Refused(str(err))
    return obs, float(reward), bool(done), bool(info.get("success", False))


def _make_envs(task, view, env_kwargs, lanes) -> dict:
    import mv_bench  # noqa: F401  (registers the tasks)
    from mv_bench.tasks import make_env

    envs = {}
    try:
        for lane in lanes:
            envs[lane] = make_env(task, view=view, **{"seed": CONSTRUCTION_SEED, **env_kwargs})
    except BaseException:
        _close_envs(envs)
        raise
    return envs


def _close_envs(envs: dict) -> None:
    for env in envs.values():
        env.close()


class _LocalLanes:
    """Every lane's env in this process."""

    def __init__(self, task, view, env_kwargs, lanes):
        self.envs = _make_envs(task, view, env_kwargs, lanes)

    def run(self, requests: dict) -> dict:
        """{lane: (op, arg)} -> {lane: result} (see :func:`_env_op`)."""
        return {lane: _env_op(self.envs[lane], op, arg) for lane, (op, arg) in requests.items()}

    def close(self, force: bool = False) -> None:
        _close_envs(self.envs)


def _worker_main(conn, task, view, env_kwargs, lanes) -> None:
    """A worker process: build the envs of ``lanes``, answer ("ok", None); then for each
    message, a list of (lane, op, arg), answer ("ok", [(lane, result)]); stop at None.
    Any error is answered ("error", traceback text) and ends the worker."""
    # Ctrl-C reaches the whole process group: the main process handles it and stops us
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    envs = {}
    try:
        envs = _make_envs(task, view, env_kwargs, lanes)
        conn.send(("ok", None))
        while True:
            msg = conn.recv()
            if msg is None:
                break
            conn.send(("ok", [(lane, _env_op(envs[lane], op, arg)) for lane, op, arg in msg]))
    except EOFError:
        pass  # the main process has gone
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except OSError:
            pass
    finally:
        _close_envs(envs)
        conn.close()


class _WorkerLanes:
    """The lanes' envs in ``workers`` spawn-context processes, lane j in worker j % workers."""

    def __init__(self, task, view, env_kwargs, lanes, workers):
        ctx = mp.get_context("spawn")
        self.owner = {lane: lane % workers for lane in lanes}
        self.procs, self.conns = [], []
        try:
            for i in range(workers):
                parent, child = ctx.Pipe()
                proc = ctx.Process(target=_worker_main, name=f"mv_bench-eval-{i}", daemon=True,
                                   args=(child, task, view, env_kwargs, [lane for lane in lanes if lane % workers == i]))
                proc.start()
                child.close()  # the worker holds the only other end: its death is EOF here
                self.procs.append(proc)
                self.conns.append(parent)
            for i in range(workers):
                self._recv(i)
        except BaseException:
            self.close(force=True)
            raise

    def _died(self, i) -> RuntimeError:
        proc = self.procs[i]
        proc.join(_JOIN_S)
        code = proc.exitcode
        if code is not None and code < 0:
            try:
                status = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                status = f"killed by signal {-code}"
        else:
            status = "still running" if code is None else f"exit code {code}"
        return RuntimeError(f"evaluation worker {i} (pid {proc.pid}) died ({status})")

    def _send(self, i, msg) -> None:
        try:
            self.conns[i].send(msg)
        except OSError:  # BrokenPipeError, ConnectionResetError
            raise self._died(i) from None

    def _recv(self, i):
        try:
            status, payload = self.conns[i].recv()
        except (EOFError, OSError):
            raise self._died(i) from None
        if status == "error":
            raise RuntimeError(f"evaluation worker {i} (pid {self.procs[i].pid}) failed:\n{payload}")
        return payload

    def run(self, requests: dict) -> dict:
        """{lane: (op, arg)} -> {lane: result}: every worker gets its lanes' requests, then
        they run in parallel while their answers are collected."""
        msgs = {}
        for lane, (op, arg) in requests.items():
            msgs.setdefault(self.owner[lane], []).append((lane, op, arg))
        for i, msg in msgs.items():
            self._send(i, msg)
        results = {}
        for i in msgs:
            results.update(self._recv(i))
        return results

    def close(self, force: bool = False) -> None:
        """Stop the workers: ask them (``force``: kill them), wait, kill what is left."""
        if not force:
            for conn in self.conns:
                try:
                    conn.send(None)
                except OSError:
                    pass
            deadline = time.monotonic() + _JOIN_S
            for proc in self.procs:
                proc.join(max(0.0, deadline - time.monotonic()))
        for proc in self.procs:
            if proc.is_alive():
                proc.terminate()
        for proc in self.procs:
            proc.join(_JOIN_S)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self.conns:
            conn.close()


# --------------------------------------------------------------------------------------
# evaluation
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


def _write_gif(path: str, frames) -> None:
    import imageio.v3 as iio

    big = [np.repeat(np.repeat(f, VIDEO_SCALE, axis=0), VIDEO_SCALE, axis=1) for f in frames]
    iio.imwrite(path, np.stack(big), extension=".gif", duration=int(VIDEO_FRAME_S * 1000), loop=0)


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
    ``observation_keys`` (sorted: the keys the policy was given); for a policy that
    reports per-row ``last_spreads`` from ``act_batch`` (an ensemble checkpoint) also
    ``episode_spread`` [float] (each episode's mean member spread over its steps) and
    ``mean_spread`` (over all steps).
    """
    from tqdm import tqdm

    from mv_bench.training.policy import act_batch, as_policy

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
    batched = hasattr(first, "act_batch")
    # one policy for all lanes when it takes batches, else one per lane
    policies = [first] * n_lanes if batched else [first] + [as_policy(policy_factory()) for _ in range(n_lanes - 1)]

    best = dict.fromkeys(OUTCOMES)  # outcome -> the lowest-index finished _Episode with it

    def wanted(index) -> bool:
        return video_dir is not None and any(best[o] is None or best[o].index > index for o in OUTCOMES)

    success, returns, steps, yaws, spreads, reasons = ([None] * episodes for _ in range(6))
    received = set()  # the observation keys the policy was given
    bar = tqdm(total=episodes, desc=desc or f"eval {task}/{view}", unit="ep", disable=not progress)
    envs = None
    finished = False
    try:
        lane_ids = list(range(n_lanes))
        envs = (_LocalLanes(task, view, env_kwargs, lane_ids) if workers == 1
                else _WorkerLanes(task, view, env_kwargs, lane_ids, workers))
        running = {}  # lane -> _Episode
        next_index = 0
        requests = {}
        for lane in lane_ids:
            requests[lane] = ("reset", seeds[next_index])
            running[lane] = _Episode(next_index, wanted(next_index))
            next_index += 1
        while requests:
            results = envs.run(requests)
            acting, observations = [], []
            for lane in lane_ids:
                if lane not in results:
                    continue
                ep = running[lane]
                if requests[lane][0] == "reset":
                    obs, done = results[lane], False
                    ep.base_yaw = float(np.asarray(obs["base_pose"])[3])
                    policies[lane].reset()
                elif isinstance(results[lane], _Refused):  # the action had a NaN or inf entry
                    obs, done = None, True
                    ep.failure_reason, ep.success = NON_FINITE_ACTION, False
                    tqdm.write(f"{desc or f'eval {task}/{view}'}: episode {ep.index} (seed {seeds[ep.index]}) "
                               f"failed: {results[lane].message}", file=sys.stderr)
                else:
                    obs, reward, done, ok = results[lane]
                    ep.steps += 1
                    ep.ret += reward
                    ep.success = ep.success or ok
                if ep.frames is not None and obs is not None:
                    if wanted(ep.index):
                        ep.frames.append(np.array(obs["basecam_image"]))
                    else:
                        ep.frames = None  # a lower-index episode already has both videos
                if done:
                    k = ep.index
                    success[k], returns[k], steps[k], yaws[k] = ep.success, ep.ret, ep.steps, ep.base_yaw
                    reasons[k] = ep.failure_reason
                    spreads[k] = float(np.mean(ep.spreads)) if ep.spreads else None
                    outcome = OUTCOMES[0] if ep.success else OUTCOMES[1]
                    if ep.frames is not None and (best[outcome] is None or best[outcome].index > k):
                        best[outcome] = ep
                    bar.update(1)
                    bar.set_postfix(success=sum(bool(s) for s in success))
                    del running[lane]
                    continue
                if policy_keys is not None:
                    obs = {key: obs[key] for key in policy_keys if key in obs}
                received.update(obs)
                acting.append(lane)
                observations.append(obs)
            requests = {}
            for lane in lane_ids:
                if lane not in running and next_index < episodes:
                    requests[lane] = ("reset", seeds[next_index])
                    running[lane] = _Episode(next_index, wanted(next_index))
                    next_index += 1
            if not acting:
                continue
            if batched:
                actions = act_batch(first, observations)
                if len(actions) != len(acting):
                    raise ValueError(f"the policy's act_batch returned {len(actions)} actions for {len(acting)} "
                                     "observations")
                row_spreads = getattr(first, "last_spreads", None)
                if row_spreads is not None:
                    for lane, spread in zip(acting, row_spreads):
                        running[lane].spreads.append(float(spread))
            else:
                actions = [np.asarray(policies[lane](obs), dtype=np.float64) for lane, obs in zip(acting, observations)]
            for lane, action in zip(acting, actions):
                requests[lane] = ("step", action)
        finished = True
    finally:
        bar.close()
        if envs is not None:
            envs.close(force=not finished)

    videos = {}
    if video_dir is not None:
        os.makedirs(video_dir, exist_ok=True)
        for outcome in OUTCOMES:
            if best[outcome] is not None:
                videos[outcome] = os.path.join(video_dir, f"{video_stem}_{outcome}.gif")
                _write_gif(videos[outcome], best[outcome].frames)
    n_success = int(sum(success))
    out = {
        "episode_seeds": seeds,
        "episode_success": [bool(s) for s in success],
        "episode_returns": [float(r) for r in returns],
        "episode_steps": [int(s) for s in steps],
        "episode_base_yaw": [float(y) for y in yaws],
        "episode_failure_reason": reasons,
        "observation_keys": sorted(received),
        "successes": n_success,
        "episodes": episodes,
        "success_rate": n_success / episodes,
        "mean_base_yaw": float(np.mean(yaws)),
        "steps": int(sum(steps)),
        "wall_time_s": time.perf_counter() - start,
        "videos": videos,
        "workers": workers,
        "lanes": n_lanes,
    }
    if all(s is not None for s in spreads):
        out["episode_spread"] = [float(s) for s in spreads]
        totals = [s * n for s, n in zip(spreads, steps)]
        out["mean_spread"] = float(sum(totals) / sum(steps))
    return out


__all__ = ["LANES", "CONSTRUCTION_SEED", "NON_FINITE_ACTION", "episode_seeds", "evaluate"]
