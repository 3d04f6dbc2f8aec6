"""mv_bench's models made known to robomimic 0.3.0, which has no registry for them.

* The backbone and pool classes (``MVPaperConv``, ``MVSpatialSoftArgmax``) go into
  ``robomimic.models.obs_core``'s (and ``base_nets``') namespace: robomimic resolves a
  config's ``backbone_class`` / ``pool_class`` with ``eval`` there.
* ``obs_nets.obs_encoder_factory`` is wrapped: an encoder that holds an ``MVRGBDCore``
  becomes a ``FusedObservationEncoder`` (early RGB-D fusion, see
  :mod:`mv_bench.training.encoder`); robomimic's factory has no hook for the encoder class.
* ``FileUtils.policy_from_checkpoint`` is wrapped: policies are built without reading a
  pretrained first-layer source (the checkpoint overwrites it), and ensemble checkpoints
  come back as an ``EnsemblePolicy``.

``MVRGBDCore``, the ``bc_ensemble`` config and its algo register themselves through
robomimic's own mechanisms when :mod:`mv_bench.training.ensemble` is imported, which
:func:`apply` does.
"""
import functools


def apply() -> None:
    """Make the registrations above (call once; :func:`mv_bench.compat.apply` does)."""
    import robomimic.models.base_nets as BaseNets
    import robomimic.models.obs_core as ObsCore
    import robomimic.models.obs_nets as ObsNets
    import robomimic.utils.file_utils as FileUtils

    from mv_bench.training import encoder, ensemble

    for cls in (encoder.MVPaperConv, encoder.MVSpatialSoftArgmax):
        setattr(ObsCore, cls.__name__, cls)
        setattr(BaseNets, cls.__name__, cls)
    ObsNets.obs_encoder_factory = fused_encoders(ObsNets.obs_encoder_factory, encoder)
    FileUtils.policy_from_checkpoint = ensemble_policies(FileUtils.policy_from_checkpoint, encoder, ensemble)


def fused_encoders(obs_encoder_factory, encoder):
    """``obs_encoder_factory`` whose encoders holding an ``MVRGBDCore`` are ``FusedObservationEncoder`` s."""

    @functools.wraps(obs_encoder_factory)
    def factory(*args, **kwargs):
        enc = obs_encoder_factory(*args, **kwargs)
        if any(isinstance(net, encoder.MVRGBDCore) for net in enc.obs_nets.values()):
            # FusedObservationEncoder adds methods only (no state of its own), so the
            # encoder robomimic built and registered its keys in can take its class
            enc.__class__ = encoder.FusedObservationEncoder
            enc.check()
        return enc

    return factory


def ensemble_policies(policy_from_checkpoint, encoder, ensemble):
    """``policy_from_checkpoint`` that skips pretrained first-layer sources and returns an
    ``EnsemblePolicy`` for a ``bc_ensemble`` checkpoint."""

    @functools.wraps(policy_from_checkpoint)
    def load(*args, **kwargs):
        with encoder.skip_pretrained_init():
            policy, ckpt_dict = policy_from_checkpoint(*args, **kwargs)
        if isinstance(policy.policy, ensemble.BCEnsemble) and not isinstance(policy, ensemble.EnsemblePolicy):
            policy = ensemble.EnsemblePolicy(policy.policy, obs_normalization_stats=policy.obs_normalization_stats)
        return policy, ckpt_dict

    return load
