"""Held-out-view scores: how well a policy does between its training yaws and beyond them.

A policy's *training yaws* are those its records name: a view set's ``train_yaws`` (e.g.
{−0.59, 0.20}), π_m's arc ``train_yaw_range`` (−0.59, 0.20), π_f's single yaw 0
(``train_yaw_range`` [0, 0]). Their *hull* is [t_lo, t_hi] = [min, max] of them. Each yaw
range [lo, hi] of the OOD sweep, with midpoint m = (lo + hi) / 2, is

* **interpolation** when t_lo < t_hi and t_lo ≤ m ≤ t_hi (within :data:`YAW_TOL`): the
  range lies between the training yaws. A range that contains a training yaw is not left
  out, so every policy whose training yaws span the arc (π_m and every view set with the
  arc's ends) is scored over the same ranges;
* **extrapolation** otherwise: the midpoint lies outside the hull. With a single training
  yaw (π_f) nothing lies between: interpolation is n/a and every range is extrapolation.

For the paper's 12 ranges and a hull of (−0.59, 0.20): interpolation is the 8 ranges
[−0.6, −0.5] to [0.1, 0.2], extrapolation the 4 ranges [−0.8, −0.7], [−0.7, −0.6],
[0.2, 0.3] and [0.3, 0.4].

Per seed (one trained policy), a class's score is the seed's OOD success over the class's
ranges weighted by range width (the view-robustness score restricted to the class; with
equal widths, the plain mean of the ranges' rates). A seed without a record for every
range of the class is left out of it. The scores are then summarised over seeds as mean
± 2 SE, SE = sd(ddof=1) / √n (:func:`mv_bench.benchmark.findings.mean_se`); no SE with
one seed. This module is statistics only; the report's tables and plots use it.
"""
from __future__ import annotations

from mv_bench.benchmark.findings import Z, mean_se

#: tolerance for comparing a range's midpoint with the hull (radians)
YAW_TOL = 1e-6
INTERPOLATION, EXTRAPOLATION = "interpolation", "extrapolation"
CLASSES = (INTERPOLATION, EXTRAPOLATION)
#: the fields :func:`scores` adds to a robustness row
SCORE_FIELDS = tuple(f"{c}{tail}" for c in CLASSES for tail in ("", "_2se", "_ranges", "_seeds"))


def training_yaws(curve: dict) -> dict | None:
    """The training yaws of an OOD curve (``mv_bench.benchmark.report.ood_curves``):
    {"yaws": [...]} for a discrete set (a view set's ``train_yaws``, or a single yaw:
    ``train_yaw_range`` [y, y]), {"range": (lo, hi)} for a continuous arc; None when the
    records name none (an outside policy) or disagree."""
    sets = curve.get("train_yaws") or []
    if len(sets) == 1:
        return {"yaws": sorted(float(y) for y in sets[0])}
    if sets:
        return None
    ranges = curve.get("train_yaw_ranges") or []
    if len(ranges) != 1:
        return None
    lo, hi = (float(v) for v in ranges[0])
    return {"yaws": [lo]} if lo == hi else {"range": (lo, hi)}


def hull(train: dict) -> tuple:
    """(t_lo, t_hi): the smallest and largest training yaw of :func:`training_yaws`'s dict."""
    if "range" in train:
        return train["range"]
    return min(train["yaws"]), max(train["yaws"])


def classify(lo: float, hi: float, train: dict) -> str:
    """:data:`INTERPOLATION` or :data:`EXTRAPOLATION` for yaw range [lo, hi] given the
    policy's training yaws (see the module docstring)."""
    t_lo, t_hi = hull(train)
    mid = (lo + hi) / 2.0
    if t_lo < t_hi and t_lo - YAW_TOL <= mid <= t_hi + YAW_TOL:
        return INTERPOLATION
    return EXTRAPOLATION


def seed_scores(points: list, train: dict, kind: str) -> dict:
    """{seed: width-weighted mean success over the ``kind`` ranges} of an OOD curve's
    ``points`` (each with ``lo``, ``hi`` and ``by_seed`` {seed: rate}); seeds missing one
    of those ranges are left out; {} when no range is of that kind."""
    chosen = [p for p in points if classify(p["lo"], p["hi"], train) == kind]
    if not chosen:
        return {}
    seeds = set.intersection(*(set(p["by_seed"]) for p in chosen))
    widths = [p["hi"] - p["lo"] for p in chosen]
    total = sum(widths)
    out = {}
    for seed in seeds:
        rates = [p["by_seed"][seed] for p in chosen]
        out[seed] = (sum(w * r for w, r in zip(widths, rates)) / total if total > 0
                     else sum(rates) / len(rates))
    return out


def scores(curve: dict) -> dict:
    """The fields :data:`SCORE_FIELDS` for one OOD curve: per class the mean over seeds
    (None: no such range, or no training yaws), twice its SE (None with fewer than two
    seeds), the number of ranges and of seeds that enter it."""
    train = training_yaws(curve)
    out = {}
    for kind in CLASSES:
        per_seed = seed_scores(curve["points"], train, kind) if train is not None else {}
        mean, se = mean_se([per_seed[s] for s in sorted(per_seed, key=lambda k: (k is None, str(k)))])
        ranges = 0 if train is None else sum(classify(p["lo"], p["hi"], train) == kind for p in curve["points"])
        out[kind] = mean
        out[f"{kind}_2se"] = None if se is None else Z * se
        out[f"{kind}_ranges"] = ranges
        out[f"{kind}_seeds"] = len(per_seed)
    return out


def training_yaws_text(curve: dict) -> str | None:
    """The training yaws in one short line: ``{-0.59, +0.20}`` for a set, ``[-0.59, +0.20]``
    for an arc; None when unknown."""
    train = training_yaws(curve)
    if train is None:
        return None
    if "range" in train:
        return "[{:+.2f}, {:+.2f}]".format(*train["range"])
    return "{" + ", ".join(f"{y:+.2f}" for y in train["yaws"]) + "}"


__all__ = ["YAW_TOL", "INTERPOLATION", "EXTRAPOLATION", "CLASSES", "SCORE_FIELDS", "training_yaws", "hull",
           "classify", "seed_scores", "scores", "training_yaws_text"]
