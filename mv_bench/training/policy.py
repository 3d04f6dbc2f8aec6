"""The evaluation policy interface: anything with ``reset()`` and ``__call__(obs) -> action``,
optionally ``act_batch(obs_list) -> actions`` for batched inference.

``obs`` is an mv_bench env's observation dict (``env.reset()`` / ``env.step()``:
``basecam_image`` uint8 (48, 64, 3), ``basecam_depth`` float32 (48, 64, 1), the
proprioceptive keys, and privileged keys a policy must not use; ``mv-bench eval`` and
the suites give a policy only the policy keys, ``mv_bench.tasks.POLICY_KEYS``); the
action is a numpy array in the env's action space. ``reset()`` is called before each
episode.

``act_batch(obs_list)`` takes the observations of several envs (one each, possibly of
different episodes) and returns their actions as one float64 array (B, action_dim): one
network pass instead of B. It is only for a policy that is stateless across steps (plain
BC, ensembles), since one instance serves every env; a policy whose action depends on
the steps before it (an RNN, which keeps a hidden state per episode) says so with a
true ``stateful`` attribute, and then neither :func:`act_batch` nor
``mv_bench.harness.evaluate`` batches it: the evaluation builds one policy per env, as it
does for a policy without ``act_batch``.

* :class:`CheckpointPolicy`: a robomimic checkpoint (``bc`` from ``mv-bench train
  --ensemble 1`` or robomimic's own ``train``; ``bc_ensemble`` from ``mv-bench train``),
  through robomimic's ``RolloutPolicy`` (an :class:`~mv_bench.training.ensemble.EnsemblePolicy`
  for ensembles: mean action; per-step member spread in ``spreads``). It passes only the
  keys the policy was trained on, processed as robomimic processes them.
  :meth:`CheckpointPolicy.act_batch` runs the network once on a batch; its actions equal
  the per-observation calls' up to float32 rounding (PyTorch's kernels sum in an order
  that depends on the batch's size), not bit for bit. A BC-RNN checkpoint
  (``algo.rnn.enabled``) is ``stateful``: robomimic's ``RolloutPolicy`` keeps its hidden
  state, reset by :meth:`~CheckpointPolicy.reset` (``start_episode``).
* :class:`CallablePolicy`: a user's function ``f(obs) -> action`` (optional ``reset``).
* :class:`MeanPolicy`: the mean action of several policies (``mv-bench eval --policy
  a.pth,b.pth``).
* :func:`as_policy`: a checkpoint path, a policy, or a callable -> a policy.
* :func:`act_batch`: a policy's actions for a list of observations (its own ``act_batch``,
  else one call per observation).
* :func:`rollout`: one episode of a policy in an env; :func:`env_from_checkpoint` builds the
  env a checkpoint was trained for (mv_bench's own, not robomimic's wrapper).
"""
from __future__ import annotations

import json
from typing import Callable, Protocol, runtime_checkable

import numpy as np


class CheckpointError(Exception):
    """A checkpoint that cannot be loaded, or that is asked to play another task (one line)."""


@runtime_checkable
class Policy(Protocol):
    """What the evaluation scores."""

    def reset(self) -> None: ...

    def __call__(self, obs: dict) -> np.ndarray: ...


class CallablePolicy:
    """A function ``fn(obs) -> action`` as a :class:`Policy`; ``reset_fn`` (optional) runs
    before each episode."""

    def __init__(self, fn: Callable[[dict], np.ndarray], reset_fn: Callable[[], None] | None = None):
        self.fn = fn
        self.reset_fn = reset_fn

    def reset(self) -> None:
        if self.reset_fn is not None:
            self.reset_fn()

    def __call__(self, obs: dict) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=np.float64)


class CheckpointPolicy:
    """A robomimic checkpoint as a :class:`Policy`.

    Args:
        path: the ``.pth`` checkpoint (loaded with full unpickling: only load checkpoints
            you trust, see ``mv_bench.training.checkpoint.load_checkpoint``).
        device: torch device (default: CPU unless the config asks for CUDA and it exists).

    Attributes: ``rollout_policy`` (robomimic's ``RolloutPolicy``), ``ckpt`` (the checkpoint
    dict), ``obs_modalities`` ({key: modality} the policy reads), ``is_ensemble``,
    ``stateful`` (an RNN policy: its action depends on the episode's steps before).

    robomimic must have been adapted in this process (:func:`mv_bench.compat.apply`, which
    the entry points call) for it to build mv_bench's encoders and ensembles.
    """

    def __init__(self, path: str, device=None):
        import robomimic.utils.file_utils as FileUtils

        self.path = path
        try:
            self.rollout_policy, self.ckpt = FileUtils.policy_from_checkpoint(ckpt_path=path, device=device)
        except Exception as err:  # noqa: BLE001  (truncated, corrupt or foreign: torch and robomimic raise many kinds)
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            raise CheckpointError(f"{path}: not a readable robomimic checkpoint ({type(err).__name__}"
                                  + (f": {first[:200]}" if first else "") + ")") from None
        config = json.loads(self.ckpt["config"])
        self.obs_modalities = {k: m for m, keys in config["observation"]["modalities"]["obs"].items() for k in keys}
        from mv_bench.training.ensemble import EnsemblePolicy

        self.is_ensemble = isinstance(self.rollout_policy, EnsemblePolicy)
        self.stateful = bool(config["algo"].get("rnn", {}).get("enabled", False))
        #: ensembles: the member spread of each row of the last :meth:`act_batch` (B,)
        self.last_spreads = None

    @property
    def spreads(self) -> list:
        """Per-step member spread of the current episode (ensembles; else empty)."""
        return list(getattr(self.rollout_policy, "spreads", []))

    def check_task(self, env_name: str) -> None:
        """:class:`CheckpointError` unless the checkpoint was trained on the env ``env_name``
        (its view may differ: scoring a policy away from its training view is the point)."""
        trained = (self.ckpt.get("env_metadata") or {}).get("env_name")
        if trained != env_name:
            raise CheckpointError(f"{self.path} was trained on {trained}; it cannot play {env_name} (its actions and "
                                  "observations are another task's)")

    def reset(self) -> None:
        self.rollout_policy.start_episode()

    def prepare(self, obs: dict) -> dict:
        """The policy's keys of a raw env observation, processed as robomimic does
        (images to float CHW in [0, 1])."""
        import robomimic.utils.obs_utils as ObsUtils

        out = {}
        for key, modality in self.obs_modalities.items():
            if key not in obs:
                raise KeyError(f"observation has no key {key!r}, which policy {self.path} uses")
            value = np.asarray(obs[key])
            if modality in ("rgb", "depth"):
                value = ObsUtils.process_obs(value, obs_modality=modality)
            out[key] = value
        return out

    def __call__(self, obs: dict) -> np.ndarray:
        return np.asarray(self.rollout_policy(self.prepare(obs)), dtype=np.float64)

    def act_batch(self, obs_list) -> np.ndarray:
        """Actions (B, action_dim), float64, for B raw observations, from one pass of the
        network: each observation prepared as :meth:`prepare` does (and normalised as
        robomimic's ``RolloutPolicy`` would), stacked, and given to the algo's
        ``get_action`` (``bc``) or to the ensemble's members (``bc_ensemble``: their mean;
        the spread of each row, as ``EnsemblePolicy`` measures it, goes to
        :attr:`last_spreads`, the members' actions (n, B, action_dim) to
        ``rollout_policy.last_member_actions``). Stateless: the episode's ``spreads`` are
        not touched. ValueError for a ``stateful`` policy (one hidden state cannot serve
        several episodes)."""
        import torch
        import robomimic.utils.obs_utils as ObsUtils
        import robomimic.utils.tensor_utils as TensorUtils

        from mv_bench.training.ensemble import member_spread

        if self.stateful:
            raise ValueError(f"{self.path} is a stateful (RNN) policy: its actions cannot be batched across episodes")
        rollout_policy = self.rollout_policy
        stats = rollout_policy.obs_normalization_stats
        prepared = []
        for obs in obs_list:
            ob = self.prepare(obs)
            prepared.append(ob if stats is None else ObsUtils.normalize_obs(ob, obs_normalization_stats=stats))
        if not prepared:
            raise ValueError("act_batch needs at least one observation")
        batch = {key: np.stack([ob[key] for ob in prepared]) for key in self.obs_modalities}
        batch = TensorUtils.to_float(TensorUtils.to_device(TensorUtils.to_tensor(batch), rollout_policy.policy.device))
        with torch.no_grad():
            if self.is_ensemble:
                members = TensorUtils.to_numpy(rollout_policy.policy.get_member_actions(obs_dict=batch))
                rollout_policy.last_member_actions = members
                self.last_spreads = member_spread(members).astype(np.float64)
                actions = members.mean(axis=0)
            else:
                actions = TensorUtils.to_numpy(rollout_policy.policy.get_action(obs_dict=batch))
        return np.asarray(actions, dtype=np.float64)


def as_policy(obj) -> Policy:
    """A :class:`Policy` from a checkpoint path, a policy, or a callable."""
    if isinstance(obj, str):
        return CheckpointPolicy(obj)
    if isinstance(obj, Policy):
        return obj
    if callable(obj):
        return CallablePolicy(obj)
    raise TypeError(f"not a policy: {obj!r} (need reset() and __call__(obs), a callable, or a checkpoint path)")


def act_batch(policy, obs_list) -> np.ndarray:
    """Actions (B, action_dim), float64, of ``policy`` for the observations ``obs_list``:
    its own ``act_batch`` if it has one, else one ``policy(obs)`` call per observation in
    order. Only for a policy whose calls do not depend on the ones before: ValueError for
    a ``stateful`` one (module docstring)."""
    if getattr(policy, "stateful", False):
        raise ValueError("a stateful policy (an RNN) cannot act for several episodes at once; use one per episode")
    if hasattr(policy, "act_batch"):
        return np.asarray(policy.act_batch(obs_list), dtype=np.float64)
    return np.stack([np.asarray(policy(obs), dtype=np.float64) for obs in obs_list])


class MeanPolicy:
    """The mean action of several policies (e.g. checkpoints of one training taken at
    different epochs: a snapshot ensemble), each reset before an episode. ``act_batch``
    averages the members' batched actions; it is there when every member has one and none
    is ``stateful`` (then the mean is stateful too)."""

    def __init__(self, members: list):
        if not members:
            raise ValueError("MeanPolicy needs at least one member")
        self.members = list(members)
        self.stateful = any(getattr(m, "stateful", False) for m in self.members)
        if all(hasattr(m, "act_batch") for m in self.members) and not self.stateful:
            self.act_batch = lambda obs_list: np.mean([act_batch(m, obs_list) for m in self.members], axis=0)

    def reset(self) -> None:
        for member in self.members:
            member.reset()

    def __call__(self, obs: dict) -> np.ndarray:
        return np.mean([np.asarray(m(obs), dtype=np.float64) for m in self.members], axis=0)


def env_from_checkpoint(ckpt: dict, **overrides):
    """The mv_bench env of a checkpoint's ``env_metadata`` (robosuite.make with the
    recorded kwargs; ``overrides`` replace them, e.g. ``view=``, ``seed=``)."""
    import robosuite

    import mv_bench  # noqa: F401  (registers the tasks)

    meta = ckpt["env_metadata"]
    kwargs = {**meta["env_kwargs"], **overrides}
    return robosuite.make(meta["env_name"], **kwargs)


def rollout(policy, env, seed: int | None = None, horizon: int | None = None) -> dict:
    """Run one episode of ``policy`` (anything :func:`as_policy` takes) in mv_bench env
    ``env`` from ``env.reset(seed=seed)``. Returns {success, steps, return}."""
    policy = as_policy(policy)
    obs = env.reset(seed=seed)
    policy.reset()
    total, steps, success, done = 0.0, 0, False, False
    limit = horizon if horizon is not None else env.horizon
    while not done and steps < limit:
        action = policy(obs)
        obs, reward, done, info = env.step(action)
        total += float(reward)
        steps += 1
        success = success or bool(info.get("success", False))
    return {"success": success, "steps": steps, "return": total}


__all__ = ["Policy", "CallablePolicy", "CheckpointPolicy", "MeanPolicy", "CheckpointError", "as_policy", "act_batch",
           "env_from_checkpoint", "rollout"]
