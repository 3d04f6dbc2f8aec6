"""The envs of an evaluation's lanes: in this process (:class:`LocalLanes`) or in
spawn-context worker processes (:class:`WorkerLanes`), each answering ``run({lane: (op,
arg)})`` with ``{lane: result}`` (see :func:`_env_op`). Every env is built with
:data:`CONSTRUCTION_SEED` (see :mod:`mv_bench.harness.evaluate`).

Workers import ``mv_bench`` (not torch) and build their envs; Ctrl-C, an exception or a
worker that fails stops every worker, and a worker that dies raises RuntimeError naming
it and its exit status.
"""
from __future__ import annotations

import multiprocessing as mp
import signal
import time
import traceback

#: robosuite's ``seed`` for building every env (unless ``env_kwargs`` give one): the reset
#: inside an env's constructor draws from it. Every episode is reset with its own seed and
#: nothing of that first reset is known to carry over (the cabinet tasks' start IK is solved
#: with the base at the origin), but a seeded construction keeps it so in every process
CONSTRUCTION_SEED = 0
#: seconds to wait for workers to exit after being asked to stop, then for a dead
#: worker's exit status
_JOIN_S = 10.0


class Refused:
    """A step the env refused: the action had a NaN or inf entry (its one-line ``message``)."""

    def __init__(self, message: str):
        self.message = message


def _env_op(env, op: str, arg):
    """``("reset", seed)`` -> obs; ``("step", action)`` -> (obs, reward, done, success), or
    :class:`Refused` for a non-finite action."""
    from mv_bench.tasks import NonFiniteActionError

    if op == "reset":
        return env.reset(seed=arg)
    try:
        obs, reward, done, info = env.step(arg)
    except NonFiniteActionError as err:
        return Refused(str(err))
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


class LocalLanes:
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


class WorkerLanes:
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


def open_lanes(task: str, view: str, env_kwargs: dict, lanes: list, workers: int):
    """The envs of ``lanes``: in this process when ``workers`` is 1, else in ``workers`` processes."""
    if workers == 1:
        return LocalLanes(task, view, env_kwargs, lanes)
    return WorkerLanes(task, view, env_kwargs, lanes, workers)


__all__ = ["CONSTRUCTION_SEED", "Refused", "LocalLanes", "WorkerLanes", "open_lanes"]
