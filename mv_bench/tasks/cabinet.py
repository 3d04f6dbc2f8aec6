"""A cabinet fixed in the world, shared by MVDoor and MVDrawer.

Everything here is built from boxes and cylinders in WORLD coordinates (metres). A cabinet
is a carcass (top, bottom, left, right and back panels, standing on a plinth) whose open
front faces -x, i.e. the nominal base, which stands in front of it facing +x. The tasks
add the moving front into that opening:

* ``add_door``: an overlay door hinged on a vertical axis at its -y edge (the right edge
  seen from the robot). Its joint angle is 0 when closed and grows as the free edge swings
  out towards the robot and over to -y, away from the side of the arc where the base
  spends most of the multiview range.
* ``add_drawer``: a drawer (front panel, bottom, sides and back) on a slide joint whose
  position is the opening, 0 when closed and growing as the drawer comes out along -x.

Both fronts carry a bright orange U-shaped pull handle near their TOP edge: a horizontal
bar (a cylinder along the front's width) on two square standoffs, with a 6.5 cm gap between
the bar and the front. The gripper comes down on it from above: the hand passes over the
front's top edge (the bar's centre is 1.5 cm below it), so the bar can be grasped with one
finger in the gap or hooked by putting the (closed) fingers into the gap and pulling; the
standoffs stop a hooked gripper from sliding off the ends of the bar.

Geoms: each solid part has a visual geom (group 1, no contacts, flat colour) and a
collision geom (group 0) of the same shape with alpha 0, which MuJoCo does not draw.
Contacts between the moving front and the carcass are excluded (``exclude`` world/front),
and the parts keep a few millimetres of clearance, so the joints' damping and friction
alone resist the motion.

The clearance of the cabinet from the base is checked by the tests (``tests/clearance_helpers.py``).
The scripted experts that open these fronts live in ``mv_bench.experts`` (``handle``,
``door``, ``drawer``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from robosuite.utils.mjcf_utils import new_body, new_element, new_joint

CARCASS_RGBA = (0.42, 0.30, 0.22, 1.0)  # dark wood
INTERIOR_RGBA = (0.22, 0.16, 0.12, 1.0)  # the inside, darker (visible once open)
FRONT_RGBA = (0.45, 0.62, 0.80, 1.0)  # pale blue door / drawer front (the arm is white)
HANDLE_RGBA = (1.0, 0.50, 0.0, 1.0)  # bright orange
PLINTH_RGBA = (0.25, 0.25, 0.27, 1.0)

#: panel thickness of the carcass
PANEL_T = 0.018
#: thickness of the door slab / drawer front
FRONT_T = 0.02
#: gap between the carcass front edges and the back face of a closed front
FRONT_GAP = 0.003
#: handle: bar radius, half length (centre to standoff centre), distance from the front's
#: outer face to the bar's axis, standoff half width, and the bar's depth below the front's
#: top edge
HANDLE_BAR_RADIUS = 0.01
HANDLE_HALF_LENGTH = 0.05
HANDLE_STANDOFF = 0.075
HANDLE_POST_HALF = 0.008
HANDLE_BELOW_TOP = 0.015

_FRICTION = "1 0.005 0.0001"


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


def add_solid(parent, name, gtype, pos, size, rgba, quat=None, collide=True):
    """A visual geom (group 1) plus, if ``collide``, an invisible collision geom (group 0)
    of the same shape, both children of ``parent`` at ``pos`` (its frame)."""
    common = dict(type=gtype, pos=_fmt(pos), size=_fmt(size))
    if quat is not None:
        common["quat"] = _fmt(quat)
    parent.append(new_element("geom", name=f"{name}_visual", rgba=_fmt(rgba), group="1", contype="0",
                              conaffinity="0", **common))
    if collide:
        parent.append(new_element("geom", name=name, rgba="0 0 0 0", group="0", friction=_FRICTION, **common))


@dataclass(frozen=True)
class Carcass:
    """The fixed box of a cabinet, world frame. The front opening is the plane
    x = ``front_x``; the carcass extends back to ``front_x + depth``, across
    ``centre_y +- width / 2`` and from ``bottom_z`` (its bottom panel's underside, on a
    plinth) to ``top_z`` (its top panel's upper face)."""

    front_x: float
    centre_y: float
    bottom_z: float
    top_z: float
    width: float
    depth: float
    t: float = PANEL_T

    @property
    def back_x(self) -> float:
        return self.front_x + self.depth

    @property
    def y_range(self) -> tuple:
        return (self.centre_y - self.width / 2, self.centre_y + self.width / 2)

    @property
    def inner_y_range(self) -> tuple:
        lo, hi = self.y_range
        return (lo + self.t, hi - self.t)

    @property
    def inner_z_range(self) -> tuple:
        return (self.bottom_z + self.t, self.top_z - self.t)


def add_carcass(worldbody, name: str, c: Carcass, plinth_inset=0.03) -> None:
    """The carcass panels and a plinth under it (visual only: nothing reaches down there,
    and it is set back ``plinth_inset`` from the front and the sides)."""
    cx = c.front_x + c.depth / 2
    t = c.t
    height = c.top_z - c.bottom_z
    zc = (c.top_z + c.bottom_z) / 2
    lo, hi = c.y_range
    add_solid(worldbody, f"{name}_top", "box", (cx, c.centre_y, c.top_z - t / 2), (c.depth / 2, c.width / 2, t / 2),
              CARCASS_RGBA)
    add_solid(worldbody, f"{name}_bottom", "box", (cx, c.centre_y, c.bottom_z + t / 2),
              (c.depth / 2, c.width / 2, t / 2), CARCASS_RGBA)
    for side, y in (("left", hi - t / 2), ("right", lo + t / 2)):
        add_solid(worldbody, f"{name}_{side}", "box", (cx, y, zc), (c.depth / 2, t / 2, height / 2), CARCASS_RGBA)
    add_solid(worldbody, f"{name}_back", "box", (c.back_x - t / 2, c.centre_y, zc), (t / 2, c.width / 2, height / 2),
              INTERIOR_RGBA)
    if c.bottom_z > 0:
        add_solid(worldbody, f"{name}_plinth", "box", (cx + plinth_inset / 2, c.centre_y, c.bottom_z / 2),
                  ((c.depth - plinth_inset) / 2, c.width / 2 - plinth_inset, c.bottom_z / 2), PLINTH_RGBA,
                  collide=False)


def add_handle(parent, name: str, centre) -> object:
    """A U-shaped pull handle as a child body of ``parent`` whose frame is the bar's
    centre (a site ``{name}_site`` marks it), in ``parent``'s frame. The bar runs along
    that frame's y axis; the standoffs reach +x from the bar to the front's outer face
    (the front lies at +x of the handle). Returns the handle body."""
    body = new_body(name=name, pos=_fmt(centre))
    r, L, s, p = HANDLE_BAR_RADIUS, HANDLE_HALF_LENGTH, HANDLE_STANDOFF, HANDLE_POST_HALF
    add_solid(body, f"{name}_bar", "cylinder", (0, 0, 0), (r, L + p), HANDLE_RGBA, quat=(0.7071068, 0.7071068, 0, 0))
    for k, y in enumerate((-L, L)):
        add_solid(body, f"{name}_post{k}", "box", (s / 2, y, 0), (s / 2, p, p), HANDLE_RGBA)
    body.append(new_element("site", name=f"{name}_site", pos="0 0 0", size="0.01", rgba="1 0 0 0", group="3"))
    return body


@dataclass(frozen=True)
class DoorSpec:
    """An overlay door covering the whole front of ``carcass``. ``angle_max``: the hinge's
    upper limit (radians); damping (N m s / rad) and frictionloss (N m) of the hinge."""

    carcass: Carcass
    angle_max: float = np.deg2rad(125.0)
    damping: float = 1.0
    frictionloss: float = 0.3
    handle_from_edge: float = 0.075

    @property
    def thickness(self) -> float:
        return FRONT_T

    @property
    def width(self) -> float:
        return self.carcass.width

    @property
    def height(self) -> float:
        return self.carcass.top_z - self.carcass.bottom_z + 0.005

    @property
    def hinge_xy(self) -> np.ndarray:
        """World (x, y) of the hinge axis: mid-thickness of the closed door, at its -y edge."""
        return np.array([self.carcass.front_x - FRONT_GAP - FRONT_T / 2, self.carcass.y_range[0]])

    @property
    def bottom_z(self) -> float:
        return self.carcass.bottom_z

    @property
    def top_z(self) -> float:
        return self.bottom_z + self.height

    @property
    def handle_local(self) -> np.ndarray:
        """Handle bar centre in the door body's frame: origin on the hinge axis at the
        door's bottom edge, axes those of the world when the door is closed."""
        return np.array([-(FRONT_T / 2 + HANDLE_STANDOFF), self.width - self.handle_from_edge,
                         self.height - HANDLE_BELOW_TOP])

    def handle_pos(self, angle: float) -> np.ndarray:
        """World position of the handle bar's centre at hinge angle ``angle`` (radians)."""
        c, s = np.cos(angle), np.sin(angle)
        x, y, z = self.handle_local
        hx, hy = self.hinge_xy
        return np.array([hx + c * x - s * y, hy + s * x + c * y, self.bottom_z + z])


def add_door(worldbody, name: str, spec: DoorSpec):
    """The door body (hinge joint ``{name}_hinge``) with its handle (body ``{name}_handle``).
    Returns (door body, handle body)."""
    hx, hy = spec.hinge_xy
    body = new_body(name=name, pos=_fmt((hx, hy, spec.bottom_z)))
    body.append(new_element("inertial", None, pos=_fmt((0, spec.width / 2, spec.height / 2)), mass="2.0",
                            diaginertia=_fmt((0.05, 0.03, 0.03))))
    body.append(new_joint(name=f"{name}_hinge", type="hinge", axis="0 0 1", pos="0 0 0", limited="true",
                          range=_fmt((0.0, spec.angle_max)), damping=_fmt(spec.damping),
                          frictionloss=_fmt(spec.frictionloss), armature="0.01"))
    add_solid(body, f"{name}_panel", "box", (0, spec.width / 2, spec.height / 2),
              (spec.thickness / 2, spec.width / 2, spec.height / 2), FRONT_RGBA)
    handle = add_handle(body, f"{name}_handle", spec.handle_local)
    body.append(handle)
    worldbody.append(body)
    return body, handle


@dataclass(frozen=True)
class DrawerSpec:
    """A drawer in ``carcass`` whose front overlays the whole carcass front; it slides out
    along -x by up to ``travel``. damping (N s / m) and frictionloss (N) of the slide."""

    carcass: Carcass
    travel: float = 0.25
    box_depth: float = 0.32
    damping: float = 10.0
    frictionloss: float = 2.0
    clearance: float = 0.004

    @property
    def front_x(self) -> float:
        """World x of the closed front panel's centre plane."""
        return self.carcass.front_x - FRONT_GAP - FRONT_T / 2

    @property
    def height(self) -> float:
        return self.carcass.top_z - self.carcass.bottom_z + 0.005

    @property
    def handle_local(self) -> np.ndarray:
        """Handle bar centre in the drawer body's frame (origin at the closed front panel's
        centre plane, at the carcass' centre y and bottom height; world axes)."""
        return np.array([-(FRONT_T / 2 + HANDLE_STANDOFF), 0.0, self.height - HANDLE_BELOW_TOP])

    def handle_pos(self, opening: float) -> np.ndarray:
        """World position of the handle bar's centre at slide position ``opening`` (m)."""
        x, y, z = self.handle_local
        return np.array([self.front_x + x - opening, self.carcass.centre_y + y, self.carcass.bottom_z + z])


def add_drawer(worldbody, name: str, spec: DrawerSpec):
    """The drawer body (slide joint ``{name}_slide``, axis -x) with its handle (body
    ``{name}_handle``). Returns (drawer body, handle body)."""
    c = spec.carcass
    body = new_body(name=name, pos=_fmt((spec.front_x, c.centre_y, c.bottom_z)))
    body.append(new_element("inertial", None, pos=_fmt((spec.box_depth / 2, 0, 0.06)), mass="1.5",
                            diaginertia=_fmt((0.02, 0.02, 0.02))))
    body.append(new_joint(name=f"{name}_slide", type="slide", axis="-1 0 0", pos="0 0 0", limited="true",
                          range=_fmt((0.0, spec.travel)), damping=_fmt(spec.damping),
                          frictionloss=_fmt(spec.frictionloss), armature="0.05"))
    add_solid(body, f"{name}_front", "box", (0, 0, spec.height / 2), (FRONT_T / 2, c.width / 2, spec.height / 2),
              FRONT_RGBA)
    # the box behind the front: inside the carcass opening with clearance all round
    ylo, yhi = c.inner_y_range
    zlo, zhi = c.inner_z_range
    k, t = spec.clearance, 0.012
    half_w = (yhi - ylo) / 2 - k
    box_h = (zhi - zlo) - 2 * k - 0.02
    z0 = zlo - c.bottom_z + k
    x0 = FRONT_T / 2 + FRONT_GAP + k  # behind the carcass front plane
    d = spec.box_depth
    yc = (ylo + yhi) / 2 - c.centre_y
    add_solid(body, f"{name}_box_bottom", "box", (x0 + d / 2, yc, z0 + t / 2), (d / 2, half_w, t / 2), INTERIOR_RGBA)
    for side, sy in (("left", 1), ("right", -1)):
        add_solid(body, f"{name}_box_{side}", "box", (x0 + d / 2, yc + sy * (half_w - t / 2), z0 + box_h / 2),
                  (d / 2, t / 2, box_h / 2), FRONT_RGBA)
    add_solid(body, f"{name}_box_back", "box", (x0 + d - t / 2, yc, z0 + box_h / 2), (t / 2, half_w, box_h / 2),
              FRONT_RGBA)
    handle = add_handle(body, f"{name}_handle", spec.handle_local)
    body.append(handle)
    worldbody.append(body)
    return body, handle


def exclude_contacts_with_world(arena, body_name: str) -> None:
    """No contacts between the fixed world geoms (carcass, floor) and ``body_name``."""
    arena.contact.append(new_element("exclude", None, body1="world", body2=body_name))


__all__ = ["Carcass", "DoorSpec", "DrawerSpec", "add_carcass", "add_door", "add_drawer", "add_handle", "add_solid",
           "exclude_contacts_with_world", "HANDLE_RGBA"]
