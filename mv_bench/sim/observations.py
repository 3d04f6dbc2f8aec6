"""Observations assembled once per control step, from the state the step ends in.

robosuite polls every observable at every physics substep (``_update_observables``) and
then builds the observation dict through each observable's methods and properties.
:class:`StepEndObservations` (an env mixin, before robosuite's env class in the bases)
polls nothing between substeps and builds the dict in one pass at the end of a step:
the same dict, values and observable state as robosuite's
``_get_observations(force_update=True)`` (tests/test_observations.py compares them).
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
from robosuite import macros as robosuite_macros
from robosuite.utils.observables import NO_CORRUPTION, NO_DELAY, NO_FILTER

__all__ = ["StepEndObservations"]


class StepEndObservations:
    """Env mixin: observables sampled once per control step (see the module docstring).
    An env (class or instance) with an ``_update_observables`` of its own gets robosuite's
    code throughout, which calls it."""

    def _update_observables(self, force=False):
        # robosuite polls every observable at every physics substep; ours are sampled once
        # per control step, from the state the step ends in (see _get_observations).
        if force:
            super()._update_observables(force=True)

    def polls_observables_at_step_end_only(self) -> bool:
        """True if this env's ``_update_observables`` is this mixin's (a class or an
        instance may set its own): nothing polls the observables between substeps, and the
        observations come from one pass at the end of a step."""
        return getattr(self._update_observables, "__func__", None) is StepEndObservations._update_observables

    def _get_observations(self, force_update=False):
        """robosuite's ``_get_observations(force_update=True)`` in one pass: each enabled
        observable updated as ``Observable.update(force=True)`` does (its sensor, corrupter
        and filter, the cache entry, its sampling clock and delay), and the active ones
        gathered, per modality too, as robosuite gathers them; the same dict, values and
        observable state, without robosuite's per-observable method and property calls. An
        env with an ``_update_observables`` of its own gets robosuite's code, which calls it."""
        if not self.polls_observables_at_step_end_only():
            return super()._get_observations(force_update=True)
        cache, dt = self._obs_cache, self.model_timestep
        observations, by_modality = OrderedDict(), OrderedDict()
        skipped_modality = None if robosuite_macros.CONCATENATE_IMAGES else "image-state"
        for name, o in self._observables.items():
            if not o._enabled:
                continue
            o._time_since_last_sample += dt
            # robosuite's defaults for the corrupter and the filter are identities, and its
            # default delayer returns 0.0: their calls are skipped, their results kept
            obs = o._sensor(cache)
            if o._corrupter is not NO_CORRUPTION:
                obs = o._corrupter(obs)
            if o._filter is not NO_FILTER:
                obs = o._filter(obs)
            obs = np.array(obs)
            value = obs[0] if obs.ndim == 1 and obs.shape[0] == 1 else obs
            o._current_observed_value = value
            cache[o.name] = np.array(value)
            o._sampled = True
            o._current_delay = 0.0 if o._delayer is NO_DELAY else o._delayer()
            if o._time_since_last_sample >= o._sampling_timestep:
                o._time_since_last_sample %= o._sampling_timestep
                o._sampled = False
            if o._active:
                observations[name] = value
                modality = o._sensor.__modality__ + "-state"
                if modality != skipped_modality:
                    # robosuite concatenates copies; the concatenation is a new array either way
                    as_array = np.array([value]) if type(value) in (int, float) or not value.shape else value
                    by_modality.setdefault(modality, []).append(as_array)
        for modality, values in by_modality.items():
            observations[modality] = np.concatenate(values, axis=-1)
        return observations
