"""The held-out-view plot: success against base yaw, one panel per policy, with the
policy's training yaws marked (the statistics are :mod:`mv_bench.report.heldout`'s;
``mv_bench.report.plots.make_plots`` decides when to draw it)."""
from __future__ import annotations

import numpy as np

from mv_bench.report import heldout
from mv_bench.report.vocabulary import PI_M, POLICY_NAMES, REFERENCE_COLOUR


def plot_heldout(path: str, title: str, entries: list) -> None:
    """Write the plot to ``path``. ``entries``: (policy, label, colour, curve) per policy,
    in panel order, with ``curve`` from :func:`mv_bench.report.model.ood_curves`.

    Each panel: the policy's mean success over seeds per yaw range (a segment over the
    range, ±2σ whiskers, as in the OOD plot), π_m's curve in grey behind the others for
    reference, the hull of the training yaws shaded (the interpolation zone), and the
    training yaws themselves: a continuous arc shaded darker, each yaw of a discrete set a
    vertical line with a ▼ at the top. The panel's title gives its interpolation and
    extrapolation scores (mean ± 2 SE over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reference = next((c for p, _, _, c in entries if p == PI_M), None)
    fig, axes = plt.subplots(len(entries), 1, figsize=(8.0, 1.9 * len(entries) + 0.9), sharex=True, sharey=True,
                             squeeze=False)
    for ax, (policy, text, colour, curve) in zip(axes[:, 0], entries):
        if reference is not None and curve is not reference:
            _steps(ax, reference["points"], REFERENCE_COLOUR, whiskers=False, linewidth=1.5)
        _steps(ax, curve["points"], colour, whiskers=True, linewidth=2.5)
        train = heldout.training_yaws(curve)
        if train is not None:
            t_lo, t_hi = heldout.hull(train)
            if t_lo < t_hi:
                ax.axvspan(t_lo, t_hi, color=colour, alpha=0.07, linewidth=0)
            if "range" in train:
                ax.axvspan(t_lo, t_hi, color=colour, alpha=0.15, linewidth=0)
            else:
                for yaw in train["yaws"]:
                    ax.axvline(yaw, color=colour, linestyle="--", linewidth=1.2)
                ax.plot(train["yaws"], [1.0] * len(train["yaws"]), "v", color=colour, markersize=7, clip_on=False,
                        transform=ax.get_xaxis_transform())
        s = heldout.scores(curve)
        what = heldout.training_yaws_text(curve) or "unknown"
        ax.set_title(f"{text}: trained at {what} · interpolation {_score(s, heldout.INTERPOLATION)} · "
                     f"extrapolation {_score(s, heldout.EXTRAPOLATION)}", fontsize=8.5, loc="left")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.set_ylabel("success")
    axes[-1, 0].set_xlabel(r"base yaw $b_\phi$ (rad); dashed/▼: training yaws, shaded: between them"
                           + (f"; grey: {POLICY_NAMES[PI_M]}" if reference is not None else ""))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _steps(ax, points, colour, whiskers: bool, linewidth: float) -> None:
    means = np.array([p["mean"] for p in points])
    centres = np.array([(p["lo"] + p["hi"]) / 2 for p in points])
    ax.hlines(means, [p["lo"] for p in points], [p["hi"] for p in points], color=colour, linewidth=linewidth)
    ax.plot(centres, means, color=colour, linewidth=0.8, alpha=0.6)
    if whiskers:
        bands = np.array([0.0 if p["band"] is None else p["band"] for p in points])
        ax.errorbar(centres, means, yerr=[means - np.clip(means - bands, 0, 1), np.clip(means + bands, 0, 1) - means],
                    fmt="o", color=colour, capsize=3, markersize=4)


def _score(s: dict, kind: str) -> str:
    if s[kind] is None:
        return "n/a"
    if s[f"{kind}_2se"] is None:
        return f"{s[kind]:.2f} ({s[f'{kind}_seeds']} seed{'s' if s[f'{kind}_seeds'] != 1 else ''})"
    return f"{s[kind]:.2f} ± {s[f'{kind}_2se']:.2f}"


__all__ = ["plot_heldout"]
