"""The keypoint picture of a feature analysis (matplotlib, Agg): per policy, each
episode's first recorded camera frame with the keypoints of a few of its features over
the episode's recorded steps drawn on it, as the paper draws its SSAM features on the
camera images. Read from the folder's ``keypoints.npz``
(:mod:`mv_bench.analysis.feature_frames`) and ``summary.json``.

Which features: a policy's selected ones (those that qualify on the gripper or the
object, :mod:`mv_bench.analysis.features`), or where none qualifies, the three most often
on each label that land on it at least once. Marker shape says the label the feature is
drawn for (circle: gripper, square: object); a filled marker is a sample whose keypoint is
on that label, an x one that is not; a sample whose map is flat (no location) is not drawn.
"""
from __future__ import annotations

import os
import re

from mv_bench.analysis.feature_frames import load_keypoints
from mv_bench.analysis.features import POLICIES
from mv_bench.report.feature_section import POLICY_OF_KEY
from mv_bench.report.vocabulary import POLICY_TEX, policy_name

#: colours of the drawn features per label, in turn
COLOURS = {"gripper": ("#1f77b4", "#17becf", "#9467bd"), "object": ("#d62728", "#ff7f0e", "#bcbd22")}
MARKERS = {"gripper": "o", "object": "s"}


def drawn_features(pol: dict) -> tuple:
    """(features, qualifying) of one policy's summary: features as (name, label) pairs,
    its selected features when any qualifies (``qualifying`` True), else the features
    most often on each label that are on it at least once (a feature once, under its
    first label)."""
    if pol.get("selected"):
        return [(f["feature"], f["label"]) for f in pol["selected"]], True
    seen, out = set(), []
    for label in ("gripper", "object"):
        for c in pol.get("most_consistent", {}).get(label, []):
            if c["feature"] not in seen and c["hit_fraction"] > 0:
                seen.add(c["feature"])
                out.append((c["feature"], label))
    return out, False


def feature_index(name: str, channels: int) -> int:
    """The column of feature ``m<member>c<channel>`` in the keypoint arrays."""
    m = re.fullmatch(r"m(\d+)c(\d+)", name)
    if m is None:
        raise ValueError(f"not a feature name: {name!r}")
    return int(m.group(1)) * channels + int(m.group(2))


def _draw_frame(ax, kp: dict, episode: int, features: list, label_names: tuple) -> list:
    """One episode's frame with ``features``' keypoints; returns the legend handles."""
    image = kp["images"][episode]
    h, w = image.shape[:2]
    ax.imshow(image, extent=(0, w, h, 0), interpolation="nearest")
    mask = kp["episode"] == episode
    turn = {label: iter(colours) for label, colours in COLOURS.items()}
    handles = []
    for name, label in features:
        f = feature_index(name, int(kp["channels"]))
        colour = next(turn[label], "k")
        uv = kp["pixels"][mask, f]
        live = ~kp["flat"][mask, f]
        on = (kp["labels"][mask, f] == label_names.index(label)) & live
        off = ~on & live
        handles.append(ax.scatter(uv[on, 0], uv[on, 1], s=22, c=colour, marker=MARKERS[label], edgecolors="k",
                                  linewidths=0.5, label=f"{name} ({label})"))
        ax.scatter(uv[off, 0], uv[off, 1], s=22, c=colour, marker="x", linewidths=1.0)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    return handles


def keypoint_plot(plots_dir: str, analysis) -> tuple | None:
    """Draw the keypoint picture of ``analysis`` (a :class:`~mv_bench.report.feature_section.Analysis`) into
    ``<plots_dir>/features-<name>-keypoints.png``; returns (path, caption), or None when
    the folder lacks ``keypoints.npz`` or an analysis ``summary.json``."""
    if analysis.keypoints is None or analysis.summary is None:
        return None
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data = load_keypoints(analysis.keypoints)
    label_names = data["label_names"]
    rows = [(key, title) for key, title in POLICIES if key in data and key in analysis.summary["policies"]]
    if not rows:
        return None
    cols = max(len(data[key]["images"]) for key, _ in rows)
    fig = Figure(figsize=(2.4 * cols + 1.6, 2.1 * len(rows) + 0.5))
    FigureCanvasAgg(fig)
    chosen = []
    for r, (key, title) in enumerate(rows):
        pol, kp = analysis.summary["policies"][key], data[key]
        features, qualifying = drawn_features(pol)
        chosen.append((key, qualifying))
        episodes = pol.get("episodes", [])
        handles = []
        for e in range(len(kp["images"])):
            ax = fig.add_subplot(len(rows), cols, r * cols + e + 1)
            handles = _draw_frame(ax, kp, e, features, label_names) or handles
            yaw = episodes[e]["base_pose"][3] if e < len(episodes) else None
            ax.set_title(f"episode {e + 1}" + ("" if yaw is None else f", base yaw {yaw:+.2f}"), fontsize=7)
            if e == 0:
                ax.set_ylabel(POLICY_TEX.get(POLICY_OF_KEY.get(key), title) + ("" if qualifying else "\n(none qualifies)"),
                              fontsize=9)
        if handles:
            ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False,
                      title="selected" if qualifying else "most often on a label", title_fontsize=6)
    fig.suptitle(f"{analysis.name}: SSAM keypoints on the base camera's frames (circle: gripper feature, square: "
                 "object feature; filled: on its label, x: not)", fontsize=8)
    fig.tight_layout()
    os.makedirs(plots_dir, exist_ok=True)
    path = os.path.join(plots_dir, f"features-{re.sub(r'[^A-Za-z0-9_.-]+', '_', analysis.name)}-keypoints.png")
    fig.savefig(path, dpi=130)
    return path, _caption(analysis.name, chosen)


def _caption(name: str, chosen: list) -> str:
    """The picture's caption: what is drawn for each policy (policies drawn alike named together)."""
    drawn = {}
    for key, qualifying in chosen:
        what = ("its selected features" if qualifying else
                "no feature qualifies; its (up to) three features most often on the gripper and on the object")
        drawn.setdefault(what, []).append(policy_name(POLICY_OF_KEY.get(key, key)))
    parts = [f"{' and '.join(names)}: {what}" for what, names in drawn.items()]
    return (f"{name}: each episode's first recorded base-camera frame with the drawn features' keypoints at every "
            f"recorded step of that episode ({'; '.join(parts)}). Filled: the keypoint is on the feature's label; "
            "x: it is not.")


__all__ = ["COLOURS", "MARKERS", "drawn_features", "feature_index", "keypoint_plot"]
