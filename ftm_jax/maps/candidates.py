"""The candidate loop: configurations -> kinematics -> metrics -> per-voxel best, in chunks.

One program serves every map builder and the design scores: candidates come from
:class:`SampleCandidates` (quasi-random configurations within the joint limits, binned by fingertip
voxel) or :class:`IkCandidates` (random seeds per target voxel centre, solved by fixed-iteration
damped least squares; seeds that do not end in their voxel are discarded). All requested fingers are
evaluated together: one MJX pass over a whole-hand configuration gives a candidate of every finger.
Candidates are processed in chunks inside a ``lax.scan`` (optionally sharded over devices), so peak
memory is set by the chunk size, not by the number of candidates. A chunk whose size would put the
rows of its trailing-batch arrays 4 KiB apart (a power of two such as 2^14) is computed with 16
dead candidates more (:func:`ftm_jax.geometry.linalg.unaliased`; the README's Performance section
has the figures).

Static (the program's shape): the hand's chains and frame, the grid shapes, the candidate source and
its chunking, the force model, gravity. Traced (arguments): the MJX model, the finger specs, the key,
the grid origins and voxel sizes, the IK targets. So maps of other designs, keys and grid origins
reuse one compiled program.

References:
  Li et al. 2024, Sec. III-E (voxelized assessment with random nullspace IK solutions per voxel).
  Roberts, "The unreasonable effectiveness of quasirandom sequences", 2018 (the R_d sequence).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg
from ftm_jax.hand.chain import FingerChain, HandFrame, finger_key
from ftm_jax.hand.ik import dls_step
from ftm_jax.hand import kinematics
from ftm_jax.hand.kinematics import chain_kinematics
from ftm_jax.maps import pruning, sampling, selection
from ftm_jax.maps.grid import voxel_index
from ftm_jax.metrics import composite


class SampleCandidates(NamedTuple):
  """Quasi-random configurations within the joint limits.

  Attributes:
    count: candidates per finger.
    chunk: candidates per chunk.
  """
  count: int
  chunk: int

  @property
  def n_chunks(self) -> int:
    return max(1, math.ceil(self.count / self.chunk))

  @property
  def evaluated(self) -> int:
    return self.n_chunks * self.chunk


class IkCandidates(NamedTuple):
  """``seeds`` IK seeds per target voxel centre, ``iterations`` DLS steps each.

  Attributes:
    seeds: seeds per target.
    iterations: DLS iterations.
    chunk: items (target, seed) per chunk.
    targets: static number of targets per finger (the targets themselves are an argument, padded
      to this count).
  """
  seeds: int
  iterations: int
  chunk: int
  targets: int

  @property
  def n_chunks(self) -> int:
    return max(1, math.ceil(self.targets * self.seeds / self.chunk))

  @property
  def evaluated(self) -> int:
    return self.targets * self.seeds


class GridArgs(NamedTuple):
  """The traced part of a finger's grid: its origin (3,) and voxel edge ()."""
  origin: jnp.ndarray
  voxel_size: jnp.ndarray


def kinematics_batch(mx, frame: HandFrame, chains: tuple[FingerChain, ...], qs, *, gravity: bool,
                     finite_tangents: bool = False):
  """Kinematics (tips, Jacobians, mass matrices, biases) of a batch of whole-hand candidates, one
  configuration per finger each, vmapped over the batch.

  Args:
    mx: MJX model.
    frame: the hand's static frame.
    chains: the fingers' chains.
    qs: tuple of (B, m_f) configurations.
    gravity: compute the gravity torques.
    finite_tangents: forward-mode tangents of the kinematics in ``mx`` that are not finite are 0
      (:func:`ftm_jax.hand.kinematics.finite_tangents`; for gradients in an MJCF tendon routing).

  Returns:
    tuple of :class:`~ftm_jax.hand.kinematics.FingerKinematics` with a leading batch, per finger.
  """
  def kin(mx, qs):
    return jax.vmap(lambda *q: chain_kinematics(mx, frame, chains, q, mass=True,
                                                gravity=gravity))(*qs)
  return (kinematics.finite_tangents(kin) if finite_tangents else kin)(mx, qs)


def coordinate_limits(chain: FingerChain, spec):
  """``(lo, hi)`` (k,) of a finger's independent coordinates: its free joints' limits."""
  lo, hi = jnp.asarray(spec.q_min), jnp.asarray(spec.q_max)
  if chain.coupling is None:
    return lo, hi
  free = np.asarray(chain.coupling.free)
  return lo[free], hi[free]


def within_limits(q, spec):
  """(B,) the configurations (B, m) with every joint within its limits (a coupled joint may leave
  its range where the coordinates it follows do not)."""
  lo, hi = jnp.asarray(spec.q_min, q.dtype), jnp.asarray(spec.q_max, q.dtype)
  tol = 1e-6 * (hi - lo)
  return jnp.all((q >= lo - tol) & (q <= hi + tol), axis=-1)


def sample_configurations(key, start, count: int, chains, specs, dtype):
  """Candidate configurations ``start .. start+count-1`` of every finger.

  Each finger has its own stream: the shifted R_d sequence in the dimension of its independent
  coordinates, with the shift drawn from ``key`` folded with the finger's name
  (:func:`ftm_jax.hand.chain.finger_key`), scaled into those coordinates' limits and expanded to
  all its joints (:meth:`ftm_jax.hand.chain.FingerChain.expand`). So a finger's candidates, and
  hence its map, are the same whichever other fingers are built with it.

  Args:
    key: PRNG key.
    start: index of the first candidate (may be traced).
    count: number of candidates (static).
    chains: the fingers' chains (their names pick the streams).
    specs: the fingers' specs (joint limits).
    dtype: float dtype.

  Returns:
    One (count, m_f) array of full joint configurations per finger.
  """
  out = []
  for chain, spec in zip(chains, specs):
    u = sampling.rd_points(finger_key(key, chain), start, count, chain.num_coordinates, dtype)
    lo, hi = coordinate_limits(chain, spec)
    coords = jax.vmap(sampling.configurations, in_axes=(0, None, None))(u, lo, hi)
    out.append(coords if chain.coupling is None else jax.vmap(chain.expand)(coords))
  return out


def states_program(frame: HandFrame, chains: tuple[FingerChain, ...], shapes, source, *,
                   model: str, gravity: bool, progress: Callable | None = None, devices=None,
                   remat: bool = False, finite_tangents: bool = False,
                   prune: pruning.PruneSettings | None = None):
  """The candidate loop as a function ``run(mx, specs, key, grids, targets) -> tuple[VoxelState]``.

  Args:
    frame: the hand's static frame.
    chains: the fingers' chains.
    shapes: one static grid shape (nx, ny, nz) per finger.
    source: :class:`SampleCandidates` or :class:`IkCandidates`.
    model: fingertip force model.
    gravity: gravity torque bias.
    progress: optional ``callback(done_chunks, total_chunks)`` called from inside the loop.
    devices: None or several devices to shard the chunks over.
    remat: recompute each chunk in the backward pass (for gradients through the loop).
    finite_tangents: see :func:`kinematics_batch` (design gradients in an MJCF tendon routing).
    prune: None (every candidate evaluated in full) or :class:`~ftm_jax.maps.pruning.PruneSettings`:
      the fingers where :func:`~ftm_jax.maps.pruning.prunable` holds evaluate in full only the
      candidates that can change their map (the same states; not differentiable).

  Returns:
    ``run(mx, specs, key, grids, targets)``: ``grids`` one :class:`GridArgs` per finger; ``targets``
    None for sampling, or per finger ``(points (T, 3), real (T,) bool)`` for IK.
  """
  n_chunks = source.n_chunks
  chunk = source.chunk
  width = linalg.unaliased(chunk)  # a chunk is computed with `width - chunk` dead candidates more
  sizes = tuple(int(np.prod(s)) for s in shapes)
  ik = isinstance(source, IkCandidates)

  def run(mx, specs, key, grids, targets):
    dtype = mx.body_pos.dtype
    states = tuple(selection.init_state(v, len(c.qpos_adr), np.shape(s.directions)[0], dtype)
                   for v, c, s in zip(sizes, chains, specs))
    pruned = (pruning.prunable(specs, chains, model) if prune is not None
              else (False,) * len(chains))
    bindings = tuple(pruning.init_binding(s.num_tendons) if p else None
                     for s, p in zip(specs, pruned))

    def make_body(mx, specs, key, grids, targets):
      def body(carry, c):
        states, bindings = carry
        qs = sample_configurations(key, c * chunk, width, chains, specs, dtype)
        item = c * chunk + jnp.arange(width)
        own = jnp.arange(width) < chunk  # the padding (next chunk's first items) is dead here
        if ik:
          live = own & (item < source.evaluated)
          ti = jnp.minimum(item // source.seeds, source.targets - 1)
          goals = [t[ti] for t, _ in targets]

          def step(_, qs):
            kins = jax.vmap(lambda *q: chain_kinematics(mx, frame, chains, q, mass=False))(*qs)
            out = []
            for k, g, q, s, ch in zip(kins, goals, qs, specs, chains):  # DLS in the coordinates
              lo, hi = coordinate_limits(ch, s)
              u = jax.vmap(dls_step, in_axes=(0, 0, 0, None, None))(k.jac, g - k.tip,
                                                                    jax.vmap(ch.reduce)(q), lo, hi)
              out.append(jax.vmap(ch.expand)(u))
            return out
          qs = jax.lax.fori_loop(0, source.iterations, step, qs)
        else:
          live = own & (item < source.count)
        kins = kinematics_batch(mx, frame, chains, qs, gravity=gravity,
                                finite_tangents=finite_tangents)
        new, new_bindings = [], []
        for f, (st, shape, g, q, k) in enumerate(zip(states, shapes, grids, qs, kins)):
          flat, inside = voxel_index(k.tip, g.origin, g.voxel_size, shape)
          legal = within_limits(q, specs[f])
          if ik:
            goal_flat, _ = voxel_index(goals[f], g.origin, g.voxel_size, shape)
            asked = live & targets[f][1][ti]
            ok = asked & legal & inside & (flat == goal_flat)  # converged into the target voxel
            counted, missed = ok, asked & ~ok
          else:
            ok = live & legal & inside
            counted, missed = live & legal, live & legal & ~inside
          bd = bindings[f]
          if pruned[f]:
            st, bd = pruning.fold(st, bd, specs[f], q, k.jac, k.mass, k.bias(gravity), flat, ok,
                                  counted, missed, prune)
          else:
            a = composite.assess_batch(specs[f], k.jac, k.mass, q, bias=k.bias(gravity),
                                       model=model, coupling=k.coupling)
            st = selection.update_state(selection.account(st, a.radius, counted, missed, chunk),
                                        flat, ok, q, a)
          new.append(st)
          new_bindings.append(bd)
        if progress is not None:
          jax.debug.callback(progress, c + 1, n_chunks)
        return (tuple(new), tuple(new_bindings)), None
      return body

    return selection.run_chunks(make_body, (mx, specs, key, grids, targets), states, n_chunks,
                                devices, remat=remat, extra=bindings)

  return run


def map_program(frame, chains, shapes, source, *, model, gravity, progress=None, devices=None,
                prune=None):
  """The map builder's program: :func:`states_program` (``prune``: see there), then each finger's
  DMI normalisation and FtM (:func:`ftm_jax.maps.selection.finish`).

  Returns:
    ``run(mx, specs, key, grids, targets, r_refs) -> tuple[(VoxelState, reachable, dmi, ftm)]``
    (flat over each grid); an ``r_refs`` entry > 0 replaces that finger's own R_max.
  """
  states = states_program(frame, chains, shapes, source, model=model, gravity=gravity,
                          progress=progress, devices=devices, prune=prune)

  def run(mx, specs, key, grids, targets, r_refs):
    out = states(mx, specs, key, grids, targets)
    return tuple((st, *selection.finish(st, r)) for st, r in zip(out, r_refs))
  return run
