"""Where a result was made: the code that ran (its fingerprint), the git commit, the
package versions and the machine.

The **code fingerprint** names the code whose behaviour a result depends on:

* ``source_sha256``: the SHA-256 over every file of the installed ``mv_bench`` package
  (its modules and its assets: XML, meshes, the paper's first-layer weights), taken in
  sorted order of their paths relative to the package folder, each as
  ``path NUL size NUL bytes``; compiled files (``__pycache__``, ``*.pyc``) are left out.
  Docs, tests, configs and results are outside the package and so outside the hash: a
  commit that changes only those keeps the fingerprint.
* the versions of the stack it runs on (:data:`FINGERPRINTED`).

``code_fingerprint`` is the first 16 hex digits of the SHA-256 of both. Two results with
the same fingerprint were made by the same code on the same stack; the git commit and
its dirty flag say which commit that was, where there is a git checkout (they are not
part of the fingerprint: an uncommitted change shows in the source hash already).

Everything here is computed once per process (the package cannot change under a
running interpreter's imports).
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import subprocess

#: the packages whose versions a record names
VERSIONED = ("mv_bench", "robosuite", "mujoco", "robomimic", "torch", "torchvision", "numpy")
#: the packages whose versions are part of the code fingerprint
FINGERPRINTED = ("robosuite", "mujoco", "robomimic", "torch", "numpy")
#: the package folder whose files the source hash covers
PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))


def _package_files(root: str) -> list:
    """The package's files below ``root`` (relative paths, '/'-separated, sorted), without
    compiled Python."""
    found = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d != "__pycache__" and not d.endswith(".egg-info")]
        for name in files:
            if not name.endswith((".pyc", ".pyo")):
                found.append(os.path.relpath(os.path.join(folder, name), root).replace(os.sep, "/"))
    return sorted(found)


def source_sha256(root: str = PACKAGE_DIR) -> str:
    """The SHA-256 (64 hex digits) of the package's files under ``root`` (module docstring)."""
    digest = hashlib.sha256()
    for rel in _package_files(root):
        with open(os.path.join(root, rel), "rb") as f:
            data = f.read()
        digest.update(rel.encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
    return digest.hexdigest()


def versions(names=VERSIONED) -> dict:
    """{package: installed version} of ``names`` (None when not installed)."""
    from importlib import metadata

    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name.replace("_", "-"))
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def fingerprint_of(source: str, stack: dict) -> str:
    """The code fingerprint (16 hex digits) of a source hash and the versions of
    :data:`FINGERPRINTED` (``stack``: {package: version})."""
    text = json.dumps({"source_sha256": source, "versions": {k: stack.get(k) for k in FINGERPRINTED}},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _git(*args) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=PACKAGE_DIR, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def git_state() -> tuple:
    """(commit, dirty) of the git checkout the package lives in: the commit's 40 hex
    digits and whether tracked files differ from it; (None, False) outside a checkout."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, False
    return commit, bool(_git("status", "--porcelain", "--untracked-files=no"))


@functools.lru_cache(maxsize=None)
def code() -> dict:
    """The running code: ``code_fingerprint``, ``source_sha256``, ``git_commit``,
    ``git_dirty`` and ``versions`` (of :data:`VERSIONED`)."""
    source = source_sha256()
    stack = versions()
    commit, dirty = git_state()
    return {"code_fingerprint": fingerprint_of(source, stack), "source_sha256": source, "git_commit": commit,
            "git_dirty": dirty, "versions": stack}


def hardware() -> dict:
    """The machine: platform, CPU model, core count, memory (GiB) and GPU (or None)."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    memory = None
    try:
        memory = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        pass
    gpu = None
    try:
        import torch

        if torch.cuda.is_available():
            gpu = torch.cuda.get_device_name(0)
    except ImportError:
        pass
    return {"platform": platform.platform(), "cpu": cpu, "cores": os.cpu_count(), "memory_gb": memory, "gpu": gpu}


def commit_text(commit, dirty, short=True) -> str:
    """A git commit (12 hex digits when ``short``), marked when dirty; "no git checkout"
    for None."""
    if commit is None:
        return "no git checkout"
    return (commit[:12] if short else commit) + (" (dirty)" if dirty else "")


def code_identity(record: dict) -> str:
    """What identifies the code that made ``record`` (a run record or any dict with its
    fields): its ``code_fingerprint``, or, for a record made before fingerprints, its git
    commit (``"commit <sha>"``, ``"commit unknown"`` without one)."""
    if record.get("code_fingerprint"):
        return record["code_fingerprint"]
    return f"commit {record.get('git_commit') or 'unknown'}" + (" (dirty)" if record.get("git_dirty") else "")


__all__ = ["VERSIONED", "FINGERPRINTED", "PACKAGE_DIR", "source_sha256", "versions", "fingerprint_of", "git_state",
           "code", "hardware", "commit_text", "code_identity"]
