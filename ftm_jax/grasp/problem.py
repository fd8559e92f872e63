"""The grasp problem of the paper's Sec. V: an object's contacts and the fingers that touch them.

An object carries ``n_c`` contact points fixed in its own frame. Each finger ``i`` of the problem
touches one contact ``f(i)`` (an injective assignment), and the paper's objective is

    p = prod_i FtM_i(x_f(i)(s_o))                                     (eq. 32)
    s.t. d0_i . (x_o - x_f(i)(s_o)) > 0  for every finger i           (eq. 33)

over the object pose ``s_o`` (:mod:`ftm_jax.grasp.rotations`), with ``FtM_i`` read from finger i's
map (:mod:`ftm_jax.grasp.fields`); :mod:`ftm_jax.grasp.score` evaluates it.

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple, Sequence

import numpy as np

from ftm_jax.errors import FtmError

#: Thumb contact's outward normal of :func:`sphere_problem` at the identity pose: ``-FMV`` of the
#: bundled Shadow Hand's thumb (paper eq. 30), so the thumb's FMV points at the centre.
THUMB_AXIS = (0.0, math.sqrt(0.5), -math.sqrt(0.5))


class GraspProblem(NamedTuple):
  """An object to grasp: contacts in its frame and the fingers that touch it (paper Sec. V).

  Attributes:
    contacts: (n_c, 3) contact points in the object frame (m).
    fingers: names of the n_f <= n_c fingers that touch the object, one contact each.
    normals: optional (n_c, 3) outward unit surface normals at the contacts (object frame); used for
      pictures and reports only (eq. 33 is stated with the centre).
    centre: (3,) the object centre ``x_o`` of eq. 33, in the object frame.
    name: a label (``"sphere"`` for :func:`sphere_problem`).
    size: the object's size (m): the largest distance of a contact from the centre. Scales the
      eq. 33 penalty and the search box.
  """
  contacts: np.ndarray
  fingers: tuple[str, ...]
  normals: np.ndarray | None = None
  centre: np.ndarray = np.zeros(3)
  name: str = "object"
  size: float = 0.0

  @property
  def num_contacts(self) -> int:
    return int(np.shape(self.contacts)[0])

  @property
  def num_fingers(self) -> int:
    return len(self.fingers)


def make_problem(contacts, fingers: Sequence[str], *, normals=None, centre=None,
                 name: str = "object") -> GraspProblem:
  """A checked :class:`GraspProblem`.

  Args:
    contacts: (n_c, 3) contact points, object frame (m).
    fingers: the n_f <= n_c finger names.
    normals: optional (n_c, 3) outward normals (normalised here).
    centre: object centre in the object frame (default: the origin).
    name: a label.

  Returns:
    The problem.

  Raises:
    FtmError: bad shapes, repeated fingers, more fingers than contacts, non-finite values.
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
  return GraspProblem(contacts, fingers, normals, centre, name, size)


def sphere_problem(radius: float = 0.025, fingers: Sequence[str] = ("thumb", "index", "middle"), *,
                   finger_spacing: float = 0.022, axis=THUMB_AXIS) -> GraspProblem:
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

  Returns:
    A :class:`GraspProblem` (contacts in ``fingers`` order, outward normals, centre at the origin).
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
                      name="sphere")


def assignments(num_fingers: int, num_contacts: int) -> np.ndarray:
  """Every injective assignment finger -> contact, (A, n_f) int, ``A = n_c! / (n_c - n_f)!``."""
  return np.asarray(list(itertools.permutations(range(num_contacts), num_fingers)),
                    np.int32).reshape(-1, num_fingers)


def num_assignments(num_fingers: int, num_contacts: int) -> int:
  return math.perm(num_contacts, num_fingers)
