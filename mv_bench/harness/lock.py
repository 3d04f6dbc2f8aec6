"""One ``mv-bench run`` at a time per results folder and per work folder.

A run holds ``<folder>/.mv-bench-run.lock`` in each: a JSON file with its pid, host,
command and start time. It takes the locks before it reads a record and removes them
when it ends, normally, on an exception or on Ctrl-C (:func:`hold`). A second run that
finds a lock is refused at once (:class:`LockError`, naming the pid) while that process
is alive (``os.kill(pid, 0)``, and on Linux the same process: its start time is in the
lock); a lock whose process is gone (a run killed with SIGKILL) is stale and is taken
over. A lock taken on another host (a work folder shared by a
cluster) cannot be checked from here: it is refused, and the message names the file to
remove once that run is gone. The lock file is read, checked and written under an
``flock`` of it, so two runs that start together cannot both take it.
"""
from __future__ import annotations

import contextlib
import datetime
import fcntl
import json
import os
import socket

LOCK_FILE = ".mv-bench-run.lock"


class LockError(Exception):
    """The folder is in use by another run (one-line message)."""


def lock_path(folder: str) -> str:
    return os.path.join(folder, LOCK_FILE)


def _stat(pid: int) -> list | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (Linux), or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _start_ticks(pid: int) -> int | None:
    """When process ``pid`` started (clock ticks after boot; Linux), or None."""
    fields = _stat(pid)
    try:
        return int(fields[19]) if fields else None
    except (IndexError, ValueError):
        return None


def _alive(pid: int, start_ticks: int | None = None) -> bool:
    """Whether process ``pid`` of this host is running: it exists (``os.kill(pid, 0)``),
    is not a zombie, and, where ``start_ticks`` is known, started then (a process that
    started later got the pid of a dead one)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        pass
    fields = _stat(pid)
    if fields is None:
        return True
    if fields[0] == "Z":
        return False
    return start_ticks is None or _start_ticks(pid) in (None, start_ticks)


def _read(fd: int) -> dict | None:
    os.lseek(fd, 0, os.SEEK_SET)
    chunks = []
    while True:
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        chunks.append(chunk)
    try:
        holder = json.loads(b"".join(chunks).decode())
    except ValueError:  # empty, or not ours: nobody holds it
        return None
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else None


class _Locked:
    """The lock file at ``path``, open (``fd``) and ``flock``-ed, and still the file at
    that path (not one a releasing run has just removed); ``fd`` is None where there is
    no file and ``create`` is false."""

    def __init__(self, path: str, create: bool):
        self.path, self.create = path, create

    def __enter__(self):
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | (os.O_CREAT if self.create else 0), 0o644)
            except FileNotFoundError:
                self.fd = None
                return self
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                if os.path.samestat(os.fstat(fd), os.stat(self.path)):
                    self.fd = fd
                    return self
            except FileNotFoundError:
                pass
            except BaseException:
                os.close(fd)
                raise
            os.close(fd)  # removed or replaced while we waited: open it again

    def __exit__(self, *exc):
        if self.fd is not None:
            os.close(self.fd)  # releases the flock


def acquire(folder: str, command: str, what: str = "folder", option: str | None = None) -> dict:
    """Take the lock of ``folder`` (made if missing) for this process; returns what it
    wrote. :class:`LockError` if a live run holds it; ``what`` and ``option`` (``--work``)
    word the message. A stale lock is taken over: the result's ``took_over`` is then the
    dead holder's record."""
    made = not os.path.isdir(folder)
    os.makedirs(folder, exist_ok=True)
    path = lock_path(folder)
    me = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
          "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
          "start_ticks": _start_ticks(os.getpid())}
    with _Locked(path, create=True) as lock:
        holder = _read(lock.fd)
        if holder is not None:
            pid, host = holder["pid"], holder.get("host")
            since = f", since {holder['started']}" if holder.get("started") else ""
            since += f": {holder['command']}" if holder.get("command") else ""
            other = f", or pass another {option}" if option else ""
            if host != me["host"]:
                raise LockError(f"the {what} {folder} is in use by another mv-bench run (pid {pid} on host {host}"
                                f"{since}), which cannot be checked from here; if that run is gone, remove {path}"
                                f"{other}")
            if _alive(pid, holder.get("start_ticks")):
                raise LockError(f"the {what} {folder} is in use by another mv-bench run (pid {pid}{since}); "
                                f"wait for it to end{other}")
        os.ftruncate(lock.fd, 0)
        os.lseek(lock.fd, 0, os.SEEK_SET)
        os.write(lock.fd, json.dumps(me).encode())
        os.fsync(lock.fd)
    return dict(me, path=path, took_over=holder, made=made)


def release(held: dict) -> None:
    """Remove the lock ``held`` (from :func:`acquire`) if it is still this one, and the
    folder if :func:`acquire` made it and it is empty."""
    with _Locked(held["path"], create=False) as lock:
        if lock.fd is None:
            return
        holder = _read(lock.fd)
        if holder is not None and all(holder.get(k) == held[k] for k in ("pid", "host", "started", "start_ticks")):
            os.unlink(held["path"])
    if held.get("made"):
        with contextlib.suppress(OSError):
            os.rmdir(os.path.dirname(held["path"]))


@contextlib.contextmanager
def hold(folders, command: str, on_take_over=None):
    """Hold the locks of ``folders`` ({folder: (what, option)}; the same folder twice is
    locked once) until the block ends, however it ends. ``on_take_over(folder, holder)``
    is called for each stale lock taken over."""
    with contextlib.ExitStack() as stack:
        seen = set()
        for folder, (what, option) in folders.items():
            real = os.path.realpath(folder)
            if real in seen:
                continue
            seen.add(real)
            held = acquire(folder, command, what, option)
            stack.callback(release, held)
            if held["took_over"] is not None and on_take_over is not None:
                on_take_over(folder, held["took_over"])
        yield


__all__ = ["LOCK_FILE", "LockError", "lock_path", "acquire", "release", "hold"]
