"""The paper's image encoder as robomimic parts: a backbone, a soft-argmax pool and an
observation core that fuses RGB and depth early.

The network (Ablett et al. 2021, "Policy Architecture and Training"; layers of Zhang et
al. 2018)::

    48x64x4 RGB-D in [0, 1]
    -> conv 64 x 7x7, stride 2, ReLU      (first layer from an ImageNet ResNet, see below)
    -> conv 32 x 1x1, ReLU
    -> conv 32 x 3x3, ReLU                 (no padding: 21x29 -> 19x27 maps)
    -> spatial soft-argmax per channel      (32 keypoints, 64 coordinates in [-1, 1])
    -> concatenated with the proprioceptive keys by robomimic's ObservationEncoder
    -> FC 512, ReLU, FC 512, ReLU, linear, tanh   (robomimic's ActorNetwork with
                                                   ``algo.actor_layer_dims = [512, 512]``)

The parts, and how robomimic 0.3.0 finds them by the names a config uses:

* :class:`MVPaperConv` (``backbone_class``): the three convolutions, put where
  robomimic's ``eval`` of ``backbone_class`` finds them (:mod:`mv_bench.compat.models`).
* :class:`MVSpatialSoftArgmax` (``pool_class``): the expected (x, y) of each channel's
  softmax over the map; registered the same way.
* :class:`MVRGBDCore` (``core_class``): backbone + pool + flatten, as one encoder core.
  It is an ``EncoderCore`` subclass, so robomimic registers it on import (its
  ``__init_subclass__`` hook). It differs from ``VisualCore`` in two ways: it can take a
  second image key as extra input channels (``fuse_key``), and its keypoints are *not*
  passed through the ReLU that robomimic's ``ObservationEncoder`` applies to every
  encoder output (a ReLU would zero every negative coordinate).

**Early fusion is the default** (the paper's choice): the ``rgb`` key's core is built with
``fuse_key="basecam_depth"`` and gets the 4-channel stack [R, G, B, D]; the depth key's
own modality is configured with ``core_class: null`` and contributes no separate
features. robomimic's ``ObservationEncoder`` encodes each key on its own, so
:mod:`mv_bench.compat.models` makes an encoder that holds an :class:`MVRGBDCore` a
:class:`FusedObservationEncoder`, which does the concatenation and skips the fused-away
key. Encoders without our core are untouched.
The alternative (two networks, robomimic's default) is ``fuse_key: null`` on both the
``rgb`` and the ``depth`` cores.

First-layer initialisation (``backbone_kwargs.init``, recorded in the run's config): the
sources and the paper's scalings are :mod:`mv_bench.training.first_layer`.

The convolutions run through :class:`EnsembleConvReLU`, whose ``torch.func.vmap`` rule
makes the members of a batched ensemble (:mod:`mv_bench.training.ensemble`) one grouped
convolution.

For analysis, :func:`record_soft_argmax` records every soft-argmax pool's feature maps and
keypoints during a forward pass, and :meth:`MVPaperConv.receptive_field` maps feature-map
cells to input pixels (``mv_bench.analysis.features``).

When a checkpoint is loaded the first layer's weights come from the checkpoint, so
:func:`skip_pretrained_init` (used by ``mv_bench.compat``'s wrapper of robomimic's
``policy_from_checkpoint`` and by :mod:`mv_bench.training.policy`) builds it without
reading the source: a checkpoint trained from a local file or a download rolls out
where neither is available.
"""
from __future__ import annotations

import contextlib
from typing import NamedTuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import robomimic.models.base_nets as BaseNets
import robomimic.models.obs_core as ObsCore
import robomimic.models.obs_nets as ObsNets
import robomimic.utils.tensor_utils as TensorUtils

from mv_bench.training.first_layer import first_layer_from_pretrained, load_conv1


class EncoderConfigError(ValueError):
    """An encoder configuration that cannot be built (message is one line)."""


_skip_pretrained = 0


@contextlib.contextmanager
def skip_pretrained_init():
    """Within this context :class:`MVPaperConv` does not read its pretrained source (the
    weights are about to be overwritten from a checkpoint): it initialises orthogonally."""
    global _skip_pretrained
    _skip_pretrained += 1
    try:
        yield
    finally:
        _skip_pretrained -= 1


class EnsembleConvReLU(torch.autograd.Function):
    """``relu(conv2d(x, weight, bias, stride))`` (no padding) whose ``torch.func.vmap``
    rule is one grouped convolution (and ReLU) over the vmapped members, in channels-last
    layout on CPU.

    ``vmap``'s built-in rule also turns a per-member convolution into a grouped one, but
    in NCHW layout, which oneDNN runs several times slower on CPU than channels-last;
    the same layout speeds up a single network on CPU. Gradients flow through the
    ordinary convolution ops (forward/backward here, the grouped op inside ``vmap``).
    """

    @staticmethod
    def forward(x, weight, bias, stride):
        return F.relu(F.conv2d(_cpu_channels_last(x), weight, bias, stride))

    @staticmethod
    def setup_context(ctx, inputs, output):
        x, weight, bias, stride = inputs
        ctx.save_for_backward(x, weight, output)
        ctx.stride = stride

    @staticmethod
    def backward(ctx, grad):
        x, weight, output = ctx.saved_tensors
        s = ctx.stride
        grad = torch.ops.aten.threshold_backward(grad, output, 0)
        gx, gw, gb = torch.ops.aten.convolution_backward(
            grad, _cpu_channels_last(x), weight, [weight.shape[0]], [s, s], [0, 0], [1, 1], False, [0, 0], 1,
            [ctx.needs_input_grad[0], ctx.needs_input_grad[1], ctx.needs_input_grad[2]])
        return gx, gw, gb, None

    @staticmethod
    def vmap(info, in_dims, x, weight, bias, stride):
        n = info.batch_size
        x, weight, bias = (t.movedim(d, 0) if d is not None else t.expand(n, *t.shape)
                           for t, d in zip((x, weight, bias), in_dims[:3]))
        _, b, c, h, w = x.shape
        o = weight.shape[1]
        grouped = _cpu_channels_last(x.transpose(0, 1).reshape(b, n * c, h, w))
        y = F.relu(F.conv2d(grouped, weight.reshape(n * o, *weight.shape[2:]), bias.reshape(n * o), stride, groups=n))
        return y.reshape(b, n, o, *y.shape[-2:]).transpose(0, 1), 0


def _cpu_channels_last(x):
    return x.contiguous(memory_format=torch.channels_last) if x.device.type == "cpu" and x.dim() == 4 else x


class MVPaperConv(BaseNets.ConvBase):
    """The paper's three convolutions (see module docstring), a robomimic backbone.

    Args:
        input_channel: input channels (4 for early-fused RGB-D; robomimic's ``VisualCore``
            and :class:`MVRGBDCore` fill it in).
        init: first-layer source, ``"torchvision[:arch]"``, a .npy/.pth path, or ``"orthogonal"``.
        rgb_scale, depth_scale: pretrained-weight scalings.
    """

    def __init__(self, input_channel=4, init="orthogonal", rgb_scale=0.75, depth_scale=0.25):
        super().__init__()
        self.input_channel = input_channel
        self.init = init
        self.nets = nn.Sequential(
            nn.Conv2d(input_channel, 64, kernel_size=7, stride=2), nn.ReLU(),
            nn.Conv2d(64, 32, kernel_size=1), nn.ReLU(),
            nn.Conv2d(32, 32, kernel_size=3), nn.ReLU(),
        )
        for conv in (self.conv1, self.conv2, self.conv3):
            nn.init.orthogonal_(conv.weight)
            nn.init.zeros_(conv.bias)
        #: whether conv1 holds pretrained weights (orthogonal re-initialisers skip it)
        self.pretrained = init != "orthogonal"
        if self.pretrained and not _skip_pretrained:
            weights = first_layer_from_pretrained(load_conv1(init), input_channel, rgb_scale, depth_scale)
            with torch.no_grad():
                self.conv1.weight.copy_(torch.from_numpy(weights))

    # (properties, not attributes: a module registered twice would be a shared parameter,
    # which torch.func.stack_module_state would list only once)
    @property
    def conv1(self) -> nn.Conv2d:
        return self.nets[0]

    @property
    def conv2(self) -> nn.Conv2d:
        return self.nets[2]

    @property
    def conv3(self) -> nn.Conv2d:
        return self.nets[4]

    def output_shape(self, input_shape):
        c, h, w = input_shape
        h, w = (h - 7) // 2 + 1, (w - 7) // 2 + 1
        return [32, h - 2, w - 2]

    def receptive_field(self):
        """``(offset, stride)``, input pixels: the receptive field of output cell (column j,
        row i) is centred at continuous input pixel coordinates (offset + stride * j,
        offset + stride * i), pixel k spanning [k, k + 1) (``mv_bench.robots.camera``'s
        convention). For the three unpadded convolutions here: (5.5, 2)."""
        offset, stride = 0.5, 1
        for conv in (self.conv1, self.conv2, self.conv3):
            (k, _), (s, _), (p, _) = conv.kernel_size, conv.stride, conv.padding
            offset += ((k - 1) / 2 - p) * stride
            stride *= s
        return offset, stride

    def forward(self, inputs):
        x = inputs
        for conv in (self.conv1, self.conv2, self.conv3):
            x = EnsembleConvReLU.apply(x, conv.weight, conv.bias, conv.stride[0])  # conv + ReLU
        return x


class MVSpatialSoftArgmax(BaseNets.ConvBase):
    """Spatial soft-argmax (Levine et al. 2016): for each channel, the expected pixel
    position under a softmax over its map, as (x, y) in [-1, 1], x along the width.
    Pixel centres sit at ``linspace(-1, 1, W)`` and ``linspace(-1, 1, H)``: the centre of
    the top-left pixel is (-1, -1), of the bottom-right (1, 1) (the convention of
    TensorFlow's ``spatial_softmax`` and robomimic's ``SpatialSoftmax``).

    Args:
        input_shape: (C, H, W) of the feature maps.
        temperature: softmax temperature (logits divided by it).
        learnable_temperature: learn it (TensorFlow's ``spatial_softmax`` default).

    Output: (C, 2), flattened by the core into [x0, y0, x1, y1, ...].
    """

    def __init__(self, input_shape, temperature=1.0, learnable_temperature=True):
        super().__init__()
        c, h, w = input_shape
        self._shape = (c, h, w)
        t = torch.tensor([float(temperature)])
        if learnable_temperature:
            self.temperature = nn.Parameter(t)
        else:
            self.register_buffer("temperature", t)
        ys, xs = torch.meshgrid(torch.linspace(-1.0, 1.0, h), torch.linspace(-1.0, 1.0, w), indexing="ij")
        self.register_buffer("pos", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1))  # (H*W, 2)

    def output_shape(self, input_shape):
        return [input_shape[0], 2]

    def forward(self, feature):
        c, h, w = self._shape
        attention = F.softmax(feature.reshape(*feature.shape[:-2], h * w) / self.temperature, dim=-1)
        return attention @ self.pos


class SoftArgmaxRecord(NamedTuple):
    """One forward call of an :class:`MVSpatialSoftArgmax`, recorded by :func:`record_soft_argmax`.

    Attributes:
        name: the pool's qualified module name inside the recorded module.
        features: (B, C, H, W) the feature maps it pooled (the backbone's output, after its
            ReLU; before the division by the temperature), detached.
        keypoints: (B, C, 2) its output, (x, y) in [-1, 1] (see the class), detached.
    """

    name: str
    features: torch.Tensor
    keypoints: torch.Tensor


@contextlib.contextmanager
def record_soft_argmax(module: nn.Module):
    """Record every forward call of the :class:`MVSpatialSoftArgmax` pools inside ``module``
    while the context is active. Yields a list to which each call appends a
    :class:`SoftArgmaxRecord`, in call order; the hooks are removed on exit.

    Only plain forward passes can be recorded: inside ``torch.func.vmap`` (the batched
    ensemble's forward with ``batching="vmap"``) the pools see batched tensors, which
    cannot leave the transform, and the hook raises RuntimeError. Evaluate ensemble members one at a time instead
    (``torch.func.functional_call`` of ``EnsembleActor.template`` with one member's state).
    """
    from torch._C._functorch import is_batchedtensor

    records = []

    def hook_for(name):
        def hook(pool, inputs, output):
            if is_batchedtensor(inputs[0]) or is_batchedtensor(output):
                raise RuntimeError("record_soft_argmax cannot record inside torch.func.vmap; "
                                   "run the ensemble members one at a time")
            records.append(SoftArgmaxRecord(name, inputs[0].detach(), output.detach()))
        return hook

    handles = [m.register_forward_hook(hook_for(name)) for name, m in module.named_modules()
               if isinstance(m, MVSpatialSoftArgmax)]
    try:
        yield records
    finally:
        for h in handles:
            h.remove()


class MVRGBDCore(ObsCore.EncoderCore, BaseNets.ConvBase):
    """Backbone + pool + flatten, an encoder core (``core_class: "MVRGBDCore"``).

    Args:
        input_shape: (C, H, W) of its own observation key (robomimic fills it in).
        backbone_class, backbone_kwargs: a backbone by name (ours or robomimic's); its
            ``input_channel`` is set to C plus ``fuse_channels`` when fusing.
        pool_class, pool_kwargs: a pool by name, or None (then the flattened maps).
        fuse_key: an image key whose channels are appended to this key's (early
            fusion, e.g. ``"basecam_depth"``), or None.
        fuse_channels: channels of ``fuse_key`` (1 for depth).
    """

    #: FusedObservationEncoder: no feature activation on this core's output
    feature_activation = False

    def __init__(self, input_shape, backbone_class="MVPaperConv", backbone_kwargs=None,
                 pool_class="MVSpatialSoftArgmax", pool_kwargs=None, fuse_key=None, fuse_channels=1):
        super().__init__(input_shape=tuple(input_shape))
        self.fuse_key = fuse_key
        self.fuse_channels = fuse_channels if fuse_key else 0
        c, h, w = input_shape
        self.net_input_shape = (c + self.fuse_channels, h, w)
        backbone_kwargs = dict(backbone_kwargs or {})
        backbone_kwargs["input_channel"] = self.net_input_shape[0]
        backbone_cls = resolve_class(backbone_class)
        self.backbone = backbone_cls(**_init_kwargs(backbone_cls, backbone_kwargs))
        feat_shape = self.backbone.output_shape(self.net_input_shape)
        self.pool = None
        if pool_class is not None:
            pool_cls = resolve_class(pool_class)
            self.pool = pool_cls(**_init_kwargs(pool_cls, {**(pool_kwargs or {}), "input_shape": feat_shape}))
            feat_shape = self.pool.output_shape(feat_shape)
        self._out_dim = int(np.prod(feat_shape))

    def output_shape(self, input_shape=None):
        return [self._out_dim]

    def forward(self, inputs):
        assert tuple(inputs.shape[-3:]) == self.net_input_shape, \
            f"MVRGBDCore expects inputs of shape {self.net_input_shape}, got {tuple(inputs.shape[-3:])}"
        x = self.backbone(inputs)
        if self.pool is not None:
            x = self.pool(x)
        return x.flatten(start_dim=1)


def resolve_class(name):
    """A backbone/pool class by name: ours (:class:`MVPaperConv`, :class:`MVSpatialSoftArgmax`,
    which ``mv_bench.compat.apply()`` also puts where robomimic's ``eval`` looks), else
    robomimic's own in ``robomimic.models.obs_core``."""
    ours = {cls.__name__: cls for cls in (MVPaperConv, MVSpatialSoftArgmax)}
    cls = ours.get(name) or vars(ObsCore).get(name)
    if not isinstance(cls, type):
        raise EncoderConfigError(f"unknown backbone/pool class {name!r}")
    return cls


def _init_kwargs(cls, kwargs):
    import inspect

    params = inspect.signature(cls.__init__).parameters
    unknown = sorted(set(kwargs) - set(params))
    if unknown:
        raise EncoderConfigError(f"{cls.__name__} has no argument(s) {', '.join(unknown)}")
    return kwargs


class FusedObservationEncoder(ObsNets.ObservationEncoder):
    """robomimic's ``ObservationEncoder`` for encoders that hold an :class:`MVRGBDCore`:
    a core with ``fuse_key`` gets that key's tensor appended along channels, the fused
    key yields no features of its own, and a core with ``feature_activation = False``
    skips the encoder's activation. Everything else is as in robomimic."""

    def fused_keys(self):
        return {net.fuse_key for net in self.obs_nets.values() if getattr(net, "fuse_key", None)}

    def check(self):
        for k, net in self.obs_nets.items():
            fuse = getattr(net, "fuse_key", None)
            if not fuse:
                continue
            if fuse not in self.obs_shapes:
                raise EncoderConfigError(f"{k}'s encoder fuses {fuse!r}, which is not an observation key "
                                         "of this policy")
            if tuple(self.obs_shapes[fuse]) != (net.fuse_channels, *self.obs_shapes[k][1:]):
                raise EncoderConfigError(f"cannot fuse {fuse} {tuple(self.obs_shapes[fuse])} into {k} "
                                 f"{tuple(self.obs_shapes[k])}: need ({net.fuse_channels}, H, W) of the same size")
            if self.obs_randomizers[k] is not None or self.obs_randomizers[fuse] is not None:
                raise EncoderConfigError(f"observation randomizers are not supported on fused keys {k}, {fuse}")
        return self

    def forward(self, obs_dict):
        assert self._locked, "ObservationEncoder: @make has not been called yet"
        fused = self.fused_keys()
        feats = []
        for k in self.obs_shapes:
            if k in fused:
                continue
            x, net, randomizer = obs_dict[k], self.obs_nets[k], self.obs_randomizers[k]
            if randomizer is not None:
                x = randomizer.forward_in(x)
            if net is not None:
                if getattr(net, "fuse_key", None):
                    x = torch.cat([x, obs_dict[net.fuse_key]], dim=-3)
                x = net(x)
                if self.activation is not None and getattr(net, "feature_activation", True):
                    x = self.activation(x)
            if randomizer is not None:
                x = randomizer.forward_out(x)
            feats.append(TensorUtils.flatten(x, begin_axis=1))
        return torch.cat(feats, dim=-1)

    def output_shape(self, input_shape=None):
        fused = self.fused_keys()
        dim = 0
        for k in self.obs_shapes:
            if k in fused:
                continue
            shape = self.obs_shapes[k]
            if self.obs_randomizers[k] is not None:
                shape = self.obs_randomizers[k].output_shape_in(shape)
            if self.obs_nets[k] is not None:
                shape = self.obs_nets[k].output_shape(shape)
            if self.obs_randomizers[k] is not None:
                shape = self.obs_randomizers[k].output_shape_out(shape)
            dim += int(np.prod(shape))
        return [dim]


def orthogonal_init_(module: nn.Module, generator: torch.Generator | None = None) -> None:
    """Random orthogonal weights and zero biases for every Linear/Conv in ``module``,
    except the first layer of a pretrained :class:`MVPaperConv` (the paper's init)."""
    keep = set()
    for m in module.modules():
        if isinstance(m, MVPaperConv) and m.pretrained:
            keep.add(id(m.conv1))
    for m in module.modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)) and id(m) not in keep:
            nn.init.orthogonal_(m.weight, generator=generator)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
