"""The first convolution's pretrained initialisation: where its weights come from and how
they map to RGB-D inputs.

First-layer initialisation (``backbone_kwargs.init``, recorded in the run's config):

* ``"paper"`` (``bc_paper.json``'s): the paper's own layer, the first convolution of an
  ImageNet ResNet-101 (Caffe release), shipped in the package
  (``mv_bench/training/assets/resnet_conv1_caffe.npy``, MIT, see NOTICE) and checked
  against :data:`PAPER_CONV1_SHA256` when it is read.
* ``"torchvision"`` (or ``"torchvision:resnet50"`` etc., default resnet18): ``conv1`` of
  torchvision's ImageNet ResNet, read from torch's hub cache only: mv_bench never
  downloads at run time, so weights that are not cached are an :class:`InitSourceError`
  saying how to fetch them once. These weights were trained on mean/std-normalised
  images; the paper feeds [0, 1] RGB unnormalised.
* a path to a ``.npy`` array or a ``.pth``/``.pt`` file (a tensor, or a state dict with
  ``conv1.weight`` or ``weight``) of shape (64, 3, 7, 7), layout (out, in, kh, kw), input
  channels in RGB order. The paper's own layer (ResNet-101, Caffe) is such a file.
* ``"orthogonal"``: no pretrained weights; random orthogonal like every other layer.

With pretrained weights the RGB input weights are scaled by ``rgb_scale`` (0.75) and the
depth channel gets the R-channel weights times ``depth_scale`` (0.25); a 1-channel
(depth-only) backbone gets the R weights times ``depth_scale``. All other weights are
random orthogonal, biases zero.
"""
from __future__ import annotations

import os

import numpy as np
import torch

#: the first-layer init sources that are not a file path
INIT_SOURCES = ("paper", "torchvision", "orthogonal")
#: the paper's first layer, package data, and the SHA-256 it must have
PAPER_CONV1 = os.path.join(os.path.dirname(os.path.abspath(__file__)), "assets", "resnet_conv1_caffe.npy")
PAPER_CONV1_SHA256 = "a050a78bd751349cd285a644f1a9e063f39ab7211cd9d728ebfaff615165ccd0"
#: the shape a pretrained first layer must have
CONV1_SHAPE = (64, 3, 7, 7)


class InitSourceError(ValueError):
    """A first-layer init source that cannot be used (message is one line)."""


def load_conv1(source: str) -> np.ndarray:
    """The (64, 3, 7, 7) float32 first-layer weights of ``source`` (see module docstring)."""
    if source == "paper":
        weights = _paper_conv1()
    elif source == "torchvision" or source.startswith("torchvision:"):
        weights = _torchvision_conv1(source.partition(":")[2] or "resnet18")
    else:
        path = os.path.expanduser(source)
        if not os.path.isfile(path):
            raise InitSourceError(f"first-layer init {source!r} is neither one of {INIT_SOURCES} nor an existing file")
        if path.endswith(".npy"):
            weights = np.load(path)
        elif path.endswith((".pth", ".pt")):
            obj = torch.load(path, map_location="cpu", weights_only=True)
            if isinstance(obj, dict):
                obj = next((obj[k] for k in ("conv1.weight", "weight") if k in obj), None)
                if obj is None:
                    raise InitSourceError(f"{source}: a state dict needs a 'conv1.weight' or 'weight' entry")
            weights = torch.as_tensor(obj).numpy()
        else:
            raise InitSourceError(f"first-layer init file {source!r} must be .npy, .pth or .pt")
    weights = np.asarray(weights, dtype=np.float32)
    if weights.shape != CONV1_SHAPE:
        raise InitSourceError(f"first-layer weights from {source!r} have shape {weights.shape}, need {CONV1_SHAPE}")
    return weights


def _paper_conv1() -> np.ndarray:
    """The paper's first layer from the package, its digest checked."""
    from mv_bench.io import file_sha256

    if not os.path.isfile(PAPER_CONV1):
        raise InitSourceError(f"the paper's first layer {PAPER_CONV1} is missing from the mv_bench install; "
                              "reinstall mv_bench")
    digest = file_sha256(PAPER_CONV1)
    if digest != PAPER_CONV1_SHA256:
        raise InitSourceError(f"{PAPER_CONV1} has SHA-256 {digest[:16]}..., not the paper's "
                              f"{PAPER_CONV1_SHA256[:16]}...; reinstall mv_bench")
    return np.load(PAPER_CONV1)


def _torchvision_conv1(arch: str) -> np.ndarray:
    """``conv1`` of torchvision's ImageNet ``arch`` from torch's hub cache; never downloads."""
    import torchvision

    try:
        weights = torchvision.models.get_model_weights(arch).DEFAULT
    except (ValueError, KeyError) as err:
        raise InitSourceError(f"torchvision has no ImageNet weights for {arch!r} ({err})") from None
    cached = os.path.join(torch.hub.get_dir(), "checkpoints", os.path.basename(weights.url))
    if not os.path.isfile(cached):
        raise InitSourceError(f"torchvision {arch} ImageNet weights are not in torch's cache ({cached}) and mv_bench "
                              f"does not download at run time: fetch them once with python -c \"import torchvision; "
                              f"torchvision.models.get_model('{arch}', weights='DEFAULT')\", or use init 'paper'")
    state = torch.load(cached, map_location="cpu", weights_only=True)
    return state["conv1.weight"].numpy()


def first_layer_from_pretrained(weights: np.ndarray, input_channel: int, rgb_scale=0.75, depth_scale=0.25):
    """Map (64, 3, 7, 7) RGB weights to ``input_channel`` inputs: 3 -> RGB x rgb_scale,
    4 -> [RGB x rgb_scale, R x depth_scale], 1 -> R x depth_scale."""
    rgb, red = weights * rgb_scale, weights[:, :1] * depth_scale
    if input_channel == 3:
        return rgb
    if input_channel == 4:
        return np.concatenate([rgb, red], axis=1)
    if input_channel == 1:
        return red
    raise InitSourceError(f"a pretrained first layer needs 1, 3 or 4 input channels, got {input_channel}")


__all__ = ["INIT_SOURCES", "PAPER_CONV1", "PAPER_CONV1_SHA256", "CONV1_SHAPE", "InitSourceError", "load_conv1",
           "first_layer_from_pretrained"]
