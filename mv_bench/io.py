"""Atomic file writes, the one way mv_bench replaces a file, and file digests.

A reader (a resumed run, a report, another process) sees either the old file or the
whole new one, never half of it, even after a crash or a power cut: the content goes to
a temporary file in the target's folder (so the rename stays on one file system), is
flushed to disk (``fsync``), and is then renamed over the target (``os.replace``).

Temporary names end in ``.tmp`` (``<name>.<random>.tmp``), so globs for the real files
(``*.json``, ``demo_*.hdf5``) never match them and ``*.tmp`` finds leftovers.

This module imports nothing from mv_bench, so every layer can use it.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path beside ``path``; when the block ends without an exception,
    fsync what was written there and rename it to ``path``; otherwise remove it.

    For writers that want a file name (``h5py.File``, ``torch.save``)::

        with atomic_path(out) as tmp:
            torch.save(obj, tmp)
    """
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=os.path.basename(path) + ".", suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it private; give it a plain file's mode
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as err:  # a full disk, say: the error names the file that was being replaced
        if os.path.exists(tmp):
            os.unlink(tmp)
        if err.filename is None and err.errno is not None:
            raise OSError(err.errno, err.strerror, path) from None
        raise
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str, text: str) -> None:
    """Replace ``path`` with ``text`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write(text)


def write_json(path: str, obj, indent: int = 1) -> None:
    """Replace ``path`` with ``obj`` as JSON atomically."""
    write_text(path, json.dumps(obj, indent=indent))


def torch_save(obj, path: str) -> None:
    """``torch.save(obj)`` to ``path`` atomically. The file is made in memory and written
    as plain bytes, so a full disk is an ``OSError`` naming ``path`` (torch's own writer
    would end in a RuntimeError from its zip container)."""
    import io

    import torch

    image = io.BytesIO()
    torch.save(obj, image)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(image.getbuffer())


def file_sha256(path: str) -> str:
    """The SHA-256 of a file's bytes (64 hex digits)."""
    import hashlib

    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


__all__ = ["atomic_path", "write_text", "write_json", "torch_save", "file_sha256"]
