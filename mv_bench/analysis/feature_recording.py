"""``mv-bench analyze-features``'s recordings (see :mod:`mv_bench.analysis.features`,
"Procedure" 1-3): every ensemble member's soft-argmax keypoints and activations for an
observation (:class:`SoftArgmaxReader`), the steps recorded around the grasp
(:func:`recording_window`), and a policy's rollouts with their keypoints in 3D and the
gripper, object and camera poses (:func:`record_policy`, :class:`PolicySamples`).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from mv_bench.analysis import geometry as geo

PROG = "mv-bench analyze-features"
#: grip site to grasp target distance (metres) within which a close command triggers recording
GRASP_RADIUS = 0.05


class FeatureError(Exception):
    """Bad input to the analysis (message is one line)."""


class SoftArgmaxReader:
    """Every ensemble member's soft-argmax keypoints and activation magnitudes for one
    observation of a :class:`~mv_bench.training.policy.CheckpointPolicy`.

    Members are evaluated one at a time (``EnsembleActor.forward_each``, whatever the
    actor's batching: a vmapped forward's intermediate tensors cannot be recorded), on the
    observation processed exactly as the policy processes it. A policy with several
    soft-argmax pools (e.g. separate RGB and depth networks) has their channels
    concatenated in module order.

    Raises:
        FeatureError: the policy has no ``MVSpatialSoftArgmax`` pool, or one whose
            backbone does not report its receptive field.
    """

    def __init__(self, policy):
        from mv_bench.training.encoder import MVSpatialSoftArgmax
        from mv_bench.training.ensemble import EnsembleActor

        self.policy = policy
        actor = policy.rollout_policy.policy.nets["policy"]
        self.actor = actor
        self.ensemble = isinstance(actor, EnsembleActor)
        self.net = actor.template if self.ensemble else actor
        self.n_members = actor.n if self.ensemble else 1
        self.pools = []  # (name, (offset, stride))
        for name, module in self.net.named_modules():
            if isinstance(module, MVSpatialSoftArgmax):
                backbone = getattr(self.net.get_submodule(name.rpartition(".")[0]), "backbone", None)
                if not hasattr(backbone, "receptive_field"):
                    raise FeatureError(f"{policy.path}: soft-argmax pool {name} sits on a backbone without a "
                                       "known receptive field (need MVPaperConv)")
                self.pools.append((name, backbone.receptive_field()))
        if not self.pools:
            raise FeatureError(f"{policy.path}: the policy has no spatial soft-argmax (MVSpatialSoftArgmax) layer")

    def __call__(self, obs: dict) -> dict:
        """Features of raw env observation ``obs``.

        Returns:
            dict of numpy arrays, M members, C channels (all pools), A action dims:
            ``keypoints`` (M, C, 2) soft-argmax (x, y) in [-1, 1]; ``pixels`` (M, C, 2)
            image pixel coordinates (u, v); ``activations`` (M, C) peak feature-map
            values; ``ranges`` (M, C) each map's max - min (0 for a flat map);
            ``actions`` (M, A) each member's action for ``obs``.
        """
        import torch

        from mv_bench.training.encoder import record_soft_argmax

        batch = self.policy.rollout_policy._prepare_observation(self.policy.prepare(obs))
        out = {k: [] for k in ("keypoints", "pixels", "activations", "ranges", "actions")}
        with torch.no_grad(), record_soft_argmax(self.net) as records:
            actions = self.actor.forward_each(batch) if self.ensemble else self.net(batch)[None]
        n_pools = len(self.pools)
        for m in range(self.n_members):
            by_name = {r.name: r for r in records[m * n_pools:(m + 1) * n_pools]}
            kps, pix, act, rng = [], [], [], []
            for name, (offset, stride) in self.pools:
                rec = by_name[name]
                kp = rec.keypoints[0].cpu().numpy().astype(float)
                kps.append(kp)
                pix.append(geo.keypoints_to_pixels(kp, rec.features.shape[-2:], offset, stride))
                peak, low = rec.features[0].amax(dim=(-2, -1)), rec.features[0].amin(dim=(-2, -1))
                act.append(peak.cpu().numpy().astype(float))
                rng.append((peak - low).cpu().numpy().astype(float))
            out["keypoints"].append(np.concatenate(kps))
            out["pixels"].append(np.concatenate(pix))
            out["activations"].append(np.concatenate(act))
            out["ranges"].append(np.concatenate(rng))
            out["actions"].append(actions[m, 0].cpu().numpy().astype(float))
        return {k: np.stack(v) for k, v in out.items()}


# --------------------------------------------------------------------------------------
# rollouts and recording
# --------------------------------------------------------------------------------------
def recording_window(trigger, distances, n_obs: int, steps: int) -> dict:
    """The recorded steps of one episode (see the module docstring, step 2).

    Args:
        trigger: the trigger step (close command near the grasp target), or None.
        distances: (n_obs,) grip site to grasp target distance at each step, metres.
        n_obs: observations the policy acted on (steps run).
        steps: the window's length.

    Returns:
        dict ``rule`` ("close" or "closest_approach"), ``anchor`` (the trigger or closest
        step), ``start`` and ``stop`` (the window is ``range(start, stop)``).
    """
    rule, anchor = ("close", int(trigger)) if trigger is not None else \
        ("closest_approach", int(np.argmin(distances)))
    start = max(min(anchor - 1, n_obs - steps), 0)
    return {"rule": rule, "anchor": anchor, "start": start, "stop": min(start + steps, n_obs)}


def _pose(xmat, xpos) -> np.ndarray:
    """A 4x4 world pose from MuJoCo's flat rotation matrix and position."""
    T = np.eye(4)
    T[:3, :3] = np.reshape(xmat, (3, 3))
    T[:3, 3] = xpos
    return T


@dataclass
class PolicySamples:
    """Everything recorded for one policy. S samples (episode steps), F features (members x
    channels); poses are 4x4 in the world frame (metres)."""

    checkpoint: str
    n_members: int
    n_channels: int
    episodes: list = field(default_factory=list)  # per episode: seed, base pose at reset, window, first image
    episode: list = field(default_factory=list)  # (S,) episode index
    step: list = field(default_factory=list)  # (S,) step within the episode
    pixels: list = field(default_factory=list)  # (S, F, 2)
    points: list = field(default_factory=list)  # (S, F, 3) world, NaN without depth
    labels: list = field(default_factory=list)  # (S, F) LABEL_*
    activations: list = field(default_factory=list)  # (S, F)
    activation_ranges: list = field(default_factory=list)  # (S, F) max - min of each map
    T_gripper: list = field(default_factory=list)  # (S, 4, 4) grip site
    T_object: list = field(default_factory=list)  # (S, 4, 4) first task-object body
    T_camera: list = field(default_factory=list)  # (S, 4, 4) optical frame

    def arrays(self) -> dict:
        """The per-sample lists as numpy arrays (shapes as commented above)."""
        return {k: np.asarray(getattr(self, k)) for k in ("episode", "step", "pixels", "points", "labels",
                                                          "activations", "activation_ranges", "T_gripper",
                                                          "T_object", "T_camera")}


def record_policy(env, policy, reader: SoftArgmaxReader, seeds, steps: int, log=print) -> PolicySamples:
    """Roll ``policy`` out from each seed and record its features over each episode's window.

    Args:
        env: the task's multiview env (an ``MVEnv`` with ``task_object_bodies``).
        policy: a :class:`~mv_bench.training.policy.CheckpointPolicy`; ``reader`` its reader.
        seeds: one env seed per episode.
        steps: the window's length (observations).
        log: called with one progress line per episode.

    The episode runs until the window is complete (or the env ends it); every step's
    observation and simulator state are kept, and after the episode the window's states
    are restored to render their segmentation labels and read the gripper and object
    poses, which therefore belong to exactly the state each observation shows.
    """
    import mujoco

    model, data = env.sim.model._model, env.sim.data._data
    target = env.sim.model.body_name2id(env.task_object_bodies[0])
    site = env.robots[0].eef_site_id["right"]
    camera = env.camera_metadata()
    rec = PolicySamples(checkpoint=policy.path, n_members=reader.n_members, n_channels=0)
    for i, seed in enumerate(seeds):
        obs = env.reset(seed=int(seed))
        policy.reset()
        observations, states, distances = [], [], []
        trigger, done = None, False
        while not done and len(observations) < env.horizon:
            mujoco.mj_kinematics(model, data)
            distances.append(float(np.linalg.norm(data.site_xpos[site] - data.xpos[target])))
            observations.append({k: np.array(v) for k, v in obs.items()})
            states.append(env.sim.get_state().flatten())
            action = policy(obs)
            t = len(observations) - 1
            if trigger is None and action[-1] > 0 and distances[t] < GRASP_RADIUS:
                trigger = t
            if trigger is not None and t + 1 >= max(trigger - 1, 0) + steps:
                break
            obs, _, done, _ = env.step(action)
        window = recording_window(trigger, distances, len(observations), steps)
        for t in range(window["start"], window["stop"]):
            env.sim.set_state_from_flattened(states[t])
            env.sim.forward()
            labels = env.basecam_labels()
            o = observations[t]
            feats = reader(o)
            pix = feats["pixels"].reshape(-1, 2)
            rec.n_channels = feats["pixels"].shape[1]
            rec.episode.append(i)
            rec.step.append(t)
            rec.pixels.append(pix)
            rec.points.append(geo.reproject_keypoints(pix, o["basecam_depth"], camera, o["base_pose"]))
            rec.labels.append(geo.label_at(labels, pix))
            rec.activations.append(feats["activations"].reshape(-1))
            rec.activation_ranges.append(feats["ranges"].reshape(-1))
            rec.T_gripper.append(_pose(data.site_xmat[site], data.site_xpos[site]))
            rec.T_object.append(_pose(data.xmat[target], data.xpos[target]))
            rec.T_camera.append(geo.camera_pose_world(camera, o["base_pose"]))
        rec.episodes.append({
            "seed": int(seed), "base_pose": [float(v) for v in observations[0]["base_pose"]], **window,
            "steps_run": len(observations), "closest_approach_m": float(np.min(distances)),
            "image": observations[window["start"]]["basecam_image"],
        })
        moment = (f"closes near the target at step {trigger}" if trigger is not None else
                  f"never closes near the target, closest at step {window['anchor']}")
        log(f"{PROG}: {os.path.basename(policy.path)} episode {i + 1}/{len(seeds)} (seed {seed}): {moment}; "
            f"recorded steps {window['start']}..{window['stop'] - 1}")
    return rec
