"""``build_map``: every requested finger's voxelized FtM map in one compiled call (paper Sec. III-E).

The grid of each finger is sized from the fingertips of a fixed quasi-random pre-pass (independent of
the caller's key, so maps of the same fingers and voxel size share one grid); the candidate loop is
:mod:`ftm_jax.maps.candidates`; the compiled program comes from :mod:`ftm_jax.cache`.

References:
  Li et al. 2024, Sec. III-E (voxelized assessment with random nullspace IK solutions per voxel).
"""

from __future__ import annotations

import time
import warnings
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.hand import actuation
from ftm_jax.hand.kinematics import chain_kinematics
from ftm_jax.hand.model import Hand
from ftm_jax.maps import candidates as cand
from ftm_jax.maps import coverage
from ftm_jax.maps import pruning
from ftm_jax.maps import refine as refine_mod
from ftm_jax.maps import selection
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.maps.grid import Grid, dilate, make_grid
from ftm_jax.metrics.spec import merge_parallel_tendons

METHODS = ("sample", "ik")


class CoverageWarning(UserWarning):
  """A map's candidates cover its workspace thinly (:mod:`ftm_jax.maps.coverage`)."""


def default_chunk_size(backend: str | None = None) -> int:
  """Candidates per chunk when none is given: 2^14 on CPU, 2^16 on a GPU or TPU (the fastest of the
  chunks tried on an H100, ``benchmarks/results/map-chunk-sweep-gpu-f32.json``)."""
  backend = backend or jax.default_backend()
  return 1 << 14 if backend == "cpu" else 1 << 16


def default_prune(backend: str | None = None) -> bool:
  """Whether ``build_map`` prunes when not told: on the CPU, where it was measured faster
  (``benchmarks/results/map-cpu-f32.json``); elsewhere off (not measured on an accelerator)."""
  return (backend or jax.default_backend()) == "cpu"


def resolve_prune(prune) -> pruning.PruneSettings | None:
  """``build_map``'s ``prune`` argument as settings (None: no pruning)."""
  if prune is None:
    prune = default_prune()
  if isinstance(prune, pruning.PruneSettings):
    return prune
  if not isinstance(prune, (bool, np.bool_)):
    raise FtmError(f"expected True, False, None or a PruneSettings, got {prune!r}", field="prune")
  return pruning.PruneSettings() if prune else None


def resolve_fingers(hand: Hand, finger) -> tuple[str, ...]:
  """The finger names of ``build_map``'s ``finger`` argument (None: every finger), checked."""
  if finger is None:
    return tuple(hand.fingers)
  names = (finger,) if isinstance(finger, str) else tuple(finger)
  for n in names:
    hand.finger(n)
  if not names:
    raise FtmError("no finger given", source=hand.source, field="finger")
  return names


def _tips_program(frame, chains, samples: int):
  def tips(mx, specs, key):
    qs = cand.sample_configurations(key, 0, samples, chains, specs, mx.body_pos.dtype)
    kins = jax.vmap(lambda *q: chain_kinematics(mx, frame, chains, q, mass=False))(*qs)
    return tuple(k.tip for k in kins)
  return jax.jit(tips)


#: Key of the fixed quasi-random sample that sizes the grids and checks the coverage of maps.
PREPASS_KEY = 12345


def fingertip_sample(hand: Hand, names: Sequence[str], *, samples: int = 1 << 15,
                     key=None) -> dict:
  """Fingertips of quasi-random configurations of each finger (its own stream, as the maps').

  Args:
    hand: the hand.
    names: finger names.
    samples: configurations per finger.
    key: PRNG key of the sequence's shift (default: the fixed ``jax.random.key(PREPASS_KEY)``).

  Returns:
    finger name -> (samples, 3) fingertips in the hand frame (m), NumPy.
  """
  names = tuple(names)
  key = jax.random.key(PREPASS_KEY) if key is None else key
  frame, chains = hand.frame, hand.chains(names)
  fn = cache.program(("maps.fingertip_sample", frame, chains, int(samples)),
                     lambda: _tips_program(frame, chains, int(samples)))
  specs = tuple(hand.finger(n).spec for n in names)
  out = jax.device_get(fn(hand.mjx_model, specs, key))  # one transfer for every finger
  return {n: np.asarray(t) for n, t in zip(names, out)}


def workspace_bounds(hand: Hand, names: Sequence[str], *, samples: int = 1 << 15, key=None):
  """Bounding boxes (lo, hi) of each finger's fingertip over quasi-random configurations
  (:func:`fingertip_sample`).

  Returns:
    finger name -> ``(lo (3,), hi (3,))`` in the hand frame (m).
  """
  tips = fingertip_sample(hand, names, samples=samples, key=key)
  return {n: (t.min(axis=0), t.max(axis=0)) for n, t in tips.items()}


def _grid_args(grids, dtype):
  return tuple(cand.GridArgs(jnp.asarray(g.origin, dtype), jnp.asarray(g.voxel_size, dtype))
               for g in grids)


def _targets(pre: dict, names, grids):
  """IK targets: the centres of the pre-pass's reachable voxels and their face neighbours, padded to
  one count for every finger."""
  pts = []
  for n, g in zip(names, grids):
    idx = np.argwhere(dilate(pre[n].reachable))
    pts.append(np.asarray(g.origin) + g.voxel_size * idx)
  t_max = max(len(p) for p in pts)
  padded = tuple((np.concatenate([p, np.repeat(p[:1], t_max - len(p), axis=0)]),
                  np.arange(t_max) < len(p)) for p in pts)
  return padded, t_max


def _to_map(hand, name, grid, r_ref, st, reach, dmi, ftm, meta, fresh_tips) -> FtmMap:
  shape = grid.shape
  f = hand.finger(name)
  r = lambda x: np.asarray(x).reshape(shape + np.shape(x)[1:])
  reach_np = r(reach)
  counts = r(st.counts).astype(np.int32)
  mask = lambda x: np.where(reach_np.reshape(shape + (1,) * (np.ndim(x) - 3)), x, 0)
  return FtmMap(
      finger=name, joint_names=f.joint_names, grid=grid, reachable=reach_np, q=mask(r(st.q)),
      fi=mask(r(st.fi)), dmi=mask(r(dmi)), jli=mask(r(st.jli)), ftm=mask(r(ftm)),
      radius=mask(r(st.radius)), peak_forces=mask(r(st.peak_forces)),
      counts=counts, r_max=float(r_ref) if r_ref > 0 else float(st.r_max),
      directions=np.asarray(f.spec.directions), weights=np.asarray(f.spec.weights),
      metadata={**meta, "outside_grid": int(st.outside), "r_max_own": float(st.r_max),
                "evaluated_in_full": int(st.evaluated),
                "coverage": coverage.coverage(grid, reach_np, counts, fresh_tips)})


def build_map(hand: Hand, finger=None, *, voxel_size: float = 0.002, candidates: int | None = None,
              method: str = "sample", key=None, chunk_size: int | None = None,
              model: str = "projection", gravity: bool = False, ik_iterations: int = 40,
              prepass: int = 1 << 16, grids: dict | None = None, r_max: dict | None = None,
              devices=None, progress: Callable[[int, int], None] | None = None, refine=None,
              merge_tendons: bool = True, prune=None):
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
    grids: optional finger -> :class:`~ftm_jax.maps.grid.Grid` to use instead of sizing one.
    r_max: optional finger -> reference R_max for the DMI normalisation (eq. 20), to compare maps on
      one scale (different candidate counts, designs); default: each finger's own largest R.
    devices: None (the default device) or a list of JAX devices (e.g. ``jax.devices()``): the
      candidate chunks are split over a 1-D device mesh with ``shard_map`` and the per-voxel
      selection merged across devices; the map equals the one-device map for the same key.
    progress: optional ``callback(done_chunks, total_chunks)`` called from inside the computation
      (``jax.debug.callback``: JAX does not write such a program to its persistent compilation
      cache, so each process compiles it again).
    refine: nullspace refinement of the built maps (:mod:`ftm_jax.maps.refine`): None or 0 (off, the
      default), an iteration count, or a :class:`~ftm_jax.maps.refine.RefineSettings`. The same as
      ``refine_maps(hand, build_map(...), ...)``; ``metadata["refine"]`` records the settings and
      the gain.
    merge_tendons: evaluate the metrics with parallel tendon columns merged
      (:func:`ftm_jax.metrics.spec.merge_parallel_tendons`: the same torque polytope with fewer
      generators, so the same metrics to rounding, at less cost); False evaluates every tendon.
      ``metadata["metric_tendons"]`` records the tendons the metrics used per finger.
    prune: skip the full metrics of candidates that cannot change the map
      (:mod:`ftm_jax.maps.pruning`: upper bounds from a few facets; the same map, ``R_max`` and
      counts): True, False, a :class:`~ftm_jax.maps.pruning.PruneSettings`, or None (the
      default: on where the default backend is the CPU, see :func:`default_prune`). Applies to the
      fingers with box tendon limits and the projection model; ``metadata["pruned"]`` names them.

  Returns:
    An :class:`FtmMap` for a single name, else a dict of them. Each map's
    ``metadata["coverage"]`` measures how well its candidates cover the workspace
    (:mod:`ftm_jax.maps.coverage`); where they do so thinly, ``FtmMap.warnings`` says so and a
    :class:`CoverageWarning` is issued.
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
  settings = refine_mod.refine_settings(refine)
  prune = resolve_prune(prune)
  names = resolve_fingers(hand, finger)
  actuation.check_model_supported(hand, names, model)
  key = jax.random.key(0) if key is None else key
  k_bounds, k_run = jax.random.split(key)
  t0 = time.perf_counter()
  # a fixed sample (not the caller's key): it sizes the grids, which then depend only on the hand,
  # finger, voxel size and prepass (maps made with other keys share them and the compiled program),
  # and, independent of the map's candidates, it checks their coverage
  fresh = fingertip_sample(hand, names, samples=prepass)
  if grids is None:
    grids = {n: make_grid(t.min(axis=0), t.max(axis=0), voxel_size) for n, t in fresh.items()}
  glist = tuple(grids[n] for n in names)
  specs = tuple(merge_parallel_tendons(hand.finger(n).spec) if merge_tendons
                else hand.finger(n).spec for n in names)
  if method == "sample":
    candidates = int(candidates or (1 << 20))
    source = cand.SampleCandidates(candidates, chunk_size)
    targets = None
  else:
    seeds = int(candidates or 16)
    pre = build_map(hand, list(names), voxel_size=voxel_size, candidates=prepass, method="sample",
                    key=k_bounds, chunk_size=chunk_size, model=model, grids=grids,
                    merge_tendons=merge_tendons, prune=prune)
    targets, t_max = _targets(pre, names, glist)
    source = cand.IkCandidates(seeds, int(ik_iterations), chunk_size, t_max)
    candidates = seeds
  frame, chains = hand.frame, hand.chains(names)
  shapes = tuple(tuple(g.shape) for g in glist)
  dtype = hand.mjx_model.body_pos.dtype
  r_ref_values = [float((r_max or {}).get(n, 0.0)) for n in names]
  args = (hand.mjx_model, specs, k_run, _grid_args(glist, dtype),
          None if targets is None else tuple((jnp.asarray(p, dtype), jnp.asarray(r))
                                             for p, r in targets),
          tuple(jnp.asarray(r, dtype) for r in r_ref_values))
  if devices and len(devices) > 1:
    args = selection.replicate(args, devices)
  device_key = None if not devices else tuple(str(d) for d in devices)
  program_key = ("maps.build_map", frame, chains, shapes, source, model, bool(gravity), progress,
                 device_key, prune)
  run, compile_s = cache.compiled(
      program_key, cand.map_program(frame, chains, shapes, source, model=model, gravity=gravity,
                                    progress=progress, devices=devices, prune=prune), args)
  t2 = time.perf_counter()
  out = run(*args)
  jax.block_until_ready(out)
  run_s = time.perf_counter() - t2
  out = jax.device_get(out)  # one device-to-host transfer for every finger
  seconds = time.perf_counter() - t0
  meta = {"hand": hand.name, "hand_source": str(hand.source), "hand_spec": hand.spec_text,
          "method": method, "candidates": int(candidates), "evaluated": int(source.evaluated),
          "model": model, "gravity": bool(gravity), "voxel_size": float(voxel_size),
          "dtype": str(dtype), "seconds": seconds, "compile_seconds": compile_s,
          "run_seconds": run_s, "key": np.asarray(jax.random.key_data(key)).tolist(),
          "metric_tendons": {n: s.num_tendons for n, s in zip(names, specs)},
          "pruned": [n for n, p in zip(names, pruning.prunable(specs, chains, model))
                     if p and prune is not None]}
  maps = {n: _to_map(hand, n, g, r, *res, meta, fresh[n])
          for n, g, r, res in zip(names, glist, r_ref_values, out)}
  for m in maps.values():
    for text in m.warnings:
      warnings.warn(f"ftm_jax map of finger {m.finger!r}: {text}", CoverageWarning, stacklevel=2)
  if settings is not None:
    maps = refine_mod.refine_built(hand, maps, settings)
  if isinstance(finger, str):
    return maps[finger]
  return maps
