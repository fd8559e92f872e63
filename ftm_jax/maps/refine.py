"""Nullspace refinement of FtM maps: improve each voxel's best candidate by gradient ascent.

``build_map(..., refine=k)`` applies it to the maps it builds; :func:`refine_maps` applies it to
maps already built (the two give the same maps).

A map keeps, per voxel, the best of the random candidates whose fingertip fell in it. A redundant
finger (m > 3 joints for a 3D fingertip position) can move in the nullspace of its fingertip Jacobian
without moving the tip to first order, so the best candidate can be improved locally: projected
gradient ascent on ``log FtM = log JLI + log R + log FI`` (derivatives in q through the MJX kinematics
and the exact zonotope metrics),

    dq = a_k N g / |N g| + c J^T (J J^T + lambda^2 I)^{-1} (x_voxel - x_tip),   N = I - J^+ J,

a normalised nullspace step of length ``a_k`` (decaying linearly from ``step`` to 0) plus a damped
least-squares correction that pulls the tip back toward the voxel centre; joints are clipped strictly
inside their limits. The projected gradient ``N g = U U^T g`` is formed from an orthonormal nullspace
basis U (``m - 3`` vectors) and forward-mode derivatives ``U^T g`` (``jax.linearize`` of the
kinematics, ``jax.jvp`` of the metrics): the same vector as projecting ``jax.grad``, at ``m - 3``
forward passes, and a program that compiles several times faster than the reverse-mode one. The
iteration count is fixed and the program is jit-compiled, vectorised over voxels (one whole-hand
configuration per item: one MJX pass serves a voxel of every finger) and chunked with ``lax.map``.

Refinement never lowers a voxel's FtM: along the iterations the best configuration whose tip stays in
the voxel is kept, and it replaces the map's candidate only where its FtM is strictly greater, by
more than ``min_gain`` (1e-6 relative by default, so that rounding-level differences of a
re-evaluation do not count); elsewhere the voxel keeps its original values bit for bit. The DMI
normalisation keeps the map's ``R_max`` (the largest R over the sampled candidates, eq. 20), so
unrefined voxels keep their values; a refined configuration may exceed it (DMI > 1), which the
metadata counts.

References:
  Li et al. 2024, Sec. III-E (voxelized FtM with nullspace IK solutions per voxel), eqs. 17-24.
  Liegeois, "Automatic supervisory control of the configuration and behavior of multibody
  mechanisms", IEEE Trans. SMC 7(12), 1977 (gradient projection onto the Jacobian nullspace).
  Wampler, "Manipulator inverse kinematic solutions based on vector formulations and damped
  least-squares methods", IEEE Trans. SMC 16(1), 1986.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.geometry import linalg
from ftm_jax.hand.chain import FingerChain, HandFrame
from ftm_jax.hand.ik import nullspace_basis, refine_step
from ftm_jax.hand.kinematics import chain_kinematics
from ftm_jax.hand.model import Hand
from ftm_jax.maps.candidates import coordinate_limits
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.maps.grid import voxel_ijk
from ftm_jax.metrics import composite, dynamic


class RefineParams(NamedTuple):
  """Traced step sizes of the refinement (changing them does not recompile).

  Attributes:
    step: initial nullspace step (rad), decaying linearly to 0 over the iterations.
    correction: fraction of the tip's offset from the voxel centre removed per iteration (DLS).
    damping: DLS damping, ``lambda^2 = damping^2 tr(J J^T) / 3``.
    fd_step: joint step (rad) of ``derivative="central"``.
  """
  step: jnp.ndarray
  correction: jnp.ndarray
  damping: jnp.ndarray
  fd_step: jnp.ndarray


class RefineSettings(NamedTuple):
  """Static settings of a refinement, as ``build_map(..., refine=RefineSettings(...))`` takes them
  (the keyword arguments of :func:`refine_maps`, with its defaults).

  Attributes:
    iterations: gradient steps per voxel (static: a new count compiles a new program).
    step: initial nullspace step (rad), decaying linearly to 0.
    correction: fraction of the tip's offset from the voxel centre removed per step.
    damping: DLS damping factor.
    chunk_size: voxels per chunk.
    voxels: which reachable voxels to refine (None: all; see :func:`refine_maps`).
    derivative: ``"jvp"`` or ``"central"``.
    fd_step: joint step (rad) of ``"central"``.
    min_gain: least relative FtM gain for a refined configuration to replace the original.
  """
  iterations: int = 24
  step: float = 0.05
  correction: float = 0.5
  damping: float = 1e-2
  chunk_size: int = 1024
  voxels: object = None
  derivative: str = "jvp"
  fd_step: float = 1e-3
  min_gain: float = 1e-6


def refine_settings(refine) -> RefineSettings | None:
  """The :class:`RefineSettings` of ``build_map``'s ``refine`` argument, or None for no refinement.

  Args:
    refine: None or 0 (off), a positive int (that many iterations, the other settings at their
      defaults), a :class:`RefineSettings`, or a dict of its fields.

  Returns:
    The settings, or None.

  Raises:
    FtmError: for a negative count or anything else.
  """
  if refine is None:
    return None
  if isinstance(refine, RefineSettings):
    out = refine
  elif isinstance(refine, dict):
    bad = sorted(set(refine) - set(RefineSettings._fields))
    if bad:
      raise FtmError(f"unknown refinement settings {bad}; expected some of "
                     f"{RefineSettings._fields}", field="refine")
    out = RefineSettings(**refine)
  elif isinstance(refine, (int, np.integer)) and not isinstance(refine, bool):
    if refine < 0:
      raise FtmError(f"must be >= 0 iterations, got {refine}", field="refine")
    out = RefineSettings(iterations=int(refine))
  else:
    raise FtmError(f"expected None, an iteration count or RefineSettings, got {refine!r}",
                   field="refine")
  return None if out.iterations == 0 else out


def refine_built(hand: Hand, maps: dict, refine) -> dict:
  """``build_map``'s last step: refine the maps it built (a dict finger -> FtmMap) when asked.

  The refined maps' ``metadata["refine"]`` records the settings, timings and gain (see
  :func:`refine_maps`); ``metadata["seconds"]`` then includes the refinement's wall time.
  """
  settings = refine_settings(refine)
  if settings is None:
    return maps
  out = refine_maps(hand, maps, **settings._asdict())
  for m in out.values():
    m.metadata["seconds"] = float(m.metadata.get("seconds", 0.0)) + m.metadata["refine"]["seconds"]
    m.metadata["refine"]["via"] = "build_map(refine=...)"
  return out


def gain_statistics(before, after) -> dict:
  """Per-voxel FtM gain of refined values ``after`` over ``before`` (flat arrays of the reachable
  voxels).

  Returns:
    dict with ``voxels``, ``improved`` (count with ``after > before``), ``improved_fraction``,
    ``mean_before``, ``mean_after``, ``gain_of_mean`` (relative gain of the mean), the mean, median
    and max of the per-voxel relative gain ``(after - before) / before`` over voxels with
    ``before > 0`` (``mean_relative_gain``, ``median_relative_gain``, ``max_relative_gain``), the
    mean and max absolute gain, and ``min_difference`` (>= 0: nothing was lowered).
  """
  b = np.asarray(before, np.float64).reshape(-1)
  a = np.asarray(after, np.float64).reshape(-1)
  pos = b > 0
  rel = (a[pos] - b[pos]) / b[pos]
  n = int(b.size)
  stat = lambda f, x: float(f(x)) if x.size else 0.0
  return {"voxels": n, "improved": int((a > b).sum()),
          "improved_fraction": float((a > b).sum() / n) if n else 0.0,
          "mean_before": stat(np.mean, b), "mean_after": stat(np.mean, a),
          "gain_of_mean": float(a.mean() / b.mean() - 1) if n and b.mean() > 0 else 0.0,
          "mean_relative_gain": stat(np.mean, rel), "median_relative_gain": stat(np.median, rel),
          "max_relative_gain": stat(np.max, rel), "mean_absolute_gain": stat(np.mean, a - b),
          "max_absolute_gain": stat(np.max, a - b), "min_difference": stat(np.min, a - b)}


class _Items(NamedTuple):
  """One finger's voxels to refine, padded to a common count (leading axes: chunks, chunk)."""
  q: jnp.ndarray        # (..., m) start configuration (the map's best candidate)
  index: jnp.ndarray    # (..., 3) int32 voxel indices
  live: jnp.ndarray     # (...,) bool, False for padding
  origin: jnp.ndarray   # (3,) grid origin
  voxel: jnp.ndarray    # () voxel size


class _Best(NamedTuple):
  """Best configuration found so far per voxel, with its metrics."""
  q: jnp.ndarray
  score: jnp.ndarray
  inside: jnp.ndarray
  fi: jnp.ndarray
  radius: jnp.ndarray
  jli: jnp.ndarray
  peak_forces: jnp.ndarray


DERIVATIVES = ("jvp", "central")


def _refine_program(frame: HandFrame, chains: tuple[FingerChain, ...], *, iterations: int,
                    model: str, gravity: bool, derivative: str):
  """``run(mx, specs, params, items) -> tuple[_Best]`` (leading axes: chunks, chunk).

  Every finger is refined in its k independent coordinates u (its joints, unless the MJCF couples
  some): the configuration is ``q(u)``, the nullspace is that of the (3, k) Jacobian ``J S``.
  ``derivative="jvp"``: one ``jax.linearize`` of u -> (kinematics, log(JLI R FI)), then its JVP
  along each vector of an orthonormal nullspace basis U (one for a 4-coordinate finger, two for a
  5-coordinate one): ``N grad = U (U^T grad)`` exactly, at ``k - 3`` forward-mode passes (a reverse
  pass gives the same vector but compiles ~1.6x slower).
  ``derivative="central"``: central differences of ``log(JLI R FI)`` along every coordinate
  (``2 k`` extra forward evaluations in one batch), then ``N grad`` with N from the Jacobian at u.
  No derivative program through MJX: it compiles ~3x faster, runs ~2x slower.
  """
  dims = tuple(c.num_coordinates for c in chains)
  k_max = max(dims)
  null_max = max(max(k - 3 for k in dims), 1)

  def kin_batch(mx, qs):
    return jax.vmap(lambda *q: chain_kinematics(mx, frame, chains, q, mass=True,
                                                gravity=gravity))(*qs)

  def expand(us):
    return tuple(jax.vmap(ch.expand)(u) for ch, u in zip(chains, us))

  def inside(tip, it):
    return jnp.all(voxel_ijk(tip, it.origin, it.voxel) == it.index, axis=-1) & it.live

  def chunk_fn(mx, specs, params, items):
    dtype = mx.body_pos.dtype
    tiny = jnp.asarray(jnp.finfo(dtype).tiny, dtype)

    def assess_all(qs, kins):
      return [composite.assess_batch(spec, kin.jac, kin.mass, q, bias=kin.bias(gravity),
                                     model=model, coupling=kin.coupling)
              for spec, q, kin in zip(specs, qs, kins)]

    def log_scores(assessed):
      return tuple(jnp.log(jnp.maximum(a.score(), tiny)) for a in assessed)

    def ascent_jvp(us):
      """Per finger: (tip, jac, Assessment, N grad) at us, forward mode."""
      def primal(*us):
        qs = expand(us)
        kins = kin_batch(mx, qs)
        assessed = assess_all(qs, kins)
        return (tuple((k.tip, k.jac) for k in kins), tuple(assessed), log_scores(assessed))
      (geo, assessed, _), lin = jax.linearize(primal, *us)
      bases = [jax.vmap(nullspace_basis)(jac) if jac.shape[-1] > 3 else None for _, jac in geo]
      tangents = []
      for u, basis in zip(us, bases):  # (K, B, k) per finger, zero-padded to K = null_max
        t = jnp.zeros((null_max,) + u.shape, dtype)
        if basis is not None:
          t = t.at[:basis.shape[2]].set(jnp.moveaxis(basis, 2, 0))
        tangents.append(t)
      slopes = jax.vmap(lin)(*tangents)[2]  # (K, B) per finger: U^T grad
      out = []
      for (tip, jac), a, basis, sl in zip(geo, assessed, bases, slopes):
        ascent = (jnp.zeros(jac.shape[:1] + jac.shape[2:], dtype) if basis is None else
                  jnp.einsum("bmk,kb->bm", basis, sl[:basis.shape[2]]))  # N grad = U U^T grad
        out.append((tip, jac, a, ascent))
      return out

    def ascent_central(us):
      """Per finger: (tip, jac, Assessment, N grad) at us, central differences along the
      coordinates."""
      lanes = []
      for ch, spec, u in zip(chains, specs, us):
        k = u.shape[-1]
        lo, hi = (x.astype(dtype) for x in coordinate_limits(ch, spec))
        span = hi - lo
        eye = jnp.eye(k, k_max, dtype=dtype).T  # (k_max, k): rows beyond k perturb nothing
        steps = jnp.concatenate([jnp.zeros((1, k), dtype), params.fd_step * eye,
                                 -params.fd_step * eye])  # (1 + 2 k_max, k)
        lanes.append(jnp.clip(u[None] + steps[:, None], lo + 1e-6 * span, hi - 1e-6 * span))
      n_lanes = 1 + 2 * k_max
      flat = tuple(x.reshape((-1, x.shape[-1])) for x in lanes)
      qs = expand(flat)
      kins = kin_batch(mx, qs)
      assessed = assess_all(qs, kins)
      out = []
      for f, (x, kin, a) in enumerate(zip(lanes, kins, assessed)):
        ls = jnp.log(jnp.maximum(a.score(), tiny)).reshape(n_lanes, -1)  # (L, B)
        k = dims[f]
        du = (x[1:1 + k_max] - x[1 + k_max:])[:k]  # (k, B, k) actual central steps
        width = jnp.einsum("ibi->ib", du)  # (k, B)
        grad = ((ls[1:1 + k] - ls[1 + k_max:1 + k_max + k])
                / jnp.where(width > 0, width, 1.0)).T  # (B, k)
        first = lambda y: y.reshape((n_lanes, -1) + y.shape[1:])[0]
        jac = first(kin.jac)
        gram = jnp.einsum("bim,bjm->bij", jac, jac)
        eye = jnp.eye(3, dtype=dtype)
        scale = jnp.trace(gram, axis1=1, axis2=2)[:, None, None] / 3.0
        jg = jnp.einsum("bim,bm->bi", jac, grad)
        proj = jax.vmap(lambda g_, r_: linalg.spd_solve(g_, r_[:, None])[:, 0])(
            gram + 1e-9 * scale * eye, jg)
        null = grad - jnp.einsum("bim,bi->bm", jac, proj)  # (I - J^+ J) grad
        a0 = composite.Assessment(*(first(v) for v in a))
        out.append((first(kin.tip), jac, a0, null))
      return out

    ascent_fn = ascent_jvp if derivative == "jvp" else ascent_central

    def visit(step_index, carry):
      us, best = carry
      alpha = params.step * jnp.maximum(1.0 - step_index / iterations, 0.0)
      new_u, new_best = [], []
      for ch, spec, u, (tip, jac, a, ascent), it, bst in zip(chains, specs, us, ascent_fn(us),
                                                             items, best):
        score = a.score()
        better = inside(tip, it) & (score > bst.score)
        pick = lambda new, old, better=better: jnp.where(
            better.reshape(better.shape + (1,) * (new.ndim - 1)), new, old)
        new_best.append(_Best(pick(jax.vmap(ch.expand)(u), bst.q), pick(score, bst.score),
                              bst.inside | better, pick(a.fi, bst.fi), pick(a.radius, bst.radius),
                              pick(a.jli, bst.jli), pick(a.peak_forces, bst.peak_forces)))
        target = it.origin + it.voxel * it.index.astype(dtype)
        lo, hi = (x.astype(dtype) for x in coordinate_limits(ch, spec))
        new_u.append(jax.vmap(refine_step, in_axes=(0, 0, 0, 0, 0, None, None, None, None, None))(
            jac, tip, target, u, ascent, lo, hi, alpha, params.correction, params.damping))
      return tuple(new_u), tuple(new_best)

    u0 = tuple(jax.vmap(ch.reduce)(it.q) for ch, it in zip(chains, items))
    best0 = tuple(_Best(it.q, jnp.full(it.live.shape, -jnp.inf, dtype),
                        jnp.zeros(it.live.shape, bool), *(jnp.zeros(it.live.shape, dtype),) * 3,
                        jnp.zeros(it.live.shape + (np.shape(s.directions)[0],), dtype))
                  for it, s in zip(items, specs))
    # iterations + 1 visits: the last one only evaluates q_K (its step is not taken further)
    _, best = jax.lax.fori_loop(0, iterations + 1, visit, (u0, best0))
    return best

  def run(mx, specs, params, items):
    grid = tuple(_Items(it.q, it.index, it.live, None, None) for it in items)
    const = tuple((it.origin, it.voxel) for it in items)

    def one(chunk):
      full = tuple(_Items(c.q, c.index, c.live, o, v) for c, (o, v) in zip(chunk, const))
      return chunk_fn(mx, specs, params, full)
    return jax.lax.map(one, grid)

  return jax.jit(run)


def select_voxels(m: FtmMap, voxels) -> np.ndarray:
  """Flat indices of the reachable voxels to refine."""
  flat = np.flatnonzero(m.reachable.reshape(-1))
  if voxels is None:
    return flat
  if isinstance(voxels, (int, np.integer)):
    if voxels >= len(flat):
      return flat
    return flat[np.linspace(0, len(flat) - 1, int(voxels)).round().astype(int)]
  mask = np.asarray(voxels, bool)
  if mask.shape != m.shape:
    raise FtmError(f"voxel mask shape {mask.shape} does not match the map {m.shape}",
                   finger=m.finger, field="voxels")
  return np.flatnonzero((mask & m.reachable).reshape(-1))


def refine_maps(hand: Hand, maps, *, iterations: int = 24, step: float = 0.05,
                correction: float = 0.5, damping: float = 1e-2, chunk_size: int = 1024,
                voxels=None, derivative: str = "jvp", fd_step: float = 1e-3,
                min_gain: float = 1e-6):
  """Refine maps by nullspace gradient ascent on log FtM; FtM never decreases in any voxel.

  All fingers given are refined together in one compiled program (one MJX pass per whole-hand
  configuration). The force model and gravity setting are the maps' own (``metadata``).

  Args:
    hand: the hand the maps were built for (its specs and MJX model are used).
    maps: one :class:`FtmMap`, or a dict finger -> FtmMap.
    iterations: gradient steps per voxel (static).
    step: initial nullspace step (rad); decays linearly to 0.
    correction: fraction of the tip's offset from the voxel centre removed per step.
    damping: DLS damping factor.
    chunk_size: voxels per chunk (bounds peak memory).
    voxels: which reachable voxels to refine: None (all), an int (at most that many per finger,
      evenly spread over the reachable voxels), or a dict finger -> (nx, ny, nz) bool mask.
    derivative: ``"jvp"`` (forward-mode derivatives through MJX and the metrics, the default) or
      ``"central"`` (central differences along the joints; compiles ~3x faster).
    fd_step: joint step (rad) of ``"central"``.
    min_gain: least relative FtM gain for a refined configuration to replace the original (so that a
      re-evaluation that differs only by rounding does not count as a refinement).

  Returns:
    The refined map(s), same type as ``maps``. A voxel's q, FI, radius, DMI, JLI, FtM and peak forces
    change only where refinement raised its FtM (by more than ``min_gain``).
    ``metadata["refine"]`` records the settings, the wall time (with the compile on a first call),
    the number of voxels tried and accepted, the largest refined R, and the gain over the map's
    reachable voxels (:func:`gain_statistics`).

  References:
    Li et al. 2024, Sec. III-E.
  """
  single = isinstance(maps, FtmMap)
  mp = {maps.finger: maps} if single else dict(maps)
  names = tuple(mp)
  for n in names:
    hand.finger(n)
  models = {(mp[n].metadata.get("model", "projection"), bool(mp[n].metadata.get("gravity", False)))
            for n in names}
  if len(models) != 1:
    raise FtmError(f"maps built with different force models or gravity settings: {models}")
  model, gravity = models.pop()
  if iterations < 1:
    raise FtmError(f"must be >= 1, got {iterations}", field="iterations")
  if derivative not in DERIVATIVES:
    raise FtmError(f"expected one of {DERIVATIVES}, got {derivative!r}", field="derivative")
  sel = {n: select_voxels(mp[n], voxels.get(n) if isinstance(voxels, dict) else voxels)
         for n in names}
  count = max(1, max(len(s) for s in sel.values()))
  chunk = int(min(chunk_size, count))
  n_chunks = math.ceil(count / chunk)
  total = n_chunks * chunk
  mx = hand.mjx_model
  dtype = mx.body_pos.dtype
  items = []
  for n in names:
    m, s = mp[n], sel[n]
    pad = np.concatenate([s, np.full(total - len(s), s[0] if len(s) else 0, np.int64)])
    idx = np.stack(np.unravel_index(pad, m.shape), axis=-1)
    q = m.q.reshape(-1, m.q.shape[-1])[pad]
    live = np.arange(total) < len(s)
    shape = lambda x: x.reshape((n_chunks, chunk) + x.shape[1:])
    items.append(_Items(jnp.asarray(shape(q), dtype), jnp.asarray(shape(idx), jnp.int32),
                        jnp.asarray(shape(live)), jnp.asarray(m.origin, dtype),
                        jnp.asarray(m.voxel_size, dtype)))
  t0 = time.perf_counter()
  frame, chains = hand.frame, hand.chains(names)
  program = cache.program(
      ("maps.refine", frame, chains, int(iterations), model, gravity, derivative),
      lambda: _refine_program(frame, chains, iterations=int(iterations), model=model,
                              gravity=gravity, derivative=derivative))
  specs = tuple(hand.finger(n).spec for n in names)
  params = RefineParams(*(jnp.asarray(x, dtype) for x in (step, correction, damping, fd_step)))
  outs = jax.device_get(program(mx, specs, params, tuple(items)))
  settings = {"iterations": int(iterations), "step": float(step), "correction": float(correction),
              "damping": float(damping), "derivative": derivative, "chunk_size": int(chunk),
              "voxels": ("all reachable" if voxels is None else int(voxels)
                         if isinstance(voxels, (int, np.integer)) else "masks"),
              "seconds": time.perf_counter() - t0}
  if derivative == "central":
    settings["fd_step"] = float(fd_step)
  result = {n: _merge(mp[n], sel[n], out, settings, min_gain) for n, out in zip(names, outs)}
  return result[names[0]] if single else result


def _merge(m: FtmMap, sel: np.ndarray, out: _Best, settings: dict, min_gain: float) -> FtmMap:
  """The map with refined voxels replaced where their FtM is greater by more than ``min_gain``
  (relative)."""
  k = len(sel)
  flat = lambda x: np.asarray(x).reshape((-1,) + np.shape(x)[2:])[:k]
  q, _, inside, fi, radius, jli, pf = (flat(x) for x in out)
  dt = m.ftm.dtype
  dmi = np.asarray(dynamic.dynamic_manipulability_index(radius.astype(dt), np.asarray(m.r_max, dt)))
  ftm = np.asarray(composite.fingertip_manipulability(fi.astype(dt), dmi, jli.astype(dt)))
  old = m.ftm.reshape(-1)[sel]
  accept = inside & np.isfinite(ftm) & (ftm > old) & (ftm > old * (1.0 + min_gain))
  idx = sel[accept]

  def put(field, new):
    arr = np.array(getattr(m, field), copy=True)
    view = arr.reshape((-1,) + arr.shape[3:])
    view[idx] = np.asarray(new)[accept].astype(arr.dtype)
    return arr

  new_ftm = put("ftm", ftm)
  gain = gain_statistics(m.ftm[m.reachable], new_ftm[m.reachable])
  meta = dict(m.metadata)
  meta["refine"] = {**settings, "min_gain": float(min_gain), "voxels_tried": int(k),
                    "accepted": int(accept.sum()),
                    "r_max_refined": float(radius[accept].max()) if accept.any() else 0.0,
                    "dmi_above_one": int((dmi[accept] > 1).sum()),
                    "gain": {key: v for key, v in gain.items() if key != "min_difference"},
                    "note": "refined where FtM rose by more than min_gain (relative); DMI "
                            "normalised by the map's R_max; gain: over the map's reachable voxels, "
                            "against the random candidates alone"}
  return dataclasses.replace(m, q=put("q", q), fi=put("fi", fi), radius=put("radius", radius),
                             dmi=put("dmi", dmi), jli=put("jli", jli), ftm=new_ftm,
                             peak_forces=put("peak_forces", pf), metadata=meta)
