"""``keypoints.npz``, the feature analysis's camera frames and keypoints: each policy's
recorded base-camera images and every feature's keypoint in every sample, so that any
feature can be drawn on the frames again without re-running the policies.

Arrays, for each policy key ``k`` of :data:`mv_bench.analysis.features.POLICIES`:

    k_images    (E, H, W, 3): each episode's first recorded base-camera image, as observed
    k_episode   (S,) int: the episode (index into ``k_images``) of each sample
    k_step      (S,) int: the sample's step within its episode
    k_pixels    (S, F, 2) float32: each feature's keypoint in image pixels (u right, v down)
    k_labels    (S, F) int8: the ground-truth label at that pixel (an index into ``label_names``)
    k_flat      (S, F) bool: the feature's map is flat in that sample (its keypoint, the
                image centre, carries no location)
    k_channels  () int: soft-argmax channels per ensemble member; feature f is named
                ``m{f // channels}c{f % channels}``

and ``label_names`` (L,) str: the names of the label indices.
"""
from __future__ import annotations

import numpy as np

FILENAME = "keypoints.npz"


def save_keypoints(path: str, samples: dict, flat: dict, label_names) -> str:
    """Write ``keypoints.npz`` at ``path`` from ``samples`` (policy key ->
    :class:`~mv_bench.analysis.feature_recording.PolicySamples`) and ``flat`` (policy key
    -> (S, F) bool flat-map mask); returns ``path``."""
    arrays = {"label_names": np.asarray(label_names, dtype=str)}
    for key, rec in samples.items():
        a = rec.arrays()
        arrays.update({f"{key}_images": np.stack([np.asarray(e["image"]) for e in rec.episodes]),
                       f"{key}_episode": a["episode"].astype(np.int32), f"{key}_step": a["step"].astype(np.int32),
                       f"{key}_pixels": a["pixels"].astype(np.float32), f"{key}_labels": a["labels"].astype(np.int8),
                       f"{key}_flat": np.asarray(flat[key], bool), f"{key}_channels": np.int32(rec.n_channels)})
    with open(path, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


def load_keypoints(path: str) -> dict:
    """``keypoints.npz`` as {policy key: {"images", "episode", "step", "pixels", "labels",
    "flat", "channels"}} plus ``label_names`` (a tuple of str)."""
    with np.load(path, allow_pickle=False) as z:
        out = {"label_names": tuple(str(n) for n in z["label_names"])}
        for name in z.files:
            key, _, field = name.rpartition("_")
            if key and name != "label_names":
                out.setdefault(key, {})[field] = z[name]
    return out


__all__ = ["FILENAME", "save_keypoints", "load_keypoints"]
