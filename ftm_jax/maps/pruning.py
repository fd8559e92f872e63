"""Exact pruning: candidates that cannot beat their voxel's best skip the full facet enumeration.

For each chunk of candidates of a finger, the cheap part is computed for all of them (kinematics,
JLI, and the zonotopes of :func:`ftm_jax.metrics.bounds.prepare`), then upper bounds of FI and
``R(P_acc)`` from a few facets (:func:`ftm_jax.metrics.bounds.upper_bounds`). A candidate goes on
to the exact metrics only if its bound of ``JLI * R * FI`` beats the best score its voxel has so far
or its bound of R beats the running ``R_max``. The others cannot change the map: their exact score
is at most their bound, hence at most the voxel's best (ties go to the earlier candidate), and
their R cannot raise ``R_max``. So the selected map, ``R_max`` and the counts are those of the full
evaluation (:func:`ftm_jax.maps.selection.update_state`).

The survivors are gathered and evaluated in pieces of a fixed size inside a ``lax.while_loop``, as
many pieces as needed. The facets used for the bounds are those of the generator pairs that bound
the exact metrics most often among the first candidates evaluated in full (:class:`Binding`,
carried through the chunks).

Not differentiable (the loop's trip count depends on the data): the design objectives use the full
evaluation.

References:
  Li et al. 2024, Sec. III-E (per-voxel selection), eqs. 17, 20, 24.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ftm_jax.maps import selection
from ftm_jax.metrics import bounds, composite, joint_limits


class PruneSettings(NamedTuple):
  """Static settings of the pruning.

  Attributes:
    force_pairs: generator pairs of the force zonotope W used for the FI bound.
    acc_pairs: generator pairs of ``P_acc`` used for the R bound.
    pieces: a chunk's survivors are evaluated in pieces of ``ceil(chunk / pieces)`` candidates.
    learn: the binding pairs are counted until this many candidates have been evaluated in full
      (one chunk of the CPU default size); the choice of pairs then stays.
  """
  force_pairs: int = 10
  acc_pairs: int = 4
  pieces: int = 8
  learn: int = 16384


class Binding(NamedTuple):
  """How often each generator pair has bound the exact metrics so far (one finger).

  Attributes:
    force: (P,) int32 counts over the peak forces that hit.
    acc: (P,) int32 counts over ``R(P_acc)``.
  """
  force: jnp.ndarray
  acc: jnp.ndarray


def init_binding(num_tendons: int) -> Binding:
  """No counts yet for a finger with ``num_tendons`` generators (P = n (n - 1) / 2 pairs)."""
  p = max(1, num_tendons * (num_tendons - 1) // 2)
  return Binding(jnp.zeros((p,), jnp.int32), jnp.zeros((p,), jnp.int32))


def _chosen(counts, k: int, table):
  """The ``k`` pairs (k, 2) with the largest counts (ties: the lower index)."""
  k = min(k, table.shape[0])
  _, idx = jax.lax.top_k(counts.astype(jnp.float32), k)
  return jnp.asarray(table)[idx]


def fold(state: selection.VoxelState, binding: Binding, spec, q, jac, mass, bias, flat, ok, counted,
         missed, settings: PruneSettings = PruneSettings()):
  """Fold a chunk of B candidates of one finger into its state, evaluating in full only those that
  can change it.

  Args:
    state: the finger's running :class:`~ftm_jax.maps.selection.VoxelState`.
    binding: the finger's :class:`Binding` counts.
    spec: its :class:`~ftm_jax.metrics.FingerSpec` (:func:`ftm_jax.metrics.bounds.applies`).
    q: (B, m) configurations.
    jac: (B, 3, k) Jacobians.
    mass: (B, k, k) mass matrices.
    bias: (B, k) joint-torque biases, or None.
    flat: (B,) flat voxel index of each tip.
    ok: (B,) candidates that may enter the map (as for ``update_state``'s ``valid``).
    counted: (B,) candidates whose R counts towards ``R_max``.
    missed: (B,) candidates counted as ``outside``.
    settings: :class:`PruneSettings`.

  Returns:
    ``(state, binding)``: the state equals the one :func:`~ftm_jax.maps.selection.update_state`
    and :func:`~ftm_jax.maps.selection.account` give with every candidate evaluated, but for
    ``evaluated``, which counts the candidates evaluated in full.
  """
  b = flat.shape[0]
  dt = jac.dtype
  move = lambda x: None if x is None else jnp.moveaxis(x, 0, -1)
  prep = bounds.prepare(spec, move(jac), move(mass), move(bias))
  jli = joint_limits.joint_limit_index_batched(move(q), spec.q_min, spec.q_max)
  table = bounds.pairs(spec.num_tendons)
  fi_ub, r_ub = bounds.upper_bounds(prep, spec.weights, _chosen(binding.force, settings.force_pairs,
                                                                table),
                                    _chosen(binding.acc, settings.acc_pairs, table))
  zero = (jli == 0) | (fi_ub == 0) | (r_ub == 0)  # 0 * inf is no bound; the exact score is 0
  score_ub = jnp.where(zero, 0.0, jli * r_ub * fi_ub)
  grow = 1.0 + 1000.0 * jnp.finfo(dt).eps  # the rounding of the products and means
  v = state.score.shape[0]
  best = state.score[jnp.minimum(flat, v - 1)]
  need = (ok & (score_ub * grow > best)) | (counted & (r_ub * grow > state.r_max))
  total = jnp.sum(need, dtype=jnp.int32)
  state = selection.count_candidates(state, flat, ok)
  state = selection.account(state, jnp.zeros((b,), dt), jnp.zeros((b,), bool), missed, total)

  size = -(-b // settings.pieces)
  order = jnp.nonzero(need, size=b, fill_value=0)[0]
  order = jnp.concatenate([order, jnp.zeros((size * settings.pieces - b,), order.dtype)])

  def piece(carry):
    i, st, bd = carry
    at = i * size + jnp.arange(size)
    idx = jax.lax.dynamic_slice(order, (i * size,), (size,))
    live = at < total
    sub = jax.tree.map(lambda x: jnp.take(x, idx, axis=-1), prep)
    learning = jnp.sum(bd.acc) < settings.learn
    ex = jax.lax.cond(learning, lambda s: bounds.exact(s, spec.weights),
                      lambda s: bounds.exact(s, spec.weights, binding=False), sub)
    a = composite.Assessment(ex.peak_forces.T, ex.hit.T, ex.fi, ex.radius, jli[idx])
    st = selection.update_state(st, flat[idx], ok[idx] & live, q[idx], a, count=False)
    st = selection.account(st, ex.radius, counted[idx] & live, jnp.zeros((size,), bool))
    seen = live & learning
    bd = Binding(bd.force.at[ex.force_pair].add((ex.hit & seen[None]).astype(jnp.int32)),
                 bd.acc.at[ex.acc_pair].add(seen.astype(jnp.int32)))
    return i + 1, st, bd

  _, state, binding = jax.lax.while_loop(lambda c: c[0] * size < total, piece,
                                         (jnp.zeros((), jnp.int32), state, binding))
  return state, binding


def prunable(specs, chains, model: str) -> tuple[bool, ...]:
  """Per finger, whether :func:`fold` applies: :func:`ftm_jax.metrics.bounds.applies` and the
  spec's constant coupling (no MJCF inputs, whose moment arms change with q)."""
  return tuple(bounds.applies(s, model) and c.inputs is None and s.num_tendons >= 2
               for s, c in zip(specs, chains))

