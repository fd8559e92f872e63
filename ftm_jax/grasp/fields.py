"""What the grasp objective reads of the fingers' maps: FtM, the distance to the reachable set and
reachability on one padded grid per problem, and sites to draw starts from.

``dist`` is the distance from a contact to the finger's nearest reachable voxel centre (an exact
Euclidean distance transform of the map, interpolated, and extended linearly beyond the grid), 0
inside the reachable set. The fields of a set of maps are built once and kept in
:mod:`ftm_jax.cache` under a digest of the maps' arrays.

References:
  Felzenszwalb, Huttenlocher, "Distance transforms of sampled functions", Theory of Computing 8,
  2012 (separable squared distance transform).
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.grasp.problem import GraspProblem
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.maps.grid import trilinear, voxel_ijk

#: ``floor_i = FLOOR * max FtM_i``: the smooth floor under the log objective.
FLOOR = 1e-3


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


def interpolate(grid, shape, origin, voxel_size, p):
  """Trilinear FtM, distance to the reachable set, and nearest-voxel reachability at a point.

  The same interpolation as :meth:`ftm_jax.maps.FtmMap.query` (unreachable voxels count as FtM 0)
  for points on the map's grid (:func:`ftm_jax.maps.grid.trilinear`). Off the grid FtM is 0, the
  distance is the one at the nearest grid point plus the distance to it, and the point is not
  reachable.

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
  ftm_i, dist_i, _ = trilinear(grid, origin, voxel_size, inner)
  on_grid = (off_grid[0] == 0) & (off_grid[1] == 0) & (off_grid[2] == 0)
  node = jnp.clip(voxel_ijk(inner, origin, voxel_size), 0, shape - 1)
  reach = on_grid & (grid[node[0], node[1], node[2], 2] > 0.5)
  off = off_grid[0] * off_grid[0] + off_grid[1] * off_grid[1] + off_grid[2] * off_grid[2]
  dist = dist_i + jnp.sqrt(off + 1e-20) - 1e-10
  return jnp.where(on_grid, ftm_i, 0.0), dist, reach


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
  """(shape..., 3) FtM / distance / reachable of a map, padded at the high ends."""
  shape = tuple(int(s) for s in shape)
  reach = np.zeros(shape, bool)
  ftm = np.zeros(shape)
  sl = tuple(slice(0, s) for s in m.shape)
  reach[sl] = np.asarray(m.reachable, bool)
  ftm[sl] = np.where(m.reachable, np.asarray(m.ftm, np.float64), 0.0)
  dist = distance_transform(reach, m.voxel_size)
  return np.stack([ftm, dist, reach.astype(np.float64)], axis=-1)


def digest(m: FtmMap) -> str:
  """SHA-256 of what the grasp fields read of a map (grid, reachability, FtM, FMV)."""
  h = hashlib.sha256()
  for x in (np.asarray(m.origin, np.float64), np.float64(m.voxel_size), np.asarray(m.shape),
            np.asarray(m.reachable, bool), np.asarray(m.ftm), np.asarray(m.directions)[0]):
    h.update(np.ascontiguousarray(x).tobytes())
  return h.hexdigest()


def fields_for(maps, problem: GraspProblem, dtype=None) -> GraspFields:
  """The :class:`GraspFields` of the problem's fingers, in ``problem.fingers`` order.

  Built once per set of maps (by content) and dtype, and kept in :mod:`ftm_jax.cache`.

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
  for m in ms:
    if m.num_reachable == 0:
      raise FtmError("the map has no reachable voxel", finger=m.finger, field="reachable")
    if min(m.shape) < 2:
      raise FtmError(f"the map's grid {m.shape} is too small to interpolate", finger=m.finger,
                     field="shape")
  key = ("grasp.fields", tuple(digest(m) for m in ms), str(dtype))
  return cache.program(key, lambda: _build_fields(ms, dtype))


def _build_fields(ms, dtype) -> GraspFields:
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
  return GraspFields(arr(grids), jnp.asarray([m.shape for m in ms], jnp.int32),
                     arr([m.origin for m in ms]), arr([m.voxel_size for m in ms]), arr(fmvs),
                     arr(floors), arr(sites), arr(cdfs))
