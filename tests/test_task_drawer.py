"""MVDrawer's own tests: the "within 2 cm of full extension" threshold on its 25 cm travel.
What MVDrawer shares with MVDoor (its action and observation specifics; the cabinet and the
drawer, at every opening, clear of the base at the extreme yaws; the threshold's 0.5 s hold;
the privileged scripted expert pulls the drawer open, grasping or hooking; reset
randomisation and seeded determinism; the drawer does not slide freely) is tested, for both,
in tests/test_cabinet_tasks.py."""
import pytest

from mv_bench.tasks.drawer import DRAWER, MVDrawer


def test_success_opening_within_2cm_of_full_extension():
    """The slide's travel is 25 cm, and success is an opening within 2 cm of it (the hold:
    test_cabinet_tasks.py::test_success_threshold_and_hold)."""
    assert MVDrawer.success_opening == pytest.approx(DRAWER.travel - 0.02) and DRAWER.travel == pytest.approx(0.25)
