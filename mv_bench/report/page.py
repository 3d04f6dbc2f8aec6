"""The report's ``index.html``: its sections in the order of :data:`SECTIONS`, each from
the same rows as the text files (:mod:`mv_bench.report.model`, cells from
:mod:`mv_bench.report.text`): the leaderboard, the plots, view robustness, the findings
(:mod:`mv_bench.report.findings_render`), training, the rollout GIFs, the learned-feature
analyses under ``<out>/features/`` (:mod:`mv_bench.report.feature_section`) and the
provenance. Every link is relative to the page.

A section is a function of the page's :class:`Context` that returns the section's HTML
body (or None to leave the section out) and one :class:`Section` line in
:data:`SECTIONS`, which gives its anchor and heading.
"""
from __future__ import annotations

import dataclasses
import os
from typing import Callable

from mv_bench.report import feature_section as _feature_section
from mv_bench.report import findings_render as _findings_render
from mv_bench.report.markup import escape as _e
from mv_bench.report.markup import href as _href
from mv_bench.report.markup import html_table as _html_table
from mv_bench.report.model import demos_order, policy_order, view_order
from mv_bench.report.text import (DASH, HELDOUT_NOTE, LEADERBOARD_HEADER, LEADERBOARD_NOTE, ROBUSTNESS_HEADER,
                                  ROBUSTNESS_NOTE, code_text, commit_text, hardware_text, leaderboard_cells,
                                  robustness_cells)
from mv_bench.report.vocabulary import POLICY_HTML, VIEW_HTML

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
nav{font-size:.9rem;margin:.4rem 0 1rem}nav a{margin-right:.8rem}
"""
_CSS += _findings_render.CSS + _feature_section.CSS


def _policy_html(policy: str) -> str:
    return POLICY_HTML.get(policy, _e(policy))


def _view_html(view: str) -> str:
    return VIEW_HTML.get(view, _e(view))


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
        return (c[4] is not None, demos_order(c[2]), policy_order(c[0]), view_order(c[3]), c[4] or ())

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


def _leaderboard_html(rows: list, multi: bool) -> str:
    lead = ["Suite"] if multi else []
    body = [([_e(w["suite"])] if multi else []) + leaderboard_cells(w, _policy_html, _view_html, _e) for w in rows]
    k = len(lead)
    return _html_table(lead + LEADERBOARD_HEADER, body, numeric={k + 4, k + 5, k + 6, k + 7, k + 8})


def _robustness_html(robust: list, multi: bool) -> str:
    if not robust:
        return '<p class="note">No out-of-distribution (yaw-range) eval records.</p>'
    lead = ["Suite"] if multi else []
    body = [([_e(w["suite"])] if multi else []) + robustness_cells(w, _policy_html, _e) for w in robust]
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


@dataclasses.dataclass
class Context:
    """What the sections are made from: the eval ``records``, the leaderboard ``rows``, the
    ``robust``-ness rows, the ``plots`` ((path, caption) pairs), the provenance ``prov``
    (:func:`mv_bench.report.model.provenance`), the results folder ``out_dir`` the page is
    written into, the ``trained`` rows, the ``findings`` model
    (:func:`mv_bench.report.findings.findings`) and the ``features`` analyses
    (:func:`mv_bench.report.feature_section.analyses`)."""

    records: list
    rows: list
    robust: list
    plots: list
    prov: dict
    out_dir: str
    trained: list = ()
    findings: list = ()
    features: list = ()

    @property
    def multi(self) -> bool:
        """Whether the tables need a Suite column."""
        return len(self.prov["suites"]) > 1


@dataclasses.dataclass(frozen=True)
class Section:
    """One section of the page: its anchor ``key``, its ``title`` and the function of the
    :class:`Context` that returns its body (HTML) or None (no section)."""

    key: str
    title: str
    body: Callable


def leaderboard_section(c: Context) -> str:
    """The leaderboard table and its note."""
    return (f'<p class="note">{_e(LEADERBOARD_NOTE)} Files: <a href="leaderboard.md">leaderboard.md</a>, '
            f'<a href="leaderboard.csv">leaderboard.csv</a>.</p>\n{_leaderboard_html(c.rows, c.multi)}')


def plots_section(c: Context) -> str:
    """Every plot, linked to its file."""
    figures = "\n".join(
        f'<figure><a href="{_href(os.path.relpath(p, c.out_dir))}"><img src="{_href(os.path.relpath(p, c.out_dir))}" '
        f'alt="{_e(cap)}"></a><figcaption>{_e(cap)}</figcaption></figure>' for p, cap in c.plots)
    return figures or '<p class="note">No plots.</p>'


def robustness_section(c: Context) -> str:
    """The view-robustness table and its note."""
    return (f'<p class="note">{_e(ROBUSTNESS_NOTE)}. {_e(HELDOUT_NOTE)} File: <a href="robustness.csv">'
            f'robustness.csv</a>.</p>\n{_robustness_html(c.robust, c.multi)}')


def findings_section(c: Context) -> str:
    """The findings (:func:`mv_bench.report.findings_render.section_html`)."""
    return _findings_render.section_html(list(c.findings)) if c.findings else '<p class="note">No findings computed.</p>'


def training_section(c: Context) -> str:
    """The training table and its note."""
    return ('<p class="note">One row per trained policy: epochs run, each member\'s best epoch (early stopping keeps '
            "its weights), the members' mean validation loss, where it trained and how long it took. File: "
            f'<a href="training.csv">training.csv</a>.</p>\n{_training_html(list(c.trained), c.multi)}')


def videos_section(c: Context) -> str:
    """The rollout GIFs."""
    return ('<p class="note">One success and one failure episode per policy seed and condition; the first seed\'s '
            f"are shown.</p>\n{_videos_html(c.records, c.out_dir)}")


def features_section(c: Context) -> str:
    """The learned-feature analyses (:func:`mv_bench.report.feature_section.section_html`)."""
    return _feature_section.section_html(list(c.features), c.out_dir)


def provenance_section(c: Context) -> str:
    """Which suites, records, dates, hardware, commits, code and versions made the page."""
    prov = c.prov
    hardware = "<br>".join(_e(hardware_text(h) + (f" — {h['platform']}" if h.get("platform") else ""))
                           for h in prov["hardware"]) or "unknown"
    versions = "<br>".join(_e(", ".join(f"{k} {v}" for k, v in sorted(vs.items()))) for vs in prov["versions"])
    commits = "<br>".join(f"<code>{_e(commit_text(cm, d, short=False))}</code>" for cm, d in prov["commits"])
    rows = [["Suites", _e(", ".join(prov["suites"]))], ["Eval records", _e(prov["records"])],
            ["Created", _e(f"{prov['first'] or 'unknown'} to {prov['last'] or 'unknown'} (UTC)")],
            ["Hardware", hardware], ["Git commit", commits],
            ["Code fingerprint", f"<code>{_e(code_text(prov['code']))}</code>"], ["Versions", versions or "unknown"]]
    return '<table class="prov"><tbody>' + "".join(f"<tr><td>{a}</td><td>{b}</td></tr>" for a, b in rows) + \
        "</tbody></table>"


#: the page's sections, top to bottom
SECTIONS = [
    Section("leaderboard", "Leaderboard", leaderboard_section),
    Section("plots", "Plots", plots_section),
    Section("robustness", "View robustness", robustness_section),
    Section("findings", "Findings", findings_section),
    Section("training", "Training", training_section),
    Section("videos", "Rollout videos", videos_section),
    Section("features", "Learned features", features_section),
    Section("provenance", "Provenance", provenance_section),
]


def page(context: Context) -> str:
    """The whole ``index.html`` (self-contained apart from the relative image/video links):
    a title, a line of links to the sections, then each section of :data:`SECTIONS` whose
    body is not None, as ``<section id=KEY><h2>TITLE</h2>BODY</section>``."""
    made = [(s, s.body(context)) for s in SECTIONS]
    made = [(s, body) for s, body in made if body is not None]
    nav = " ".join(f'<a href="#{_e(s.key)}">{_e(s.title)}</a>' for s, _ in made)
    body = "\n".join(f'<section id="{_e(s.key)}">\n<h2>{_e(s.title)}</h2>\n{b}\n</section>' for s, b in made)
    title = f"mv_bench report: {', '.join(context.prov['suites'])}"
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_e(title)}</title><style>{_CSS}</style></head>
<body>
<h1>{_e(title)}</h1>
<p class="note">Multiview vs fixed-view behavioural cloning, after Ablett et al., "Seeing All the Angles" (IROS 2021).
π<sub>m</sub> / π<sub>f</sub>: policies trained on multiview / fixed-view demos; T<sub>m</sub> / T<sub>f</sub>:
evaluated in the multiview / fixed-view task.</p>
<nav>{nav}</nav>
{body}
</body></html>
"""


__all__ = ["Context", "Section", "SECTIONS", "page"]
