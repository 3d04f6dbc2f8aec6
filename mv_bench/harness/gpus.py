"""The GPUs a suite run hands out: which CUDA devices this machine shows
(:func:`visible_gpus`, :func:`local_gpu_ids`), the shares of them that training jobs hold
(:class:`GpuPool`), and the check that a run asking for GPUs has some (:func:`check_gpus`)."""
from __future__ import annotations

import os
import subprocess

from mv_bench.harness.backends import RunError


def visible_gpus(environ=None) -> list:
    """The CUDA devices this process may use, as ``CUDA_VISIBLE_DEVICES`` entries: that
    variable's entries where it is set, else one per GPU ``nvidia-smi -L`` lists, else
    none. (No CUDA context is made: the runner itself never uses a GPU.)"""
    environ = os.environ if environ is None else environ
    if "CUDA_VISIBLE_DEVICES" in environ:
        return [d.strip() for d in environ["CUDA_VISIBLE_DEVICES"].split(",") if d.strip() and d.strip() != "-1"]
    try:
        out = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return [str(i) for i, line in enumerate(l for l in out.splitlines() if l.startswith("GPU "))]


class GpuPool:
    """Shares of ``count`` GPUs, handed out to jobs: :meth:`take` gives a job with share
    ``g`` (0 < g <= 1) the index of the GPU with the most left (the lowest index among
    equals), or None when no GPU has ``g`` left; :meth:`give` returns it. Shares are
    counted in thousandths, so that four quarters fill a GPU exactly."""

    UNIT = 1000

    def __init__(self, count: int):
        self.free = [self.UNIT] * int(count)

    def _units(self, share: float) -> int:
        return round(share * self.UNIT)

    def take(self, share: float):
        need = self._units(share)
        if not self.free or max(self.free) < need:
            return None
        index = max(range(len(self.free)), key=lambda i: (self.free[i], -i))
        self.free[index] -= need
        return index

    def give(self, index: int, share: float) -> None:
        self.free[index] += self._units(share)


def local_gpu_ids(requested: int | None) -> list:
    """The ``CUDA_VISIBLE_DEVICES`` entries the local backend hands out: the visible GPUs
    (:func:`visible_gpus`), or the first ``requested`` of them (``--gpus``; where more are
    asked for than are seen, devices 0 to requested - 1)."""
    seen = visible_gpus()
    if requested is None:
        return seen
    return seen[:requested] if requested <= len(seen) else [str(i) for i in range(requested)]


def check_gpus(todo: list, gpus: int, where: str) -> None:
    """RunError when a job of ``todo`` asks for a GPU share and ``where`` has no GPU."""
    share = max((job.gpus for job in todo), default=0)
    if share > 0 and gpus < 1:
        raise RunError(f"train.gpus is {share:g} but {where} has no CUDA GPU; set train.gpus to 0 to train on the "
                       f"CPU, or run where there are GPUs")


__all__ = ["visible_gpus", "local_gpu_ids", "GpuPool", "check_gpus"]
