"""Feature statistics in the form LeRobot's normalisers read (``meta/stats.json``).

Per feature: ``min``, ``max``, ``mean``, ``std`` (population), ``count`` (frames) and the
quantiles ``q01``, ``q10``, ``q50``, ``q90``, ``q99``. A vector feature of shape (D,)
gets (D,) statistics; an image feature (H, W, C) gets per-channel statistics of shape
(C, 1, 1), RGB scaled to 0..1 (divided by 255), as LeRobot computes them.

Two kinds of accumulator, both with memory independent of the number of frames:

* :class:`RunningStats` over float vectors: min, max, mean and std exact (float64 sums,
  merged with Chan's parallel formula), quantiles from a fixed histogram over a range given
  up front (``bins`` bins): within one bin width, ``(high - low) / bins``, of numpy's
  ``np.quantile`` (linear interpolation); values outside the range land in the edge bins.
* the same class with ``integers=True`` over uint8 values (one bin per value): every
  statistic, quantiles included, equals numpy's exactly.

:func:`exact_stats` computes the same dictionary with numpy from an array in memory
(one episode's data, for the per-episode statistics in ``meta/episodes``).
"""
from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)


class RunningStats:
    """Statistics of a stream of (N, D) rows, column by column.

    Args:
        low, high: (D,) the histogram range of each column (quantiles only).
        bins: histogram bins per column (ignored with ``integers``).
        integers: the values are integers in 0..255 (uint8 pixels): one bin each, exact.
    """

    def __init__(self, low, high, bins: int = 1 << 16, integers: bool = False):
        self.integers = integers
        self.low = np.zeros(1) if integers else np.asarray(low, dtype=np.float64)
        self.high = np.full(1, 256.0) if integers else np.asarray(high, dtype=np.float64)
        self.bins = 256 if integers else int(bins)
        self.count = 0
        self.mean = None
        self.m2 = None
        self.min = None
        self.max = None
        self.hist = None

    def update(self, rows: np.ndarray) -> None:
        """Add (N, D) rows."""
        rows = np.asarray(rows)
        n, d = rows.shape
        if n == 0:
            return
        if self.integers:  # everything follows from the histogram: see result()
            if self.hist is None:
                self.hist = np.zeros((d, 256), dtype=np.int64)
            for j in range(d):
                self.hist[j] += np.bincount(rows[:, j], minlength=256)
            self.count += n
            return
        values = rows.astype(np.float64)
        mean = values.mean(axis=0)
        m2 = ((values - mean) ** 2).sum(axis=0)
        self._merge_moments(n, mean, m2, values.min(axis=0), values.max(axis=0))
        if self.hist is None:
            self.hist = np.zeros((d, self.bins), dtype=np.int64)
            self.low = np.broadcast_to(self.low, (d,)).astype(np.float64)
            self.high = np.broadcast_to(self.high, (d,)).astype(np.float64)
        for j in range(d):
            self.hist[j] += np.bincount(self._bin(values[:, j], j), minlength=self.bins)
        self.count += n

    def _merge_moments(self, n, mean, m2, low, high) -> None:
        """Chan's parallel update of the float moments with a batch of ``n`` rows."""
        if self.count == 0:
            self.mean, self.m2, self.min, self.max = mean, m2, low, high
            return
        total = self.count + n
        delta = mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self.m2 = self.m2 + m2 + delta ** 2 * (self.count * n / total)
        self.min = np.minimum(self.min, low)
        self.max = np.maximum(self.max, high)

    def merge(self, other: "RunningStats") -> None:
        """Add everything ``other`` (made with the same range and bins) has seen."""
        if other.count == 0:
            return
        if self.hist is None:
            self.hist = np.zeros_like(other.hist)
            self.low, self.high = other.low, other.high
        if not self.integers:
            self._merge_moments(other.count, other.mean, other.m2, other.min, other.max)
        self.hist += other.hist
        self.count += other.count

    def _bin(self, column, j):
        width = (self.high[j] - self.low[j]) / self.bins
        if width <= 0:
            return np.zeros(len(column), dtype=np.int64)
        return np.clip(((column - self.low[j]) / width).astype(np.int64), 0, self.bins - 1)

    def bin_width(self) -> np.ndarray:
        """(D,) the quantiles' error bound (0 for integer values)."""
        if self.integers:
            return np.zeros(len(self.hist))
        return (self.high - self.low) / self.bins

    def _value_at_rank(self, j: int, cumulative: np.ndarray, rank: int) -> float:
        """The value of the ``rank``-th smallest element (0-based) of column ``j``."""
        b = int(np.searchsorted(cumulative, rank, side="right"))
        if self.integers:
            return float(b)
        before = cumulative[b - 1] if b > 0 else 0
        inside = cumulative[b] - before
        width = (self.high[j] - self.low[j]) / self.bins
        value = self.low[j] + width * (b + (rank - before + 0.5) / inside)
        return float(np.clip(value, self.min[j], self.max[j]))

    def quantile(self, q: float) -> np.ndarray:
        """(D,) numpy's linear-interpolation quantile ``q`` (see the module docstring)."""
        out = np.empty(len(self.hist))
        position = q * (self.count - 1)
        lo = int(np.floor(position))
        hi = min(lo + 1, self.count - 1)
        for j in range(len(self.hist)):
            cumulative = np.cumsum(self.hist[j])
            a, b = self._value_at_rank(j, cumulative, lo), self._value_at_rank(j, cumulative, hi)
            out[j] = a + (b - a) * (position - lo)
        return out

    def result(self) -> dict:
        """The statistics as (D,) float64 arrays, ``count`` as (1,) int64."""
        if self.count == 0:
            raise ValueError("no values")
        if self.integers:
            values = np.arange(256, dtype=np.float64)
            self.mean = self.hist @ values / self.count
            self.m2 = np.array([h @ (values - m) ** 2 for h, m in zip(self.hist, self.mean)])
            self.min = np.array([float(np.flatnonzero(h)[0]) for h in self.hist])
            self.max = np.array([float(np.flatnonzero(h)[-1]) for h in self.hist])
        out = {"min": self.min, "max": self.max, "mean": self.mean, "std": np.sqrt(self.m2 / self.count),
               "count": np.array([self.count], dtype=np.int64)}
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            out[key] = self.quantile(q)
        return out


def exact_stats(rows: np.ndarray) -> dict:
    """The statistics of (N, D) rows with numpy, as :meth:`RunningStats.result`."""
    values = np.asarray(rows, dtype=np.float64)
    out = {"min": values.min(axis=0), "max": values.max(axis=0), "mean": values.mean(axis=0),
           "std": values.std(axis=0), "count": np.array([len(values)], dtype=np.int64)}
    for key, value in zip(QUANTILE_KEYS, np.quantile(values, QUANTILES, axis=0)):
        out[key] = value
    return out


def as_image_stats(stats: dict, scale: float = 1.0) -> dict:
    """Per-channel (C,) statistics as LeRobot keeps an image's: (C, 1, 1), divided by
    ``scale`` (255 for RGB); ``count`` unchanged."""
    return {k: v if k == "count" else (np.asarray(v, dtype=np.float64) / scale).reshape(-1, 1, 1)
            for k, v in stats.items()}


def to_json(stats: dict) -> dict:
    """Nested lists (what ``stats.json`` holds)."""
    return {k: np.asarray(v).tolist() for k, v in stats.items()}
