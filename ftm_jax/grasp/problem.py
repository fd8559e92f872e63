"""The grasp problem of the paper's Sec. V: an object's contacts and the fingers that touch them.

An object carries ``n_c`` contact points fixed in its own frame. Each finger ``i`` of the problem
touches one contact ``f(i)`` (an injective assignment), and the paper's objective is

    p = prod_i FtM_i(x_f(i)(s_o))                                     (eq. 32)
    s.t. d0_i . (x_o - x_f(i)(s_o)) > 0  for every finger i           (eq. 33)

over the object pose ``s_o`` (:mod:`ftm_jax.grasp.rotations`), with ``FtM_i`` read from finger i's
map (:mod:`ftm_jax.grasp.fields`); :mod:`ftm_jax.grasp.score` evaluates it.

A problem made from an object (:func:`sphere_problem`, :func:`box_problem`, :func:`cylinder_problem`)
also carries its :class:`~ftm_jax.grasp.objects.Shape` (surface, signed distance: collision
penalties and simulation), its mass and the contacts' friction coefficient (wrench quality,
:mod:`ftm_jax.grasp.wrench`), and outward surface normals at the contacts from the shape.

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple, Sequence

import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.grasp import objects as go

#: Thumb contact's outward normal of :func:`sphere_problem` at the identity pose: ``-FMV`` of the
#: bundled Shadow Hand's thumb (paper eq. 30), so the thumb's FMV points at the centre.
THUMB_AXIS = (0.0, math.sqrt(0.5), -math.sqrt(0.5))


class GraspProblem(NamedTuple):
  """An object to grasp: contacts in its frame and the fingers that touch it (paper Sec. V).

  Attributes:
    contacts: (n_c, 3) contact points in the object frame (m).
    fingers: names of the n_f <= n_c fingers that touch the object, one contact each.
    normals: optional (n_c, 3) outward unit surface normals at the contacts (object frame). The
      wrench quality needs them (a finger pushes along ``-normal``); eq. 33 is stated with the
      centre.
    centre: (3,) the object centre ``x_o`` of eq. 33, in the object frame (also its centre of mass
      and the reference point of object wrenches).
    name: a label (``"sphere"``, ``"box"``, ``"cylinder"`` for the object problems).
    size: the object's size (m): the largest distance of a contact from the centre. Scales the
      eq. 33 penalty, the search box, and is the default torque scale of wrenches.
    shape: the object's :class:`~ftm_jax.grasp.objects.Shape` (centred at ``centre``), or None for
      bare contacts (then no object collision penalty and no simulation).
    mass: the object's mass (kg): its weight is the disturbance the grasp must hold.
    friction: Coulomb friction coefficient ``mu`` of every contact.
  """
  contacts: np.ndarray
  fingers: tuple[str, ...]
  normals: np.ndarray | None = None
  centre: np.ndarray = np.zeros(3)
  name: str = "object"
  size: float = 0.0
  shape: go.Shape | None = None
  mass: float = 0.05
  friction: float = 0.5

  @property
  def num_contacts(self) -> int:
    return int(np.shape(self.contacts)[0])

  @property
  def num_fingers(self) -> int:
    return len(self.fingers)


def make_problem(contacts, fingers: Sequence[str], *, normals=None, centre=None,
                 name: str = "object", shape: go.Shape | None = None, mass: float = 0.05,
                 friction: float = 0.5) -> GraspProblem:
  """A checked :class:`GraspProblem`.

  Args:
    contacts: (n_c, 3) contact points, object frame (m).
    fingers: the n_f <= n_c finger names.
    normals: optional (n_c, 3) outward normals (normalised here); with a ``shape`` and no normals,
      the shape's surface normals at the contacts.
    centre: object centre in the object frame (default: the origin).
    name: a label.
    shape: optional object shape, centred at ``centre``.
    mass: object mass (kg), > 0.
    friction: contact friction coefficient, > 0.

  Returns:
    The problem.

  Raises:
    FtmError: bad shapes, repeated fingers, more fingers than contacts, non-finite values, a contact
      off the shape's surface (by more than 1 um), a mass or friction that is not positive.
  """
  contacts = np.asarray(contacts, np.float64)
  if contacts.ndim != 2 or contacts.shape[1] != 3 or contacts.shape[0] < 1:
    raise FtmError(f"contacts must have shape (n_c, 3), got {contacts.shape}", field="contacts")
  if isinstance(fingers, str):
    fingers = (fingers,)
  fingers = tuple(str(f) for f in fingers)
  if not fingers:
    raise FtmError("no finger given", field="fingers")
  if len(set(fingers)) != len(fingers):
    raise FtmError(f"a finger is listed twice: {list(fingers)}", field="fingers")
  if len(fingers) > contacts.shape[0]:
    raise FtmError(f"{len(fingers)} fingers but only {contacts.shape[0]} contacts: each finger needs "
                   "its own contact (the assignment of eq. 32 is injective)", field="fingers")
  centre = np.zeros(3) if centre is None else np.asarray(centre, np.float64)
  if centre.shape != (3,):
    raise FtmError(f"centre must have shape (3,), got {centre.shape}", field="centre")
  for label, v in (("mass", mass), ("friction", friction)):
    if not (math.isfinite(float(v)) and float(v) > 0):
      raise FtmError(f"must be positive and finite, got {v}", field=label)
  if shape is not None:
    gap = np.abs(np.asarray(go.sdf(shape, contacts - centre), np.float64))
    if np.any(gap > 1e-6):
      raise FtmError(f"contact(s) {np.flatnonzero(gap > 1e-6).tolist()} are not on the {shape.kind}'s "
                     f"surface (off by up to {1000 * gap.max():.3g} mm)", field="contacts")
    if normals is None:
      normals = go.surface_normal(shape, contacts - centre)
  if normals is not None:
    normals = np.asarray(normals, np.float64)
    if normals.shape != contacts.shape:
      raise FtmError(f"normals must have the shape of contacts {contacts.shape}, got "
                     f"{normals.shape}", field="normals")
    n = np.linalg.norm(normals, axis=1, keepdims=True)
    if np.any(n < 1e-12):
      raise FtmError("a normal is zero", field="normals")
    normals = normals / n
  for label, arr in (("contacts", contacts), ("centre", centre), ("normals", normals)):
    if arr is not None and not np.all(np.isfinite(arr)):
      raise FtmError("non-finite values", field=label)
  size = float(np.max(np.linalg.norm(contacts - centre, axis=1)))
  if size <= 0:
    raise FtmError("every contact coincides with the centre", field="contacts")
  return GraspProblem(contacts, fingers, normals, centre, name, size, shape, float(mass),
                      float(friction))


def sphere_problem(radius: float = 0.025, fingers: Sequence[str] = ("thumb", "index", "middle"), *,
                   finger_spacing: float = 0.022, axis=THUMB_AXIS, mass: float = 0.05,
                   friction: float = 0.5) -> GraspProblem:
  """The paper's example (Sec. V, Fig. 7): a sphere grasped at pre-defined contacts.

  The paper shows its three contacts only in a picture. Here they form a precision tripod on one
  great circle: the first finger (the thumb) at ``r a``, opposite the others, which sit side by side
  on the far arc, ``finger_spacing`` apart (chord), centred on ``-r a``. With three fingers the others
  are at ``r (-cos(alpha) a +- sin(alpha) t)``, ``sin(alpha) = finger_spacing / (2 r)`` (22 mm: about the
  Shadow Hand's index-middle spacing, so alpha = 26.1 deg for r = 25 mm), index on the ``+t`` side.

  In the object frame ``a`` is ``axis`` (default ``-FMV_thumb = (0, 0.707, -0.707)`` of the bundled
  Shadow Hand) and ``t`` the unit vector along +Y orthogonal to ``a``; so at the identity pose the
  great circle is the hand's Y-Z plane, the thumb's FMV points at the centre and the index and middle
  FMVs ``(0, 0, -1)`` point into the sphere (inward normals at 18 and 71 deg to them): every eq. 33
  holds. The search turns the object freely, so this only fixes the contacts' mutual geometry.

  Args:
    radius: sphere radius (m); the paper's is 25 mm.
    fingers: the fingers, the opposing one (thumb) first; one contact per finger.
    finger_spacing: chord between neighbouring non-opposing contacts (m).
    axis: the opposition axis ``a`` in the object frame.
    mass: the sphere's mass (kg).
    friction: the contacts' friction coefficient.

  Returns:
    A :class:`GraspProblem` (contacts in ``fingers`` order, outward normals, centre at the origin,
    the sphere as its shape).
  """
  if not radius > 0:
    raise FtmError(f"must be positive, got {radius}", field="radius")
  fingers = tuple(fingers)
  n = len(fingers)
  if n < 1:
    raise FtmError("no finger given", field="fingers")
  a = np.asarray(axis, np.float64)
  a = a / np.linalg.norm(a)
  t = np.array([0.0, 1.0, 0.0]) - a[1] * a
  if np.linalg.norm(t) < 1e-9:
    t = np.array([0.0, 0.0, 1.0]) - a[2] * a
  t = t / np.linalg.norm(t)
  alpha = math.asin(min(1.0, finger_spacing / (2.0 * radius)))
  normals = [a]
  for k in range(n - 1):
    ang = (k - (n - 2) / 2.0) * 2.0 * alpha  # index first, on the +t side
    normals.append(-math.cos(ang) * a - math.sin(ang) * t)
  normals = np.asarray(normals)
  if n >= 3:  # order so the second finger (index) sits on the +t side
    normals[1:] = normals[1:][np.argsort(-(normals[1:] @ t))]
  return make_problem(radius * normals, fingers, normals=normals, centre=np.zeros(3),
                      name="sphere", shape=go.make_shape("sphere", (radius,)), mass=mass,
                      friction=friction)


def box_problem(half_extents=(0.02, 0.025, 0.02),
                fingers: Sequence[str] = ("thumb", "index", "middle"), *,
                finger_spacing: float = 0.022, mass: float = 0.05,
                friction: float = 0.5) -> GraspProblem:
  """A box grasped across its x extent: the first finger (the thumb) at the centre of the +x face,
  the others side by side on the -x face, ``finger_spacing`` apart along y
  (:func:`ftm_jax.grasp.objects.box_layout`); inward normals -/+x.

  Args:
    half_extents: (hx, hy, hz) half extents (m).
    fingers: the fingers, the opposing one first.
    finger_spacing: distance between neighbouring fingers on the -x face (m).
    mass: the box's mass (kg).
    friction: the contacts' friction coefficient.

  Returns:
    A :class:`GraspProblem` with the box as its shape.
  """
  shape = go.make_shape("box", half_extents)
  contacts, normals = go.box_layout(shape.size, len(tuple(fingers)), finger_spacing)
  return make_problem(contacts, fingers, normals=normals, name="box", shape=shape, mass=mass,
                      friction=friction)


def cylinder_problem(radius: float = 0.02, half_height: float = 0.03,
                     fingers: Sequence[str] = ("thumb", "index", "middle"), *,
                     finger_spacing: float = 0.022, mass: float = 0.05,
                     friction: float = 0.5) -> GraspProblem:
  """A cylinder grasped around its side: the first finger (the thumb) at ``(r, 0, 0)``, the others at
  ``(-r, 0, z_k)``, side by side along the axis, ``finger_spacing`` apart
  (:func:`ftm_jax.grasp.objects.cylinder_layout`); inward normals radial.

  Args:
    radius: cylinder radius (m).
    half_height: half its height (m); the axis is the object frame's z.
    fingers: the fingers, the opposing one first.
    finger_spacing: distance between neighbouring fingers along the axis (m).
    mass: the cylinder's mass (kg).
    friction: the contacts' friction coefficient.

  Returns:
    A :class:`GraspProblem` with the cylinder as its shape.
  """
  shape = go.make_shape("cylinder", (radius, half_height))
  contacts, normals = go.cylinder_layout(radius, half_height, len(tuple(fingers)), finger_spacing)
  return make_problem(contacts, fingers, normals=normals, name="cylinder", shape=shape, mass=mass,
                      friction=friction)


#: The problem constructor of each object kind.
OBJECT_PROBLEMS = {"sphere": sphere_problem, "box": box_problem, "cylinder": cylinder_problem}


def assignments(num_fingers: int, num_contacts: int) -> np.ndarray:
  """Every injective assignment finger -> contact, (A, n_f) int, ``A = n_c! / (n_c - n_f)!``."""
  return np.asarray(list(itertools.permutations(range(num_contacts), num_fingers)),
                    np.int32).reshape(-1, num_fingers)


def num_assignments(num_fingers: int, num_contacts: int) -> int:
  return math.perm(num_contacts, num_fingers)
