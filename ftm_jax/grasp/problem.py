"""The grasp problem of the paper's Sec. V: object pose, contacts, the eq. 32 objective, eq. 33.

An object carries ``n_c`` contact points fixed in its own frame. Its pose in the hand frame is
``s_o = (x_o, phi_o)`` (eq. 32's search variable; ``phi_o`` a rotation vector). Each finger ``i`` of
the problem touches one contact ``f(i)`` (an injective assignment), and the objective is

    p = prod_i FtM_i(x_f(i)(s_o))                                     (eq. 32)
    s.t. d0_i . (x_o - x_f(i)(s_o)) > 0  for every finger i           (eq. 33)

with ``FtM_i`` read from finger i's :class:`~ftm_jax.maps.FtmMap` by trilinear interpolation.

Search parameterisation. A rotation vector (the paper's ``phi_o``) is singular at angle 2 pi (and its
gradient ill-conditioned near pi), so the searches use ``z = (x / POSITION_SCALE, u)`` in R^7: the
object frame's origin in units of :data:`POSITION_SCALE` and an *unnormalised* quaternion ``u``,
normalised inside (``R(u / |u|)``). That map from R^4 \\ {0} onto SO(3) is smooth and has no singular
orientation; a weak penalty ``(|u|^2 - 1)^2`` keeps ``|u|`` near 1 so the step size in angle stays
fixed. Results come back as :class:`ObjectPose` (unit quaternion, with the rotation vector on demand).

Conditioning. The searches maximise a *score* (:func:`evaluate`):

    score = sum_i log(FtM_i + floor_i)                       (log of eq. 32, product -> sum)
            - reach  * sum_i (dist_i / h_i)^2                (pulls contacts into the reachable set)
            - constraint * sum_i relu(1 - u_i / margin)^2    (pulls eq. 33 back in)
            - norm * (|u|^2 - 1)^2

``floor_i`` is ``FLOOR`` times finger i's largest FtM (a tiny value: inside the workspace the score is
the log objective to within ``floor / FtM``); ``dist_i`` the distance from the contact to finger i's
nearest reachable voxel centre (an exact Euclidean distance transform of the map, interpolated, and
extended linearly beyond the grid), 0 inside the reachable set; ``h_i`` the voxel size; ``u_i`` the
eq. 33 value ``d0_i . (x_o - x_f(i))`` divided by the object's size (the largest distance of a contact
from the centre), so the penalty is scale-free and zero once ``u_i >= margin``.

A pose is *feasible* when every contact lies in a reachable voxel of its finger (the voxel whose cube
contains it), every eq. 33 value is > 0 (by more than :data:`FEASIBLE_TOL` times the object size, to
be robust to rounding) and the eq. 32 product is > 0.

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
  Zhou, Barnes, Lu, Yang, Li, "On the continuity of rotation representations in neural networks",
  CVPR 2019 (why 3-parameter rotations are a poor search space).
"""

from __future__ import annotations

import functools
import itertools
import math
from typing import NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.geometry import linalg
from ftm_jax.maps.ftm_map import FtmMap

#: Unit of the position part of the search vector (m): one unit of ``z[:3]`` is 5 cm, so one Adam
#: step of the same size moves the object ~ as far (in units of its size) as it turns it.
POSITION_SCALE = 0.05
#: ``floor_i = FLOOR * max FtM_i``: the smooth floor under the log objective.
FLOOR = 1e-3
#: A pose counts as satisfying eq. 33 when every ``d0 . (x_o - x_f(i)) > FEASIBLE_TOL * size``:
#: strictly positive, with room for float32 rounding (25 nm on a 25 mm sphere; the rounding of the
#: margin is a few nm), so that a pose the search keeps satisfies eq. 33 however it is re-evaluated.
FEASIBLE_TOL = 1e-6
#: Dimension of the search vector ``z``.
DIM = 7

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


# --------------------------------------------------------------------------------------- the pose

class ObjectPose(NamedTuple):
  """An object pose in the hand frame.

  Attributes:
    position: (3,) the object frame's origin in the hand frame (m).
    quaternion: (4,) unit quaternion ``(w, x, y, z)``, ``w >= 0``, object frame -> hand frame.
  """
  position: np.ndarray
  quaternion: np.ndarray

  def rotation_matrix(self) -> np.ndarray:
    return np.asarray(quaternion_to_matrix(jnp.asarray(self.quaternion)), np.float64)

  def rotation_vector(self) -> np.ndarray:
    """``phi_o`` of the paper: axis times angle (rad), angle in [0, pi]."""
    return quaternion_to_rotation_vector(self.quaternion)

  def centre(self, problem: GraspProblem) -> np.ndarray:
    """``x_o``: the object centre in the hand frame."""
    return self.position + self.rotation_matrix() @ np.asarray(problem.centre)

  def s_o(self, problem: GraspProblem) -> np.ndarray:
    """The paper's ``s_o = (x_o, phi_o)`` (6,)."""
    return np.concatenate([self.centre(problem), self.rotation_vector()])

  def transform(self, points) -> np.ndarray:
    """Object-frame points (..., 3) in the hand frame."""
    return np.asarray(points) @ self.rotation_matrix().T + self.position


def quaternion_to_matrix(u):
  """Rotation matrix of ``u / |u|`` for a (4,) quaternion ``(w, x, y, z)`` of any nonzero norm.

  Uses ``R = I + 2 (w [v]x + [v]x^2) / |u|^2``: smooth on R^4 \\ {0}, no square root.
  """
  w, x, y, z = u[0], u[1], u[2], u[3]
  s = 2.0 / jnp.maximum(w * w + x * x + y * y + z * z, 1e-12)
  return jnp.stack([
      jnp.stack([1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)]),
      jnp.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)]),
      jnp.stack([s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)]),
  ])


def quaternion_to_rotation_vector(q) -> np.ndarray:
  q = np.asarray(q, np.float64)
  q = q / np.linalg.norm(q)
  if q[0] < 0:
    q = -q
  v = q[1:]
  s = np.linalg.norm(v)
  if s < 1e-12:
    return 2.0 * v
  return (2.0 * math.atan2(s, q[0]) / s) * v


def rotation_vector_to_quaternion(phi) -> np.ndarray:
  phi = np.asarray(phi, np.float64)
  ang = np.linalg.norm(phi)
  if ang < 1e-12:
    return np.array([1.0, *(phi / 2.0)])
  return np.concatenate([[math.cos(ang / 2)], math.sin(ang / 2) * phi / ang])


def params_to_pose(z) -> ObjectPose:
  """The :class:`ObjectPose` of a search vector ``z`` (7,)."""
  z = np.asarray(z, np.float64)
  q = z[3:] / np.linalg.norm(z[3:])
  if q[0] < 0:
    q = -q
  return ObjectPose(z[:3] * POSITION_SCALE, q)


def pose_to_params(pose: ObjectPose) -> np.ndarray:
  """The search vector (7,) of a pose."""
  return np.concatenate([np.asarray(pose.position) / POSITION_SCALE, np.asarray(pose.quaternion)])


# ----------------------------------------------------------------------------------- map fields

class GraspFields(NamedTuple):
  """What the objective needs of the problem's fingers' maps, stacked over fingers (a jit argument).

  The fingers' grids are padded at their high ends to one common shape (the padding is unreachable),
  so the objective is one ``vmap`` over fingers rather than one copy per finger: a program a third
  the size, compiled in a third of the time.

  Attributes:
    grid: (n_f, nx, ny, nz, 3) per voxel: FtM (N, 0 where unreachable), the distance of its centre
      to the nearest reachable voxel centre (m), and 1.0 if reachable else 0.0; one array, so one
      gather per contact reads all three.
    shape: (n_f, 3) int32, each finger's grid shape before padding.
    origin: (n_f, 3) centre of voxel (0, 0, 0) (m).
    voxel_size: (n_f,) voxel edge (m).
    fmv: (n_f, 3) the fingers' FMVs ``d0`` (eq. 15), hand frame.
    floor: (n_f,) the log floors ``FLOOR * max FtM``.
    sites: (n_f, K, 3) reachable voxel centres, for drawing starts (padded by repetition).
    site_cdf: (n_f, K) cumulative distribution over the sites, in proportion to their FtM (1.0 on
      the padding): starts are drawn by inverse-CDF sampling.
  """
  grid: jnp.ndarray
  shape: jnp.ndarray
  origin: jnp.ndarray
  voxel_size: jnp.ndarray
  fmv: jnp.ndarray
  floor: jnp.ndarray
  sites: jnp.ndarray
  site_cdf: jnp.ndarray

  @property
  def num_fingers(self) -> int:
    return int(self.grid.shape[0])


_CORNERS = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], np.int32)


def interpolate(grid, shape, origin, voxel_size, p):
  """Trilinear FtM, distance to the reachable set, and nearest-voxel reachability at a point.

  Same interpolation as :meth:`ftm_jax.maps.FtmMap.query` (unreachable voxels count as FtM 0) for
  points on the map's grid, written as one 8-corner gather so that it compiles small. Off the grid
  FtM is 0, the distance is the one at the nearest grid point plus the distance to it, and the point
  is not reachable.

  Args:
    grid: (nx, ny, nz, 3) one finger's slice of :attr:`GraspFields.grid`.
    shape: (3,) the finger's unpadded grid shape.
    origin: (3,) its origin.
    voxel_size: () its voxel edge.
    p: (3,) point in the hand frame (m).

  Returns:
    ``(ftm, distance, reachable)``: two scalars and a bool.
  """
  hi = origin + voxel_size * (shape - 1).astype(p.dtype)
  inner = jnp.clip(p, origin, hi)
  off_grid = p - inner
  x = (inner - origin) / voxel_size
  base = jnp.clip(jnp.floor(x).astype(jnp.int32), 0, shape - 2)
  t = x - base.astype(p.dtype)
  corners = jnp.asarray(_CORNERS)
  idx = base[None, :] + corners
  vals = grid[idx[:, 0], idx[:, 1], idx[:, 2]]                                # (8, 3)
  f = jnp.where(corners == 1, t[None, :], 1.0 - t[None, :])                   # (8, 3)
  w = f[:, 0] * f[:, 1] * f[:, 2]                                             # (8,)
  ftm_i = linalg.sum_leading(w * vals[:, 0])
  dist_i = linalg.sum_leading(w * vals[:, 1])
  on_grid = (off_grid[0] == 0) & (off_grid[1] == 0) & (off_grid[2] == 0)
  near = ((t[0] >= 0.5).astype(jnp.int32) * 4 + (t[1] >= 0.5).astype(jnp.int32) * 2
          + (t[2] >= 0.5).astype(jnp.int32))
  reach = on_grid & (vals[near, 2] > 0.5)
  dist = dist_i + jnp.sqrt(_dot3(off_grid, off_grid) + 1e-20) - 1e-10
  return jnp.where(on_grid, ftm_i, 0.0), dist, reach


def _dot3(a, b):
  """``a . b`` for (..., 3) arrays as explicit adds (XLA:CPU miscompiles some fused multiply-reduces
  at large batch: see :func:`ftm_jax.geometry.linalg.sum_leading`)."""
  return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _matvec(m, v):
  """``m @ v`` for a (3, 3) matrix and (3,) vector as explicit adds (see :func:`_dot3`)."""
  return m[:, 0] * v[0] + m[:, 1] * v[1] + m[:, 2] * v[2]


def distance_transform(mask: np.ndarray, voxel_size: float) -> np.ndarray:
  """Exact Euclidean distance (m) from every voxel centre to the nearest ``True`` voxel centre.

  Separable squared distance transform: three passes of ``g(i) = min_j (i - j)^2 + f(j)`` along the
  axes (brute force per line, vectorised over the other two axes; O(N n) for N voxels, n per axis).
  A mask with no ``True`` voxel gives ``inf`` everywhere.
  """
  if not mask.any():
    return np.full(mask.shape, np.inf)
  big = 4.0 * (float(sum(s * s for s in mask.shape)) + 1.0)  # > any squared distance on the grid
  f = np.where(mask, 0.0, big)
  for ax in range(3):
    f = np.moveaxis(f, ax, 0)
    j = np.arange(f.shape[0], dtype=np.float64)
    out = np.empty_like(f)
    for i in range(f.shape[0]):
      out[i] = np.min(((i - j) ** 2)[:, None, None] + f, axis=0)
    f = np.moveaxis(out, 0, ax)
  return np.sqrt(f) * voxel_size


def _padded_grid(m: FtmMap, shape) -> np.ndarray:
  """(shape..., 3) FtM / distance / reachable of a map, padded at the high ends (cached on the map)."""
  shape = tuple(int(s) for s in shape)
  cache = m.__dict__.setdefault("_grasp_grids", {})
  if shape not in cache:
    reach = np.zeros(shape, bool)
    ftm = np.zeros(shape)
    sl = tuple(slice(0, s) for s in m.shape)
    reach[sl] = np.asarray(m.reachable, bool)
    ftm[sl] = np.where(m.reachable, np.asarray(m.ftm, np.float64), 0.0)
    dist = distance_transform(reach, m.voxel_size)
    cache[shape] = np.stack([ftm, dist, reach.astype(np.float64)], axis=-1)
  return cache[shape]


def fields_for(maps, problem: GraspProblem, dtype=None) -> GraspFields:
  """The :class:`GraspFields` of the problem's fingers, in ``problem.fingers`` order.

  Args:
    maps: finger name -> :class:`FtmMap` (a dict, as :func:`ftm_jax.maps.build_map` returns for a
      list of fingers), or a single map for a one-finger problem.
    problem: the problem.
    dtype: float dtype (default JAX's default float).

  Raises:
    FtmError: a finger of the problem has no map, or a map has no reachable voxel.
  """
  dtype = dtype or jnp.result_type(float)
  if isinstance(maps, FtmMap):
    maps = {maps.finger: maps}
  missing = [f for f in problem.fingers if f not in maps]
  if missing:
    raise FtmError(f"no map for finger(s) {missing}; maps given for {sorted(maps)}",
                   field="fingers")
  ms = [maps[f] for f in problem.fingers]
  ckey = (tuple(id(m) for m in ms), str(dtype))
  hit = _FIELDS_CACHE.get(ckey)
  if hit is not None and all(a is b for a, b in zip(hit[0], ms)):
    return hit[1]
  for m in ms:
    if m.num_reachable == 0:
      raise FtmError("the map has no reachable voxel", finger=m.finger, field="reachable")
    if min(m.shape) < 2:
      raise FtmError(f"the map's grid {m.shape} is too small to interpolate", finger=m.finger,
                     field="shape")
  shape = np.max([m.shape for m in ms], axis=0)
  k = max(m.num_reachable for m in ms)
  grids, sites, cdfs, fmvs, floors = [], [], [], [], []
  for m in ms:
    grids.append(_padded_grid(m, shape))
    vals = np.asarray(m.ftm, np.float64)[m.reachable]
    fmax = max(float(vals.max()), 1e-30)
    c = m.centers()[m.reachable]
    wts = np.maximum(vals, FLOOR * fmax)
    cdf = np.cumsum(wts) / wts.sum()
    pad = k - len(c)
    sites.append(np.concatenate([c, np.repeat(c[:1], pad, axis=0)]))
    cdfs.append(np.concatenate([cdf, np.ones(pad)]))
    d0 = np.asarray(m.directions, np.float64)[0]
    fmvs.append(d0 / np.linalg.norm(d0))
    floors.append(FLOOR * fmax)
  arr = lambda x: jnp.asarray(np.asarray(x), dtype)
  out = GraspFields(arr(grids), jnp.asarray([m.shape for m in ms], jnp.int32),
                    arr([m.origin for m in ms]), arr([m.voxel_size for m in ms]), arr(fmvs),
                    arr(floors), arr(sites), arr(cdfs))
  if len(_FIELDS_CACHE) >= 8:
    _FIELDS_CACHE.pop(next(iter(_FIELDS_CACHE)))
  _FIELDS_CACHE[ckey] = (tuple(ms), out)  # holds the maps, so their ids stay theirs
  return out


#: (map ids, dtype) -> (maps, GraspFields): the last few fields built, so repeated searches on the
#: same maps skip the conversion.
_FIELDS_CACHE: dict = {}


# ---------------------------------------------------------------------------- the objective

class Weights(NamedTuple):
  """Penalty weights and margins of the search score (see the module docstring).

  Both penalties are linear in voxels, so their gradients are bounded (a quadratic penalty's
  gradient grows without bound, and one large gradient stalls Adam for as long as its second-moment
  estimate remembers it).

  Attributes:
    reach: weight of ``dist / h``, the distance to the reachable set in voxels.
    constraint: weight of ``relu(margin * size - g) / h``, eq. 33's violation in voxels.
    margin: eq. 33 margin as a fraction of the object size: the penalty vanishes for
      ``g = d0 . (x_o - x_c) >= margin * size``.
    norm: weight of ``(|u|^2 - 1)^2`` on the quaternion.
  """
  reach: float = 1.0
  constraint: float = 2.0
  margin: float = FEASIBLE_TOL
  norm: float = 0.1


class Evaluation(NamedTuple):
  """One pose evaluated (every field for one search vector; a leading batch under ``vmap``).

  Attributes:
    score: the penalised log objective the searches maximise.
    log_objective: ``sum_i log(FtM_i + floor_i)``.
    objective: eq. 32, ``prod_i FtM_i`` where feasible, else 0.
    ftm: (n_f,) interpolated FtM at each finger's contact (N).
    margins: (n_f,) eq. 33 values ``d0_i . (x_o - x_f(i))`` (m).
    distance: (n_f,) distance of each contact to its finger's reachable set (m).
    feasible: every contact in a reachable voxel, every margin > ``FEASIBLE_TOL * size``, product
      > 0.
  """
  score: jnp.ndarray
  log_objective: jnp.ndarray
  objective: jnp.ndarray
  ftm: jnp.ndarray
  margins: jnp.ndarray
  distance: jnp.ndarray
  feasible: jnp.ndarray


def contact_points(z, contacts):
  """Hand-frame contact points (n, 3) of object-frame ``contacts`` (n, 3) at search vector ``z``."""
  rot = quaternion_to_matrix(z[3:])
  pos = z[:3] * POSITION_SCALE
  return jnp.stack([_matvec(rot, contacts[i]) + pos for i in range(contacts.shape[0])])


def evaluate(fields: GraspFields, contacts, centre, size, z, weights: Weights = Weights(), *,
             tol: float = FEASIBLE_TOL) -> Evaluation:
  """The search score and eqs. 32-33 of one search vector (pure; jit/vmap/grad-able in ``z``).

  Args:
    fields: the fingers' :class:`GraspFields`.
    contacts: (n_f, 3) the object-frame contact of each finger (the assignment applied).
    centre: (3,) object centre, object frame.
    size: object size (m), scales eq. 33's margin.
    z: (7,) search vector.
    weights: penalty weights.
    tol: eq. 33 counts as satisfied for margins above ``tol * size``.

  Returns:
    An :class:`Evaluation`.
  """
  chex.assert_shape(z, (DIM,))
  chex.assert_shape(contacts, (fields.grid.shape[0], 3))
  rot = quaternion_to_matrix(z[3:])
  pos = z[:3] * POSITION_SCALE
  pts = jnp.stack([_matvec(rot, contacts[i]) + pos for i in range(contacts.shape[0])])
  x_o = _matvec(rot, centre) + pos
  ftm, dist, inside = jax.vmap(interpolate)(fields.grid, fields.shape, fields.origin,
                                            fields.voxel_size, pts)
  marg = _dot3(fields.fmv, x_o[None, :] - pts)
  h = fields.voxel_size
  log_obj = linalg.sum_leading(jnp.log(jnp.maximum(ftm, 0.0) + fields.floor))
  pen = linalg.sum_leading(weights.reach * dist / h
                           + weights.constraint * jax.nn.relu(weights.margin * size - marg) / h)
  qn = z[3] * z[3] + z[4] * z[4] + z[5] * z[5] + z[6] * z[6]
  pen = pen + weights.norm * (qn - 1.0) ** 2
  prod = linalg.prod_leading(ftm)
  feasible = linalg.prod_leading(inside.astype(ftm.dtype)) * linalg.prod_leading(
      (marg > tol * size).astype(ftm.dtype)) * (prod > 0).astype(ftm.dtype) > 0.5
  return Evaluation(log_obj - pen, log_obj, jnp.where(feasible, prod, 0.0), ftm, marg, dist,
                    feasible)


@functools.partial(jax.jit, static_argnames=("num",))
def sample_starts(key, fields: GraspFields, contacts, num: int):
  """``num`` search vectors (num, 7) around where the fingers do well.

  Each start draws a uniformly random rotation and, for every finger, a reachable voxel centre with
  probability proportional to its FtM; the object is placed so that its contacts' centroid lies at
  the centroid of those voxel centres.

  Args:
    key: PRNG key.
    fields: the fingers' fields.
    contacts: (num, n_f, 3) or (n_f, 3) object-frame contacts of each start's assignment.
    num: number of starts.

  Returns:
    (num, 7) search vectors.
  """
  n_f = fields.grid.shape[0]
  contacts = jnp.broadcast_to(contacts, (num, n_f, 3))
  k_rot, k_sites = jax.random.split(key)
  u = jax.random.normal(k_rot, (num, 4), contacts.dtype)
  u = u * (jnp.where(u[:, :1] < 0, -1.0, 1.0) * jax.lax.rsqrt(
      u[:, :1] ** 2 + u[:, 1:2] ** 2 + u[:, 2:3] ** 2 + u[:, 3:] ** 2))
  r = jax.random.uniform(k_sites, (n_f, num), fields.site_cdf.dtype)
  pick = jax.vmap(lambda cdf, x: jnp.searchsorted(cdf, x, side="right"))(fields.site_cdf, r)
  pick = jnp.minimum(pick, fields.site_cdf.shape[1] - 1)                      # (n_f, num)
  target = linalg.sum_leading(jnp.take_along_axis(fields.sites, pick[:, :, None], axis=1)) / n_f
  mean_c = linalg.sum_leading(jnp.moveaxis(contacts, 1, 0)) / n_f                 # (num, 3)
  moved = jax.vmap(lambda q, v: _matvec(quaternion_to_matrix(q), v))(u, mean_c)
  return jnp.concatenate([(target - moved) / POSITION_SCALE, u], axis=1)


def search_box(fields: GraspFields, problem: GraspProblem):
  """(lo, hi) (7,) bounds of the search vector: the box of every finger's reachable voxels, grown by
  the object's size plus its centre offset, for the position; [-1, 1] for the quaternion."""
  sites = np.asarray(fields.sites)
  lo, hi = sites.min(axis=(0, 1)), sites.max(axis=(0, 1))
  grow = problem.size + float(np.linalg.norm(problem.centre))
  lo, hi = (lo - grow) / POSITION_SCALE, (hi + grow) / POSITION_SCALE
  return (np.concatenate([lo, -np.ones(4)]), np.concatenate([hi, np.ones(4)]))
