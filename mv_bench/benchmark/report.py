"""``mv-bench report``: leaderboard tables, plots and a static HTML page from eval records.

    mv-bench report [--runs results/runs] [--out results] [--suite NAME]

Input: the ``eval`` run records under ``--runs`` (see :mod:`mv_bench.benchmark.records`).
Output, in ``--out``::

    leaderboard.md        provenance line, the leaderboard and the view-robustness table
    findings.md           the paper's findings F1-F4: per-seed paired differences, mean
                          ± 2 SE and a verdict by the rules of docs/benchmark.md
                          (:mod:`mv_bench.benchmark.findings`)
    leaderboard.csv       one row per (suite, task, policy, train_view, eval_view, demos)
    robustness.csv        one row per (suite, task, policy, demos)
    training.csv          one row per trained policy (the ``train`` records): epochs, best
                          epochs, early stop, validation loss, device, wall time
    plots/*.png           per task: success vs demos (Fig. 6 style), OOD success vs yaw (Fig. 9)
    index.html            all of it on one page, with the rollout GIFs and any learned-feature
                          analyses found in ``<out>/features/*/`` (features.png shown, summary.md
                          as preformatted text, summary.json linked); every link is relative, so
                          the folder can be copied

Statistics. A *seed* is one trained policy (records with the same ``seed``; an outside
policy's null seed counts as one). A seed's success rate is its successes over its
episodes (its record's ``success_rate``; several records of one seed in one condition are
pooled). The leaderboard shows the mean of the seeds' rates and a 2σ band: twice the
sample standard deviation (ddof=1) over seeds, "n/a" with a single seed. Beside them,
the 95% Wilson score interval of the pooled episodes' success rate
(:func:`wilson_interval`) says how much the episodes alone leave open (with 10 episodes
a rate of 0.3 is anything from 0.11 to 0.60), whatever the number of seeds. The
view-robustness score of a policy is its OOD success averaged over the yaw ranges
weighted by range width: per range the mean over seeds, then sum(width * mean) /
sum(width), i.e. the area under the success-vs-yaw step curve over the total width.
Beside it, each policy's interpolation and extrapolation scores: its OOD success between
its training yaws and outside them, mean ± 2 SE over seeds (:mod:`mv_bench.benchmark.heldout`
defines them); with view-set policies (held-out-view suites) a plot per task marks each
policy's training yaws (:mod:`mv_bench.benchmark.heldout_plot`).

Video paths in records are relative to the results folder; the page links them relative
to ``--out``, so ``--out`` should be that folder (the default).
"""
from __future__ import annotations

import csv
import glob
import os
import re
import sys

import numpy as np

from mv_bench.benchmark import findings as _findings
from mv_bench.benchmark import findings_render as _findings_render
from mv_bench.benchmark import heldout as _heldout
from mv_bench.benchmark.markup import escape as _e
from mv_bench.benchmark.markup import href as _href
from mv_bench.benchmark.markup import html_table as _html_table
from mv_bench.benchmark.markup import md_table as _md_table
from mv_bench.benchmark.records import RecordError, load_records
from mv_bench.benchmark.suite import policy_name

PROG = "mv-bench report"
#: the paper's names for the suite's BC policies and evaluation views
POLICY_NAMES = {"bc_multiview": "π_m", "bc_fixed": "π_f"}
VIEW_NAMES = {"multiview": "T_m", "fixed": "T_f"}
_POLICY_TEX = {"bc_multiview": r"$\pi_m$", "bc_fixed": r"$\pi_f$"}
_VIEW_TEX = {"multiview": r"$\mathcal{T}_m$", "fixed": r"$\mathcal{T}_f$"}
_POLICY_HTML = {"bc_multiview": "π<sub>m</sub>", "bc_fixed": "π<sub>f</sub>"}
_VIEW_HTML = {"multiview": "T<sub>m</sub>", "fixed": "T<sub>f</sub>"}
_POLICY_COLOURS = {"bc_multiview": "tab:blue", "bc_fixed": "tab:orange"}
_OUTSIDE_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
DASH = "—"
LEADERBOARD_FIELDS = ("suite", "task", "policy", "label", "train_view", "eval_view", "demos", "success_mean",
                      "success_2sigma", "success_ci95_lo", "success_ci95_hi", "seeds", "episodes", "successes",
                      "privileged")
ROBUSTNESS_FIELDS = ("suite", "task", "policy", "label", "train_view", "demos", "robustness", "ranges",
                     "width_rad", "yaw_lo", "yaw_hi", "seeds", "episodes", "training_yaws") + _heldout.SCORE_FIELDS
TRAINING_FIELDS = ("suite", "task", "policy", "label", "train_view", "demos", "seed", "members", "epochs",
                   "best_epochs", "stopped_early", "valid_loss", "device", "wall_time_s")
_EVAL_FIELDS = {"suite": str, "task": str, "policy": str, "eval_view": str, "episodes": int, "successes": int}


class ReportError(Exception):
    """Nothing to report on, or input the report cannot use (one-line message)."""


# --------------------------------------------------------------------------- statistics


def _check(record: dict) -> None:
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


def _policy_order(policy: str) -> tuple:
    return (0, "") if policy == "bc_multiview" else (1, "") if policy == "bc_fixed" else (2, policy)


def _view_order(view: str) -> tuple:
    return (0, "") if view == "multiview" else (1, "") if view == "fixed" else (2, view)


def _demos_order(demos) -> tuple:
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
    rows.sort(key=lambda w: (w["task"], _demos_order(w["demos"]), _policy_order(w["policy"]),
                             _view_order(w["eval_view"]), w["suite"]))
    return rows


def ood_curves(records: list) -> dict:
    """The OOD sweep (eval records with a ``yaw_range``) per (suite, task, policy,
    train_view, demos): a dict with ``points`` (sorted by range: lo, hi, mean over seeds,
    2σ or None, seeds, episodes, ``by_seed`` {seed: rate}), ``train_yaw_ranges`` (the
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
            by_seed = {seed: _seed_rates([r for r in group if r.get("seed") == seed])[0][0]
                       for seed in {r.get("seed") for r in group}}
            points.append({"lo": lo, "hi": hi, "mean": float(np.mean(rates)), "band": _band(rates),
                           "seeds": len(rates), "episodes": episodes, "by_seed": by_seed})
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
    (:func:`mv_bench.benchmark.heldout.scores`), sorted like the leaderboard."""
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
    rows.sort(key=lambda w: (w["task"], _demos_order(w["demos"]), _policy_order(w["policy"]), w["suite"]))
    return rows


def training(train_records: list) -> list:
    """Rows (dicts with :data:`TRAINING_FIELDS`) of the ``train`` records, sorted like the
    leaderboard then by seed; ``best_epochs`` as text (one per member), fields a record
    lacks as None."""
    rows = []
    for r in train_records:
        policy = policy_name(r.get("train_view"))
        best = r.get("best_epochs")
        rows.append({"suite": r.get("suite"), "task": r.get("task"), "policy": policy, "label": label(policy),
                     "train_view": r.get("train_view"), "demos": r.get("demos"), "seed": r.get("seed"),
                     "members": r.get("members"), "epochs": r.get("epochs"),
                     "best_epochs": None if best is None else " ".join(str(b) for b in best),
                     "stopped_early": r.get("stopped_early"), "valid_loss": r.get("valid_loss"),
                     "device": r.get("device"), "wall_time_s": r.get("wall_time_s")})
    rows.sort(key=lambda w: (str(w["task"]), _demos_order(w["demos"]), _policy_order(w["policy"]),
                             str(w["seed"]), str(w["suite"])))
    return rows


def provenance(records: list) -> dict:
    """What the records say about where and when they were made: suites, first and last
    ``created`` times, distinct hardware, git commits (with dirty flag) and versions."""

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
            "versions": distinct(r.get("versions") for r in records if r.get("versions"))}


def hardware_text(hw: dict) -> str:
    """One line for a record's ``hardware`` dict."""
    parts = [str(hw.get("cpu") or "unknown CPU")]
    if hw.get("cores"):
        parts.append(f"{hw['cores']} cores")
    if hw.get("memory_gb"):
        parts.append(f"{hw['memory_gb']} GiB")
    parts.append(f"GPU {hw['gpu']}" if hw.get("gpu") else "no GPU")
    return ", ".join(parts)


def _commit_text(commit, dirty, short=True) -> str:
    if commit is None:
        return "no git checkout"
    return (commit[:12] if short else commit) + (" (dirty)" if dirty else "")


def _day(iso):
    return iso[:10] if iso else "unknown date"


# --------------------------------------------------------------------------- markdown / CSV


def _fmt(value, digits=2) -> str:
    return DASH if value is None else f"{value:.{digits}f}"


def _band_text(band, seeds) -> str:
    return "n/a (1 seed)" if seeds == 1 else _fmt(band)


def _ci_text(row) -> str:
    return f"{_fmt(row['success_ci95_lo'])}–{_fmt(row['success_ci95_hi'])}"


def provenance_line(prov: dict) -> str:
    """The one-line provenance header: suites, dates, hardware, commits."""
    days = sorted({_day(prov["first"]), _day(prov["last"])})
    hardware = "; ".join(hardware_text(h) for h in prov["hardware"]) or "unknown"
    commits = ", ".join(_commit_text(c, d) for c, d in prov["commits"])
    return (f"Suite{'s' if len(prov['suites']) > 1 else ''}: {', '.join(prov['suites'])} · "
            f"{prov['records']} eval record{'s' if prov['records'] != 1 else ''} · {' to '.join(days)} · "
            f"hardware: {hardware} · git: {commits}")


LEADERBOARD_HEADER = ["Task", "Policy", "Demos", "Eval view", "Success", "±2σ", "95% CI", "Seeds", "Episodes"]
ROBUSTNESS_HEADER = ["Task", "Policy", "Demos", "Robustness", "Ranges", "Yaw span (rad)", "Width (rad)", "Seeds",
                     "Episodes", "Interpolation ±2 SE", "Extrapolation ±2 SE"]
LEADERBOARD_NOTE = ("Success: mean over seeds of each seed's success rate; ±2σ: twice the sample standard deviation "
                    "over seeds; 95% CI: the Wilson interval of the success rate of all the episodes, which is what "
                    "the episodes alone leave open.")
ROBUSTNESS_NOTE = ("Out-of-distribution success in the multiview task over base-yaw ranges, weighted by range width "
                   "(per range the mean over seeds)")
HELDOUT_NOTE = ("Interpolation / extrapolation: the same over the ranges whose midpoint lies between the policy's "
                "smallest and largest training yaw / beyond them, per seed, then mean ± 2 SE over seeds (n/a: no such "
                "range, e.g. π_f's interpolation; (k seeds): fewer than two seeds, no SE; see docs/benchmark.md).")


def _plain(value):
    return value


def _leaderboard_cells(w, policy=label, view=lambda v: VIEW_NAMES.get(v, v), esc=_plain) -> list:
    """One leaderboard row's cells after :data:`LEADERBOARD_HEADER`; ``policy``, ``view``
    and ``esc`` format them for Markdown (default) or HTML."""
    privileged = esc(" (privileged)") if w.get("privileged") else ""  # given privileged observations
    return [esc(w["task"]), policy(w["policy"]) + privileged, DASH if w["demos"] is None else esc(w["demos"]),
            view(w["eval_view"]), _fmt(w["success_mean"]), esc(_band_text(w["success_2sigma"], w["seeds"])),
            esc(_ci_text(w)), esc(w["seeds"]), esc(w["episodes"])]


def _score_text(w, kind) -> str:
    """An interpolation or extrapolation cell: ``0.53 ± 0.12``, ``0.53 (1 seed)`` without an
    SE, ``n/a`` without a range of that kind."""
    mean, band, seeds = w.get(kind), w.get(f"{kind}_2se"), w.get(f"{kind}_seeds", 0)
    if mean is None:
        return "n/a"
    if band is None:
        return f"{mean:.2f} ({seeds} seed{'s' if seeds != 1 else ''})"
    return f"{mean:.2f} ± {band:.2f}"


def _robustness_cells(w, policy=label, esc=_plain) -> list:
    """One robustness row's cells after :data:`ROBUSTNESS_HEADER` (see :func:`_leaderboard_cells`)."""
    return [esc(w["task"]), policy(w["policy"]), DASH if w["demos"] is None else esc(w["demos"]),
            _fmt(w["robustness"]), esc(w["ranges"]), f"[{w['yaw_lo']:+.2f}, {w['yaw_hi']:+.2f}]", _fmt(w["width_rad"]),
            esc(w["seeds"]), esc(w["episodes"]), esc(_score_text(w, _heldout.INTERPOLATION)),
            esc(_score_text(w, _heldout.EXTRAPOLATION))]


def markdown(rows: list, robust: list, prov: dict) -> str:
    """``leaderboard.md``: title, provenance line, the leaderboard and robustness tables."""
    suites = len(prov["suites"]) > 1
    lead = ["Suite"] if suites else []
    table = [([w["suite"]] if suites else []) + _leaderboard_cells(w) for w in rows]
    out = ["# mv_bench leaderboard", "", provenance_line(prov), "",
           LEADERBOARD_NOTE + " π_m / π_f: BC trained on multiview / fixed-view demos; T_m / T_f: evaluated in the "
           "multiview / fixed-view task.", "", _md_table(lead + LEADERBOARD_HEADER, table)]
    if robust:
        table = [([w["suite"]] if suites else []) + _robustness_cells(w) for w in robust]
        out += ["", "## View robustness", "",
                ROBUSTNESS_NOTE + ": the area under success vs yaw divided by the total width. " + HELDOUT_NOTE, "",
                _md_table(lead + ROBUSTNESS_HEADER, table)]
    return "\n".join(out) + "\n"


def _write_csv(path: str, fields: tuple, rows: list) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row[k] is None else row[k] for k in fields})


# --------------------------------------------------------------------------- plots


def _slug(text) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text))


def _tex_label(policy: str) -> str:
    return _POLICY_TEX.get(policy, policy.replace("$", r"\$"))


def _outside_colour(policy: str, names: list) -> str:
    return _OUTSIDE_COLOURS[names.index(policy) % len(_OUTSIDE_COLOURS)]


def _series(ax, x, mean, band, colour, style, text, nudge: float = 0.0) -> None:
    """One curve with its 2σ band: a shaded band over two or more x values, error bars
    (or a bare point without a band) at a single one, moved sideways by the fraction
    ``nudge`` of x so that equal points of several series stay visible."""
    x, mean = np.asarray(x, float), np.asarray(mean, float)
    band = np.array([np.nan if b is None else b for b in band], float)
    if len(x) == 1:
        ax.errorbar(x * (1.0 + nudge), mean, yerr=None if np.isnan(band[0]) else band, color=colour, fmt="o", capsize=5,
                    label=text)
        return
    ax.plot(x, mean, style, color=colour, marker="o", label=text)
    ok = ~np.isnan(band)
    ax.fill_between(x[ok], np.clip(mean - band, 0, 1)[ok], np.clip(mean + band, 0, 1)[ok], color=colour, alpha=0.2,
                    linewidth=0)


def plot_demos(path: str, suite: str, task: str, rows: list, outside: list) -> None:
    """Success vs number of demos for one task (Fig. 6 style): a panel per evaluation view
    (T_m, T_f) with π_m and π_f and their 2σ bands; outside policies of the task (no demo
    count) as dotted horizontal lines in the panel of their view."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    views = sorted({w["eval_view"] for w in rows + outside}, key=_view_order)
    # outside policies and BC policies other than π_m / π_f (view sets) share the other colours
    names = sorted({w["policy"] for w in outside} | {w["policy"] for w in rows if w["policy"] not in _POLICY_COLOURS})
    fig, axes = plt.subplots(1, len(views), figsize=(5.2 * len(views), 3.8), sharey=True, squeeze=False)
    demos = sorted({w["demos"] for w in rows})
    policies = sorted({w["policy"] for w in rows}, key=_policy_order)
    for ax, view in zip(axes[0], views):
        for i, policy in enumerate(policies):
            sel = sorted((w for w in rows if w["policy"] == policy and w["eval_view"] == view),
                         key=lambda w: w["demos"])
            if sel:
                colour = _POLICY_COLOURS.get(policy) or _outside_colour(policy, names)
                one_seed = " (1 seed)" if all(w["seeds"] == 1 for w in sel) else ""
                _series(ax, [w["demos"] for w in sel], [w["success_mean"] for w in sel],
                        [w["success_2sigma"] for w in sel], colour, "-",
                        f"{_tex_label(policy)} in {_VIEW_TEX.get(view, view)}{one_seed}",
                        nudge=0.04 * (i - (len(policies) - 1) / 2))
        for w in outside:
            if w["eval_view"] == view:
                where = "" if w["suite"] == suite else f" [{w['suite']}]"
                ax.axhline(w["success_mean"], color=_outside_colour(w["policy"], names), linestyle=":",
                           label=f"{_tex_label(w['policy'])}{where}")
        ax.set_title(f"{task}: evaluated in {_VIEW_TEX.get(view, view)}")
        ax.set_xlabel("training demos")
        ax.set_xticks(demos)
        if len(demos) == 1:
            ax.set_xlim(demos[0] * 0.5, demos[0] * 1.5)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    axes[0][0].set_ylabel("success rate")
    fig.suptitle(f"{suite} · {task}: mean over seeds, shaded ±2σ", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_ood(path: str, title: str, curves: list) -> None:
    """OOD success vs base yaw (Fig. 9 style): per policy, a horizontal segment over each
    yaw range at its mean success (so the range width shows), joined through the range
    centres, with 2σ whiskers (clipped to [0, 1]); the policies' training ranges shaded (a line where the
    range is a single yaw, e.g. fixed-view training at 0). ``curves``: (suite, policy,
    curve) with curve from :func:`ood_curves`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9.0, 4.0))
    outside = sorted({policy for _, policy, _ in curves if policy not in _POLICY_COLOURS})
    for i, (suite, policy, curve) in enumerate(curves):
        colour = _POLICY_COLOURS.get(policy) or _outside_colour(policy, outside)
        pts = curve["points"]
        centres = np.array([(p["lo"] + p["hi"]) / 2 for p in pts])
        means = np.array([p["mean"] for p in pts])
        bands = np.array([np.nan if p["band"] is None else p["band"] for p in pts])
        shift = (i - (len(curves) - 1) / 2) * 0.008
        ax.hlines(means, [p["lo"] for p in pts], [p["hi"] for p in pts], color=colour, linewidth=2.5)
        ax.plot(centres, means, color=colour, linewidth=0.8, alpha=0.6)
        bands = np.where(np.isnan(bands), 0.0, bands)
        whiskers = [means - np.clip(means - bands, 0, 1), np.clip(means + bands, 0, 1) - means]
        ax.errorbar(centres + shift, means, yerr=whiskers, fmt="o", color=colour, capsize=3, markersize=4,
                    label=_tex_label(policy) + (" (1 seed)" if curve["seeds"] == 1 else ""))
        for n, yaw in enumerate(y for yaws in curve.get("train_yaws", []) for y in yaws):  # a view set
            ax.axvline(yaw, color=colour, linestyle=":", linewidth=1.2,
                       label=f"{_tex_label(policy)} training yaws" if n == 0 else None)
        for lo, hi in [] if curve.get("train_yaws") else curve["train_yaw_ranges"]:
            text = f"{_tex_label(policy)} training yaw" + ("" if lo == hi else "s")
            if lo == hi:
                ax.axvline(lo, color=colour, linestyle="--", linewidth=1.2, label=text)
            else:
                ax.axvspan(lo, hi, color=colour, alpha=0.1, label=text)
    ax.set_xlabel(r"base yaw $b_\phi$ (rad, range centre; bars span each range)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    top = ax.secondary_xaxis("top", functions=(np.degrees, np.radians))
    top.set_xlabel("degrees", fontsize=8)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def make_plots(plot_dir: str, rows: list, curves: dict) -> list:
    """Write every plot into ``plot_dir``; returns [(path, caption)]. One success-vs-demos
    plot per (suite, task) with BC rows, one OOD plot per (suite, task, demos) with BC OOD
    curves (and one per task whose OOD curves are all outside policies). Outside policies
    of a task (any suite) join that task's plots. Where a (suite, task, demos) has view-set
    policies (records with ``train_yaws``), also its held-out-view plot
    (:func:`mv_bench.benchmark.heldout_plot.plot_heldout`)."""
    os.makedirs(plot_dir, exist_ok=True)
    out = []
    bc = [w for w in rows if w["demos"] is not None]
    outside = [w for w in rows if w["demos"] is None]
    for suite, task in sorted({(w["suite"], w["task"]) for w in bc}):
        path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-demos.png")
        plot_demos(path, suite, task, [w for w in bc if (w["suite"], w["task"]) == (suite, task)],
                   [w for w in outside if w["task"] == task])
        out.append((path, f"{suite} · {task}: success vs training demos"))
    groups = {}
    for (suite, task, policy, _, demos), curve in curves.items():
        if demos is not None:
            groups.setdefault((suite, task, demos), []).append((suite, policy, curve))
    tasks_with_bc = {task for _, task, _ in groups}
    for (suite, task, policy, _, demos), curve in curves.items():
        if demos is None:
            targets = [k for k in groups if k[1] == task] if task in tasks_with_bc else [(suite, task, None)]
            for key in targets:
                groups.setdefault(key, []).append((suite, policy, curve))
    for (suite, task, demos), series in sorted(groups.items(),
                                               key=lambda kv: (kv[0][1], kv[0][0], _demos_order(kv[0][2]))):
        series.sort(key=lambda s: (_policy_order(s[1]), s[0]))
        tail = f"{demos}demos" if demos is not None else "outside"
        path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-ood-{tail}.png")
        what = f"{demos} demos" if demos is not None else "outside policies"
        plot_ood(path, f"{suite} · {task}: OOD success vs base yaw ({what}), mean over seeds ±2σ", series)
        out.append((path, f"{suite} · {task}: out-of-distribution success vs base yaw ({what})"))
        bc_series = [(p, c) for s, p, c in series if s == suite and demos is not None]
        if any(c.get("train_yaws") for _, c in bc_series):
            from mv_bench.benchmark.heldout_plot import plot_heldout

            path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-heldout-{tail}.png")
            others = sorted({q for _, q, _ in series if q not in _POLICY_COLOURS})  # plot_ood's colours
            plot_heldout(path, f"{suite} · {task}: held-out views ({what}), success vs base yaw, mean over seeds ±2σ",
                         [(p, label(p), _POLICY_COLOURS.get(p) or _outside_colour(p, others), c) for p, c in bc_series])
            out.append((path, f"{suite} · {task}: held-out views: success vs base yaw, each policy's training yaws "
                              f"marked ({what})"))
    return out


# --------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:2rem auto;max-width:1200px;
padding:0 1rem;color:#1d1d1f;line-height:1.45}
h1{font-size:1.7rem;margin-bottom:.2rem}h2{border-bottom:1px solid #ddd;padding-bottom:.2rem;margin-top:2.2rem}
table{border-collapse:collapse;margin:.6rem 0;font-size:.9rem}
th,td{border:1px solid #ccc;padding:.25rem .55rem;text-align:left;vertical-align:top}
th{background:#f1f3f5}tr:nth-child(even) td{background:#fafafa}td.num{text-align:right;font-variant-numeric:tabular-nums}
.prov td:first-child{font-weight:600;white-space:nowrap}.note{color:#555;font-size:.9rem}
figure{margin:1rem 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{font-size:.85rem;color:#444}
.gif{image-rendering:pixelated;width:128px;border:1px solid #ccc}.missing{color:#b00}
details{margin:.6rem 0}summary{cursor:pointer;font-weight:600}code{background:#f1f3f5;padding:0 .2rem}
pre.summary{white-space:pre-wrap;background:#f8f9fa;border:1px solid #ddd;padding:.5rem .7rem;font-size:.8rem}
"""
_CSS += _findings_render.CSS


def _policy_html(policy: str) -> str:
    return _POLICY_HTML.get(policy, _e(policy))


def _view_html(view: str) -> str:
    return _VIEW_HTML.get(view, _e(view))


def _video_cell(kind: str, group: list, out_dir: str) -> str:
    """One cell of the video table: the first seed's ``kind`` GIF embedded, every seed's
    linked (a missing file is marked)."""
    items = [(r.get("seed"), r["videos"][kind]) for r in group if isinstance(r.get("videos"), dict)
             and r["videos"].get(kind)]
    if not items:
        return f'<span class="note">no {kind} episode</span>'
    parts = []
    for n, (seed, rel) in enumerate(items):
        rel = os.path.relpath(rel, out_dir) if os.path.isabs(rel) else rel
        name = "GIF" if seed is None else f"seed {seed}"
        exists = os.path.isfile(os.path.join(out_dir, rel))
        if n == 0 and exists:
            parts.append(f'<a href="{_href(rel)}"><img class="gif" loading="lazy" src="{_href(rel)}" '
                         f'alt="{_e(kind)} rollout, {_e(name)}"></a><br>')
        link = f'<a href="{_href(rel)}">{_e(name)}</a>'
        parts.append(link if exists else f'{link} <span class="missing">(missing)</span>')
    return " ".join(parts)


def _videos_html(records: list, out_dir: str) -> str:
    """The rollout-video section: per (suite, task), a table of conditions (in-distribution,
    then the OOD ranges) with success and failure GIFs."""
    with_videos = [r for r in records if r.get("videos")]
    if not with_videos:
        return '<p class="note">No eval record has rollout videos.</p>'

    def condition(r):
        return (r["policy"], r.get("train_view"), r.get("demos"), r["eval_view"],
                None if r.get("yaw_range") is None else tuple(r["yaw_range"]))

    def order(c):
        return (c[4] is not None, _demos_order(c[2]), _policy_order(c[0]), _view_order(c[3]), c[4] or ())

    blocks = []
    # per task, suites with BC policies before those of outside policies only
    has_bc = {(r["suite"], r["task"]) for r in with_videos if r.get("demos") is not None}
    keys = sorted({(r["suite"], r["task"]) for r in with_videos}, key=lambda k: (k[1], k not in has_bc, k[0]))
    for n, (suite, task) in enumerate(keys):
        conditions = {}
        for r in with_videos:
            if (r["suite"], r["task"]) == (suite, task):
                conditions.setdefault(condition(r), []).append(r)
        rows = []
        for c in sorted(conditions, key=order):
            group = sorted(conditions[c], key=lambda r: (r.get("seed") is None, str(r.get("seed"))))
            policy, _, demos, view, yaw = c
            where = _view_html(view) + ("" if yaw is None else f", b<sub>φ</sub> ∈ [{yaw[0]:+.2f}, {yaw[1]:+.2f}]")
            rows.append([_policy_html(policy), DASH if demos is None else _e(demos), where,
                         _video_cell("success", group, out_dir), _video_cell("failure", group, out_dir)])
        table = _html_table(["Policy", "Demos", "Evaluated in", "Success", "Failure"], rows)
        blocks.append(f"<details{' open' if n == 0 else ''}><summary>{_e(suite)} · {_e(task)} "
                      f"({len(conditions)} conditions)</summary>{table}</details>")
    return "\n".join(blocks)


def _features_html(out_dir: str) -> str:
    """The learned-features section: each ``<out>/features/<name>/`` with its
    ``summary.md`` as preformatted text (Markdown reads as plain text; the page does not
    parse it), ``features.png`` shown and ``summary.json`` linked."""
    folders = sorted(d for d in glob.glob(os.path.join(out_dir, "features", "*")) if os.path.isdir(d))
    if not folders:
        return '<p class="note">No feature analyses in <code>features/</code>.</p>'
    blocks = []
    for folder in folders:
        name = os.path.basename(folder)
        rel = os.path.relpath(folder, out_dir)
        parts = [f"<h3>{_e(name)}</h3>"]
        md = os.path.join(folder, "summary.md")
        if os.path.isfile(md):
            with open(md, encoding="utf-8", errors="replace") as f:
                parts.append(f'<pre class="summary">{_e(f.read().rstrip())}</pre>')
        if os.path.isfile(os.path.join(folder, "features.png")):
            src = _href(os.path.join(rel, "features.png"))
            parts.append(f'<figure><a href="{src}"><img src="{src}" alt="{_e(name)} features"></a></figure>')
        if os.path.isfile(os.path.join(folder, "summary.json")):
            parts.append(f'<p><a href="{_href(os.path.join(rel, "summary.json"))}">summary.json</a></p>')
        blocks.append("\n".join(parts))
    return "\n".join(blocks)


def _leaderboard_html(rows: list, multi: bool) -> str:
    lead = ["Suite"] if multi else []
    body = [([_e(w["suite"])] if multi else []) + _leaderboard_cells(w, _policy_html, _view_html, _e) for w in rows]
    k = len(lead)
    return _html_table(lead + LEADERBOARD_HEADER, body, numeric={k + 4, k + 5, k + 6, k + 7, k + 8})


def _robustness_html(robust: list, multi: bool) -> str:
    if not robust:
        return '<p class="note">No out-of-distribution (yaw-range) eval records.</p>'
    lead = ["Suite"] if multi else []
    body = [([_e(w["suite"])] if multi else []) + _robustness_cells(w, _policy_html, _e) for w in robust]
    k = len(lead)
    return _html_table(lead + ROBUSTNESS_HEADER, body, numeric={k + 3, k + 4, k + 6, k + 7, k + 8, k + 9, k + 10})


def _training_html(rows: list, multi: bool) -> str:
    if not rows:
        return '<p class="note">No training records.</p>'
    lead = ["Suite"] if multi else []

    def cell(value, digits=None):
        if value is None:
            return DASH
        return _e(f"{value:.{digits}f}" if digits is not None else value)

    body = [([_e(w["suite"])] if multi else []) + [
        _e(w["task"]), _policy_html(w["policy"]), cell(w["demos"]), cell(w["seed"]), cell(w["members"]),
        cell(w["epochs"]), cell(w["best_epochs"]), cell(None if w["stopped_early"] is None else
                                                        ("yes" if w["stopped_early"] else "no")),
        cell(w["valid_loss"], 5), cell(w["device"]), cell(None if w["wall_time_s"] is None else w["wall_time_s"] / 60, 1)]
        for w in rows]
    k = len(lead)
    return _html_table(lead + ["Task", "Policy", "Demos", "Seed", "Members", "Epochs", "Best epochs", "Stopped early",
                               "Valid loss", "Device", "Minutes"], body,
                       numeric={k + 2, k + 3, k + 4, k + 5, k + 8, k + 10})


def page(records: list, rows: list, robust: list, plots: list, prov: dict, out_dir: str,
         trained: list = (), findings_html: str = "") -> str:
    """The whole ``index.html`` (self-contained apart from the relative image/video links);
    ``findings_html``: the Findings section's body (:func:`findings_render.section_html`)."""
    multi = len(prov["suites"]) > 1
    hardware = "<br>".join(_e(hardware_text(h) + (f" — {h['platform']}" if h.get("platform") else ""))
                           for h in prov["hardware"]) or "unknown"
    versions = "<br>".join(_e(", ".join(f"{k} {v}" for k, v in sorted(vs.items()))) for vs in prov["versions"])
    commits = "<br>".join(f"<code>{_e(_commit_text(c, d, short=False))}</code>" for c, d in prov["commits"])
    prov_rows = [["Suites", _e(", ".join(prov["suites"]))], ["Eval records", _e(prov["records"])],
                 ["Created", _e(f"{prov['first'] or 'unknown'} to {prov['last'] or 'unknown'} (UTC)")],
                 ["Hardware", hardware], ["Git commit", commits], ["Versions", versions or "unknown"]]
    prov_table = "<table class=\"prov\"><tbody>" + "".join(
        f"<tr><td>{a}</td><td>{b}</td></tr>" for a, b in prov_rows) + "</tbody></table>"
    figures = "\n".join(
        f'<figure><a href="{_href(os.path.relpath(p, out_dir))}"><img src="{_href(os.path.relpath(p, out_dir))}" '
        f'alt="{_e(c)}"></a><figcaption>{_e(c)}</figcaption></figure>' for p, c in plots)
    title = f"mv_bench report: {', '.join(prov['suites'])}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_e(title)}</title><style>{_CSS}</style></head>
<body>
<h1>{_e(title)}</h1>
<p class="note">Multiview vs fixed-view behavioural cloning, after Ablett et al., "Seeing All the Angles" (IROS 2021).
π<sub>m</sub> / π<sub>f</sub>: policies trained on multiview / fixed-view demos; T<sub>m</sub> / T<sub>f</sub>:
evaluated in the multiview / fixed-view task.</p>
<h2>Provenance</h2>
{prov_table}
<h2>Findings</h2>
{findings_html or '<p class="note">No findings computed.</p>'}
<h2>Leaderboard</h2>
<p class="note">{_e(LEADERBOARD_NOTE)} Files: <a href="leaderboard.md">leaderboard.md</a>,
<a href="leaderboard.csv">leaderboard.csv</a>.</p>
{_leaderboard_html(rows, multi)}
<h2>View robustness</h2>
<p class="note">{_e(ROBUSTNESS_NOTE)}. {_e(HELDOUT_NOTE)} File: <a href="robustness.csv">robustness.csv</a>.</p>
{_robustness_html(robust, multi)}
<h2>Training</h2>
<p class="note">One row per trained policy: epochs run, each member's best epoch (early stopping keeps its
weights), the members' mean validation loss, where it trained and how long it took. File:
<a href="training.csv">training.csv</a>.</p>
{_training_html(list(trained), multi)}
<h2>Plots</h2>
{figures or '<p class="note">No plots.</p>'}
<h2>Rollout videos</h2>
<p class="note">One success and one failure episode per policy seed and condition; the first seed's are shown.</p>
{_videos_html(records, out_dir)}
<h2>Learned features</h2>
{_features_html(out_dir)}
</body></html>
"""


# --------------------------------------------------------------------------- entry points


def write_report(runs_dir: str = "results/runs", out_dir: str = "results", suite: str | None = None) -> dict:
    """Read the eval records under ``runs_dir`` (one ``suite``, or all) and write the
    report into ``out_dir`` (see module docstring). Returns ``leaderboard_md`` (the
    markdown text), the paths ``leaderboard_md_path``, ``leaderboard_csv``,
    ``robustness_csv``, ``training_csv``, ``index_html`` and ``plots`` (list), and the rows
    ``leaderboard``, ``robustness`` and ``training``; ``findings`` (the model of
    :func:`mv_bench.benchmark.findings.findings`) and ``findings_md`` (its path). Raises
    :class:`ReportError` with no eval records, :class:`RecordError` for a file that is not
    a usable record, OSError when ``out_dir`` cannot be written."""
    everything = load_records(runs_dir, suite=suite)
    records = [r for r in everything if r["kind"] == "eval"]
    if not records:
        where = f"{runs_dir} (suite {suite})" if suite else runs_dir
        raise ReportError(f"no eval records under {where}")
    for r in records:
        _check(r)
    rows = leaderboard(records)
    curves = ood_curves(records)
    robust = robustness(curves)
    prov = provenance(records)
    os.makedirs(out_dir, exist_ok=True)
    text = markdown(rows, robust, prov)
    md_path = os.path.join(out_dir, "leaderboard.md")
    with open(md_path, "w", encoding="utf-8") as f:
        f.write(text)
    csv_path = os.path.join(out_dir, "leaderboard.csv")
    _write_csv(csv_path, LEADERBOARD_FIELDS, rows)
    robust_path = os.path.join(out_dir, "robustness.csv")
    _write_csv(robust_path, ROBUSTNESS_FIELDS, robust)
    trained = training([r for r in everything if r["kind"] == "train"])
    training_path = os.path.join(out_dir, "training.csv")
    _write_csv(training_path, TRAINING_FIELDS, trained)
    plots = make_plots(os.path.join(out_dir, "plots"), rows, curves)
    found = _findings.findings(records)
    findings_path = os.path.join(out_dir, "findings.md")
    with open(findings_path, "w", encoding="utf-8") as f:
        f.write(_findings_render.markdown(found))
    index = os.path.join(out_dir, "index.html")
    with open(index, "w", encoding="utf-8") as f:
        f.write(page(records, rows, robust, plots, prov, out_dir, trained, _findings_render.section_html(found)))
    return {"leaderboard_md": text, "leaderboard_md_path": md_path, "leaderboard_csv": csv_path,
            "robustness_csv": robust_path, "training_csv": training_path, "index_html": index,
            "plots": [p for p, _ in plots], "leaderboard": rows, "robustness": robust, "training": trained,
            "findings": found, "findings_md": findings_path}


def add_arguments(parser) -> None:
    """The ``mv-bench report`` options (for a parser or a CLI subparser)."""
    parser.add_argument("--runs", default="results/runs", help="run-records folder (default results/runs)")
    parser.add_argument("--out", default="results", help="output folder, the results folder (default results)")
    parser.add_argument("--suite", default=None, help="report on this suite only (default: every suite)")


def run(args) -> int:
    """Write the report for parsed ``args`` and print the leaderboard markdown; a one-line
    error and exit code 2 on bad input (no records, a file that is not a record, an
    unwritable output folder)."""
    try:
        result = write_report(args.runs, args.out, args.suite)
    except (ReportError, RecordError) as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"{PROG}: error: cannot write the report to {args.out}: {err.strerror or err}", file=sys.stderr)
        return 2
    print(result["leaderboard_md"], end="")
    print("\nFindings (" + result["findings_md"] + "):")
    for line in _findings_render.summary_lines(result["findings"]):
        print("  " + line)
    print(f"\nreport: {result['index_html']}")
    return 0


def main(argv=None) -> int:
    """``python -m mv_bench.benchmark.report``: the same as ``mv-bench report``."""
    import argparse

    parser = argparse.ArgumentParser(prog=PROG, description="Leaderboard tables, plots and an HTML page")
    add_arguments(parser)
    return run(parser.parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
