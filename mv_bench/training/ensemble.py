"""Ensembles of BC policies trained as one batched model, and their robomimic algo.

The paper's policies are five-member ensembles: each member sees the same data in its
own shuffle, starts from its own random orthogonal initialisation (the pretrained first
layer aside), and the policy's action is the members' mean.

**Where the batching happens.** :class:`EnsembleActor` holds the members' parameters
*stacked* (``torch.func.stack_module_state``: every parameter gets a leading member
dimension), so that the ensemble is one module with one optimizer step (Adam is
elementwise, so one Adam over the stacked parameters is exactly five independent Adams
when the loss is the sum of the members' losses) and one Python trip through the
trainer. Its forward pass evaluates the members in one of two ways
(``algo.ensemble.batching``):

* ``"vmap"``: one call of ``torch.func.vmap`` over ``torch.func.functional_call`` of one
  member network (a parameter-less template on the ``meta`` device). Every convolution
  with per-member weights and inputs becomes one grouped convolution (for
  ``MVPaperConv`` through :class:`~mv_bench.training.encoder.EnsembleConvReLU`'s own
  vmap rule) and every linear layer one batched matmul: one kernel launch per layer for
  all members, which is what a GPU, where a step of this small network is bound by
  launches, needs.
* ``"loop"``: the same template called once per member on that member's slice of the
  stacked parameters (one ``unbind`` per tensor, so gradients come back as one
  ``stack``). On a CPU a step is bound by arithmetic, which batching cannot save, and
  the five-times larger grouped tensors fall out of cache (timings: docs/training.md,
  from ``benchmarks/train_throughput.py``).
* ``"auto"`` (the default): ``"loop"`` when the parameters are on the CPU, else ``"vmap"``.

Both give the same outputs and gradients (to float rounding). Members can take their own
batches (``shared=False``, inputs with a leading member dimension; training) or one shared
batch (``shared=True``; validation and rollouts).

**robomimic.** :class:`BCEnsembleConfig` (``algo_name: "bc_ensemble"``, robomimic's BC
config plus ``algo.ensemble.n``) and :class:`BCEnsemble` (a ``BC`` whose ``policy`` net is
an :class:`EnsembleActor` of robomimic ``ActorNetwork``\\ s) register with robomimic when
this module is imported, so a checkpoint with ``algo_name "bc_ensemble"`` loads through
``FileUtils.policy_from_checkpoint``. ``mv_bench.compat.apply()`` wraps that function so that it
returns an :class:`EnsemblePolicy` (a ``RolloutPolicy``: the mean action, with the
members' spread recorded) for ensemble checkpoints, and builds every policy with
:func:`mv_bench.training.encoder.skip_pretrained_init`.
"""
from __future__ import annotations

import copy
import json
import logging
from collections import OrderedDict

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.func import functional_call, stack_module_state, vmap

import robomimic.models.policy_nets as PolicyNets
import robomimic.utils.obs_utils as ObsUtils
import robomimic.utils.tensor_utils as TensorUtils
from robomimic.algo import RolloutPolicy, register_algo_factory_func
from robomimic.algo.bc import BC
from robomimic.config.bc_config import BCConfig

from mv_bench.training import encoder as Encoder

log = logging.getLogger(__name__)

ALGO_NAME = "bc_ensemble"
#: the paper's ensemble size
DEFAULT_MEMBERS = 5
#: ``algo.ensemble.batching`` values (module docstring)
BATCHING_MODES = ("auto", "vmap", "loop")


def member_seed(seed: int, member: int, stream: int = 0) -> int:
    """A 32-bit seed for ``member`` of the run seeded ``seed``; ``stream`` 0: its
    initialisation, 1: its shuffles."""
    return int(np.random.SeedSequence([int(seed), int(member), int(stream)]).generate_state(1)[0])


class EnsembleActor(nn.Module):
    """``n`` copies of one network architecture evaluated as one batched model.

    Args:
        members: modules of identical structure (their own initialisations).
        batching: how :meth:`forward` evaluates the members, one of :data:`BATCHING_MODES`
            (module docstring).

    The stacked parameters are registered under the member network's parameter names
    with ``.`` replaced by ``/`` (``param_names`` maps them back); :meth:`member_state_dict`
    gives one member's ordinary state dict.
    """

    def __init__(self, members, batching: str = "auto"):
        super().__init__()
        if batching not in BATCHING_MODES:
            raise ValueError(f"ensemble batching must be one of {', '.join(BATCHING_MODES)} (got {batching!r})")
        self.n = len(members)
        self.batching = batching
        params, buffers = stack_module_state(list(members))
        self.param_names = list(params)
        self.buffer_names = list(buffers)
        # a module registered under two names (robomimic's VisualCore keeps its backbone
        # as .backbone and inside .nets) is one stacked tensor: map every state-dict name
        # to the name it is stacked under
        first = members[0]
        canonical = {id(t): name for name, t in first.named_parameters()}
        canonical.update({id(t): name for name, t in first.named_buffers()})
        self.state_names = OrderedDict((k, canonical[id(v)]) for k, v in first.state_dict(keep_vars=True).items())
        for name, value in params.items():
            self.register_parameter(name.replace(".", "/"), nn.Parameter(value.detach().clone()))
        for name, value in buffers.items():
            self.register_buffer(name.replace(".", "/"), value.detach().clone())
        # the architecture, without storage; a list keeps it out of this module's children
        self._template = [copy.deepcopy(members[0]).to("meta")]

    @property
    def template(self) -> nn.Module:
        return self._template[0]

    def train(self, mode: bool = True):
        super().train(mode)
        self.template.train(mode)
        return self

    def stacked_state(self) -> dict:
        """{member parameter/buffer name: stacked tensor (n, ...)}."""
        state = {name: getattr(self, name.replace(".", "/")) for name in self.param_names}
        state.update({name: getattr(self, name.replace(".", "/")) for name in self.buffer_names})
        return state

    def member_state_dict(self, member: int) -> OrderedDict:
        """Member ``member``'s state dict, as the member network names it."""
        stacked = self.stacked_state()
        return OrderedDict((k, stacked[name][member].detach().clone()) for k, name in self.state_names.items())

    def resolved_batching(self) -> str:
        """``"vmap"`` or ``"loop"``: what :meth:`forward` does on the parameters' device."""
        if self.batching != "auto":
            return self.batching
        return "loop" if next(self.parameters()).device.type == "cpu" else "vmap"

    def forward_each(self, obs_dict, goal_dict=None, shared=True):
        """:meth:`forward` as a loop over the members (``batching="loop"``): the template
        called once per member, in member order, on that member's slice of the stacked
        parameters, so hooks on the template's modules see every member's plain tensors."""
        state = {name: t.unbind(0) for name, t in self.stacked_state().items()}

        def inputs(tensors, m):
            return tensors if shared or tensors is None else {k: v[m] for k, v in tensors.items()}

        return torch.stack([functional_call(self.template, {name: t[m] for name, t in state.items()},
                                            (inputs(obs_dict, m),), {"goal_dict": inputs(goal_dict, m)})
                            for m in range(self.n)])

    def forward(self, obs_dict, goal_dict=None, shared=True):
        """Every member's output: (n, B, ...). ``shared``: one batch for all members
        (tensors (B, ...)); else per-member batches (tensors (n, B, ...))."""
        if self.resolved_batching() == "loop":
            return self.forward_each(obs_dict, goal_dict, shared)
        template = self.template

        def member(state, obs, goal):
            return functional_call(template, state, (obs,), {"goal_dict": goal})

        dim = None if shared else 0
        goal_dim = None if goal_dict is None else dim
        return vmap(member, in_dims=(0, dim, goal_dim))(self.stacked_state(), obs_dict, goal_dict)


class BCEnsembleConfig(BCConfig):
    """robomimic's BC config plus ``algo.ensemble.n`` and ``algo.ensemble.batching``
    (registered as ``"bc_ensemble"``)."""

    ALGO_NAME = ALGO_NAME

    def algo_config(self):
        super().algo_config()
        self.algo.ensemble.n = DEFAULT_MEMBERS
        self.algo.ensemble.batching = "auto"


@register_algo_factory_func(ALGO_NAME)
def algo_config_to_class(algo_config):
    """robomimic's factory hook: the algo class for a ``bc_ensemble`` config."""
    for part in ("gaussian", "gmm", "vae", "rnn", "transformer"):
        if part in algo_config and algo_config[part].enabled:
            raise ValueError(f"bc_ensemble supports plain BC only; algo.{part}.enabled must be false")
    return BCEnsemble, {}


class BCEnsemble(BC):
    """BC with an :class:`EnsembleActor` of ``algo.ensemble.n`` robomimic ActorNetworks.

    Members are built in turn, each after ``torch.manual_seed(member_seed(train.seed, m))``
    and then re-initialised orthogonally (:func:`~mv_bench.training.encoder.orthogonal_init_`,
    the pretrained first layer kept). Under robomimic's own training loop every member
    gets the same batch; ``mv-bench train`` gives each its own shuffle.
    """

    def _create_networks(self):
        self.nets = nn.ModuleDict()
        ensemble = self.algo_config.ensemble
        self.nets["policy"] = EnsembleActor(build_members(self, ensemble.n, self.global_config.train.seed),
                                            batching=ensemble.batching)
        self.nets = self.nets.float().to(self.device)

    @property
    def n_members(self) -> int:
        return self.nets["policy"].n

    def member_losses(self, predictions, targets):
        """Per-member loss (n,) of actions (n, B, A) against targets (n, B, A) or (B, A),
        weighted like robomimic's BC loss (``algo.loss``)."""
        if targets.dim() == predictions.dim() - 1:
            targets = targets.expand_as(predictions)
        weights = self.algo_config.loss
        loss = weights.l2_weight * ((predictions - targets) ** 2).mean(dim=(1, 2))
        if weights.l1_weight:
            loss = loss + weights.l1_weight * F.smooth_l1_loss(predictions, targets, reduction="none").mean(dim=(1, 2))
        if weights.cos_weight:
            cos = F.cosine_similarity(predictions[..., :3], targets[..., :3], dim=-1)
            loss = loss + weights.cos_weight * (1.0 - cos).mean(dim=1)
        return loss

    # robomimic's training loop (every member sees robomimic's batch)
    def _forward_training(self, batch):
        return OrderedDict(actions=self.nets["policy"](batch["obs"], goal_dict=batch["goal_obs"]))

    def _compute_losses(self, predictions, batch):
        members = self.member_losses(predictions["actions"], batch["actions"])
        return OrderedDict(member_losses=members, l2_loss=members.mean(), action_loss=members.sum())

    def log_info(self, info):
        log_ = super().log_info(info)
        log_["Loss"] = info["losses"]["member_losses"].mean().item()
        return log_

    def get_member_actions(self, obs_dict, goal_dict=None):
        """Every member's action (n, B, A)."""
        assert not self.nets.training
        return self.nets["policy"](obs_dict, goal_dict=goal_dict)

    def get_action(self, obs_dict, goal_dict=None):
        """The ensemble's action: the members' mean (B, A)."""
        return self.get_member_actions(obs_dict, goal_dict).mean(dim=0)


def ensemble_config(config, n: int, batching: str | None = None):
    """A ``bc_ensemble`` config of ``n`` members holding every value of ``config`` (a
    ``bc`` or ``bc_ensemble`` config); ``batching`` None keeps the config's (``"auto"``
    for a ``bc`` one)."""
    from robomimic.config import config_factory

    values = json.loads(config.dump())
    values.pop("algo_name", None)
    ens = config_factory(ALGO_NAME)
    with ens.values_unlocked():
        ens.update(values)
        ens.algo.ensemble.n = n
        if batching is not None:
            ens.algo.ensemble.batching = batching
    return ens


def build_members(algo, n: int, seed: int) -> list:
    """``n`` robomimic ActorNetworks for ``algo`` (a BC), member m seeded by
    ``member_seed(seed, m)``, each re-initialised orthogonally (pretrained first layer kept)."""
    members = []
    for m in range(n):
        torch.manual_seed(member_seed(seed, m))
        net = PolicyNets.ActorNetwork(
            obs_shapes=algo.obs_shapes,
            goal_shapes=algo.goal_shapes,
            ac_dim=algo.ac_dim,
            mlp_layer_dims=algo.algo_config.actor_layer_dims,
            encoder_kwargs=ObsUtils.obs_encoder_kwargs_from_config(algo.obs_config.encoder),
        )
        generator = torch.Generator().manual_seed(member_seed(seed, m))
        Encoder.orthogonal_init_(net, generator=generator)
        members.append(net.float())
    return members


def member_spread(members):
    """The ensemble's spread of member actions (n, ..., A): the standard deviation across
    members, averaged over the action dimensions; shape (...)."""
    return members.std(axis=0).mean(axis=-1)


class EnsemblePolicy(RolloutPolicy):
    """robomimic's ``RolloutPolicy`` for a :class:`BCEnsemble`: ``policy(ob)`` returns the
    members' mean action; the spread (standard deviation across members, averaged over
    action dimensions) of every step is kept in ``spreads`` for the current episode and
    logged (INFO, logger ``mv_bench.training.ensemble``) when the next one starts."""

    def __init__(self, policy, obs_normalization_stats=None):
        super().__init__(policy, obs_normalization_stats=obs_normalization_stats)
        self.spreads = []
        self.last_member_actions = None

    def start_episode(self):
        if self.spreads:
            log.info("ensemble spread over the last episode: mean %.4f, max %.4f (%d steps)",
                     float(np.mean(self.spreads)), float(np.max(self.spreads)), len(self.spreads))
        self.spreads = []
        super().start_episode()

    def __call__(self, ob, goal=None):
        ob = self._prepare_observation(ob)
        if goal is not None:
            goal = self._prepare_observation(goal)
        with torch.no_grad():
            members = self.policy.get_member_actions(obs_dict=ob, goal_dict=goal)[:, 0]
        members = TensorUtils.to_numpy(members)
        self.last_member_actions = members
        self.spreads.append(float(member_spread(members)))
        return members.mean(axis=0)
