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
± 2 SE, SE = sd(ddof=1) / √n (:func:`mv_bench.report.findings.mean_se`); no SE with
one seed.

The held-out questions (:func:`questions`; docs/findings.md, "Held-out questions and
their verdict rules") compare each view set S with π_m, per BC seed: H1 over the ranges
that are interpolation for both, H2 over those that are extrapolation for both, by the
bounded-loss rule at δ. They are :class:`~mv_bench.report.findings.Finding` objects
with ``source`` "Question", so ``findings.md`` lists them after the paper's findings.

This module is statistics only; the report's tables, plots and findings use it.
"""
from __future__ import annotations

from mv_bench.report.findings import BOUNDED_LOSS, QUESTION, Z, Finding, Part, mean_se
from mv_bench.report.vocabulary import PI_M, task_name

#: tolerance for comparing a range's midpoint with the hull (radians)
YAW_TOL = 1e-6
INTERPOLATION, EXTRAPOLATION = "interpolation", "extrapolation"
CLASSES = (INTERPOLATION, EXTRAPOLATION)
#: the fields :func:`scores` adds to a robustness row
SCORE_FIELDS = tuple(f"{c}{tail}" for c in CLASSES for tail in ("", "_2se", "_ranges", "_seeds"))


def training_yaws(curve: dict) -> dict | None:
    """The training yaws of an OOD curve (``mv_bench.report.model.ood_curves``):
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
    return _weighted_by_seed([p for p in points if classify(p["lo"], p["hi"], train) == kind])


def _weighted_by_seed(chosen: list) -> dict:
    """{seed: width-weighted mean of ``by_seed`` over the points ``chosen``} for the seeds
    that every chosen point has; {} for no points."""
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


# --------------------------------------------------------------------------- held-out questions


def _seed_order(seed):
    return (seed is None, str(seed))


def set_part(curve_set: dict, curve_m: dict, kind: str, label: str, task: str, demos) -> Part:
    """One view set against π_m in class ``kind``: per seed that both curves have on every
    range of the class for both, the set's width-weighted success minus π_m's; finished
    with the bounded-loss rule."""
    quantity = f"S − π_m, {kind}"
    part = Part(label=label, quantity=quantity, task=task, rule=BOUNDED_LOSS, demos=demos)
    train_s, train_m = training_yaws(curve_set), training_yaws(curve_m)
    if train_s is None or train_m is None:
        part.notes.append("the records do not name one set of training yaws for both policies")
        return part
    ranges = {(p["lo"], p["hi"]) for p in curve_set["points"] if classify(p["lo"], p["hi"], train_s) == kind}
    ranges &= {(p["lo"], p["hi"]) for p in curve_m["points"] if classify(p["lo"], p["hi"], train_m) == kind}
    if not ranges:
        part.notes.append(f"no yaw range is {kind} for both policies")
        return part
    chosen_s = [p for p in curve_set["points"] if (p["lo"], p["hi"]) in ranges]
    chosen_m = [p for p in curve_m["points"] if (p["lo"], p["hi"]) in ranges]
    part.notes.append(f"{len(ranges)} ranges: " + ", ".join(f"[{lo:+.2f}, {hi:+.2f}]" for lo, hi in sorted(ranges)))
    by_s, by_m = _weighted_by_seed(chosen_s), _weighted_by_seed(chosen_m)
    for seed in sorted(set(by_s) ^ set(by_m), key=_seed_order):
        part.notes.append(f"seed {seed}: only {'S' if seed in by_s else 'π_m'} has every range; left out")
    for seed in sorted(set(by_s) & set(by_m), key=_seed_order):
        part.seeds.append(seed)
        part.values.append(by_s[seed] - by_m[seed])
        part.episodes.append(int(sum(p.get("episodes_by_seed", {}).get(seed, 0) for p in chosen_s)))
    if not part.values:
        part.notes.append("no seed has every range for both policies")
    return part.finish()


def questions(curves: dict) -> list:
    """H1 and H2 (finished :class:`Finding`, ``source`` "Question") for one suite's OOD
    curves (:func:`mv_bench.report.model.ood_curves`, keyed (suite, task, policy,
    train_view, demos)): a part per task and view-set policy, at the largest demo count
    where both it and π_m have a curve; [] when the curves hold no view-set policy."""
    sets = sorted({(task, policy) for (_, task, policy, _, _), c in curves.items() if c.get("train_yaws")})
    if not sets:
        return []
    by_key = {(task, policy, demos): c for (_, task, policy, _, demos), c in curves.items()}
    found = []
    for key, kind, title, claim in (
            ("H1", INTERPOLATION, "between the training views, a view set loses at most δ to π_m",
             "a policy trained at a few base yaws does between them about as well as π_m, trained on the whole arc"),
            ("H2", EXTRAPOLATION, "beyond the training views, a view set loses at most δ to π_m",
             "a policy trained at a few base yaws does beyond them about as well as π_m")):
        parts = []
        for task, policy in sets:
            label = f"{task_name(task)}: {policy.removeprefix('bc_')}"
            both = sorted({d for (t, p, d) in by_key if (t, p) == (task, policy)}
                          & {d for (t, p, d) in by_key if (t, p) == (task, PI_M)}, key=lambda d: (d is None, d or 0))
            if not both:
                part = Part(label=label, quantity=f"S − π_m, {kind}", task=task, rule=BOUNDED_LOSS)
                part.notes.append("no demo count with OOD records of both the set and π_m")
                parts.append(part)
                continue
            demos = both[-1]
            parts.append(set_part(by_key[(task, policy, demos)], by_key[(task, PI_M, demos)], kind, label, task, demos))
        found.append(Finding(key, title, claim, parts, source=QUESTION).finish())
    return found


__all__ = ["YAW_TOL", "INTERPOLATION", "EXTRAPOLATION", "CLASSES", "SCORE_FIELDS", "training_yaws", "hull",
           "classify", "seed_scores", "scores", "training_yaws_text", "set_part", "questions"]
