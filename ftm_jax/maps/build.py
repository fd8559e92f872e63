"""Building FtM maps: candidate configurations -> kinematics -> metrics -> best pose per voxel.

``build_map`` runs one jit-compiled function from candidate generation to per-voxel selection for all
requested fingers at once (the fingers are independent chains, so one MJX pass over a whole-hand
configuration evaluates a candidate of every finger). Candidates are processed in chunks inside a
``lax.scan``, so peak memory is set by ``chunk_size``, not by the number of candidates.

Per voxel the candidate with the greatest FtM is kept. FtM = JLI * (R / R_max) * FI with R_max the
largest R over all of the finger's candidates (eq. 20); since R_max is common to the finger, ranking by
``JLI * R * FI`` selects the same candidate before R_max is known.

References:
  Li et al. 2024, Sec. III-E (voxelized assessment with random nullspace IK solutions per voxel).
"""

from __future__ import annotations

import hashlib
import math
import time
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.hand.kinematics import _index, kinematics_from_qpos
from ftm_jax.hand.model import Hand
from ftm_jax.maps import sampling
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.metrics import composite

METHODS = ("sample", "ik")


class Grid(NamedTuple):
  """A voxel grid: voxel (i,j,k) centred at ``origin + voxel_size * (i,j,k)``; ``shape`` static."""
  origin: np.ndarray
  voxel_size: float
  shape: tuple[int, int, int]

  @property
  def size(self) -> int:
    return int(np.prod(self.shape))


class VoxelState(NamedTuple):
  """Running per-voxel best candidate of one finger (flat over the grid)."""
  score: jnp.ndarray      # (V,) JLI * R * FI of the best candidate, -1 where none yet
  q: jnp.ndarray          # (V, m)
  fi: jnp.ndarray         # (V,)
  radius: jnp.ndarray     # (V,)
  jli: jnp.ndarray        # (V,)
  peak_forces: jnp.ndarray  # (V, r)
  counts: jnp.ndarray     # (V,) int32
  r_max: jnp.ndarray      # () largest R over all candidates
  outside: jnp.ndarray    # () int32 candidates whose tip fell outside the grid


def init_state(grid: Grid, m: int, r: int, dtype) -> VoxelState:
  v = grid.size
  z = lambda *s: jnp.zeros((v, *s), dtype)
  return VoxelState(jnp.full((v,), -1.0, dtype), z(m), z(), z(), z(), z(r),
                    jnp.zeros((v,), jnp.int32), jnp.zeros((), dtype), jnp.zeros((), jnp.int32))


def voxel_index(grid: Grid, tips):
  """Flat voxel index (B,) of tips (B, 3) and whether each lies in the grid."""
  idx = jnp.rint((tips - jnp.asarray(grid.origin, tips.dtype)) / grid.voxel_size).astype(jnp.int32)
  shape = jnp.asarray(grid.shape, jnp.int32)
  inside = jnp.all((idx >= 0) & (idx < shape), axis=-1)
  flat = (idx[:, 0] * grid.shape[1] + idx[:, 1]) * grid.shape[2] + idx[:, 2]
  return jnp.where(inside, flat, 0), inside


def update_state(state: VoxelState, flat, valid, q, a: composite.Assessment) -> VoxelState:
  """Fold a chunk of B candidates into the per-voxel best (ties: the earliest candidate).

  The winners are scattered into the carried state (O(B) per field); the only per-chunk O(V) work is
  one integer buffer for the tie-break.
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
      counts=state.counts.at[seg].add(valid.astype(state.counts.dtype), mode="drop"),
      r_max=state.r_max, outside=state.outside)


class _Problem(NamedTuple):
  names: tuple[str, ...]
  index: tuple          # per-finger static kinematics indices
  dims: tuple[int, ...]  # joints per finger


def _problem(hand: Hand, names) -> _Problem:
  fingers = [hand.finger(n) for n in names]
  return _Problem(tuple(names), tuple(_index(f) for f in fingers),
                  tuple(f.num_joints for f in fingers))


def evaluate(hand: Hand, prob: _Problem, mx, specs, qs, *, model: str, gravity: bool):
  """Tips and assessments of a batch of whole-hand candidates (one configuration per finger each).

  Kinematics are vmapped over the batch; the metrics run in the trailing-batch layout
  (:func:`ftm_jax.metrics.assess_batch`).

  Args:
    hand: the hand (for qpos0 and the frame).
    prob: static finger indices.
    mx: MJX model.
    specs: tuple of FingerSpec (traced: design gradients flow through them).
    qs: tuple of (B, m_f) configurations.
    model: fingertip force model.
    gravity: include the gravity torque bias.

  Returns:
    tuple of ``(tips (B, 3), Assessment with leading batch)`` per finger.
  """
  def kin(*q):
    return kinematics_from_qpos(mx, _qpos(hand, prob, mx, q), prob.index, hand.frame_rotation,
                                hand.frame_origin, mass=True, gravity=gravity)
  kins = jax.vmap(kin)(*qs)
  out = []
  for spec, q, k in zip(specs, qs, kins):
    a = composite.assess_batch(spec, k.jac, k.mass, q, bias=k.gravity if gravity else None,
                               model=model)
    out.append((k.tip, a))
  return tuple(out)


def _split(u, dims):
  parts, start = [], 0
  for m in dims:
    parts.append(u[..., start:start + m])
    start += m
  return parts


def workspace_bounds(hand: Hand, names: Sequence[str], *, samples: int = 1 << 15, key=None):
  """Bounding boxes (lo, hi) of each finger's fingertip over quasi-random configurations."""
  prob = _problem(hand, names)
  key = jax.random.key(12345) if key is None else key
  cache = hand.__dict__.setdefault("_bounds_programs", {})
  ckey = (tuple(names), samples, str(hand.mjx_model.body_pos.dtype))
  if ckey not in cache:
    def tips(mx, specs, key):
      u = sampling.rd_points(key, 0, samples, sum(prob.dims), mx.body_pos.dtype)

      def one(ui):
        qs = [sampling.configurations(p, s.q_min, s.q_max)
              for p, s in zip(_split(ui, prob.dims), specs)]
        kins = kinematics_from_qpos(mx, _qpos(hand, prob, mx, qs), prob.index,
                                    hand.frame_rotation, hand.frame_origin, mass=False)
        return tuple(k.tip for k in kins)
      return tuple((jnp.min(t, axis=0), jnp.max(t, axis=0)) for t in jax.vmap(one)(u))
    cache[ckey] = jax.jit(tips)
  specs = tuple(hand.finger(n).spec for n in names)
  out = cache[ckey](hand.mjx_model, specs, key)
  out = jax.device_get(out)  # one transfer for every finger
  return {n: (np.asarray(lo), np.asarray(hi)) for n, (lo, hi) in zip(names, out)}


def make_grid(lo, hi, voxel_size: float, *, margin_voxels: int = 2, margin_fraction: float = 0.03):
  """A grid on the global lattice ``voxel_size * Z^3`` covering [lo, hi] plus a margin."""
  lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
  pad = margin_voxels * voxel_size + margin_fraction * (hi - lo)
  i0 = np.floor((lo - pad) / voxel_size).astype(int)
  i1 = np.ceil((hi + pad) / voxel_size).astype(int)
  return Grid(origin=i0 * voxel_size, voxel_size=float(voxel_size),
              shape=tuple(int(s) for s in (i1 - i0 + 1)))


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
                    outside=jax.lax.psum(st.outside, axis))


def run_chunks(make_body, env, states, n_chunks: int, devices=None):
  """``lax.scan`` of ``make_body(*env)`` over chunk indices 0..n_chunks-1, on one device or split
  into contiguous blocks over ``devices`` with ``shard_map`` and merged by :func:`combine_states`.

  Args:
    make_body: ``make_body(*env) -> body(states, chunk_index) -> (states, None)``.
    env: tuple of arrays/pytrees the body needs (replicated on every device).
    states: initial per-finger states (a tuple of :class:`VoxelState`).
    n_chunks: number of chunks.
    devices: None or a list of devices; more than one shards the chunks over a 1-D mesh.

  Returns:
    The final states (replicated).
  """
  if not devices or len(devices) == 1:
    out, _ = jax.lax.scan(make_body(*env), states, jnp.arange(n_chunks))
    return out
  from jax.sharding import Mesh, PartitionSpec as P
  nd = len(devices)
  per = math.ceil(n_chunks / nd)
  ids = jnp.arange(nd * per).reshape(nd, per)  # device d: chunks d*per .. (d+1)*per-1
  mesh = Mesh(np.asarray(devices), ("d",))

  def local(env, states, ids):
    out, _ = jax.lax.scan(make_body(*env), states, ids[0])
    return tuple(combine_states(st, "d") for st in out)

  fn = jax.shard_map(local, mesh=mesh, in_specs=(P(), P(), P("d")), out_specs=P(),
                     check_vma=False)
  return fn(env, states, ids)


def _finish(state: VoxelState, r_ref):
  """Normalise the DMI by R_max (or by ``r_ref`` where it is > 0) and form FtM (eq. 24); zero out
  unreachable voxels."""
  reach = state.counts > 0
  r_max = jnp.where(r_ref > 0, r_ref, state.r_max)
  dmi = jnp.where(r_max > 0, state.radius / jnp.where(r_max > 0, r_max, 1.0), 0.0)
  dmi = jnp.where(reach, dmi, 0.0)
  ftm = composite.fingertip_manipulability(state.fi, dmi, state.jli)
  return reach, dmi, ftm


def _sample_program(hand, prob, grids, *, candidates, chunk, model, gravity, progress,
                    devices=None):
  n_chunks = max(1, math.ceil(candidates / chunk))
  dim = sum(prob.dims)

  def run(mx, specs, key, r_refs):
    dtype = mx.body_pos.dtype
    states = tuple(init_state(g, m, np.shape(s.directions)[0], dtype)
                   for g, m, s in zip(grids, prob.dims, specs))

    def make_body(mx, specs, key):
      return lambda states, c: body(mx, specs, key, states, c)

    def body(mx, specs, key, states, c):
      u = sampling.rd_points(key, c * chunk, chunk, dim, dtype)
      valid_n = (c * chunk + jnp.arange(chunk)) < candidates
      qs = [jax.vmap(sampling.configurations, in_axes=(0, None, None))(p, s.q_min, s.q_max)
            for p, s in zip(_split(u, prob.dims), specs)]
      res = evaluate(hand, prob, mx, specs, qs, model=model, gravity=gravity)
      new = []
      for st, g, q, (tip, a) in zip(states, grids, qs, res):
        flat, inside = voxel_index(g, tip)
        st = st._replace(r_max=jnp.maximum(st.r_max, jnp.max(jnp.where(valid_n, a.radius, 0.0))),
                         outside=st.outside + jnp.sum(valid_n & ~inside))
        new.append(update_state(st, flat, inside & valid_n, q, a))
      if progress is not None:
        jax.debug.callback(progress, c + 1, n_chunks)
      return tuple(new), None

    states = run_chunks(make_body, (mx, specs, key), states, n_chunks, devices)
    return tuple((st, *_finish(st, r)) for st, r in zip(states, r_refs))

  return jax.jit(run), n_chunks * chunk


def _dilate(mask: np.ndarray) -> np.ndarray:
  out = mask.copy()
  for ax in range(3):
    for s in (-1, 1):
      out |= np.roll(mask, s, axis=ax) & _valid_roll(mask.shape, ax, s)
  return out


def _valid_roll(shape, ax, s):
  v = np.ones(shape, bool)
  sl = [slice(None)] * 3
  sl[ax] = 0 if s == 1 else -1
  v[tuple(sl)] = False
  return v


def dls_step(jac, err, q, q_min, q_max, *, damping: float = 1e-2, max_step: float = 0.01):
  """One damped-least-squares IK step ``dq = J^T (J J^T + lambda^2 I)^{-1} e``, clipped to limits.

  ``lambda^2 = damping^2 * tr(J J^T) / 3`` (scale-free); the task-space error is capped at
  ``max_step`` metres per step.
  """
  from ftm_jax.geometry import linalg
  n = jnp.linalg.norm(err)
  err = err * jnp.minimum(1.0, max_step / jnp.maximum(n, 1e-12))
  gram = jac @ jac.T
  gram = gram + (damping ** 2) * jnp.trace(gram) / 3.0 * jnp.eye(3, dtype=jac.dtype)
  dq = jac.T @ linalg.spd_solve(gram, err[:, None])[:, 0]
  span = q_max - q_min
  return jnp.clip(q + dq, q_min + 1e-6 * span, q_max - 1e-6 * span)


def _ik_program(hand, prob, grids, targets, *, seeds, chunk, iterations, model, gravity, progress,
                devices=None):
  """IK candidates: for every target voxel centre, ``seeds`` random starts, fixed-iteration DLS."""
  t_max = max(len(t) for t in targets)
  items = t_max * seeds
  n_chunks = max(1, math.ceil(items / chunk))
  dim = sum(prob.dims)
  tgt = [np.concatenate([t, np.repeat(t[:1], t_max - len(t), axis=0)]) for t in targets]
  real = [np.arange(t_max) < len(t) for t in targets]

  def run(mx, specs, key, r_refs):
    dtype = mx.body_pos.dtype
    states = tuple(init_state(g, m, np.shape(s.directions)[0], dtype)
                   for g, m, s in zip(grids, prob.dims, specs))
    tg = [jnp.asarray(t, dtype) for t in tgt]
    rl = [jnp.asarray(r) for r in real]

    def make_body(mx, specs, key):
      return lambda states, c: body(mx, specs, key, states, c)

    def body(mx, specs, key, states, c):
      kin_only = lambda qs: kinematics_from_qpos(
          mx, _qpos(hand, prob, mx, qs), prob.index, hand.frame_rotation, hand.frame_origin,
          mass=False)
      item = c * chunk + jnp.arange(chunk)
      live = item < items
      ti = jnp.minimum(item // seeds, t_max - 1)
      u = sampling.rd_points(key, c * chunk, chunk, dim, dtype)
      qs = [jax.vmap(sampling.configurations, in_axes=(0, None, None))(p, s.q_min, s.q_max)
            for p, s in zip(_split(u, prob.dims), specs)]
      goal = [t[ti] for t in tg]

      def step(_, qs):
        kins = jax.vmap(kin_only)(tuple(qs))
        return [jax.vmap(dls_step, in_axes=(0, 0, 0, None, None))(k.jac, gl - k.tip, q, s.q_min,
                                                                  s.q_max)
                for k, gl, q, s in zip(kins, goal, qs, specs)]
      qs = jax.lax.fori_loop(0, iterations, step, qs)
      res = evaluate(hand, prob, mx, specs, qs, model=model, gravity=gravity)
      new = []
      for st, g, q, (tip, a), gl, r in zip(states, grids, qs, res, goal, rl):
        flat, inside = voxel_index(g, tip)
        gflat, _ = voxel_index(g, gl)
        ok = live & r[ti] & inside & (flat == gflat)  # converged into the target voxel
        st = st._replace(r_max=jnp.maximum(st.r_max, jnp.max(jnp.where(ok, a.radius, 0.0))),
                         outside=st.outside + jnp.sum(live & r[ti] & ~ok))
        new.append(update_state(st, flat, ok, q, a))
      if progress is not None:
        jax.debug.callback(progress, c + 1, n_chunks)
      return tuple(new), None

    states = run_chunks(make_body, (mx, specs, key), states, n_chunks, devices)
    return tuple((st, *_finish(st, r)) for st, r in zip(states, r_refs))

  return jax.jit(run), items


def _qpos(hand, prob, mx, qs):
  qpos = jnp.asarray(hand.qpos0, mx.body_pos.dtype)
  for f, q in zip(prob.index, qs):
    qpos = qpos.at[np.asarray(f.qpos)].set(q)
  return qpos


def _to_map(hand, name, grid, r_ref, st, reach, dmi, ftm, meta) -> FtmMap:
  shape = grid.shape
  f = hand.finger(name)
  r = lambda x: np.asarray(x).reshape(shape + np.shape(x)[1:])
  reach_np = r(reach)
  mask = lambda x: np.where(reach_np.reshape(shape + (1,) * (np.ndim(x) - 3)), x, 0)
  return FtmMap(
      finger=name, joint_names=f.joint_names, origin=np.asarray(grid.origin),
      voxel_size=grid.voxel_size, reachable=reach_np, q=mask(r(st.q)), fi=mask(r(st.fi)),
      dmi=mask(r(dmi)), jli=mask(r(st.jli)), ftm=mask(r(ftm)), radius=mask(r(st.radius)),
      peak_forces=mask(r(st.peak_forces)), counts=r(st.counts).astype(np.int32),
      r_max=float(r_ref) if r_ref > 0 else float(st.r_max),
      directions=np.asarray(f.spec.directions), weights=np.asarray(f.spec.weights),
      metadata={**meta, "outside_grid": int(st.outside), "r_max_own": float(st.r_max)})


def default_chunk_size(backend: str | None = None) -> int:
  """Candidates per chunk when none is given: 2^14 on CPU, 2^16 on a GPU or TPU.

  On an H100 the whole-hand 2 mm map ran fastest at 2^16 of the chunks tried (2^16 to 2^21,
  ``benchmarks/results/map-*gpu*.json``); on CPU it stays 2^14, the chunk the CPU benchmarks use.
  """
  backend = backend or jax.default_backend()
  return 1 << 14 if backend == "cpu" else 1 << 16


def resolve_fingers(hand: Hand, finger) -> tuple[str, ...]:
  if finger is None:
    return tuple(hand.fingers)
  names = (finger,) if isinstance(finger, str) else tuple(finger)
  for n in names:
    hand.finger(n)
  if not names:
    raise FtmError("no finger given", source=hand.source, field="finger")
  return names


def build_map(hand: Hand, finger=None, *, voxel_size: float = 0.002, candidates: int | None = None,
              method: str = "sample", key=None, chunk_size: int | None = None,
              model: str = "projection", gravity: bool = False, ik_iterations: int = 40,
              prepass: int = 1 << 16, grids: dict | None = None, r_max: dict | None = None,
              devices=None, progress: Callable[[int, int], None] | None = None, refine=None):
  """Build the FtM map of one finger, several, or the whole hand (paper Sec. III-E).

  Args:
    hand: the :class:`~ftm_jax.hand.model.Hand`.
    finger: a finger name (returns one :class:`FtmMap`), a list of names, or None for every finger
      (returns a dict name -> FtmMap).
    voxel_size: voxel edge in metres (paper: 2 mm).
    candidates: ``"sample"``: quasi-random configurations per finger (default 2^20);
      ``"ik"``: random IK seeds per target voxel (default 16).
    method: ``"sample"`` (quasi-random configurations within the joint limits, binned by fingertip
      voxel) or ``"ik"`` (the paper's way: for each voxel centre reached by a quasi-random pre-pass
      and its neighbours, seeds solved by fixed-iteration damped least squares; seeds that do not end
      in the voxel are discarded).
    key: JAX PRNG key (default ``jax.random.key(0)``); the map is deterministic for a given key.
    chunk_size: candidates per chunk inside the compiled loop (bounds peak memory); default
      :func:`default_chunk_size` (2^14 on CPU, 2^16 on an accelerator).
    model: fingertip force set, ``"projection"`` (eq. 14) or ``"equilibrium"``.
    gravity: include the gravity torque bias ``G(q)`` (paper footnote 3).
    ik_iterations: DLS iterations for ``"ik"``.
    prepass: quasi-random configurations used to size the grid (a fixed set, independent of ``key``,
      so maps of the same fingers and voxel size share one grid) and, for ``"ik"``, to find targets.
    grids: optional finger -> :class:`Grid` to use instead of sizing one.
    r_max: optional finger -> reference R_max for the DMI normalisation (eq. 20), to compare maps on
      one scale (different candidate counts, designs); default: each finger's own largest R.
    devices: None (the default device) or a list of JAX devices (e.g. ``jax.devices()``): the
      candidate chunks are split over a 1-D device mesh with ``shard_map`` and the per-voxel
      selection merged across devices; the map equals the one-device map for the same key.
    progress: optional ``callback(done_chunks, total_chunks)`` called from inside the computation.
    refine: nullspace refinement of the built maps (:mod:`ftm_jax.maps.refine`): None or 0 (off, the
      default), an iteration count, or a :class:`~ftm_jax.maps.refine.RefineSettings`. Every voxel's
      best candidate is improved by projected gradient ascent on log FtM in the nullspace of the tip
      Jacobian (tip kept in its voxel, joints in their limits, the map's R_max kept); no voxel's FtM
      is lowered. The same as ``refine_maps(hand, build_map(...), ...)``; ``metadata["refine"]``
      records the settings and the gain.

  Returns:
    An :class:`FtmMap` for a single name, else a dict of them.
  """
  if method not in METHODS:
    raise FtmError(f"expected one of {METHODS}, got {method!r}", field="method")
  if voxel_size <= 0:
    raise FtmError(f"must be positive, got {voxel_size}", field="voxel_size")
  if candidates is not None and candidates <= 0:  # 0 would silently mean the default
    raise FtmError(f"must be positive, got {candidates}", field="candidates")
  chunk_size = default_chunk_size() if chunk_size is None else int(chunk_size)
  if chunk_size <= 0:
    raise FtmError(f"must be positive, got {chunk_size}", field="chunk_size")
  names = resolve_fingers(hand, finger)
  key = jax.random.key(0) if key is None else key
  k_bounds, k_run = jax.random.split(key)
  prob = _problem(hand, names)
  t0 = time.perf_counter()
  if grids is None:
    # a fixed key (not the caller's): the grid depends only on the hand, fingers, voxel size and
    # prepass, so maps made with other keys share it (and the compiled program)
    bounds = workspace_bounds(hand, names, samples=prepass)
    grids = {n: make_grid(*bounds[n], voxel_size) for n in names}
  glist = tuple(grids[n] for n in names)
  specs = tuple(hand.finger(n).spec for n in names)
  if method == "sample":
    candidates = int(candidates or (1 << 20))
    fn, total = _sample_program(hand, prob, glist, candidates=candidates, chunk=chunk_size,
                                model=model, gravity=gravity, progress=progress, devices=devices)
  else:
    seeds = int(candidates or 16)
    pre = build_map(hand, list(names), voxel_size=voxel_size, candidates=prepass, method="sample",
                    key=k_bounds, chunk_size=chunk_size, model=model, grids=grids)
    targets = []
    for n, g in zip(names, glist):
      mask = _dilate(pre[n].reachable)
      idx = np.argwhere(mask)
      targets.append(g.origin + g.voxel_size * idx)
    fn, total = _ik_program(hand, prob, glist, targets, seeds=seeds, chunk=chunk_size,
                            iterations=ik_iterations, model=model, gravity=gravity,
                            progress=progress, devices=devices)
    candidates = seeds
  cache = hand.__dict__.setdefault("_map_programs", {})
  ckey = (method, names, tuple((tuple(g.origin.tolist()), g.voxel_size, g.shape) for g in glist),
          candidates, chunk_size, model, gravity, ik_iterations, progress,
          None if not devices else tuple(str(d) for d in devices),
          str(hand.mjx_model.body_pos.dtype), None if method == "sample" else
          hashlib.sha256(b"".join(np.ascontiguousarray(t).tobytes() for t in targets)).hexdigest())
  t1 = time.perf_counter()
  r_ref_values = [float((r_max or {}).get(n, 0.0)) for n in names]
  r_refs = tuple(jnp.asarray(r, hand.mjx_model.body_pos.dtype) for r in r_ref_values)
  args = (hand.mjx_model, specs, k_run, r_refs)
  if devices and len(devices) > 1:
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    args = jax.device_put(args, NamedSharding(Mesh(np.asarray(devices), ("d",)), P()))
  if ckey not in cache:
    cache[ckey] = fn.lower(*args).compile()
  compile_s = time.perf_counter() - t1
  t2 = time.perf_counter()
  out = cache[ckey](*args)
  jax.block_until_ready(out)
  run_s = time.perf_counter() - t2
  out = jax.device_get(out)  # one device-to-host transfer for every finger
  seconds = time.perf_counter() - t0
  meta = {"hand": hand.name, "hand_source": str(hand.source), "hand_spec": hand.spec_text,
          "method": method, "candidates": int(candidates), "evaluated": int(total),
          "model": model, "gravity": bool(gravity), "voxel_size": float(voxel_size),
          "dtype": str(hand.mjx_model.body_pos.dtype), "seconds": seconds,
          "compile_seconds": compile_s, "run_seconds": run_s,
          "key": np.asarray(jax.random.key_data(key)).tolist()}
  maps = {n: _to_map(hand, n, g, r, *res, meta)
          for n, g, r, res in zip(names, glist, r_ref_values, out)}
  if refine is not None:
    from ftm_jax.maps.refine import refine_built  # not at the top: maps.refine imports this module
    maps = refine_built(hand, maps, refine)
  if isinstance(finger, str):
    return maps[finger]
  return maps
