"""Per-voxel selection: each voxel keeps its best candidate configuration (paper Sec. III-E).

FtM = JLI * (R / R_max) * FI with R_max the largest R over all of the finger's candidates (eq. 20);
since R_max is common to the finger, ranking by ``JLI * R * FI`` (:meth:`Assessment.score`) selects
the same candidate before R_max is known. Ties go to the earliest candidate, across chunks and
across devices, so a map does not depend on how its candidates are split.

References:
  Li et al. 2024, Sec. III-E, eq. 20.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.metrics import composite, dynamic


class VoxelState(NamedTuple):
  """Running per-voxel best candidate of one finger (flat over the grid).

  Attributes:
    score: (V,) ``JLI * R * FI`` of the best candidate, -1 where none yet.
    q: (V, m) its configuration.
    fi: (V,) its Force Index.
    radius: (V,) its ``R(P_acc)``.
    jli: (V,) its JLI.
    peak_forces: (V, r) its peak forces.
    counts: (V,) int32 candidates whose tip fell in the voxel.
    r_max: () largest R over all candidates.
    outside: () int32 candidates whose tip fell outside the grid.
    evaluated: () int32 candidates whose metrics were computed in full (all of them unless
      :mod:`ftm_jax.maps.pruning` skipped some).
  """
  score: jnp.ndarray
  q: jnp.ndarray
  fi: jnp.ndarray
  radius: jnp.ndarray
  jli: jnp.ndarray
  peak_forces: jnp.ndarray
  counts: jnp.ndarray
  r_max: jnp.ndarray
  outside: jnp.ndarray
  evaluated: jnp.ndarray


def init_state(size: int, m: int, r: int, dtype) -> VoxelState:
  """The empty state of a grid of ``size`` voxels, m joints, r directions."""
  z = lambda *s: jnp.zeros((size, *s), dtype)
  return VoxelState(jnp.full((size,), -1.0, dtype), z(m), z(), z(), z(), z(r),
                    jnp.zeros((size,), jnp.int32), jnp.zeros((), dtype), jnp.zeros((), jnp.int32),
                    jnp.zeros((), jnp.int32))


def update_state(state: VoxelState, flat, valid, q, a: composite.Assessment, *,
                 count: bool = True) -> VoxelState:
  """Fold a chunk of B candidates into the per-voxel best (ties: the earliest candidate).

  The winners are scattered into the carried state (O(B) per field); the only per-chunk O(V) work is
  one integer buffer for the tie-break. Folding the candidates of a chunk in several consecutive
  parts, in order, gives the same state.

  Args:
    state: the running state.
    flat: (B,) flat voxel index of each candidate's tip.
    valid: (B,) candidates to fold in (tip on the grid, and any other condition of the caller).
    q: (B, m) configurations.
    a: their :class:`~ftm_jax.metrics.composite.Assessment` (leading batch B).
    count: add the valid candidates to ``counts`` (False: the caller counts them with
      :func:`count_candidates`, e.g. when only some of them are folded in).

  Returns:
    The new state (``r_max`` and ``outside`` unchanged: see :func:`account`).
  """
  v = state.score.shape[0]
  b = flat.shape[0]
  score = jnp.where(valid, a.score(), -1.0)
  seg = jnp.where(valid, flat, v)  # invalid candidates index past the end: dropped by the scatters
  at = jnp.minimum(seg, v - 1)
  new_score = state.score.at[seg].max(score, mode="drop")
  # candidates that beat the voxel's previous best and equal its new best ...
  top = valid & (score > state.score[at]) & (score == new_score[at])
  # ... of which the earliest wins, as across chunks (strict improvement), so the result does not
  # depend on how candidates are split into chunks or over devices
  order = jnp.arange(b)
  win = jnp.full((v,), b, order.dtype).at[seg].min(jnp.where(top, order, b), mode="drop")
  winner = top & (win[at] == order)
  put = jnp.where(winner, seg, v)  # at most one winner per voxel

  def take(old, new):
    return old.at[put].set(new.astype(old.dtype), mode="drop")

  return VoxelState(
      score=new_score, q=take(state.q, q), fi=take(state.fi, a.fi),
      radius=take(state.radius, a.radius), jli=take(state.jli, a.jli),
      peak_forces=take(state.peak_forces, a.peak_forces),
      counts=count_candidates(state, flat, valid).counts if count else state.counts,
      r_max=state.r_max, outside=state.outside, evaluated=state.evaluated)


def count_candidates(state: VoxelState, flat, valid) -> VoxelState:
  """Add the ``valid`` candidates (B,) to the ``counts`` of their voxels ``flat`` (B,)."""
  seg = jnp.where(valid, flat, state.counts.shape[0])
  return state._replace(
      counts=state.counts.at[seg].add(valid.astype(state.counts.dtype), mode="drop"))


def account(state: VoxelState, radius, counted, missed, evaluated=0) -> VoxelState:
  """``R_max`` over the ``counted`` candidates' radii, the count of ``missed`` ones (tips off the
  grid, or IK that did not end in its voxel), and ``evaluated`` more candidates evaluated in full."""
  return state._replace(
      r_max=jnp.maximum(state.r_max, jnp.max(jnp.where(counted, radius, 0.0))),
      outside=state.outside + jnp.sum(missed, dtype=jnp.int32),
      evaluated=state.evaluated + jnp.asarray(evaluated, jnp.int32))


def combine_states(st: VoxelState, axis: str) -> VoxelState:
  """Merge per-device states inside ``shard_map``: per voxel the best score wins, ties to the lowest
  device index (which holds the earliest candidates); counts and ``outside`` add, R_max is the max.
  The winner's fields are copied exactly (a sum with zeros), so N devices give the 1-device map."""
  best = jax.lax.pmax(st.score, axis)
  me = jax.lax.axis_index(axis)
  owner = jax.lax.pmin(jnp.where(st.score == best, me, jnp.iinfo(jnp.int32).max), axis)
  mine = me == owner

  def pick(x):
    mask = mine.reshape(mine.shape + (1,) * (x.ndim - 1))
    return jax.lax.psum(jnp.where(mask, x, jnp.zeros_like(x)), axis)

  return VoxelState(score=best, q=pick(st.q), fi=pick(st.fi), radius=pick(st.radius),
                    jli=pick(st.jli), peak_forces=pick(st.peak_forces),
                    counts=jax.lax.psum(st.counts, axis), r_max=jax.lax.pmax(st.r_max, axis),
                    outside=jax.lax.psum(st.outside, axis),
                    evaluated=jax.lax.psum(st.evaluated, axis))


def replicate(tree, devices):
  """Every array of ``tree`` replicated over a 1-D mesh of ``devices``, which may span several
  processes: each array goes through the host (a committed array cannot move to another process's
  device) and each process places its own copy on its devices, so every process must hold the same
  values (the builders' inputs are deterministic). (``jax.device_put`` would compare the copies
  across processes, and fails on arrays holding NaN, as MJX models do.)

  Args:
    tree: a pytree of arrays (PRNG keys included) and static leaves.
    devices: the devices, e.g. ``jax.devices()``.

  Returns:
    The tree with each array a global, fully replicated ``jax.Array``.
  """
  from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
  sharding = NamedSharding(Mesh(np.asarray(devices), ("d",)), P())

  def put(x):
    if isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
      return jax.random.wrap_key_data(put(jax.random.key_data(x)), impl=jax.random.key_impl(x))
    if isinstance(x, (jax.Array, np.ndarray, np.generic)):
      host = np.asarray(x)
      return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])
    return x
  return jax.tree.map(put, tree)


def run_chunks(make_body, env, states, n_chunks: int, devices=None, *, remat: bool = False,
               extra=()):
  """``lax.scan`` of ``make_body(*env)`` over chunk indices 0..n_chunks-1, on one device or split
  into contiguous blocks over ``devices`` with ``shard_map`` and merged by :func:`combine_states`.

  Args:
    make_body: ``make_body(*env) -> body((states, extra), chunk_index) -> ((states, extra), None)``.
    env: tuple of arrays/pytrees the body needs (replicated on every device).
    states: initial per-finger states (a tuple of :class:`VoxelState`).
    n_chunks: number of chunks.
    devices: None or a list of devices; more than one shards the chunks over a 1-D mesh.
    remat: recompute each chunk in the backward pass (``jax.checkpoint``): the gradient's memory is
      then that of one chunk, not of every candidate.
    extra: any other carry of the body (per device; not returned).

  Returns:
    The final states (replicated).
  """
  def scan(env, states, extra, ids):
    body = make_body(*env)
    (out, _), _ = jax.lax.scan(jax.checkpoint(body) if remat else body, (states, extra), ids)
    return out

  if not devices or len(devices) == 1:
    return scan(env, states, extra, jnp.arange(n_chunks))
  from jax.sharding import Mesh, PartitionSpec as P
  nd = len(devices)
  per = math.ceil(n_chunks / nd)
  ids = jnp.arange(nd * per).reshape(nd, per)  # device d: chunks d*per .. (d+1)*per-1
  mesh = Mesh(np.asarray(devices), ("d",))

  def local(env, states, extra, ids):
    return tuple(combine_states(st, "d") for st in scan(env, states, extra, ids[0]))

  fn = jax.shard_map(local, mesh=mesh, in_specs=(P(), P(), P(), P("d")), out_specs=P(),
                     check_vma=False)
  return fn(env, states, extra, ids)


def finish(state: VoxelState, r_ref):
  """Normalise the DMI by R_max (or by ``r_ref`` where it is > 0) and form FtM (eq. 24); unreachable
  voxels get 0.

  Returns:
    ``(reachable (V,), dmi (V,), ftm (V,))``.
  """
  reach = state.counts > 0
  r_max = jnp.where(r_ref > 0, r_ref, state.r_max)
  dmi = jnp.where(reach, dynamic.dynamic_manipulability_index(state.radius, r_max), 0.0)
  return reach, dmi, composite.fingertip_manipulability(state.fi, dmi, state.jli)
