"""``mv-bench analyze-features``: where the spatial soft-argmax (SSAM) keypoints of a
multiview policy (pi_m) and a fixed-view policy (pi_f) land in 3D, as in the paper's
"Learned Feature Analysis" (Ablett et al. 2021, Sec. V-C and Fig. 8)::

    mv-bench analyze-features --policy-m CKPT_M --policy-f CKPT_F --task door \\
        [--episodes 5] [--steps 5] [--seed 1000] [--horizon H] [--out results/features/door]

(also ``python -m mv_bench.analysis.features ...``). Writes ``features.png``,
``summary.json``, ``summary.md`` and ``keypoints.npz`` into ``--out`` (default
``results/features/<task>``).

Procedure
---------
1. **Rollouts.** Each policy acts in the task's MULTIVIEW variant (the env of pi_m's
   checkpoint with ``view="multiview"`` and the task's multiview yaw range) for
   ``--episodes`` episodes; episode i starts from ``env.reset(seed=seed + i)``, so both
   policies see the same N base poses (N views) and initial states.
2. **Recording moment** (the paper: "starting from one time step before the policy
   initially closed the gripper (attempting to grasp the door handle)"). Every task
   declares its task object (``MVEnv.task_object_bodies``; the first body is the grasp
   target). The trigger step is the first step whose action commands the gripper closed
   (last action component > 0) while the grip site is within ``GRASP_RADIUS`` = 5 cm of
   the grasp target's origin:

   * door, drawer: the handle bar's centre (body ``door_handle`` / ``drawer_handle``),
     so for a hooking policy, whose fingers stay closed throughout, it is the first step
     at the handle;
   * lift: the block's centre (``block_main``); stack: the blue block's centre
     (``blue_block_main``, the block to move; the green one counts as "elsewhere");
     pick_and_insert: the peg's centre (``peg_main``).

   Recording starts one step before the trigger (at step 0 if the trigger is step 0) and
   covers ``--steps`` consecutive observations. A rollout that never triggers (a policy
   that never closes near the object) is recorded around its **closest approach**
   instead: the window starts one step before the step at which the grip site is nearest
   the grasp target over the whole episode. A window that would run past the episode's
   end is moved earlier to fit; an episode shorter than ``--steps`` is recorded whole.
   ``summary.json`` says which rule each episode used.
3. **Features.** A feature is one (ensemble member, soft-argmax channel) pair: 32 per
   member, all members of the ensemble (a 5-member ensemble has 160). At each recorded
   step every member is evaluated on the observation the policy acted on (one plain
   forward pass per member, :class:`SoftArgmaxReader`), giving each channel's keypoint
   and its **activation magnitude**. The paper does not define the latter; here it is
   the peak of the channel's feature map: the maximum over the map of the last
   convolution's ReLU output, which the soft-argmax divides by its learned temperature
   and turns into the distribution whose mean is the keypoint (the larger the peak, the
   more sharply the channel responds to something in the image). Its unit is that of the
   network's activations (unitless). The reader also reports each map's **range** (max
   minus min): a map whose range is at most ``DEAD_EPS`` is *flat* (e.g. a channel that
   is zero everywhere after the ReLU), its softmax is uniform and its keypoint is the
   image centre whatever the image shows.
4. **Reprojection.** A keypoint (x, y) in [-1, 1] is mapped to image pixels through the
   backbone's receptive field (:meth:`MVPaperConv.receptive_field`), then lifted to the
   world with the camera intrinsics, the observation's (normalised) depth image converted
   back to metres, and the camera pose T_WB(base_pose) @ T_BC
   (:func:`mv_bench.analysis.geometry.reproject_keypoints`, the same function that works
   offline from a dataset's recorded camera metadata and base pose).
5. **Labels.** Each keypoint is labelled gripper / object / elsewhere by the ground-truth
   segmentation of the base camera at the pixel that contains it
   (``MVEnv.basecam_labels``).
6. **Selection and spread.** A sample in which a feature's map is flat carries no
   location: its keypoint is the image centre, and the base camera on its arc always
   looks at the workspace centre, so a flat channel would land on the same scene point
   in every view and look perfectly view-consistent. Such samples never count as hits,
   and a feature whose map is flat in every sample is **dead**: it is left out of the
   selection and of the "most often on a label" lists, and ``summary.json`` /
   ``summary.md`` say how many were left out. Over the S = episodes x steps samples, a
   feature's hit fraction for a label is the fraction of samples labelled so (flat
   samples excluded from the hits, not from S); its mean activation is the mean over
   all S samples. For each policy the ``TOP_K`` = 3 features with the
   highest mean activation among those on the gripper in at least ``MIN_HIT_FRACTION`` =
   80 % of the samples (the paper's 20 of 25) are kept, and likewise 3 on the object. Each
   one's spread is the unbiased sample covariance of its 3D positions on that label
   (samples elsewhere are left out), expressed in the gripper's frame (the grip site) or
   the object's frame (the first task-object body) at that step, and the volume of its
   2-sigma ellipsoid, 4/3 pi prod(2 sqrt(eigenvalues)), in cm^3. When fewer than 3
   features qualify, those that do are reported and ``summary.md`` says so.

Outputs
-------
``features.png``
    One row per policy (pi_f on top, pi_m below, as in Fig. 8): the first recorded image
    of each episode with the selected features' keypoints of that episode (filled: on the
    feature's label, x: elsewhere); then all their on-label 3D points carried into one
    reference view (episode 0's first recorded step) through the gripper's or the
    object's pose there, with the projected outlines of their 2-sigma ellipsoids; then
    the ellipsoids in 3D (world frame at the reference step, metres).
``summary.json``
    Provenance (checkpoints and their SHA-256, task, seeds, steps, horizon, date, the
    definitions above), per-episode recording windows and base poses, counts of
    qualifying features, the three features most often on each label (qualifying or
    not, with their hit fractions), and for every selected feature its label, frame, mean
    activation, hit fraction, mean position, covariance (m^2), eigenvalues and 2-sigma
    volume (cm^3).
``summary.md``
    A Markdown table: policy, feature, label, mean activation, hit fraction, 2-sigma
    volume (cm^3).
``keypoints.npz``
    The recorded frames and every feature's keypoint pixels, labels and flat-map masks in
    every sample (:mod:`mv_bench.analysis.feature_frames`).

Bad input (a missing or unreadable checkpoint, an unknown task, a checkpoint of another
task, a policy without soft-argmax keypoints, a non-positive count) prints one line on
stderr and returns 2.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys

import numpy as np

from mv_bench.analysis import geometry as geo
from mv_bench.analysis.feature_frames import FILENAME as KEYPOINTS_FILE, save_keypoints
from mv_bench.io import file_sha256
from mv_bench.analysis.feature_recording import (GRASP_RADIUS, PROG, FeatureError, PolicySamples,  # noqa: F401
                                                 SoftArgmaxReader, record_policy)

#: the fraction of samples a feature must spend on a label to qualify (the paper: 20 of 25)
MIN_HIT_FRACTION = 0.8
#: features kept per label and policy
TOP_K = 3
#: a feature map whose max - min is at most this is flat (no location: a uniform softmax,
#: the keypoint at the image centre); a feature flat in every sample is dead
DEAD_EPS = 1e-6
DEFAULT_SEED = 1000
#: summary keys and figure titles of the two policies, in the figure's row order
POLICIES = (("pi_f", r"$\pi_f$ (fixed-view)"), ("pi_m", r"$\pi_m$ (multiview)"))


# --------------------------------------------------------------------------------------
# selection and spread
# --------------------------------------------------------------------------------------
def flat_samples(ranges, eps: float = DEAD_EPS) -> np.ndarray:
    """(S, F) bool: the samples in which a feature's map is flat (max - min <= ``eps``)."""
    return np.asarray(ranges, dtype=float) <= eps


def select_features(labels, activations, label: int, count: int = TOP_K, min_fraction: float = MIN_HIT_FRACTION,
                    flat=None):
    """The features on ``label`` in at least ``min_fraction`` of the samples, highest mean
    activation first, at most ``count``.

    Args:
        labels: (S, F) per-sample labels; activations: (S, F).
        flat: (S, F) bool, the samples whose map is flat (:func:`flat_samples`), or None
            (none flat). A flat sample is never a hit, and a feature flat in every sample
            (dead) never qualifies.

    Returns:
        (selected feature indices, hit fraction (F,), mean activation (F,), number qualifying).
    """
    labels, activations = np.asarray(labels), np.asarray(activations, dtype=float)
    flat = np.zeros(labels.shape, bool) if flat is None else np.asarray(flat, bool)
    if flat.shape != labels.shape:
        raise ValueError(f"flat has shape {flat.shape}, labels {labels.shape}")
    hit = ((labels == label) & ~flat).mean(axis=0)
    mean_act = activations.mean(axis=0)
    dead = flat.all(axis=0)
    qualifying = np.flatnonzero((hit >= min_fraction - 1e-12) & ~dead)
    order = qualifying[np.argsort(-mean_act[qualifying], kind="stable")]
    return order[:count], hit, mean_act, len(qualifying)


def analyze(samples: PolicySamples, object_body: str) -> dict:
    """Selected gripper and object features of one policy, with their spreads (see the
    module docstring, step 6). Returns the policy's part of ``summary.json`` plus, under
    ``_draw``, what the figure needs (local points and covariances)."""
    from mv_bench.tasks.labels import LABEL_GRIPPER, LABEL_NAMES, LABEL_OBJECT

    a = samples.arrays()
    n_samples, n_features = a["labels"].shape
    if a["activation_ranges"].shape != (n_samples, n_features):
        raise ValueError(f"activation_ranges has shape {a['activation_ranges'].shape}, labels {(n_samples, n_features)}")
    flat = flat_samples(a["activation_ranges"])
    dead = np.flatnonzero(flat.all(axis=0))
    dead_set = set(dead.tolist())
    name = lambda f: f"m{f // samples.n_channels}c{f % samples.n_channels}"  # noqa: E731
    result = {"checkpoint": os.path.abspath(samples.checkpoint), "sha256": file_sha256(samples.checkpoint),
              "members": samples.n_members, "channels_per_member": samples.n_channels,
              "features": n_features, "samples": n_samples,
              "dead": {"count": int(len(dead)), "features": [name(f) for f in dead]},
              "flat_samples": int(flat.sum()), "qualifying": {}, "most_consistent": {}, "selected": [],
              "episodes": [{k: v for k, v in e.items() if k != "image"} for e in samples.episodes], "_draw": []}
    for label, frame_key, frame_name in ((LABEL_GRIPPER, "T_gripper", "gripper (grip site)"),
                                         (LABEL_OBJECT, "T_object", f"object ({object_body})")):
        chosen, hit, mean_act, n_qual = select_features(a["labels"], a["activations"], label, flat=flat)
        result["qualifying"][LABEL_NAMES[label]] = n_qual
        # the live features most often on this label, qualifying or not: what a threshold hides
        live = [f for f in np.argsort(-hit, kind="stable") if f not in dead_set]
        result["most_consistent"][LABEL_NAMES[label]] = [
            {"feature": name(f), "hit_fraction": float(hit[f]), "mean_activation": float(mean_act[f])}
            for f in live[:TOP_K]]
        for f in chosen:
            pts = a["points"][:, f]
            on = (a["labels"][:, f] == label) & ~flat[:, f] & np.all(np.isfinite(pts), axis=1)
            local = geo.to_frame(pts[on], a[frame_key][on])
            entry = {"feature": name(f),
                     "member": int(f // samples.n_channels), "channel": int(f % samples.n_channels),
                     "label": LABEL_NAMES[label], "frame": frame_name, "mean_activation": float(mean_act[f]),
                     "hit_fraction": float(hit[f]), "hits": int(round(hit[f] * n_samples)),
                     "points_used": int(on.sum())}
            stats = geo.spread(local) if len(local) >= 2 else None
            if stats is not None:
                entry.update(mean_position_m=stats["mean"].tolist(), covariance_m2=stats["cov"].tolist(),
                             eigenvalues_m2=stats["eigenvalues"].tolist(),
                             volume_2sigma_cm3=stats["volume_2sigma"] * 1e6)
            else:
                entry.update(mean_position_m=None, covariance_m2=None, eigenvalues_m2=None, volume_2sigma_cm3=None)
            result["selected"].append(entry)
            result["_draw"].append({"index": int(f), "label": label, "frame_key": frame_key, "local": local,
                                    "mean": None if stats is None else stats["mean"],
                                    "cov": None if stats is None else stats["cov"]})
    return result


# --------------------------------------------------------------------------------------
# outputs
# --------------------------------------------------------------------------------------
def _colours(draw) -> list:
    """Blues for the gripper's features, reds for the object's, in draw order."""
    from mv_bench.tasks.labels import LABEL_GRIPPER

    g, o = iter(("#1f77b4", "#17becf", "#9467bd")), iter(("#d62728", "#ff7f0e", "#bcbd22"))
    return [next(g) if d["label"] == LABEL_GRIPPER else next(o) for d in draw]


def _image_axes(ax, w: int, h: int, title: str) -> None:
    """An image panel: the image's pixel extent, no ticks, a small title."""
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)


def plot_features(path: str, results: dict, samples: dict, K, task: str) -> None:
    """Write the Fig. 8 style figure (see the module docstring, Outputs)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from scipy.spatial import ConvexHull

    from mv_bench.robots import camera as cam
    from mv_bench.tasks.labels import LABEL_GRIPPER

    n_eps = max(len(samples[key].episodes) for key, _ in POLICIES)
    cols = n_eps + 2
    fig = Figure(figsize=(2.3 * cols, 2.2 * len(POLICIES) + 0.6))
    FigureCanvasAgg(fig)
    for row, (key, title) in enumerate(POLICIES):
        rec, res = samples[key], results[key]
        a = rec.arrays()
        draw = res["_draw"]
        colours = _colours(draw)
        markers = ["o" if d["label"] == LABEL_GRIPPER else "s" for d in draw]
        h, w = rec.episodes[0]["image"].shape[:2]
        for e, ep in enumerate(rec.episodes):
            ax = fig.add_subplot(len(POLICIES), cols, row * cols + e + 1)
            ax.imshow(ep["image"], extent=(0, w, h, 0), interpolation="nearest")
            mask = a["episode"] == e
            for d, c, mk in zip(draw, colours, markers):
                uv = a["pixels"][mask, d["index"]]
                on = a["labels"][mask, d["index"]] == d["label"]
                ax.scatter(uv[on, 0], uv[on, 1], s=14, c=c, marker=mk, edgecolors="k", linewidths=0.4)
                ax.scatter(uv[~on, 0], uv[~on, 1], s=14, c=c, marker="x", linewidths=0.8)
            _image_axes(ax, w, h, f"seed {ep['seed']}, yaw {ep['base_pose'][3]:+.2f}")
            if e == 0:
                ax.set_ylabel(title, fontsize=9)
        # all on-label points in one reference view: episode 0's first recorded step
        ref = int(np.flatnonzero(a["episode"] == 0)[0])
        ax = fig.add_subplot(len(POLICIES), cols, row * cols + n_eps + 1)
        ax.imshow(rec.episodes[0]["image"], extent=(0, w, h, 0), interpolation="nearest", alpha=0.6)
        ax3 = fig.add_subplot(len(POLICIES), cols, row * cols + n_eps + 2, projection="3d")
        extent = []
        for d, c, mk, sel in zip(draw, colours, markers, res["selected"]):
            T_ref = a[d["frame_key"]][ref]
            world = d["local"] @ T_ref[:3, :3].T + T_ref[:3, 3]
            if len(world):
                uv, z = cam.project_points(world, a["T_camera"][ref], K)
                ax.scatter(uv[z > 0, 0], uv[z > 0, 1], s=8, c=c, marker=mk, edgecolors="k", linewidths=0.3)
                ax3.scatter(world[:, 0], world[:, 1], world[:, 2], s=5, c=c, marker=mk,
                            label=sel["feature"])
                extent.append(world)
            if d["cov"] is not None:
                surf = geo.ellipsoid_surface(d["mean"], d["cov"]) @ T_ref[:3, :3].T + T_ref[:3, 3]
                ax3.plot_wireframe(surf[..., 0], surf[..., 1], surf[..., 2], color=c, linewidth=0.4)
                extent.append(surf.reshape(-1, 3))
                uv, z = cam.project_points(surf.reshape(-1, 3), a["T_camera"][ref], K)
                uv = uv[z > 0]
                if len(uv) >= 3 and np.ptp(uv, axis=0).min() > 1e-6:
                    hull = uv[ConvexHull(uv).vertices]
                    ax.plot(*np.vstack([hull, hull[:1]]).T, color=c, linewidth=0.9)
        _image_axes(ax, w, h, "all points, one view")
        if extent:
            pts = np.vstack(extent)
            centre, half = pts.mean(axis=0), max(np.ptp(pts, axis=0).max() / 2, 0.02)
            for setter, c0 in zip((ax3.set_xlim, ax3.set_ylim, ax3.set_zlim), centre):
                setter(c0 - half, c0 + half)
        ax3.set_box_aspect((1, 1, 1))
        ax3.tick_params(labelsize=5)
        ax3.set_title("2-sigma ellipsoids (world, m)", fontsize=7)
        if draw:
            ax3.legend(fontsize=5, loc="upper left", frameon=False, handletextpad=0.2, borderaxespad=0.0)
        else:
            ax3.text2D(0.5, 0.5, "no feature qualifies", transform=ax3.transAxes, ha="center", fontsize=7)
    fig.suptitle(f"{task}: top-{TOP_K} gripper (circles) and object (squares) SSAM features; "
                 "x = sample off the feature's label", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def summary_markdown(summary: dict) -> str:
    """``summary.md``: a table of the selected features and a few lines of context."""
    rows = ["| policy | feature | label | mean activation | hit fraction | 2σ volume (cm^3) |",
            "|---|---|---|---|---|---|"]
    notes = []
    for key, _ in POLICIES:
        pol = summary["policies"][key]
        if not pol["selected"]:
            rows.append(f"| {key} | (none qualifies) | | | | |")
        for f in pol["selected"]:
            vol = "n/a" if f["volume_2sigma_cm3"] is None else f"{f['volume_2sigma_cm3']:.3g}"
            rows.append(f"| {key} | {f['feature']} | {f['label']} | {f['mean_activation']:.3g} | "
                        f"{f['hit_fraction']:.2f} ({f['hits']}/{pol['samples']}) | {vol} |")
        counts = pol["qualifying"]
        notes.append(f"- {key}: `{pol['checkpoint']}`, {pol['members']} member(s) x {pol['channels_per_member']} "
                     f"channels = {pol['features']} features"
                     + _dead_text(pol)
                     + f"; qualifying (hit fraction >= {MIN_HIT_FRACTION:g}): "
                     f"{counts['gripper']} on the gripper, {counts['object']} on the object"
                     + ("" if min(counts.values()) >= TOP_K else f" (fewer than {TOP_K} on some label: only those "
                        "that qualify are listed)")
                     + "; most often on the gripper / object: "
                     + " / ".join(", ".join(f"{c['feature']} {c['hit_fraction']:.2f}" for c in pol["most_consistent"][name])
                                  for name in ("gripper", "object"))
                     + "; recording rule per episode: "
                     + ", ".join(f"{e['rule']}@{e['anchor']}" for e in pol["episodes"]) + ".")
    head = (f"# SSAM feature analysis: {summary['task']}\n\n{summary['episodes']} episodes x {summary['steps']} "
            f"steps in the multiview variant (env seeds {summary['seeds'][0]}..{summary['seeds'][-1]}), "
            f"{summary['date']}. Volumes: 2σ ellipsoid of each feature's on-label 3D positions in the "
            "gripper's or the object's frame. Definitions: `summary.json`.\n")
    return head + "\n" + "\n".join(rows) + "\n\n" + "\n".join(notes) + "\n"


def _dead_text(pol: dict) -> str:
    """``summary.md``'s words on a policy's dead features (a summary without the count, from
    before it was kept, says nothing)."""
    dead = pol.get("dead")
    if dead is None:
        return ""
    names = f" ({', '.join(dead['features'])})" if dead["count"] else ""
    return (f"; dead (a flat map in every sample, so its keypoint is the image centre; left out of the selection): "
            f"{dead['count']}{names}")


DEFINITIONS = {
    "feature": "one (ensemble member, soft-argmax channel) pair; named m<member>c<channel>",
    "activation_magnitude": "peak (max over the map) of the channel's last-conv ReLU feature map, the "
                            "soft-argmax's input before its temperature; unitless",
    "recording": "from one step before the first close command (gripper action > 0) with the grip site within "
                 f"{GRASP_RADIUS} m of the grasp target (first task-object body), for `steps` steps; without one, "
                 "from one step before the step of closest approach of the grip site to that target",
    "reprojection": "keypoint -> pixel through the backbone's receptive field; metric depth from the normalised "
                    "depth image (inverse-depth bilinear, nearest pixel across depth edges); T_WC = "
                    "T_WB(base_pose) @ T_base_camera",
    "label": "ground-truth segmentation of the base camera at the pixel containing the keypoint",
    "selection": f"top {TOP_K} by mean activation (over all samples) among features with hit fraction >= "
                 f"{MIN_HIT_FRACTION} on the label; a sample whose feature map is flat (max - min <= {DEAD_EPS:g}) "
                 "is never a hit, and a feature flat in every sample (dead: its keypoint is the image centre, which "
                 "the base camera's arc always points at the workspace centre) is left out",
    "spread": "unbiased sample covariance (m^2) of the feature's on-label 3D positions in the gripper's (grip "
              "site) or object's frame at each sample's step; volume_2sigma_cm3 = 4/3 pi prod(2 sqrt(eig)) in cm^3",
}


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------
def add_arguments(parser) -> None:
    """The ``mv-bench analyze-features`` options (for a parser or a CLI subparser)."""
    parser.add_argument("--policy-m", required=True, help="checkpoint (.pth) of the multiview policy pi_m")
    parser.add_argument("--policy-f", required=True, help="checkpoint (.pth) of the fixed-view policy pi_f")
    parser.add_argument("--task", required=True, help="task short name (e.g. door) or env name (MVDoor)")
    parser.add_argument("--episodes", type=int, default=5, help="episodes (views) per policy (default 5)")
    parser.add_argument("--steps", type=int, default=5, help="recorded steps per episode (default 5)")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED,
                        help=f"env seed of the first episode; episode i uses seed + i (default {DEFAULT_SEED})")
    parser.add_argument("--horizon", type=int, default=None, help="episode length limit (default: the task's)")
    parser.add_argument("--out", default=None, help="output folder (default results/features/<task>)")


def _load_policy(path: str, env_name: str):
    from mv_bench.training.policy import CheckpointPolicy

    try:
        policy = CheckpointPolicy(path)
    except Exception as err:  # not a checkpoint, a foreign algo, ...
        first = str(err).splitlines()[0] if str(err) else ""
        raise FeatureError(f"cannot load checkpoint {path} ({type(err).__name__}: {first})") from None
    trained_on = policy.ckpt.get("env_metadata", {}).get("env_name")
    if trained_on != env_name:
        raise FeatureError(f"checkpoint {path} is a policy for {trained_on}, not {env_name}")
    return policy


def run(args) -> int:
    """Run parsed ``args`` (see module docstring); one-line error and 2 on bad input."""
    try:
        return _run(args)
    except FeatureError as err:
        print(f"{PROG}: error: {err}", file=sys.stderr)
        return 2


def _run(args) -> int:
    for name in ("episodes", "steps"):
        if getattr(args, name) < 1:
            raise FeatureError(f"--{name} must be at least 1")
    if args.horizon is not None and args.horizon < 1:
        raise FeatureError("--horizon must be at least 1")
    import mv_bench  # noqa: F401  (registers robot and tasks)
    from mv_bench.tasks import UnknownTaskError, env_name

    try:
        name = env_name(args.task)
    except UnknownTaskError as err:
        raise FeatureError(str(err)) from None
    for path in (args.policy_m, args.policy_f):
        if not os.path.isfile(path):
            raise FeatureError(f"checkpoint {path} does not exist")
    policies = {"pi_m": _load_policy(args.policy_m, name), "pi_f": _load_policy(args.policy_f, name)}
    readers = {k: SoftArgmaxReader(p) for k, p in policies.items()}
    from mv_bench.training.policy import env_from_checkpoint

    env = env_from_checkpoint(policies["pi_m"].ckpt, view="multiview", base_yaw_range=None, horizon=args.horizon,
                              seed=args.seed)
    try:
        if not env.task_object_bodies:
            raise FeatureError(f"task {name} declares no task object (task_object_bodies)")
        seeds = [args.seed + i for i in range(args.episodes)]
        samples = {key: record_policy(env, policies[key], readers[key], seeds, args.steps) for key, _ in POLICIES}
        K = np.asarray(env.camera_metadata()["intrinsics"], dtype=float)
        object_body = env.task_object_bodies[0]
        horizon = env.horizon
    finally:
        env.close()
    results = {key: analyze(samples[key], object_body) for key, _ in POLICIES}
    provenance = {"task": args.task, "env_name": name, "episodes": args.episodes, "steps": args.steps,
                  "seeds": seeds, "horizon": horizon}
    paths = write_outputs(args.out or os.path.join("results", "features", args.task), results, samples, K, provenance)
    print(f"{PROG}: wrote {', '.join(paths)}")
    return 0


def write_outputs(out: str, results: dict, samples: dict, K, provenance: dict) -> list:
    """Write ``features.png``, ``summary.json``, ``summary.md`` and ``keypoints.npz`` into ``out``.

    Args:
        results: {"pi_m", "pi_f"} -> :func:`analyze`'s result.
        samples: {"pi_m", "pi_f"} -> :class:`PolicySamples`.
        K: (3, 3) camera intrinsics (pixels).
        provenance: task, env_name, episodes, steps, seeds, horizon.

    Returns:
        the four paths written.
    """
    import mv_bench
    from mv_bench.tasks.labels import LABEL_NAMES

    os.makedirs(out, exist_ok=True)
    paths = [os.path.join(out, n) for n in ("features.png", "summary.json", "summary.md", KEYPOINTS_FILE)]
    plot_features(paths[0], results, samples, K, provenance["task"])
    summary = {
        **provenance, "view": "multiview",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "mv_bench_version": mv_bench.__version__, "definitions": DEFINITIONS,
        "policies": {key: {k: v for k, v in results[key].items() if k != "_draw"} for key, _ in POLICIES},
    }
    with open(paths[1], "w") as f:
        json.dump(summary, f, indent=1, default=lambda o: o.tolist())  # numpy arrays and scalars
    with open(paths[2], "w") as f:
        f.write(summary_markdown(summary))
    save_keypoints(paths[3], samples, {k: flat_samples(s.arrays()["activation_ranges"]) for k, s in samples.items()},
                   LABEL_NAMES)
    return paths


def main(argv=None) -> int:
    """``python -m mv_bench.analysis.features`` (the same options as ``mv-bench analyze-features``)."""
    parser = argparse.ArgumentParser(prog=PROG, description="Where pi_m's and pi_f's SSAM features land in 3D")
    add_arguments(parser)
    return run(parser.parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
