"""Zonotopes: exact H-representations, ray shooting and inscribed balls.

A zonotope is ``Z = {c + G u : |u|_inf <= 1}`` with centre ``c`` (d,) and generators ``G`` (d, n).
The torque set of a tendon-driven finger, ``P_tau = C [f_min, f_max]^n`` (paper eq. 13), is one, and
so are its linear images ``P_fft = J^{+T} P_tau`` (eq. 14) and ``P_acc = J M^{-1} P_tau`` (eq. 19).

The support function of Z is ``h(a) = a.c + sum_k |a.g_k|``. Every facet of a full-dimensional
zonotope in R^d is parallel to d-1 of its generators, so its normal is the generalised cross product
of those generators and ``{x : a.x <= h(a)}`` over all (d-1)-subsets and both signs is the exact
H-representation (the hyperplane-shifting method). Subsets whose generators are linearly dependent
(parallel or zero generators) give no facet and are masked out (``valid`` is False for them).

Batching: every function here also accepts a trailing batch, ``center`` (d, *batch) and
``generators`` (d, n, *batch), and returns arrays with the same trailing batch (``normals``
(K, d, *batch), ``offsets`` (K, *batch), ...). Per-configuration calls simply have no batch axes and
compose with ``jax.vmap``; the trailing layout is the fast path used by maps (see
:mod:`ftm_jax.geometry.linalg`). The R^m facets (:func:`facets_nd`) are unbatched: they are built once
per finger.

References:
  Gouttefarde, Krut, "Characterization of parallel manipulator available wrench set facets",
  Advances in Robot Kinematics, 2010 (hyperplane shifting).
  Skuric, Padois, Daney, "pycapacity", JOSS 2023 (``hyper_plane_shift_method``).
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg


class Zonotope(NamedTuple):
  """``{center + generators @ u : |u|_inf <= 1}``.

  Attributes:
    center: (d, *batch) centre.
    generators: (d, n, *batch) generators, one per column.
  """
  center: jnp.ndarray
  generators: jnp.ndarray


class HalfSpaces(NamedTuple):
  """``{x : normals[k] . x <= offsets[k] for every k with valid[k]}``.

  Attributes:
    normals: (K, d, *batch) unit outward normals (invalid entries: arbitrary unit vectors).
    offsets: (K, *batch) offsets ``h``; the signed distance of the origin to facet k.
    valid: (K, *batch) bool, False for generator subsets that do not span a facet.
  """
  normals: jnp.ndarray
  offsets: jnp.ndarray
  valid: jnp.ndarray


def box_zonotope(coupling: jnp.ndarray, f_min, f_max, bias=None) -> Zonotope:
  """The torque zonotope ``P_tau = {C f - bias : f_min <= f <= f_max}`` (eq. 13).

  Args:
    coupling: (m, n) coupling matrix C (moment arms, metres).
    f_min: scalar or (n,) lower tendon forces (N).
    f_max: scalar or (n,) upper tendon forces (N).
    bias: optional (m, *batch) joint-torque bias subtracted from every torque (gravity ``G(q)``,
      paper footnote 3); None for none.

  Returns:
    The zonotope with centre ``C (f_min + f_max) / 2 - bias`` and generators
    ``C diag((f_max - f_min) / 2)``.
  """
  coupling = jnp.asarray(coupling)
  n = coupling.shape[-1]
  f_min = jnp.broadcast_to(jnp.asarray(f_min, coupling.dtype), (n,))
  f_max = jnp.broadcast_to(jnp.asarray(f_max, coupling.dtype), (n,))
  center = linalg.matvec(coupling, (f_min + f_max) / 2)
  if bias is not None:
    bias = jnp.asarray(bias, coupling.dtype)
    center = linalg.pad_batch(center, 1, bias.ndim - 1) - bias
  return Zonotope(center, coupling * ((f_max - f_min) / 2)[None, :])


def linear_image(a: jnp.ndarray, z: Zonotope) -> Zonotope:
  """The image ``A Z`` of a zonotope under a linear map ``A`` (k, d)."""
  return Zonotope(linalg.matvec(a, z.center), linalg.matmul(a, z.generators))


def support(z: Zonotope, a: jnp.ndarray) -> jnp.ndarray:
  """Support function ``h_Z(a) = max_{x in Z} a.x = a.c + sum_k |a.g_k|`` of an unbatched zonotope;
  a is (..., d)."""
  return a @ z.center + jnp.sum(jnp.abs(a @ z.generators), axis=-1)


def _rtol(dtype) -> float:
  return 1000.0 * float(jnp.finfo(dtype).eps)


def _spread(dots, gsq, own) -> jnp.ndarray:
  """``sum_k |a_s . g_k|`` over axis 1 of ``dots`` (S, n, *batch), with the terms that vanish
  identically set to exactly 0.

  ``a_s . g_k`` is 0 by construction for the generators that span ``a_s`` (``own``, a static (S, n)
  mask) and, up to rounding, for generators parallel to them (C4's identical columns 4 and 8). ``|.|``
  has no derivative at 0, and under jit XLA may evaluate such a rounding-level value with different
  signs in the forward and the backward fusions, which breaks the cancellation in the chain rule
  (O(1) errors in ``jit(grad(...))``, correct values). Their true derivative is 0, so they are zeroed:
  the own ones by the mask, the others where ``|a_s . g_k| <= 100 eps |g_k|`` (an offset error of at
  most that, far below float32's 1e-4 agreement with LPs; 1000 eps would not be).
  """
  nb = dots.ndim - 2
  own = linalg.pad_batch(jnp.asarray(own), 2, nb)
  tiny = own | (dots * dots <= (100.0 * jnp.finfo(dots.dtype).eps) ** 2 * gsq[None])
  return linalg.sum_leading(jnp.moveaxis(jnp.abs(jnp.where(tiny, 0.0, dots)), 1, 0))


def _own(n: int, k: int) -> np.ndarray:
  """(C(n, k), n) bool: row s marks the generators of the s-th k-subset (lexicographic)."""
  own = np.zeros((math.comb(n, k), n), dtype=bool)
  for s, sub in enumerate(itertools.combinations(range(n), k)):
    own[s, list(sub)] = True
  return own


def _facets_3d(z: Zonotope) -> HalfSpaces:
  """Facets in R^3 from pairs i < j of generators, ``a_ij = g_i x g_j``, built from static slices only
  (no gathers, no tiny matmuls), for any trailing batch."""
  g = z.generators  # (3, n, *batch)
  c = linalg.pad_batch(z.center, 1, g.ndim - 2)
  n = g.shape[1]
  blocks = []
  for i in range(n - 1):
    gi, rest = g[:, i:i + 1], g[:, i + 1:]
    blocks.append(jnp.stack([gi[1] * rest[2] - gi[2] * rest[1],
                             gi[2] * rest[0] - gi[0] * rest[2],
                             gi[0] * rest[1] - gi[1] * rest[0]], axis=0))
  a = jnp.concatenate(blocks, axis=1)  # (3, S, *batch), S = n (n - 1) / 2, lexicographic pairs
  gsq = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]  # (n, *batch)
  gprod = jnp.concatenate([gsq[i:i + 1] * gsq[i + 1:] for i in range(n - 1)], axis=0)
  sq = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]  # (S, *batch)
  valid = sq > (_rtol(g.dtype) ** 2) * gprod
  inv = jnp.where(valid, 1.0 / jnp.sqrt(jnp.where(valid, sq, 1.0)), 0.0)
  unit = a * inv[None]
  unit = unit.at[0].set(jnp.where(valid, unit[0], 1.0))  # arbitrary unit normal where masked
  dots = (unit[0][:, None] * g[0][None] + unit[1][:, None] * g[1][None]
          + unit[2][:, None] * g[2][None])  # (S, n, *batch)
  spread = _spread(dots, gsq, _own(n, 2))
  centre = unit[0] * c[0] + unit[1] * c[1] + unit[2] * c[2]
  normals = jnp.swapaxes(unit, 0, 1)  # (S, 3, *batch)
  return HalfSpaces(
      normals=jnp.concatenate([normals, -normals], axis=0),
      offsets=jnp.concatenate([spread + centre, spread - centre], axis=0),
      valid=jnp.concatenate([valid, valid], axis=0),
  )


def facets(z: Zonotope) -> HalfSpaces:
  """Exact H-representation of a zonotope in R^d, d >= 2.

  For every (d-1)-subset of generators, the normal is their generalised cross product (for d = 3 the
  ordinary cross product of a pair), normalised; both signs are kept. A subset is a facet candidate
  only if the normal's length exceeds ``1000 eps`` times the product of the generators' lengths
  (Hadamard's bound), so parallel, zero or otherwise dependent generators are masked.

  Args:
    z: zonotope with d-dimensional centre and n >= d-1 generators.

  Returns:
    HalfSpaces with ``K = 2 C(n, d-1)`` rows: the normals ``+a`` of the subsets in lexicographic
    order, then ``-a``.
  """
  g = z.generators
  d, n = g.shape[:2]
  if d == 3:
    return _facets_3d(z)
  if g.ndim != 2:
    raise ValueError("facets in R^d, d != 3, are built unbatched (once per finger); got generators "
                     f"of shape {g.shape}")
  idx = linalg.subsets(n, d - 1)  # (S, d-1)
  sub = jnp.moveaxis(g[:, idx], 0, 1)  # (S, d, d-1)
  raw = linalg.generalized_cross(sub)  # (S, d)
  sq = jnp.sum(raw * raw, axis=-1)
  gn = jnp.prod(jnp.sum(sub * sub, axis=-2), axis=-1)  # product of squared generator lengths
  valid = sq > (_rtol(g.dtype) ** 2) * gn
  safe_sq = jnp.where(valid, sq, 1.0)
  unit = jnp.where(valid[:, None], raw, jnp.eye(d, dtype=g.dtype)[0]) / jnp.sqrt(safe_sq)[:, None]
  spread = _spread((unit @ g)[:, :, None], jnp.sum(g * g, axis=0)[:, None], _own(n, d - 1))[:, 0]
  centre = unit @ z.center
  return HalfSpaces(
      normals=jnp.concatenate([unit, -unit], axis=0),
      offsets=jnp.concatenate([spread + centre, spread - centre], axis=0),
      valid=jnp.concatenate([valid, valid], axis=0),
  )


def facets_3d(z: Zonotope) -> HalfSpaces:
  """Facets of a zonotope in R^3 by hyperplane shifting over pairs of generators; see :func:`facets`."""
  if z.generators.shape[0] != 3:
    raise ValueError(f"facets_3d needs a zonotope in R^3, got dimension {z.generators.shape[0]}")
  return facets(z)


def facets_nd(z: Zonotope) -> HalfSpaces:
  """Facets of a zonotope in R^m from generalised cross products of (m-1)-subsets; see :func:`facets`."""
  return facets(z)


def shift(h: HalfSpaces, offset: jnp.ndarray) -> HalfSpaces:
  """The half-spaces of ``P + offset`` from those of ``P``: ``h_k -> h_k + a_k . offset``."""
  nb = max(h.normals.ndim - 2, jnp.ndim(offset) - 1)
  normals = linalg.pad_batch(h.normals, 2, nb)
  offset = linalg.pad_batch(offset, 1, nb)
  dot = linalg.sum_leading(jnp.stack([normals[:, c] * offset[c] for c in range(normals.shape[1])]))
  return h._replace(offsets=linalg.pad_batch(h.offsets, 1, nb) + dot)


class Ray(NamedTuple):
  """Result of ray shooting from the origin.

  Attributes:
    length: ``max{z >= 0 : z d in P}``, or 0 where the ray misses P (see ``hit``).
    hit: False where no ``z >= 0`` has ``z d`` in P, or where P does not bound the ray (a degenerate,
      flat H-representation, or a direction with no facet ahead of it).
  """
  length: jnp.ndarray
  hit: jnp.ndarray


def ray_lengths(h: HalfSpaces, directions: jnp.ndarray) -> Ray:
  """Ray shooting from the origin along each row of ``directions`` (r, d): the largest z >= 0 with
  ``z * d`` in the polytope.

  ``max{z >= 0 : a_k . (z d) <= h_k  for all k}``: facets ahead of the ray (``a.d > 0``) bound z from
  above by ``h/(a.d)``, facets behind it (``a.d < 0``) bound it from below, facets parallel to it
  require ``h >= 0``. The result is the upper bound where the bounds are consistent. Directions need
  not be unit: the answer is in units of their length.

  Args:
    h: H-representation of the polytope (K facets, any trailing batch).
    directions: (r, d, *batch) directions.

  Returns:
    A :class:`Ray` with (r, *batch) ``length`` and ``hit``.
  """
  nb = max(h.normals.ndim - 2, jnp.ndim(directions) - 2)
  normals = linalg.pad_batch(h.normals, 2, nb)
  dirs = linalg.pad_batch(directions, 2, nb)
  ad = linalg.sum_leading(jnp.stack([dirs[:, None, c] * normals[None, :, c]
                                     for c in range(normals.shape[1])]))  # (r, K, *batch)
  valid = linalg.pad_batch(h.valid, 1, nb)[None]
  off = linalg.pad_batch(h.offsets, 1, nb)[None]
  ahead = valid & (ad > 0)
  behind = valid & (ad < 0)
  level = valid & (ad == 0)
  inf = jnp.asarray(jnp.inf, ad.dtype)
  upper = jnp.min(jnp.where(ahead, off / jnp.where(ahead, ad, 1.0), inf), axis=1)
  lower = jnp.max(jnp.where(behind, off / jnp.where(behind, ad, 1.0), -inf), axis=1)
  lower = jnp.maximum(lower, 0.0)
  level_ok = jnp.all(jnp.where(level, off >= 0, True), axis=1)
  hit = jnp.isfinite(upper) & (upper >= lower) & level_ok
  length = jnp.where(hit, jnp.where(jnp.isfinite(upper), upper, 0.0), 0.0)
  return Ray(length, hit)


def ray_length(h: HalfSpaces, direction: jnp.ndarray) -> Ray:
  """Ray shooting along one direction (d, *batch); see :func:`ray_lengths`."""
  r = ray_lengths(h, jnp.asarray(direction)[None])
  return Ray(r.length[0], r.hit[0])


def inscribed_radius(h: HalfSpaces) -> jnp.ndarray:
  """Radius of the largest ball centred at the origin inside the polytope.

  ``R = max(0, min_k h_k)`` over valid facets with unit normals (Graettinger and Krogh's acceleration
  radius when applied to ``P_acc``). A polytope that does not contain the origin, a flat one
  (rank-deficient image) and one with no valid facet all give 0.

  Args:
    h: H-representation with unit normals, as from :func:`facets`.

  Returns:
    Radius, shape (*batch).
  """
  inf = jnp.asarray(jnp.inf, h.offsets.dtype)
  r = jnp.min(jnp.where(h.valid, h.offsets, inf), axis=0)
  return jnp.where(jnp.isfinite(r), jnp.maximum(r, 0.0), 0.0)


def contains_origin(h: HalfSpaces) -> jnp.ndarray:
  """True where the origin satisfies every valid facet inequality (``h_k >= 0``)."""
  return jnp.all(jnp.where(h.valid, h.offsets >= 0, True), axis=0)
