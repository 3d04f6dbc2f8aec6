"""Contact tests on geom-id masks: the answers of robosuite's ``check_contact`` and
``_check_grasp`` without naming every contact's geoms at every call.

robosuite resolves a geom group (a geom name, a list of names, or a model's
``contact_geoms``, which it rebuilds from its naming prefix at each access) and then looks
up the name of both geoms of every active contact. A task's reward does that several times
a control step. :class:`ContactIndex` turns each group into a boolean mask over the model's
geoms once, and tests all active contacts of ``MjData`` against the masks at once. The
answer is the same: a contact pairs the groups if (geom1 in group 1 and geom2 in group 2)
or (geom1 in group 2 and geom2 in group 1), with "any geom" for a missing group 2; names
that the model lacks match no contact, as in robosuite. :class:`ContactQueries` is the env
mixin that answers robosuite's ``check_contact`` and ``_check_grasp`` from such an index.
"""
from __future__ import annotations

import mujoco
import numba
import numpy as np
from robosuite.models.base import MujocoModel
from robosuite.models.grippers import GripperModel

__all__ = ["ContactIndex", "ContactQueries"]


class ContactIndex:
    """Geom-group masks of one ``mujoco.MjModel``, each built at its group's first use.

    A group is a geom name, a list or tuple of names (keyed by its contents, so a list
    changed later is looked up anew), or a robosuite ``MujocoModel`` (its ``contact_geoms``;
    keyed by the object, whose names are fixed once it is built)."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self._by_names: dict[tuple, np.ndarray] = {}
        self._by_model: dict[int, tuple[MujocoModel, np.ndarray]] = {}
        self._pads: dict[int, tuple[GripperModel, tuple[np.ndarray, np.ndarray]]] = {}

    @staticmethod
    def covers(geoms) -> bool:
        """Whether ``geoms`` is a group this index takes (else robosuite's code answers)."""
        if type(geoms) is str or isinstance(geoms, MujocoModel):
            return True
        return isinstance(geoms, (list, tuple)) and all(type(g) is str for g in geoms)

    def _mask_of_names(self, names) -> np.ndarray:
        mask = np.zeros(self.model.ngeom, dtype=bool)
        for name in names:
            gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid >= 0:
                mask[gid] = True
        return mask

    def mask(self, geoms) -> np.ndarray:
        """The (ngeom,) bool mask of a group (see the class docstring; ``covers`` must hold)."""
        if isinstance(geoms, MujocoModel):
            hit = self._by_model.get(id(geoms))
            if hit is None or hit[0] is not geoms:
                hit = self._by_model[id(geoms)] = (geoms, self._mask_of_names(geoms.contact_geoms))
            return hit[1]
        key = (geoms,) if type(geoms) is str else tuple(geoms)
        mask = self._by_names.get(key)
        if mask is None:
            mask = self._by_names[key] = self._mask_of_names(key)
        return mask

    def fingerpad_masks(self, gripper: GripperModel) -> tuple[np.ndarray, np.ndarray]:
        """Masks of the gripper's ``left_fingerpad`` and ``right_fingerpad`` geom groups,
        the two groups robosuite's ``_check_grasp`` needs in contact with the object."""
        hit = self._pads.get(id(gripper))
        if hit is None or hit[0] is not gripper:
            pads = tuple(self._mask_of_names(gripper.important_geoms[side]) for side in ("left_fingerpad", "right_fingerpad"))
            hit = self._pads[id(gripper)] = (gripper, pads)
        return hit[1]

    @staticmethod
    def touching(data: mujoco.MjData, mask_1: np.ndarray, mask_2: np.ndarray | None = None) -> bool:
        """Whether an active contact of ``data`` joins a geom of ``mask_1`` to one of
        ``mask_2`` (either way round), or to any geom where ``mask_2`` is None."""
        if data.ncon == 0:
            return False
        return _any_contact(data.contact.geom, mask_1, mask_1 if mask_2 is None else mask_2, mask_2 is None)


@numba.njit(cache=True)
def _any_contact(pairs, mask_1, mask_2, any_geom):
    """Whether a row (geom1, geom2) of ``pairs`` has one geom in ``mask_1`` and the other in
    ``mask_2``, or (``any_geom``) either in ``mask_1``."""
    for i in range(pairs.shape[0]):
        a, b = pairs[i, 0], pairs[i, 1]
        if any_geom:
            if mask_1[a] or mask_1[b]:
                return True
        elif (mask_1[a] and mask_2[b]) or (mask_1[b] and mask_2[a]):
            return True
    return False


class ContactQueries:
    """Env mixin (before robosuite's env class in the bases): robosuite's ``check_contact``
    and ``_check_grasp``, same answers, tested on the masks of a :class:`ContactIndex` of
    the env's current model (built anew when a hard reset makes a new model)."""

    def _contact_index(self) -> ContactIndex:
        index = self.__dict__.get("_contacts")
        if index is None or index.model is not self.sim.model._model:
            index = self._contacts = ContactIndex(self.sim.model._model)
        return index

    def check_contact(self, geoms_1, geoms_2=None) -> bool:
        """robosuite's ``check_contact`` (same answer), tested on :class:`ContactIndex` masks."""
        if not (ContactIndex.covers(geoms_1) and (geoms_2 is None or ContactIndex.covers(geoms_2))):
            return super().check_contact(geoms_1, geoms_2)
        index = self._contact_index()
        mask_2 = None if geoms_2 is None else index.mask(geoms_2)
        return index.touching(self.sim.data._data, index.mask(geoms_1), mask_2)

    def _check_grasp(self, gripper, object_geoms) -> bool:
        """robosuite's ``_check_grasp`` (same answer): a gripper model grasps when both of
        its finger pads touch the object (robosuite's code takes other forms, and asks this
        method again for each gripper of a dict)."""
        if not (isinstance(gripper, GripperModel) and ContactIndex.covers(object_geoms)):
            return super()._check_grasp(gripper, object_geoms)
        index = self._contact_index()
        data, obj = self.sim.data._data, index.mask(object_geoms)
        return all(index.touching(data, pad, obj) for pad in index.fingerpad_masks(gripper))
