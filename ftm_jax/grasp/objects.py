"""Objects to grasp: sphere, box and cylinder, with their surfaces, contact layouts and mass.

An object is a :class:`Shape` in its own frame (centred at the origin, the cylinder's axis along
local z). What the grasp layer needs of it:

* the signed distance ``sdf(p)`` (m; negative inside), exact for the three shapes:

      sphere    |p| - r
      box       |max(q, 0)| + min(max_k q_k, 0),          q = |p| - h      (h the half extents)
      cylinder  |max(d, 0)| + min(max(d_1, d_2), 0),      d = (|p_xy| - r, |p_z| - h_z)

  (the collision penalties of :mod:`ftm_jax.grasp.collision` read it);
* the outward unit normal on the surface (:func:`surface_normal`, closed form on faces, sides and
  caps; the contact's *inward* normal, along which a finger pushes, is its negative);
* contact layouts for three or more fingers, the first (the thumb) opposing the others
  (:func:`box_problem`, :func:`cylinder_problem`; the sphere's is
  :func:`ftm_jax.grasp.problem.sphere_problem`);
* mass, centre of mass (the origin) and the principal inertia of a homogeneous solid
  (:func:`inertia`), and the MuJoCo geom that draws and collides it (:func:`mujoco_geom`).

References:
  Quilez, "Distance functions" (box and capped-cylinder distance), iquilezles.org, 2008.
  Goldstein, Poole, Safko, "Classical Mechanics", 3rd ed., Table 5.1 (moments of inertia).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError

KINDS = ("sphere", "box", "cylinder")
#: MuJoCo's geom type name of each kind.
MUJOCO_TYPES = {"sphere": "mjGEOM_SPHERE", "box": "mjGEOM_BOX", "cylinder": "mjGEOM_CYLINDER"}


class Shape(NamedTuple):
  """A solid in its own frame, centred at the origin (hashable: a static argument of programs).

  Attributes:
    kind: ``"sphere"``, ``"box"`` or ``"cylinder"``.
    size: sphere ``(r,)``; box ``(hx, hy, hz)`` half extents; cylinder ``(r, h)``, radius and half
      height, axis along local z (m).
  """
  kind: str
  size: tuple

  @property
  def extent(self) -> float:
    """The largest distance of a surface point from the centre (m)."""
    if self.kind == "sphere":
      return float(self.size[0])
    if self.kind == "box":
      return float(np.linalg.norm(self.size))
    return float(math.hypot(self.size[0], self.size[1]))

  @property
  def volume(self) -> float:
    if self.kind == "sphere":
      return 4.0 / 3.0 * math.pi * self.size[0] ** 3
    if self.kind == "box":
      return 8.0 * self.size[0] * self.size[1] * self.size[2]
    return 2.0 * math.pi * self.size[0] ** 2 * self.size[1]


def make_shape(kind: str, size: Sequence[float]) -> Shape:
  """A checked :class:`Shape`.

  Raises:
    FtmError: unknown kind, wrong number of sizes, a size that is not positive and finite.
  """
  if kind not in KINDS:
    raise FtmError(f"unknown object {kind!r}; one of {list(KINDS)}", field="object")
  size = tuple(float(s) for s in np.atleast_1d(np.asarray(size, np.float64)))
  want = {"sphere": 1, "box": 3, "cylinder": 2}[kind]
  if len(size) != want:
    raise FtmError(f"a {kind} needs {want} size value(s), got {len(size)}", field="size")
  if not all(math.isfinite(s) and s > 0 for s in size):
    raise FtmError(f"sizes must be positive and finite, got {list(size)}", field="size")
  return Shape(kind, size)


def sdf(shape: Shape, p):
  """Signed distance (m) of object-frame points ``p`` (..., 3) to the surface: negative inside.

  Exact for every kind (module docstring); differentiable (the square roots are guarded, so the
  gradient is finite everywhere and equals the outward normal off the medial axis).
  """
  p = jnp.asarray(p)
  x, y, z = p[..., 0], p[..., 1], p[..., 2]
  tiny = 1e-30
  if shape.kind == "sphere":
    return jnp.sqrt(x * x + y * y + z * z + tiny) - shape.size[0]
  if shape.kind == "box":
    hx, hy, hz = shape.size
    qx, qy, qz = jnp.abs(x) - hx, jnp.abs(y) - hy, jnp.abs(z) - hz
    ox, oy, oz = jnp.maximum(qx, 0.0), jnp.maximum(qy, 0.0), jnp.maximum(qz, 0.0)
    outside = jnp.sqrt(ox * ox + oy * oy + oz * oz + tiny) - math.sqrt(tiny)
    return outside + jnp.minimum(jnp.maximum(qx, jnp.maximum(qy, qz)), 0.0)
  if shape.kind == "cylinder":
    r, h = shape.size
    d1 = jnp.sqrt(x * x + y * y + tiny) - r
    d2 = jnp.abs(z) - h
    o1, o2 = jnp.maximum(d1, 0.0), jnp.maximum(d2, 0.0)
    return (jnp.sqrt(o1 * o1 + o2 * o2 + tiny) - math.sqrt(tiny)
            + jnp.minimum(jnp.maximum(d1, d2), 0.0))
  raise FtmError(f"unknown object {shape.kind!r}", field="object")


def box_sdf(half, p):
  """Signed distance (m) of points ``p`` (..., 3) in a box's frame to a box of half extents
  ``half`` (3,) (an array: boxes of a hand's model)."""
  q = jnp.abs(p) - half
  o = jnp.maximum(q, 0.0)
  tiny = 1e-30
  outside = jnp.sqrt(o[..., 0] ** 2 + o[..., 1] ** 2 + o[..., 2] ** 2 + tiny) - math.sqrt(tiny)
  return outside + jnp.minimum(jnp.maximum(q[..., 0], jnp.maximum(q[..., 1], q[..., 2])), 0.0)


def surface_normal(shape: Shape, p) -> np.ndarray:
  """Outward unit normal(s) (..., 3) at object-frame surface points ``p`` (..., 3), float64.

  Sphere: ``p / |p|``. Box: the axis of the face the point lies on (the coordinate with the largest
  ``|p_k| / h_k``). Cylinder: ``(x, y, 0) / r`` on the side, ``(0, 0, sign z)`` on a cap (whichever
  of ``|p_xy| / r`` and ``|z| / h`` is larger). On an edge or corner the choice is one of the
  adjacent faces (a contact there has no unique normal).
  """
  p = np.asarray(p, np.float64)
  if shape.kind == "sphere":
    return p / np.linalg.norm(p, axis=-1, keepdims=True)
  if shape.kind == "box":
    rel = np.abs(p) / np.asarray(shape.size)
    k = np.argmax(rel, axis=-1)
    n = np.zeros_like(p)
    np.put_along_axis(n, k[..., None], np.take_along_axis(np.sign(p), k[..., None], -1), -1)
    return n
  if shape.kind == "cylinder":
    r, h = shape.size
    rho = np.linalg.norm(p[..., :2], axis=-1)
    side = rho / r >= np.abs(p[..., 2]) / h
    radial = np.concatenate([p[..., :2] / np.maximum(rho, 1e-300)[..., None],
                             np.zeros_like(p[..., :1])], axis=-1)
    cap = np.zeros_like(p)
    cap[..., 2] = np.where(p[..., 2] >= 0, 1.0, -1.0)
    return np.where(side[..., None], radial, cap)
  raise FtmError(f"unknown object {shape.kind!r}", field="object")


def inertia(shape: Shape, mass: float) -> np.ndarray:
  """Principal moments of inertia (3,) (kg m^2) of the homogeneous solid about its centre, axes
  along the object frame's: sphere ``2/5 m r^2``; box ``m/3 (h_y^2 + h_z^2)`` etc. (half extents);
  cylinder ``m/12 (3 r^2 + 4 h^2)`` about x and y, ``m r^2 / 2`` about its axis."""
  if shape.kind == "sphere":
    return np.full(3, 0.4 * mass * shape.size[0] ** 2)
  if shape.kind == "box":
    hx, hy, hz = shape.size
    return mass / 3.0 * np.array([hy * hy + hz * hz, hx * hx + hz * hz, hx * hx + hy * hy])
  r, h = shape.size
  side = mass / 12.0 * (3.0 * r * r + 4.0 * h * h)
  return np.array([side, side, 0.5 * mass * r * r])


def mujoco_geom(shape: Shape) -> tuple[str, list]:
  """MuJoCo's geom type name and its 3-vector ``size`` for the shape (sphere ``[r, 0, 0]``, box the
  half extents, cylinder ``[r, h, 0]``)."""
  size = list(shape.size) + [0.0] * (3 - len(shape.size))
  return MUJOCO_TYPES[shape.kind], size


def _spread(n: int, spacing: float) -> np.ndarray:
  """Offsets of n points in a row, ``spacing`` apart, centred on 0."""
  return (np.arange(n) - (n - 1) / 2.0) * spacing


def box_layout(half_extents, num_fingers: int, finger_spacing: float = 0.022):
  """Contacts and outward normals of an opposition grasp on a box: the first finger (the thumb) at the
  centre of the +x face, the others side by side on the -x face, ``finger_spacing`` apart along y
  (centred; the second finger on the +y side).

  Returns:
    ``(contacts (n, 3), normals (n, 3))`` in the object frame.

  Raises:
    FtmError: the fingers do not fit on the face (``(n - 2) / 2 * spacing`` > ``h_y``).
  """
  hx, hy, _ = (float(v) for v in half_extents)
  n = int(num_fingers)
  ys = -_spread(n - 1, finger_spacing) if n > 1 else np.zeros(0)
  if n > 1 and np.max(np.abs(ys)) >= hy:
    raise FtmError(f"{n - 1} fingers {1000 * finger_spacing:g} mm apart do not fit on a face "
                   f"{2000 * hy:g} mm wide", field="size")
  contacts = [[hx, 0.0, 0.0]] + [[-hx, y, 0.0] for y in ys]
  normals = [[1.0, 0.0, 0.0]] + [[-1.0, 0.0, 0.0]] * (n - 1)
  return np.asarray(contacts), np.asarray(normals)


def cylinder_layout(radius: float, half_height: float, num_fingers: int,
                    finger_spacing: float = 0.022):
  """Contacts and outward normals of an opposition grasp around a cylinder's side: the first finger
  (the thumb) at ``(r, 0, 0)``, the others at ``(-r, 0, z_k)``, side by side along the axis,
  ``finger_spacing`` apart (centred; the second finger at the top).

  Returns:
    ``(contacts (n, 3), normals (n, 3))`` in the object frame.

  Raises:
    FtmError: the fingers do not fit along the side.
  """
  r, h = float(radius), float(half_height)
  n = int(num_fingers)
  zs = -_spread(n - 1, finger_spacing) if n > 1 else np.zeros(0)
  if n > 1 and np.max(np.abs(zs)) >= h:
    raise FtmError(f"{n - 1} fingers {1000 * finger_spacing:g} mm apart do not fit along a side "
                   f"{2000 * h:g} mm long", field="size")
  contacts = [[r, 0.0, 0.0]] + [[-r, 0.0, z] for z in zs]
  normals = [[1.0, 0.0, 0.0]] + [[-1.0, 0.0, 0.0]] * (n - 1)
  return np.asarray(contacts), np.asarray(normals)
