"""Upper bounds of FI and ``R(P_acc)`` from a few facets, for skipping candidates exactly.

Both metrics are minima over a zonotope's facets (paper eqs. 17 and 20): a peak force is the
smallest ``h(a) / (a.d)`` over the facets ahead of its ray, ``R(P_acc)`` the smallest ``h(a)``. Any
subset of the facets therefore bounds them from above, and so bounds the map's ranking score
``JLI * R * FI`` (:meth:`ftm_jax.metrics.composite.Assessment.score`). A candidate whose bound does
not beat its voxel's best cannot be selected, so the map builder evaluates only the others in full
(:mod:`ftm_jax.maps.pruning`): the selected map is the same.

The facets used are those of k generator pairs (of the n (n - 1) / 2 that span the facets in R^3),
chosen at run time; :func:`exact` also reports which pair bound each metric, so the caller can keep
choosing the pairs that bind most often. Box tendon limits and the projection model (eq. 14) only:
the sets are then the zonotopes of :func:`ftm_jax.metrics.force.projected_force_set` and
:func:`ftm_jax.metrics.dynamic.acceleration_zonotope`.

References:
  Li et al. 2024, eqs. 14, 17, 19-20.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg
from ftm_jax.geometry import zonotope as zt
from ftm_jax.metrics import dynamic, force
from ftm_jax.metrics.spec import FingerSpec


class Prepared(NamedTuple):
  """The two zonotopes behind one finger's FI and ``R(P_acc)``, trailing batch.

  Attributes:
    force: the :class:`~ftm_jax.metrics.force.ProjectedForceSet` (eq. 14).
    acc: ``P_acc`` (eq. 19).
  """
  force: force.ProjectedForceSet
  acc: zt.Zonotope


class Exact(NamedTuple):
  """The exact metrics of :func:`exact` (trailing batch) and the pairs that bound them.

  Attributes:
    peak_forces: (r, *batch) peak forces (N).
    hit: (r, *batch) False where a peak force is the defined fallback 0.
    fi: (*batch) Force Index (eq. 17).
    radius: (*batch) ``R(P_acc)`` (eq. 20).
    force_pair: (r, *batch) int32 index (lexicographic, :func:`pairs`) of the generator pair whose
      facet bounds each peak force (meaningful where ``hit``).
    acc_pair: (*batch) int32 index of the pair whose facet is nearest the origin in ``P_acc``.
  """
  peak_forces: jnp.ndarray
  hit: jnp.ndarray
  fi: jnp.ndarray
  radius: jnp.ndarray
  force_pair: jnp.ndarray
  acc_pair: jnp.ndarray


def applies(spec: FingerSpec, model: str) -> bool:
  """Whether the bounds describe the finger's metrics: box limits (no ``constraints``), full-rank
  sets (not ``actuation="mjcf"``, which may be underactuated) and the projection model."""
  return spec.constraints is None and spec.actuation != "mjcf" and model == "projection"


def pairs(n: int) -> np.ndarray:
  """(n (n - 1) / 2, 2) the generator pairs ``i < j`` in lexicographic order, the order of the facet
  rows of :func:`ftm_jax.geometry.zonotope.facets` in R^3."""
  return np.asarray(list(itertools.combinations(range(n), 2)), np.int32).reshape(-1, 2)


def prepare(spec: FingerSpec, jac, mass, bias=None) -> Prepared:
  """The zonotopes of a trailing batch: jac (3, k, *batch), mass (k, k, *batch), bias (k, *batch).

  Args:
    spec: the finger's specification (:func:`applies` must hold).
    jac: Jacobians.
    mass: mass matrices.
    bias: optional joint-torque biases.

  Returns:
    A :class:`Prepared`.
  """
  dt = jac.dtype
  c = jnp.asarray(spec.coupling, dt)
  d = jnp.asarray(spec.directions, dt)
  return Prepared(force.projected_force_set(jac, c, spec.f_min, spec.f_max, d, bias),
                  dynamic.acceleration_zonotope(jac, mass, c, spec.f_min, spec.f_max, bias=bias))


#: The rounding allowance of a support value, in units of eps (|c| + sum_k |g_k|): the offsets of
#: a facet computed twice (here and by the exact path) differ by a few eps times that scale.
SLACK_EPS = 100.0


def slack(z: zt.Zonotope):
  """The rounding allowance added to the support values of z: ``SLACK_EPS eps (|c| + sum_k
  |g_k|)`` (*batch)."""
  g, c = z.generators, z.center
  scale = linalg.norm_leading(c) + linalg.sum_leading(linalg.norm_leading(g))
  return SLACK_EPS * jnp.finfo(g.dtype).eps * scale


def _mean(values, weights):
  """:func:`ftm_jax.metrics.force.weighted_mean` of bounds that may be ``+inf``: a direction with
  weight 0 adds 0."""
  w = linalg.pad_batch(linalg.as_float(weights), 1, jnp.ndim(values) - 1)
  return force.weighted_mean(jnp.where(w > 0, values, 0.0), weights)


def upper_bounds(p: Prepared, weights, force_pairs, acc_pairs):
  """Upper bounds of FI and ``R(P_acc)`` from the facets of the given generator pairs.

  ``z_i <= min_a (h(a) + s) / (a.d_i)`` over the chosen pairs' facets ahead of ``R d_i`` in W, and
  ``R <= min_a h(a) + s`` over the chosen facets of ``P_acc``
  (:func:`ftm_jax.geometry.zonotope.ray_upper_bounds`, ``radius_upper_bound``), with a rounding
  allowance ``s`` (:func:`slack`); FI's bound is the weighted mean of the peak
  forces' (eq. 17). A bound is ``+inf`` where no chosen facet applies.

  Args:
    p: the :class:`Prepared` zonotopes.
    weights: (r,) the directions' weights.
    force_pairs: (k_f, 2) generator pairs of W (traced or static).
    acc_pairs: (k_a, 2) generator pairs of ``P_acc``.

  Returns:
    ``(fi_bound (*batch), radius_bound (*batch))``, each >= the exact value.
  """
  w, acc = p.force.zonotope, p.acc
  z = zt.ray_upper_bounds(zt.pair_facets(w, force_pairs), p.force.rays, slack=slack(w))
  z = jnp.where(p.force.ok[None], z, 0.0)  # a singular J has every peak force 0
  radius = zt.radius_upper_bound(zt.pair_facets(acc, acc_pairs), slack=slack(acc))
  return _mean(z, weights), radius


def exact(p: Prepared, weights, *, binding: bool = True) -> Exact:
  """The exact peak forces, FI and ``R(P_acc)`` of :class:`Prepared` zonotopes, with the generator
  pairs that bound them: the values of :func:`ftm_jax.metrics.force.peak_forces_batched` and
  :func:`ftm_jax.metrics.dynamic.acceleration_radius_batched` (same functions, same order).

  Args:
    p: the zonotopes.
    weights: (r,) the directions' weights.
    binding: find the binding pairs; False leaves them 0 (on a CPU, finding them costs about a
      quarter of the metrics inside the map's loop).

  Returns:
    An :class:`Exact`.
  """
  z, hit, *force_row = force.projected_peak_forces(p.force, binding=binding)
  h_acc = zt.facets(p.acc)
  radius = zt.inscribed_radius(h_acc)
  fi = force.weighted_mean(z, weights)
  if not binding:
    return Exact(z, hit, fi, radius, jnp.zeros(z.shape, jnp.int32),
                 jnp.zeros(radius.shape, jnp.int32))
  inf = jnp.asarray(jnp.inf, radius.dtype)
  acc_row = jnp.argmin(jnp.where(h_acc.valid, h_acc.offsets, inf), axis=0)
  n_pairs = h_acc.offsets.shape[0] // 2
  return Exact(z, hit, fi, radius, (force_row[0] % n_pairs).astype(jnp.int32),
               (acc_row % n_pairs).astype(jnp.int32))
