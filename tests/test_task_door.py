"""MVDoor's own tests: the hinge's range beyond 90 deg, and the box separation that its (and
every task's) base-clearance check uses. What MVDoor shares with MVDrawer (its action and
observation specifics; the cabinet and the door, at every angle, clear of the base at the
extreme yaws; the > 90 deg threshold and its 0.5 s hold; the privileged scripted expert
opens the door; reset randomisation and seeded determinism; the door does not swing
freely) is tested, for both, in tests/test_cabinet_tasks.py."""
import numpy as np
import pytest

import clearance_helpers as clearance
from mv_bench.tasks.door import DOOR


def test_separation_of_simple_boxes():
    """The clearance check's box separation, on cases worked by hand."""
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    unit = np.ones(3)
    a = clearance.upright_boxes([(np.zeros(3), np.eye(3), unit)])
    cases = [
        ((3.0, 0.0, 0.0), np.eye(3), 1.0),  # faces 1 m apart along x
        ((0.0, 0.0, 2.5), np.eye(3), 0.5),  # stacked, 0.5 m apart along z
        ((1.5, 0.0, 0.0), np.eye(3), -0.5),  # overlapping by 0.5 m
        ((1.0 + np.sqrt(2) + 0.1, 0.0, 0.0), rz(np.pi / 4), 0.1),  # a diamond's corner 0.1 m from a face
        ((2.0, 2.0, 0.0), rz(np.pi / 4), 2 * np.sqrt(2) - 1 - np.sqrt(2)),  # diagonal: along the diamond's axis
    ]
    for centre, R, want in cases:
        b = clearance.upright_boxes([(np.array(centre), R, unit)])
        assert clearance.separation(a, b)[0, 0] == pytest.approx(want, abs=1e-9), centre
    with pytest.raises(ValueError):
        clearance.upright_boxes([(np.zeros(3), np.array([[1, 0, 0], [0, 0.6, -0.8], [0, 0.8, 0.6]]), unit)])


def test_door_range_beyond_90_deg():
    """The hinge opens to 125 deg (at least 120): well past the 90 deg threshold.
    test_cabinet_tasks.py::test_open_front_clear_of_robot_and_held_at_its_limit checks that,
    at that angle, at the extreme yaws, the door touches nothing and the hinge stops there."""
    assert DOOR.angle_max >= np.deg2rad(120)
