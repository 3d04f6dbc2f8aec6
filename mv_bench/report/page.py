"""The report's ``index.html``, from the same rows as its text files
(:mod:`mv_bench.report.model`, cells from :mod:`mv_bench.report.text`)
and the findings' section (:mod:`mv_bench.report.findings_render`): provenance, findings,
the leaderboard, view-robustness and training tables, the plots, the rollout GIFs and the
learned-feature analyses under ``<out>/features/``. Every link is relative to the page.
"""
from __future__ import annotations

import glob
import os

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
pre.summary{white-space:pre-wrap;background:#f8f9fa;border:1px solid #ddd;padding:.5rem .7rem;font-size:.8rem}
"""
_CSS += _findings_render.CSS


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


def page(records: list, rows: list, robust: list, plots: list, prov: dict, out_dir: str,
         trained: list = (), findings_html: str = "") -> str:
    """The whole ``index.html`` (self-contained apart from the relative image/video links);
    ``findings_html``: the Findings section's body (:func:`findings_render.section_html`)."""
    multi = len(prov["suites"]) > 1
    hardware = "<br>".join(_e(hardware_text(h) + (f" — {h['platform']}" if h.get("platform") else ""))
                           for h in prov["hardware"]) or "unknown"
    versions = "<br>".join(_e(", ".join(f"{k} {v}" for k, v in sorted(vs.items()))) for vs in prov["versions"])
    commits = "<br>".join(f"<code>{_e(commit_text(c, d, short=False))}</code>" for c, d in prov["commits"])
    prov_rows = [["Suites", _e(", ".join(prov["suites"]))], ["Eval records", _e(prov["records"])],
                 ["Created", _e(f"{prov['first'] or 'unknown'} to {prov['last'] or 'unknown'} (UTC)")],
                 ["Hardware", hardware], ["Git commit", commits],
                 ["Code fingerprint", f"<code>{_e(code_text(prov['code']))}</code>"],
                 ["Versions", versions or "unknown"]]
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


__all__ = ["page"]
