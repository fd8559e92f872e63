"""The voxel grid of a map: voxel indices, voxel centres, and trilinear interpolation over it.

Voxel ``(i, j, k)`` is the cube of side ``voxel_size`` centred at ``origin + voxel_size * (i, j, k)``
in the hand frame; a point belongs to the voxel ``rint((x - origin) / voxel_size)``. Grids lie on the
global lattice ``voxel_size * Z^3`` (:func:`make_grid`), so maps of one finger at one voxel size
share voxel centres. Flat voxel indices are C order over ``shape``.

Every function that places points in voxels or interpolates between them is here, so that the map
builder, pose lookup, refinement, design scores and grasp search agree voxel for voxel.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

#: The 8 corners of an interpolation cell, as (8, 3) offsets (bit 2: x, bit 1: y, bit 0: z).
CORNERS = np.array([[(c >> 2) & 1, (c >> 1) & 1, c & 1] for c in range(8)], np.int32)


class Grid(NamedTuple):
  """A voxel grid.

  Attributes:
    origin: (3,) centre of voxel (0, 0, 0), hand frame (m).
    voxel_size: voxel edge (m).
    shape: (nx, ny, nz).
  """
  origin: np.ndarray
  voxel_size: float
  shape: tuple[int, int, int]

  @property
  def size(self) -> int:
    return int(np.prod(self.shape))

  def centers(self) -> np.ndarray:
    """(nx, ny, nz, 3) voxel centres in the hand frame."""
    idx = np.stack(np.meshgrid(*[np.arange(s) for s in self.shape], indexing="ij"), axis=-1)
    return np.asarray(self.origin, np.float64) + self.voxel_size * idx

  def flat_centers(self) -> np.ndarray:
    """(V, 3) voxel centres, flattened in C order (the maps' voxel order)."""
    return self.centers().reshape(-1, 3)

  def index_of(self, points) -> tuple[np.ndarray, np.ndarray]:
    """Integer voxel indices (..., 3) of points (..., 3) and whether each lies inside the grid."""
    idx = np.rint((np.asarray(points, np.float64) - np.asarray(self.origin, np.float64))
                  / self.voxel_size).astype(np.int64)
    return idx, np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)

  def flat_index_of(self, points) -> tuple[np.ndarray, np.ndarray]:
    """Flat voxel indices (...) of points (..., 3) (0 where outside) and whether each is inside."""
    idx, inside = self.index_of(points)
    safe = np.where(inside[..., None], idx, 0)
    return np.ravel_multi_index(tuple(np.moveaxis(safe, -1, 0)), self.shape), inside


def voxel_ijk(points, origin, voxel_size):
  """Integer voxel indices (..., 3) int32 of points (..., 3), in JAX (origin and size may be traced)."""
  return jnp.rint((points - origin) / voxel_size).astype(jnp.int32)


def voxel_index(points, origin, voxel_size, shape):
  """Flat voxel index (...) of points (..., 3) and whether each lies in the grid, in JAX.

  Args:
    points: (..., 3) points in the hand frame.
    origin: (3,) grid origin (may be traced).
    voxel_size: voxel edge (may be traced).
    shape: static (nx, ny, nz).

  Returns:
    ``(flat, inside)``: flat indices (0 where outside) and the bool mask.
  """
  idx = voxel_ijk(points, jnp.asarray(origin, points.dtype), jnp.asarray(voxel_size, points.dtype))
  inside = jnp.all((idx >= 0) & (idx < jnp.asarray(shape, jnp.int32)), axis=-1)
  flat = (idx[..., 0] * shape[1] + idx[..., 1]) * shape[2] + idx[..., 2]
  return jnp.where(inside, flat, 0), inside


def trilinear(values, origin, voxel_size, points, outside=0.0):
  """Trilinear interpolation of ``values`` (nx, ny, nz, *channels) at points (..., 3).

  Node (i, j, k) sits at ``origin + voxel_size * (i, j, k)``; nodes off the grid count as
  ``outside``. One gather of the 8 corners per point; differentiable in ``points`` (piecewise
  linear).

  Args:
    values: (nx, ny, nz) or (nx, ny, nz, c) node values.
    origin: (3,) grid origin.
    voxel_size: voxel edge.
    points: (..., 3) points.
    outside: value of off-grid nodes.

  Returns:
    (...) or (..., c) interpolated values.
  """
  values = jnp.asarray(values)
  points = jnp.asarray(points, values.dtype)
  shape = jnp.asarray(values.shape[:3], jnp.int32)
  x = (points - origin) / voxel_size
  base = jnp.floor(x)
  t = x - base
  idx = base.astype(jnp.int32)[..., None, :] + jnp.asarray(CORNERS)  # (..., 8, 3)
  ok = jnp.all((idx >= 0) & (idx < shape), axis=-1)  # (..., 8)
  safe = jnp.clip(idx, 0, shape - 1)
  vals = values[safe[..., 0], safe[..., 1], safe[..., 2]]  # (..., 8, *c)
  chan = values.ndim - 3
  vals = jnp.where(ok.reshape(ok.shape + (1,) * chan), vals, outside)
  f = jnp.where(jnp.asarray(CORNERS) == 1, t[..., None, :], 1.0 - t[..., None, :])  # (..., 8, 3)
  w = f[..., 0] * f[..., 1] * f[..., 2]
  terms = w.reshape(w.shape + (1,) * chan) * vals  # (..., 8, *c)
  ax = terms.ndim - 1 - chan  # the corner axis; summed as explicit adds in corner order (see
  out = jnp.take(terms, 0, axis=ax)  # ftm_jax.geometry.linalg.sum_leading on XLA:CPU's reduce)
  for c in range(1, 8):
    out = out + jnp.take(terms, c, axis=ax)
  return out


def make_grid(lo, hi, voxel_size: float, *, margin_voxels: int = 2,
              margin_fraction: float = 0.03) -> Grid:
  """A grid on the global lattice ``voxel_size * Z^3`` covering [lo, hi] plus a margin."""
  lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
  pad = margin_voxels * voxel_size + margin_fraction * (hi - lo)
  i0 = np.floor((lo - pad) / voxel_size).astype(int)
  i1 = np.ceil((hi + pad) / voxel_size).astype(int)
  return Grid(origin=i0 * voxel_size, voxel_size=float(voxel_size),
              shape=tuple(int(s) for s in (i1 - i0 + 1)))


def dilate(mask: np.ndarray) -> np.ndarray:
  """A voxel mask grown by its face neighbours (no wrap-around at the grid's faces)."""
  out = mask.copy()
  for ax in range(3):
    lo = tuple(slice(None, -1) if a == ax else slice(None) for a in range(3))
    hi = tuple(slice(1, None) if a == ax else slice(None) for a in range(3))
    out[hi] |= mask[lo]
    out[lo] |= mask[hi]
  return out
