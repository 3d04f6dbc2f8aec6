"""The report's plots (matplotlib, Agg), from the rows and OOD curves of
:mod:`mv_bench.report.model`: per task success vs demos (Fig. 6 style) and OOD
success vs base yaw (Fig. 9), and where view-set policies are, the held-out-view plot of
:mod:`mv_bench.report.heldout_plot`. :func:`make_plots` decides which to draw.
"""
from __future__ import annotations

import os
import re

import numpy as np

from mv_bench.report.heldout_plot import plot_heldout
from mv_bench.report.model import demos_order, label, policy_order, view_order
from mv_bench.report.vocabulary import POLICY_COLOURS, POLICY_TEX, VIEW_TEX, other_colour



def _slug(text) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(text))


def _tex_label(policy: str) -> str:
    return POLICY_TEX.get(policy, policy.replace("$", r"\$"))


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

    views = sorted({w["eval_view"] for w in rows + outside}, key=view_order)
    # outside policies and BC policies other than π_m / π_f (view sets) share the other colours
    names = sorted({w["policy"] for w in outside} | {w["policy"] for w in rows if w["policy"] not in POLICY_COLOURS})
    fig, axes = plt.subplots(1, len(views), figsize=(5.2 * len(views), 3.8), sharey=True, squeeze=False)
    demos = sorted({w["demos"] for w in rows})
    policies = sorted({w["policy"] for w in rows}, key=policy_order)
    for ax, view in zip(axes[0], views):
        for i, policy in enumerate(policies):
            sel = sorted((w for w in rows if w["policy"] == policy and w["eval_view"] == view),
                         key=lambda w: w["demos"])
            if sel:
                colour = POLICY_COLOURS.get(policy) or other_colour(policy, names)
                one_seed = " (1 seed)" if all(w["seeds"] == 1 for w in sel) else ""
                _series(ax, [w["demos"] for w in sel], [w["success_mean"] for w in sel],
                        [w["success_2sigma"] for w in sel], colour, "-",
                        f"{_tex_label(policy)} in {VIEW_TEX.get(view, view)}{one_seed}",
                        nudge=0.04 * (i - (len(policies) - 1) / 2))
        for w in outside:
            if w["eval_view"] == view:
                where = "" if w["suite"] == suite else f" [{w['suite']}]"
                ax.axhline(w["success_mean"], color=other_colour(w["policy"], names), linestyle=":",
                           label=f"{_tex_label(w['policy'])}{where}")
        ax.set_title(f"{task}: evaluated in {VIEW_TEX.get(view, view)}")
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
    outside = sorted({policy for _, policy, _ in curves if policy not in POLICY_COLOURS})
    for i, (suite, policy, curve) in enumerate(curves):
        colour = POLICY_COLOURS.get(policy) or other_colour(policy, outside)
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


def _ood_groups(curves: dict) -> dict:
    """The OOD plots' series: {(suite, task, demos): [(suite, policy, curve)]}, a key per
    (suite, task, demos) with BC curves; an outside policy's curve (no demos) joins every
    key of its task, or has its own (suite, task, None) where the task has no BC curves."""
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
    return groups


def make_plots(plot_dir: str, rows: list, curves: dict) -> list:
    """Write every plot into ``plot_dir``; returns [(path, caption)]. One success-vs-demos
    plot per (suite, task) with BC rows, one OOD plot per (suite, task, demos) with BC OOD
    curves (and one per task whose OOD curves are all outside policies). Outside policies
    of a task (any suite) join that task's plots. Where a (suite, task, demos) has view-set
    policies (records with ``train_yaws``), also its held-out-view plot
    (:func:`mv_bench.report.heldout_plot.plot_heldout`)."""
    os.makedirs(plot_dir, exist_ok=True)
    out = []
    bc = [w for w in rows if w["demos"] is not None]
    outside = [w for w in rows if w["demos"] is None]
    for suite, task in sorted({(w["suite"], w["task"]) for w in bc}):
        path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-demos.png")
        plot_demos(path, suite, task, [w for w in bc if (w["suite"], w["task"]) == (suite, task)],
                   [w for w in outside if w["task"] == task])
        out.append((path, f"{suite} · {task}: success vs training demos"))
    groups = _ood_groups(curves)
    for (suite, task, demos), series in sorted(groups.items(),
                                               key=lambda kv: (kv[0][1], kv[0][0], demos_order(kv[0][2]))):
        series.sort(key=lambda s: (policy_order(s[1]), s[0]))
        tail = f"{demos}demos" if demos is not None else "outside"
        path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-ood-{tail}.png")
        what = f"{demos} demos" if demos is not None else "outside policies"
        plot_ood(path, f"{suite} · {task}: OOD success vs base yaw ({what}), mean over seeds ±2σ", series)
        out.append((path, f"{suite} · {task}: out-of-distribution success vs base yaw ({what})"))
        bc_series = [(p, c) for s, p, c in series if s == suite and demos is not None]
        if any(c.get("train_yaws") for _, c in bc_series):
            path = os.path.join(plot_dir, f"{_slug(suite)}-{_slug(task)}-heldout-{tail}.png")
            others = sorted({q for _, q, _ in series if q not in POLICY_COLOURS})  # plot_ood's colours
            plot_heldout(path, f"{suite} · {task}: held-out views ({what}), success vs base yaw, mean over seeds ±2σ",
                         [(p, label(p), POLICY_COLOURS.get(p) or other_colour(p, others), c) for p, c in bc_series])
            out.append((path, f"{suite} · {task}: held-out views: success vs base yaw, each policy's training yaws "
                              f"marked ({what})"))
    return out


__all__ = ["plot_demos", "plot_ood", "make_plots"]
