"""The report's tables as text, from the rows of :mod:`mv_bench.report.model`:
``leaderboard.md`` (:func:`markdown`), the CSV files (:func:`write_csv`), and the tables'
headers, notes and cells, defined once here and formatted for Markdown (the default) or,
by :mod:`mv_bench.report.page`, for HTML.
"""
from __future__ import annotations

import csv

from mv_bench.provenance import commit_text
from mv_bench.report import heldout as _heldout
from mv_bench.report.markup import md_table
from mv_bench.report.model import label
from mv_bench.report.vocabulary import view_name

#: an empty cell (no demo count, no value)
DASH = "—"
#: the tables' columns (after a leading "Suite" when the report spans several suites)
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


def hardware_text(hw: dict) -> str:
    """One line for a record's ``hardware`` dict."""
    parts = [str(hw.get("cpu") or "unknown CPU")]
    if hw.get("cores"):
        parts.append(f"{hw['cores']} cores")
    if hw.get("memory_gb"):
        parts.append(f"{hw['memory_gb']} GiB")
    parts.append(f"GPU {hw['gpu']}" if hw.get("gpu") else "no GPU")
    return ", ".join(parts)


def _day(iso):
    return iso[:10] if iso else "unknown date"


def fmt(value, digits=2) -> str:
    """A number with ``digits`` decimals; :data:`DASH` for None."""
    return DASH if value is None else f"{value:.{digits}f}"


def _band_text(band, seeds) -> str:
    return "n/a (1 seed)" if seeds == 1 else fmt(band)


def _ci_text(row) -> str:
    return f"{fmt(row['success_ci95_lo'])}–{fmt(row['success_ci95_hi'])}"


def provenance_line(prov: dict) -> str:
    """The one-line provenance header: suites, dates, hardware, commits."""
    days = sorted({_day(prov["first"]), _day(prov["last"])})
    hardware = "; ".join(hardware_text(h) for h in prov["hardware"]) or "unknown"
    commits = ", ".join(commit_text(c, d) for c, d in prov["commits"])
    return (f"Suite{'s' if len(prov['suites']) > 1 else ''}: {', '.join(prov['suites'])} · "
            f"{prov['records']} eval record{'s' if prov['records'] != 1 else ''} · {' to '.join(days)} · "
            f"hardware: {hardware} · git: {commits} · code: {code_text(prov['code'])}")


def code_text(fingerprints: list) -> str:
    """The provenance's code fingerprints, "none recorded" for records made before them."""
    return ", ".join(f or "none recorded" for f in fingerprints) or "none recorded"


def _plain(value):
    return value


def leaderboard_cells(w, policy=label, view=view_name, esc=_plain) -> list:
    """One leaderboard row's cells after :data:`LEADERBOARD_HEADER`; ``policy``, ``view``
    and ``esc`` format them for Markdown (default) or HTML."""
    privileged = esc(" (privileged)") if w.get("privileged") else ""  # given privileged observations
    return [esc(w["task"]), policy(w["policy"]) + privileged, DASH if w["demos"] is None else esc(w["demos"]),
            view(w["eval_view"]), fmt(w["success_mean"]), esc(_band_text(w["success_2sigma"], w["seeds"])),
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


def robustness_cells(w, policy=label, esc=_plain) -> list:
    """One robustness row's cells after :data:`ROBUSTNESS_HEADER` (see :func:`leaderboard_cells`)."""
    return [esc(w["task"]), policy(w["policy"]), DASH if w["demos"] is None else esc(w["demos"]),
            fmt(w["robustness"]), esc(w["ranges"]), f"[{w['yaw_lo']:+.2f}, {w['yaw_hi']:+.2f}]", fmt(w["width_rad"]),
            esc(w["seeds"]), esc(w["episodes"]), esc(_score_text(w, _heldout.INTERPOLATION)),
            esc(_score_text(w, _heldout.EXTRAPOLATION))]


def markdown(rows: list, robust: list, prov: dict) -> str:
    """``leaderboard.md``: title, provenance line, the leaderboard and robustness tables."""
    suites = len(prov["suites"]) > 1
    lead = ["Suite"] if suites else []
    table = [([w["suite"]] if suites else []) + leaderboard_cells(w) for w in rows]
    out = ["# mv_bench leaderboard", "", provenance_line(prov), "",
           LEADERBOARD_NOTE + " π_m / π_f: BC trained on multiview / fixed-view demos; T_m / T_f: evaluated in the "
           "multiview / fixed-view task.", "", md_table(lead + LEADERBOARD_HEADER, table)]
    if robust:
        table = [([w["suite"]] if suites else []) + robustness_cells(w) for w in robust]
        out += ["", "## View robustness", "",
                ROBUSTNESS_NOTE + ": the area under success vs yaw divided by the total width. " + HELDOUT_NOTE, "",
                md_table(lead + ROBUSTNESS_HEADER, table)]
    return "\n".join(out) + "\n"


def write_csv(path: str, fields: tuple, rows: list) -> None:
    """Rows (dicts) as CSV with the columns ``fields``; None as an empty cell."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row[k] is None else row[k] for k in fields})


__all__ = ["DASH", "LEADERBOARD_HEADER", "ROBUSTNESS_HEADER", "LEADERBOARD_NOTE", "ROBUSTNESS_NOTE",
           "HELDOUT_NOTE", "hardware_text", "commit_text", "code_text", "fmt", "provenance_line", "leaderboard_cells",
           "robustness_cells", "markdown", "write_csv"]
