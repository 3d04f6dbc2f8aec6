"""The report's row model and its statistics, from the eval and train records: the
leaderboard rows (mean over seeds, 2σ band, Wilson interval), the OOD curves and the
view-robustness rows made from them, the training rows and the provenance of the records.
The rules are in :mod:`mv_bench.report.write`'s docstring. Everything the report
writes (:mod:`~mv_bench.report.text`, :mod:`~mv_bench.report.plots`,
:mod:`~mv_bench.report.page`) is rendered from these rows.
"""
from __future__ import annotations

import numpy as np

from mv_bench.harness.records import RecordError
from mv_bench.harness.suite import policy_name
from mv_bench.report import heldout as _heldout
from mv_bench.report.vocabulary import FIXED, MULTIVIEW, PI_F, PI_M, POLICY_NAMES, POLICY_VARIANTS
#: the rows' fields, which are also the columns of leaderboard.csv, robustness.csv, training.csv
LEADERBOARD_FIELDS = ("suite", "task", "policy", "label", "train_view", "eval_view", "demos", "success_mean",
                      "success_2sigma", "success_ci95_lo", "success_ci95_hi", "seeds", "episodes", "successes",
                      "privileged")
ROBUSTNESS_FIELDS = ("suite", "task", "policy", "label", "train_view", "demos", "robustness", "ranges",
                     "width_rad", "yaw_lo", "yaw_hi", "seeds", "episodes", "training_yaws") + _heldout.SCORE_FIELDS
TRAINING_FIELDS = ("suite", "task", "policy", "label", "train_view", "demos", "seed", "members", "epochs",
                   "best_epochs", "stopped_early", "valid_loss", "device", "wall_time_s")
#: the eval-record fields the report reads, and their types
_EVAL_FIELDS = {"suite": str, "task": str, "policy": str, "eval_view": str, "episodes": int, "successes": int}


def check(record: dict) -> None:
    """RecordError unless ``record`` has the eval fields the report reads."""
    where = record.get("_path", record.get("job"))
    for name, kind in _EVAL_FIELDS.items():
        if not isinstance(record.get(name), kind):
            raise RecordError(f"{where}: eval record field {name!r} is missing or not {kind.__name__}")
    if record["episodes"] < 1 or not 0 <= record["successes"] <= record["episodes"]:
        raise RecordError(f"{where}: eval record has {record['successes']} successes in {record['episodes']} episodes")
    yaw = record.get("yaw_range")
    if yaw is not None and not (isinstance(yaw, list) and len(yaw) == 2 and yaw[0] <= yaw[1]):
        raise RecordError(f"{where}: yaw_range must be null or [lo, hi] with lo <= hi, got {yaw!r}")


def _seed_rates(records: list) -> tuple:
    """(per-seed success rates in seed order, total episodes, total successes) of the
    records of one condition; records of the same seed are pooled."""
    pooled = {}
    for r in records:
        s, n = pooled.get(r.get("seed"), (0, 0))
        pooled[r.get("seed")] = (s + r["successes"], n + r["episodes"])
    keys = sorted(pooled, key=lambda k: (k is None, str(k)))
    rates = [pooled[k][0] / pooled[k][1] for k in keys]
    return rates, sum(n for _, n in pooled.values()), sum(s for s, _ in pooled.values())


def wilson_interval(successes: int, episodes: int, z: float = 1.959964) -> tuple:
    """(lo, hi): the Wilson score interval of a success rate ``successes / episodes``
    (95% for the default ``z``). Unlike the normal approximation it stays within [0, 1]
    and is not empty at 0 or 1 successes: 0 of 10 gives (0, 0.278), 5 of 10 (0.237, 0.763)."""
    if episodes < 1:
        raise ValueError("a success rate needs at least one episode")
    p, n, z2 = successes / episodes, episodes, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, float(centre - half)), min(1.0, float(centre + half))


def _band(rates: list) -> float | None:
    """2 × the sample standard deviation of ``rates``; None with fewer than two."""
    return 2.0 * float(np.std(rates, ddof=1)) if len(rates) > 1 else None


def policy_order(policy: str) -> tuple:
    """Sort key: π_m, π_f, the other architectures' π_m and π_f (by architecture), then
    the other policies by name (so too :func:`view_order` for T_m, T_f and the other
    views, and :func:`demos_order`: by count, None last)."""
    if policy in (PI_M, PI_F):
        return (0, "", policy != PI_M)
    if policy in POLICY_VARIANTS:
        arch, view = POLICY_VARIANTS[policy]
        return (1, arch, view != MULTIVIEW)
    return (2, policy, False)


def view_order(view: str) -> tuple:
    return (0, "") if view == MULTIVIEW else (1, "") if view == FIXED else (2, view)


def demos_order(demos) -> tuple:
    return (demos is None, demos or 0)


def label(policy: str) -> str:
    """The policy's display name: π_m / π_f for a suite's BC policies, else its own name."""
    return POLICY_NAMES.get(policy, policy)


def leaderboard(records: list) -> list:
    """Rows (dicts with :data:`LEADERBOARD_FIELDS`) of the in-distribution eval records
    (``yaw_range`` null), one per (suite, task, policy, train_view, eval_view, demos,
    privileged: the policy was given privileged observations), sorted by task, demos,
    policy, eval view and suite."""
    groups = {}
    for r in records:
        if r.get("yaw_range") is None:
            key = (r["suite"], r["task"], r["policy"], r.get("train_view"), r["eval_view"], r.get("demos"),
                   bool(r.get("privileged")))
            groups.setdefault(key, []).append(r)
    rows = []
    for (suite, task, policy, train_view, eval_view, demos, privileged), group in groups.items():
        rates, episodes, successes = _seed_rates(group)
        lo, hi = wilson_interval(successes, episodes)
        rows.append({"suite": suite, "task": task, "policy": policy, "label": label(policy), "train_view": train_view,
                     "eval_view": eval_view, "demos": demos, "success_mean": float(np.mean(rates)),
                     "success_2sigma": _band(rates), "success_ci95_lo": lo, "success_ci95_hi": hi,
                     "seeds": len(rates), "episodes": episodes, "successes": successes, "privileged": privileged})
    rows.sort(key=lambda w: (w["task"], demos_order(w["demos"]), policy_order(w["policy"]),
                             view_order(w["eval_view"]), w["suite"]))
    return rows


def ood_curves(records: list) -> dict:
    """The OOD sweep (eval records with a ``yaw_range``) per (suite, task, policy,
    train_view, demos): a dict with ``points`` (sorted by range: lo, hi, mean over seeds,
    2σ or None, seeds, episodes, ``by_seed`` {seed: rate}, ``episodes_by_seed``
    {seed: episodes}), ``train_yaw_ranges`` (the
    distinct training ranges the records name) and ``train_yaws`` (the distinct training
    yaw sets of view-set records; empty for the others)."""
    by_range = {}
    for r in records:
        if r.get("yaw_range") is not None:
            key = (r["suite"], r["task"], r["policy"], r.get("train_view"), r.get("demos"))
            by_range.setdefault(key, {}).setdefault(tuple(float(v) for v in r["yaw_range"]), []).append(r)
    curves = {}
    for key, ranges in by_range.items():
        points = []
        for (lo, hi), group in sorted(ranges.items()):
            rates, episodes, _ = _seed_rates(group)
            by_seed, episodes_by_seed = {}, {}
            for seed in {r.get("seed") for r in group}:
                seed_rate, seed_episodes, _ = _seed_rates([r for r in group if r.get("seed") == seed])
                by_seed[seed], episodes_by_seed[seed] = seed_rate[0], seed_episodes
            points.append({"lo": lo, "hi": hi, "mean": float(np.mean(rates)), "band": _band(rates),
                           "seeds": len(rates), "episodes": episodes, "by_seed": by_seed,
                           "episodes_by_seed": episodes_by_seed})
        train = sorted({tuple(float(v) for v in r["train_yaw_range"])
                        for group in ranges.values() for r in group if r.get("train_yaw_range") is not None})
        yaw_sets = sorted({tuple(float(v) for v in r["train_yaws"])
                           for group in ranges.values() for r in group if r.get("train_yaws") is not None})
        seeds = {r.get("seed") for group in ranges.values() for r in group}
        curves[key] = {"points": points, "train_yaw_ranges": train, "train_yaws": yaw_sets, "seeds": len(seeds)}
    return curves


def robustness(curves: dict) -> list:
    """View-robustness rows (dicts with :data:`ROBUSTNESS_FIELDS`) from :func:`ood_curves`:
    the width-weighted mean of the per-range mean success (None when every range has zero
    width), the training yaws, and the interpolation and extrapolation scores
    (:func:`mv_bench.report.heldout.scores`), sorted like the leaderboard."""
    rows = []
    for (suite, task, policy, train_view, demos), curve in curves.items():
        points = curve["points"]
        widths = [p["hi"] - p["lo"] for p in points]
        total = sum(widths)
        score = sum(w * p["mean"] for w, p in zip(widths, points)) / total if total > 0 else None
        rows.append({"suite": suite, "task": task, "policy": policy, "label": label(policy), "train_view": train_view,
                     "demos": demos, "robustness": score, "ranges": len(points), "width_rad": total,
                     "yaw_lo": min(p["lo"] for p in points), "yaw_hi": max(p["hi"] for p in points),
                     "seeds": curve["seeds"], "episodes": sum(p["episodes"] for p in points),
                     "training_yaws": _heldout.training_yaws_text(curve), **_heldout.scores(curve)})
    rows.sort(key=lambda w: (w["task"], demos_order(w["demos"]), policy_order(w["policy"]), w["suite"]))
    return rows


def training(train_records: list) -> list:
    """Rows (dicts with :data:`TRAINING_FIELDS`) of the ``train`` records (their policy:
    the record's ``policy``, else named from its view and ``architecture``), sorted like the
    leaderboard then by seed; ``best_epochs`` as text (one per member), fields a record
    lacks as None."""
    rows = []
    for r in train_records:
        policy = r.get("policy") or policy_name(r.get("train_view"), r.get("architecture", "bc"))
        best = r.get("best_epochs")
        rows.append({"suite": r.get("suite"), "task": r.get("task"), "policy": policy, "label": label(policy),
                     "train_view": r.get("train_view"), "demos": r.get("demos"), "seed": r.get("seed"),
                     "members": r.get("members"), "epochs": r.get("epochs"),
                     "best_epochs": None if best is None else " ".join(str(b) for b in best),
                     "stopped_early": r.get("stopped_early"), "valid_loss": r.get("valid_loss"),
                     "device": r.get("device"), "wall_time_s": r.get("wall_time_s")})
    rows.sort(key=lambda w: (str(w["task"]), demos_order(w["demos"]), policy_order(w["policy"]),
                             str(w["seed"]), str(w["suite"])))
    return rows


def provenance(records: list) -> dict:
    """What the records say about where and when they were made: suites, first and last
    ``created`` times, distinct hardware, git commits (with dirty flag), code
    fingerprints (None for a record made before fingerprints) and versions."""

    def distinct(values):
        out = []
        for v in values:
            if v not in out:
                out.append(v)
        return out

    created = sorted(r["created"] for r in records if isinstance(r.get("created"), str))
    return {"suites": sorted({r["suite"] for r in records}), "records": len(records),
            "first": created[0] if created else None, "last": created[-1] if created else None,
            "hardware": distinct(r.get("hardware") for r in records if r.get("hardware")),
            "commits": distinct((r.get("git_commit"), bool(r.get("git_dirty"))) for r in records),
            "code": distinct(r.get("code_fingerprint") for r in records),
            "versions": distinct(r.get("versions") for r in records if r.get("versions"))}


__all__ = ["LEADERBOARD_FIELDS", "ROBUSTNESS_FIELDS", "TRAINING_FIELDS", "check", "wilson_interval",
           "policy_order", "view_order", "demos_order", "label", "leaderboard", "ood_curves", "robustness", "training",
           "provenance"]
