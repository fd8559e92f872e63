"""What the grasp objective reads of the fingers' maps: FtM, the distance to the reachable set and
reachability on one padded grid per problem, and sites to draw starts from; with the hand, what each
voxel's stored pose means for the wrench quality and for collisions.

``dist`` is the distance from a contact to the finger's nearest reachable voxel centre (an exact
Euclidean distance transform of the map, interpolated, and extended linearly beyond the grid), 0
inside the reachable set. The fields of a set of maps are built once and kept in
:mod:`ftm_jax.cache` under a digest of the maps' arrays.

:class:`HandFields` (:func:`hand_fields_for`) holds, for every reachable voxel of every grasping
finger, at the voxel's stored configuration ``q`` (paper Sec. III-E): the fingertip force zonotope
``J^{+T} P_tau`` (from the Jacobian by MuJoCo's C API, :func:`ftm_jax.hand.mujoco_c.jacobians_at`,
and :func:`ftm_jax.grasp.wrench.fingertip_polytope`) and the segment ends of the finger's link
capsules (:func:`ftm_jax.hand.links.capsules_at`); plus the static capsules (palm, other fingers at
the reference configuration). The objective reads the row of the voxel that holds the contact.

References:
  Felzenszwalb, Huttenlocher, "Distance transforms of sampled functions", Theory of Computing 8,
  2012 (separable squared distance transform).
"""

from __future__ import annotations

import hashlib
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

import jax

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.grasp import collision as gc
from ftm_jax.grasp import wrench as gw
from ftm_jax.grasp.problem import GraspProblem
from ftm_jax.hand import links
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import jacobians_at, mj_data_at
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


# ------------------------------------------------------------------------------- per-voxel poses

class HandFields(NamedTuple):
  """Per reachable voxel of each grasping finger (stacked over fingers; a jit argument): what its
  stored pose gives the wrench quality and the collision penalties.

  Attributes:
    row: (n_f, nx, ny, nz) int32: the voxel's row in the arrays below, -1 where unreachable (padded
      like :attr:`GraspFields.grid`).
    centre: (n_f, V, 3) the fingertip force zonotope's centre ``J^{+T} (C mid)`` (N).
    generators: (n_f, V, 3, n) its generators (merged parallel ones; zero columns pad).
    ok: (n_f, V) bool: the Jacobian is regular (else the finger applies no force).
    ends: (n_f, V, K, 2, 3) the finger's link capsules' segment ends (hand frame, m).
    radius: (n_f, K) capsule radii (m; 0 on padding).
    valid: (n_f, K) bool: a real capsule (not padding).
    tip: (n_f, K) bool: the capsule is on the fingertip body.
    allowance: (n_f,) depth of the fingertip point inside its own fingertip-body capsules (m).
    static_ends: (S, 2, 3) static capsules (palm and the other fingers at ``qpos0``).
    static_radius: (S,) their radii.
    static_pair: (n_f, K, S) bool: capsule pairs to test (MuJoCo's parent/child filter applied,
      and pairs that already overlap at the reference configuration, a model's designed overlaps,
      left out).
    box_centre: (B, 3) static boxes' centres (hand frame).
    box_rot: (B, 3, 3) their axes (columns).
    box_half: (B, 3) their half extents.
    box_pair: (n_f, K, B) bool: link-box pairs to test (the same filters).
    finger_pair: (n_f, n_f, K, K) bool: link pairs of two fingers to test (pairs overlapping at
      the reference configuration left out).
    tips: (n_f, V, 3) the fingertip at each voxel's stored pose (hand frame, m).
    base: (n_f, 3) each finger's first joint position (hand frame, m).
  """
  row: jnp.ndarray
  centre: jnp.ndarray
  generators: jnp.ndarray
  ok: jnp.ndarray
  ends: jnp.ndarray
  radius: jnp.ndarray
  valid: jnp.ndarray
  tip: jnp.ndarray
  allowance: jnp.ndarray
  static_ends: jnp.ndarray
  static_radius: jnp.ndarray
  static_pair: jnp.ndarray
  box_centre: jnp.ndarray
  box_rot: jnp.ndarray
  box_half: jnp.ndarray
  box_pair: jnp.ndarray
  finger_pair: jnp.ndarray
  tips: jnp.ndarray
  base: jnp.ndarray


def _q_digest(m: FtmMap) -> str:
  h = hashlib.sha256(digest(m).encode())
  h.update(np.ascontiguousarray(np.asarray(m.q, np.float64)).tobytes())
  return h.hexdigest()


def hand_fields_for(hand: Hand, maps, problem: GraspProblem, dtype=None) -> HandFields:
  """The :class:`HandFields` of the problem's fingers (``problem.fingers`` order), built once per
  hand, set of maps (by content, stored poses included) and dtype, and kept in :mod:`ftm_jax.cache`.

  Raises:
    FtmError: a finger has no map, or no collision geom.
  """
  dtype = dtype or jnp.result_type(float)
  if isinstance(maps, FtmMap):
    maps = {maps.finger: maps}
  missing = [f for f in problem.fingers if f not in maps]
  if missing:
    raise FtmError(f"no map for finger(s) {missing}", field="fingers")
  ms = [maps[f] for f in problem.fingers]
  key = ("grasp.hand_fields", hand.fingerprint, tuple(problem.fingers),
         tuple(_q_digest(m) for m in ms), str(dtype))
  return cache.program(key, lambda: _build_hand_fields(hand, ms, problem.fingers, dtype))


def _build_hand_fields(hand: Hand, ms, names, dtype) -> HandFields:
  shape = tuple(int(v) for v in np.max([m.shape for m in ms], axis=0))
  v_max = max(m.num_reachable for m in ms)
  caps = [links.finger_capsules(hand, n) for n in names]
  k_max = max(c.count for c in caps)
  static, boxes = links.static_geoms(hand, names)
  s_ends = links.capsule_endpoints(hand, static).reshape(-1, 2, 3)
  b_centre, b_rot = links.box_poses(hand, boxes)
  q0 = {n: hand.qpos0[hand.finger(n).qpos_adr] for n in names}
  ref = [np.pad(links.capsule_endpoints(hand, c, q0), ((0, k_max - c.count), (0, 0), (0, 0)))
         for c in caps]                                                       # (K, 2, 3) at qpos0
  polys, rows, ends, radius, valid, tip, allow, pairs, bpairs = [], [], [], [], [], [], [], [], []
  tip_pos, bases = [], []
  ref_data = mj_data_at(hand, {})
  for f_i, (n, m, cap) in enumerate(zip(names, ms, caps)):
    spec = hand.finger(n).spec
    idx = np.argwhere(m.reachable)
    grid = -np.ones(shape, np.int32)
    grid[tuple(idx.T)] = np.arange(len(idx), dtype=np.int32)
    rows.append(grid)
    q = np.asarray(m.q, np.float64)[m.reachable]
    tips_n, jac = jacobians_at(hand, n, q)
    tip_pos.append(tips_n)
    first = links.finger_bodies(hand, n)[0]
    bases.append((ref_data.xpos[first] - np.asarray(hand.frame_origin))
                 @ np.asarray(hand.frame_rotation))
    tc, tg = gw.torque_zonotope(spec.coupling, spec.f_min, spec.f_max)
    with jax.ensure_compile_time_eval():
      poly = jax.vmap(lambda j: gw.fingertip_polytope(j, jnp.asarray(tc, j.dtype),
                                                      jnp.asarray(tg, j.dtype)))(
          jnp.asarray(jac, dtype))
      zono = jax.vmap(gw.force_zonotope)(poly)
    polys.append((np.asarray(zono.center), np.asarray(zono.generators), np.asarray(poly.ok)))
    e = links.capsules_at(hand, n, cap, q)                                     # (V, K, 2, 3)
    pad_k = k_max - cap.count
    ends.append(np.pad(e, ((0, 0), (0, pad_k), (0, 0), (0, 0))))
    radius.append(np.pad(cap.radius, (0, pad_k)))
    valid.append(np.pad(np.ones(cap.count, bool), (0, pad_k)))
    tip.append(np.pad(cap.tip, (0, pad_k)))
    allow.append(links.tip_depth(hand, n, cap))
    with jax.ensure_compile_time_eval():
      d_ref = np.asarray(gc.pair_depth(jnp.asarray(ref[f_i][:cap.count]), jnp.asarray(cap.radius),
                                       jnp.asarray(s_ends), jnp.asarray(static.radius)))
      b_ref = np.asarray(gc.box_depth(jnp.asarray(ref[f_i][:cap.count]), jnp.asarray(cap.radius),
                                      jnp.asarray(b_centre), jnp.asarray(b_rot),
                                      jnp.asarray(boxes.half)))
    pair = np.zeros((k_max, static.count), bool)
    bpair = np.zeros((k_max, boxes.count), bool)
    for a in range(cap.count):
      for b in range(static.count):
        pair[a, b] = (not links.skip_pair(hand.mj_model, int(cap.body[a]), int(static.body[b]))
                      and d_ref[a, b] < 0)
      for b in range(boxes.count):
        bpair[a, b] = (not links.skip_pair(hand.mj_model, int(cap.body[a]), int(boxes.body[b]))
                       and b_ref[a, b] < 0)
    pairs.append(pair)
    bpairs.append(bpair)
  n_f = len(names)
  fpair = np.zeros((n_f, n_f, k_max, k_max), bool)
  for i in range(n_f):
    for j in range(i + 1, n_f):
      with jax.ensure_compile_time_eval():
        d = np.asarray(gc.pair_depth(jnp.asarray(ref[i]), jnp.asarray(radius[i]),
                                     jnp.asarray(ref[j]), jnp.asarray(radius[j])))
      fpair[i, j] = (d < 0) & valid[i][:, None] & valid[j][None, :]
  n_max = max(p[1].shape[-1] for p in polys)
  pad_v = lambda x: np.concatenate([x, np.repeat(x[:1], v_max - len(x), axis=0)])
  centre = np.stack([pad_v(p[0]) for p in polys])
  gens = np.stack([pad_v(np.pad(p[1], ((0, 0), (0, 0), (0, n_max - p[1].shape[-1]))))
                   for p in polys])
  ok = np.stack([pad_v(p[2]) for p in polys])
  arr = lambda x: jnp.asarray(np.asarray(x), dtype)
  return HandFields(jnp.asarray(np.stack(rows)), arr(centre), arr(gens), jnp.asarray(ok),
                    arr(np.stack([pad_v(e) for e in ends])), arr(radius),
                    jnp.asarray(np.stack(valid)), jnp.asarray(np.stack(tip)), arr(allow),
                    arr(s_ends), arr(static.radius), jnp.asarray(np.stack(pairs)),
                    arr(b_centre), arr(b_rot), arr(boxes.half), jnp.asarray(np.stack(bpairs)),
                    jnp.asarray(fpair), arr(np.stack([pad_v(t) for t in tip_pos])), arr(bases))


def voxel_rows(hand_fields: HandFields, fields: GraspFields, points):
  """Each finger's row (n_f,) int32 in :class:`HandFields` for its contact (n_f, 3), and whether the
  contact's voxel is reachable (the voxel :func:`interpolate` calls the contact's)."""
  def one(row, shape, origin, h, p):
    hi = origin + h * (shape - 1).astype(p.dtype)
    node = jnp.clip(voxel_ijk(jnp.clip(p, origin, hi), origin, h), 0, shape - 1)
    r = row[node[0], node[1], node[2]]
    return jnp.maximum(r, 0), r >= 0
  return jax.vmap(one)(hand_fields.row, fields.shape, fields.origin, fields.voxel_size, points)
