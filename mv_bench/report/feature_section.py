"""The page's learned-feature section: each folder ``<out>/features/<name>/`` that
``mv-bench analyze-features`` wrote (:mod:`mv_bench.analysis.features`), as tables read
from its ``summary.json`` and as pictures: the keypoints drawn on the recorded camera
frames (:mod:`mv_bench.report.feature_plots`, from ``keypoints.npz``) and the analysis's
own ``features.png``.

No path of the machine the analysis ran on reaches the page: a checkpoint is named by its
file name and the start of its SHA-256, and every link is relative to the page.
"""
from __future__ import annotations

import dataclasses
import glob
import json
import os

from mv_bench.analysis.feature_frames import FILENAME as KEYPOINTS_FILE
from mv_bench.analysis.features import MIN_HIT_FRACTION, POLICIES
from mv_bench.report.markup import escape as _e
from mv_bench.report.markup import href as _href
from mv_bench.report.markup import html_table
from mv_bench.report.vocabulary import PI_F, PI_M, POLICY_HTML

#: the analysis's policy keys as the report's policies
POLICY_OF_KEY = {"pi_m": PI_M, "pi_f": PI_F}
CSS = """
.features h3{margin-top:1.6rem}.features figure img{max-width:100%}
"""


@dataclasses.dataclass
class Analysis:
    """One feature-analysis folder: its ``name`` (the folder's), its path ``folder``, its
    ``summary`` (``summary.json``; None when missing or not an analysis summary), its
    ``keypoints`` file (``keypoints.npz``; None when missing) and the ``picture`` drawn from
    them ((PNG path, caption), or None)."""

    name: str
    folder: str
    summary: dict | None = None
    keypoints: str | None = None
    picture: tuple | None = None


def _read_summary(path: str) -> dict | None:
    try:
        with open(path, encoding="utf-8") as f:
            summary = json.load(f)
    except (OSError, ValueError):
        return None
    return summary if isinstance(summary, dict) and isinstance(summary.get("policies"), dict) else None


def analyses(out_dir: str) -> list:
    """The :class:`Analysis` of every folder under ``<out_dir>/features/``, by name."""
    found = []
    for folder in sorted(d for d in glob.glob(os.path.join(out_dir, "features", "*")) if os.path.isdir(d)):
        npz = os.path.join(folder, KEYPOINTS_FILE)
        found.append(Analysis(os.path.basename(folder), folder, _read_summary(os.path.join(folder, "summary.json")),
                              npz if os.path.isfile(npz) else None))
    return found


def _policy_html(key: str) -> str:
    return POLICY_HTML.get(POLICY_OF_KEY.get(key), _e(key))


def _policies(summary: dict) -> list:
    """(key, policy summary) in the analysis's order (π_f, then π_m), then any others."""
    keys = [k for k, _ in POLICIES if k in summary["policies"]]
    return [(k, summary["policies"][k]) for k in keys + sorted(set(summary["policies"]) - set(keys))]


def _consistent(pol: dict, label: str) -> str:
    return ", ".join(f"{_e(c['feature'])} {c['hit_fraction']:.2f}" for c in pol.get("most_consistent", {}).get(label, [])
                     ) or "—"


def _policy_table(summary: dict) -> str:
    """Per policy: its checkpoint, features, dead features, how many qualify on each
    label and the features most often on each."""
    rows = []
    for key, pol in _policies(summary):
        ckpt = os.path.basename(str(pol.get("checkpoint", "")).replace("\\", "/")) or "—"
        sha = pol.get("sha256") or ""
        dead = pol.get("dead", {}).get("count")
        qual = pol.get("qualifying", {})
        rows.append([_policy_html(key), f"<code>{_e(ckpt)}</code>" + (f" <span class=\"note\">sha256 {_e(sha[:12])}"
                                                                      "</span>" if sha else ""),
                     f"{_e(pol.get('members'))} × {_e(pol.get('channels_per_member'))} = {_e(pol.get('features'))}",
                     "—" if dead is None else _e(dead), _e(pol.get("samples")),
                     f"{_e(qual.get('gripper', '—'))} / {_e(qual.get('object', '—'))}",
                     _consistent(pol, "gripper"), _consistent(pol, "object")])
    return html_table(["Policy", "Checkpoint", "Features (members × channels)", "Dead", "Samples",
                       "Qualifying (gripper / object)", "Most often on the gripper (hit fraction)",
                       "Most often on the object (hit fraction)"], rows, numeric={3, 4})


def _selected_table(summary: dict) -> str:
    """The selected features with their spread, or a line saying none qualifies."""
    rows = []
    for key, pol in _policies(summary):
        for f in pol.get("selected", []):
            vol = f.get("volume_2sigma_cm3")
            rows.append([_policy_html(key), _e(f["feature"]), _e(f["label"]), f"{f['mean_activation']:.3g}",
                         f"{f['hit_fraction']:.2f} ({f.get('hits', '?')}/{pol.get('samples', '?')})",
                         "n/a" if vol is None else f"{vol:.3g}"])
    if not rows:
        return (f'<p class="note">No feature qualifies (on its label in at least {MIN_HIT_FRACTION:.0%} of the '
                "samples) in either policy, so no spread is computed; the picture shows each policy's features "
                "most often on each label.</p>")
    return html_table(["Policy", "Feature", "Label", "Mean activation", "Hit fraction", "2σ volume (cm³)"], rows,
                      numeric={3, 4, 5})


def _windows_table(summary: dict) -> str:
    """The recording window of every episode of every policy, folded away."""
    rows = []
    for key, pol in _policies(summary):
        for e in pol.get("episodes", []):
            yaw = e.get("base_pose", [None] * 4)[3]
            approach = e.get("closest_approach_m")
            rows.append([_policy_html(key), _e(e.get("seed")), "—" if yaw is None else f"{yaw:+.2f}",
                         _e(f"{str(e.get('rule')).replace('_', ' ')} at step {e.get('anchor')}"), _e(f"{e.get('start')}–{e.get('stop', 1) - 1}"),
                         _e(e.get("steps_run")), "—" if approach is None else f"{approach * 100:.1f}"])
    table = html_table(["Policy", "Env seed", "Base yaw (rad)", "Recording rule", "Steps recorded", "Steps run",
                        "Closest approach (cm)"], rows, numeric={1, 2, 5, 6})
    return f"<details><summary>Recording windows ({len(rows)} episodes)</summary>{table}</details>"


def _figure(rel: str, alt: str, caption: str) -> str:
    return (f'<figure><a href="{_href(rel)}"><img src="{_href(rel)}" alt="{_e(alt)}" loading="lazy"></a>'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _summary_line(summary: dict) -> str:
    seeds = summary.get("seeds") or []
    where = f" (env seeds {seeds[0]}–{seeds[-1]})" if seeds else ""
    return (f'<p class="note">{_e(summary.get("episodes"))} episodes × {_e(summary.get("steps"))} recorded steps of '
            f"each policy in the {_e(summary.get('view', 'multiview'))} variant of {_e(summary.get('task'))}{where}, "
            f"{_e(summary.get('date', 'date unknown'))}. A feature is one spatial soft-argmax keypoint (an ensemble "
            "member's channel, m&lt;member&gt;c&lt;channel&gt;); it qualifies on the gripper or the object when its "
            f"keypoint lands there in at least {MIN_HIT_FRACTION:.0%} of the samples. Definitions: summary.json.</p>")


def _analysis_html(a: Analysis, out_dir: str) -> str:
    rel = os.path.relpath(a.folder, out_dir)
    parts = [f"<h3>{_e(a.name)}</h3>"]
    if a.summary is not None:
        parts.append(_summary_line(a.summary))
    if a.picture is not None:
        path, caption = a.picture
        parts.append(_figure(os.path.relpath(path, out_dir), f"{a.name}: keypoints on the camera frames", caption))
    if a.summary is not None:
        parts += [_policy_table(a.summary), _selected_table(a.summary), _windows_table(a.summary)]
    else:
        parts.append('<p class="note">No analysis summary (summary.json with its policies) in this folder.</p>')
    if os.path.isfile(os.path.join(a.folder, "features.png")):
        figure = _figure(os.path.join(rel, "features.png"), f"{a.name} features",
                         "The analysis's figure (features.png): per policy, each episode's first recorded frame with "
                         "the selected features' keypoints, all their on-label points in one view, and their 2σ "
                         "ellipsoids in 3D (empty where no feature qualifies).")
        none = a.summary is not None and not any(p.get("selected") for p in a.summary["policies"].values())
        parts.append(f"<details><summary>The analysis's figure (features.png): no feature qualifies, so it draws no "
                     f"keypoints</summary>{figure}</details>" if none else figure)
    links = [f'<a href="{_href(os.path.join(rel, n))}">{_e(n)}</a>' for n in ("summary.json", "summary.md",
                                                                               KEYPOINTS_FILE)
             if os.path.isfile(os.path.join(a.folder, n))]
    if links:
        parts.append(f'<p class="note">Files: {", ".join(links)}.</p>')
    return "\n".join(parts)


def section_html(found: list, out_dir: str) -> str:
    """The section's body: every :class:`Analysis` in ``found``, links relative to ``out_dir``."""
    if not found:
        return '<p class="note">No feature analyses in <code>features/</code>.</p>'
    return '<div class="features">' + "\n".join(_analysis_html(a, out_dir) for a in found) + "</div>"


__all__ = ["POLICY_OF_KEY", "CSS", "Analysis", "analyses", "section_html"]
