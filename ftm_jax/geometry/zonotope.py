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

import jax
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
    coupling: (m, n) coupling matrix C (moment arms, metres), or (m, n, *batch) per configuration.
    f_min: scalar or (n,) lower tendon forces (N).
    f_max: scalar or (n,) upper tendon forces (N).
    bias: optional (m, *batch) joint-torque bias subtracted from every torque (gravity ``G(q)``,
      paper footnote 3); None for none.

  Returns:
    The zonotope with centre ``C (f_min + f_max) / 2 - bias`` and generators
    ``C diag((f_max - f_min) / 2)``.
  """
  coupling = jnp.asarray(coupling)
  n = coupling.shape[1]
  f_min = jnp.broadcast_to(jnp.asarray(f_min, coupling.dtype), (n,))
  f_max = jnp.broadcast_to(jnp.asarray(f_max, coupling.dtype), (n,))
  center = linalg.matvec(coupling, (f_min + f_max) / 2)
  if bias is not None:
    bias = jnp.asarray(bias, coupling.dtype)
    nb = max(bias.ndim - 1, coupling.ndim - 2)
    center = linalg.pad_batch(center, 1, nb) - linalg.pad_batch(bias, 1, nb)
  half = linalg.pad_batch(((f_max - f_min) / 2)[None, :], 2, coupling.ndim - 2)
  return Zonotope(center, coupling * half)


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
  if n < 2:  # no pair: no facet of a full-dimensional zonotope
    batch = jnp.broadcast_shapes(g.shape[2:], c.shape[1:])
    return HalfSpaces(jnp.zeros((0, 3) + batch, g.dtype), jnp.zeros((0,) + batch, g.dtype),
                      jnp.zeros((0,) + batch, bool))
  blocks = []
  for i in range(n - 1):
    gi, rest = g[:, i:i + 1], g[:, i + 1:]
    blocks.append(jnp.stack([gi[1] * rest[2] - gi[2] * rest[1],
                             gi[2] * rest[0] - gi[0] * rest[2],
                             gi[0] * rest[1] - gi[1] * rest[0]], axis=0))
  a = jnp.concatenate(blocks, axis=1)  # (3, S, *batch), S = n (n - 1) / 2, lexicographic pairs
  gsq = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]  # (n, *batch)
  gprod = jnp.concatenate([gsq[i:i + 1] * gsq[i + 1:] for i in range(n - 1)], axis=0)
  return _pair_halfspaces(a, g, c, gsq, gprod, _own(n, 2), _rtol(g.dtype))


def _pair_halfspaces(a, g, c, gsq, gprod, own, rtol) -> HalfSpaces:
  """Both signs of the pair normals ``a`` (3, S, *batch) (unnormalised cross products of the pairs
  marked by ``own`` (S, n)) with the zonotope's support offsets; a pair is valid where
  ``|a|^2 > rtol^2 |g_i|^2 |g_j|^2`` (``gprod``)."""
  sq = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]  # (S, *batch)
  valid = sq > (rtol ** 2) * gprod
  inv = jnp.where(valid, 1.0 / jnp.sqrt(jnp.where(valid, sq, 1.0)), 0.0)
  unit = a * inv[None]
  unit = unit.at[0].set(jnp.where(valid, unit[0], 1.0))  # arbitrary unit normal where masked
  dots = (unit[0][:, None] * g[0][None] + unit[1][:, None] * g[1][None]
          + unit[2][:, None] * g[2][None])  # (S, n, *batch)
  spread = _spread(dots, gsq, own)
  centre = unit[0] * c[0] + unit[1] * c[1] + unit[2] * c[2]
  normals = jnp.swapaxes(unit, 0, 1)  # (S, 3, *batch)
  return HalfSpaces(
      normals=jnp.concatenate([normals, -normals], axis=0),
      offsets=jnp.concatenate([spread + centre, spread - centre], axis=0),
      valid=jnp.concatenate([valid, valid], axis=0),
  )


def pair_facets(z: Zonotope, pairs, *, margin: float = 100.0) -> HalfSpaces:
  """The rows of :func:`facets` of a zonotope in R^3 that belong to the given generator pairs: a
  subset of its facets, chosen at run time.

  Each row is a supporting half-space of Z, so the bounds it gives are upper bounds of the exact
  ones: :func:`radius_upper_bound` of ``R``, :func:`ray_upper_bounds` of ray lengths. A pair counts
  as valid only where its cross product is ``margin`` times longer than :func:`facets` requires, so
  every valid row here is, rounding included, a valid row of :func:`facets` too.

  Args:
    z: zonotope in R^3 (centre (3, *batch), generators (3, n, *batch)).
    pairs: (k, 2) integer generator indices ``i != j`` (may be traced).
    margin: the validity threshold relative to :func:`facets`' (>= 1).

  Returns:
    HalfSpaces with 2k rows: ``+a`` of every pair, then ``-a``.
  """
  g = z.generators
  c = linalg.pad_batch(z.center, 1, g.ndim - 2)
  n = g.shape[1]
  pairs = jnp.asarray(pairs)
  gi, gj = jnp.take(g, pairs[:, 0], axis=1), jnp.take(g, pairs[:, 1], axis=1)  # (3, k, *batch)
  a = jnp.stack([gi[1] * gj[2] - gi[2] * gj[1], gi[2] * gj[0] - gi[0] * gj[2],
                 gi[0] * gj[1] - gi[1] * gj[0]], axis=0)
  gsq = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
  gprod = jnp.take(gsq, pairs[:, 0], axis=0) * jnp.take(gsq, pairs[:, 1], axis=0)
  cols = jnp.arange(n)[None, :]
  own = (cols == pairs[:, :1]) | (cols == pairs[:, 1:])
  return _pair_halfspaces(a, g, c, gsq, gprod, own, margin * _rtol(g.dtype))


def facets(z: Zonotope, *, lower_rank: bool = False) -> HalfSpaces:
  """Exact H-representation of a zonotope in R^d, d >= 2.

  For every (d-1)-subset of generators, the normal is their generalised cross product (for d = 3 the
  ordinary cross product of a pair), normalised; both signs are kept. A subset is a facet candidate
  only if the normal's length exceeds ``1000 eps`` times the product of the generators' lengths
  (Hadamard's bound), so parallel, zero or otherwise dependent generators are masked.

  That is the whole H-representation of a full-dimensional zonotope. A lower-dimensional one (its
  generators span fewer than d dimensions: an underactuated finger's force set) has none of its
  own: with ``lower_rank`` (d = 2 or 3), the half-spaces of its affine hull and of its relative
  boundary are added, valid only at the rank the generators have: for a planar zonotope in R^3 the
  plane (both sides) and the in-plane edges ``n x g_k``; for a segment the two planes through it
  and its two caps; for a point six planes. The ranks are decided to ``1000 eps`` relative.

  Args:
    z: zonotope with d-dimensional centre and n >= d-1 generators; a trailing batch is allowed.
    lower_rank: also describe zonotopes of lower dimension exactly (d = 2 or 3).

  Returns:
    HalfSpaces with ``K = 2 C(n, d-1)`` rows (plus, with ``lower_rank``, the rows of the lower-rank
    descriptions, masked by rank): the normals ``+a`` of the subsets in lexicographic order, then
    ``-a``.
  """
  g = z.generators
  d, n = g.shape[:2]
  if d == 3:
    h = _facets_3d(z)
    return _concat(h, _lower_rank_3d(z)) if lower_rank else h
  if d == 2 and lower_rank:
    return _facets_2d(z)
  if g.ndim != 2:
    return _batched(facets, z)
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


def _batched(fn, z: Zonotope) -> HalfSpaces:
  """``fn`` of a zonotope with a trailing batch, by ``vmap`` over the flattened batch (for the R^d
  facets, d != 3, of per-configuration torque zonotopes)."""
  d, n = z.generators.shape[:2]
  batch = z.generators.shape[2:]
  g = z.generators.reshape((d, n, -1))
  c = jnp.broadcast_to(linalg.pad_batch(z.center, 1, len(batch)), (d,) + batch).reshape((d, -1))
  h = jax.vmap(lambda gi, ci: fn(Zonotope(ci, gi)), in_axes=(2, 1), out_axes=-1)(g, c)
  return HalfSpaces(h.normals.reshape(h.normals.shape[:2] + batch),
                    h.offsets.reshape(h.offsets.shape[:1] + batch),
                    h.valid.reshape(h.valid.shape[:1] + batch))


def _concat(*hs: HalfSpaces) -> HalfSpaces:
  nb = max(h.normals.ndim - 2 for h in hs)
  shape = jnp.broadcast_shapes(*(h.offsets.shape[1:] for h in hs))
  fit = lambda x, core: jnp.broadcast_to(linalg.pad_batch(x, core, nb), x.shape[:core] + shape)
  return HalfSpaces(jnp.concatenate([fit(h.normals, 2) for h in hs], axis=0),
                    jnp.concatenate([fit(h.offsets, 1) for h in hs], axis=0),
                    jnp.concatenate([fit(h.valid, 1) for h in hs], axis=0))


def _unit(v, axis=0):
  """``v / |v|`` over ``axis`` (size 2 or 3) and ``|v|^2``; 0 where v is 0."""
  sq = linalg.sum_leading(jnp.moveaxis(v * v, axis, 0))
  inv = jnp.where(sq > 0, 1.0 / jnp.sqrt(jnp.where(sq > 0, sq, 1.0)), 0.0)
  return v * jnp.expand_dims(inv, axis), sq


def _halfspaces_of(normals, z: Zonotope, valid) -> HalfSpaces:
  """Both signs of unit ``normals`` (K, d, *batch) with the zonotope's support offsets."""
  g = z.generators
  c = linalg.pad_batch(z.center, 1, g.ndim - 2)
  d = g.shape[0]
  dots = linalg.sum_leading(jnp.stack([normals[:, i][:, None] * g[i][None] for i in range(d)]))
  gsq = linalg.sum_leading(g * g)
  spread = _spread(dots, gsq, np.zeros(dots.shape[:2], bool))  # (K, *batch)
  centre = linalg.sum_leading(jnp.stack([normals[:, i] * c[i][None] for i in range(d)]))
  return HalfSpaces(jnp.concatenate([normals, -normals], axis=0),
                    jnp.concatenate([spread + centre, spread - centre], axis=0),
                    jnp.concatenate([valid, valid], axis=0))


def _ranks_3d(z: Zonotope):
  """``(rank3, rank2, rank1, plane normal n*, longest unit generator)`` of a zonotope in R^3."""
  g = z.generators  # (3, n, *batch)
  n = g.shape[1]
  tol2 = _rtol(g.dtype) ** 2
  gsq = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]  # (n, *batch)
  pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
  best_sq = jnp.zeros(g.shape[2:], g.dtype)
  best = jnp.zeros((3,) + g.shape[2:], g.dtype)
  best_rel = jnp.zeros(g.shape[2:], bool)
  for i, j in pairs:  # the pair with the largest cross product spans the plane
    a = jnp.stack([g[1, i] * g[2, j] - g[2, i] * g[1, j], g[2, i] * g[0, j] - g[0, i] * g[2, j],
                   g[0, i] * g[1, j] - g[1, i] * g[0, j]])
    sq = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    take = sq > best_sq
    best_sq = jnp.where(take, sq, best_sq)
    best = jnp.where(take[None], a, best)
    best_rel = jnp.where(take, sq > tol2 * gsq[i] * gsq[j], best_rel)
  plane, _ = _unit(best)
  off = (plane[0][None] * g[0] + plane[1][None] * g[1] + plane[2][None] * g[2])  # (n, *batch)
  rank3 = best_rel & jnp.any(off * off > tol2 * gsq, axis=0)
  k = jnp.argmax(gsq, axis=0)
  longest = jnp.take_along_axis(g, k[None, None], axis=1)[:, 0]
  tiny = jnp.finfo(g.dtype).tiny
  rank1 = jnp.max(gsq, axis=0) > tiny
  rank2 = best_rel & ~rank3
  return rank3, rank2, rank1 & ~best_rel, plane, _unit(longest)[0]


def _lower_rank_3d(z: Zonotope) -> HalfSpaces:
  """The extra half-spaces that describe a planar, linear or point zonotope in R^3 exactly (masked
  by rank; see :func:`facets`)."""
  g = z.generators
  nb = g.ndim - 2
  n = g.shape[1]
  rank3, rank2, rank1, plane, line = _ranks_3d(z)
  rank0 = ~rank3 & ~rank2 & ~rank1
  cross = lambda a, b: jnp.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                                  a[0] * b[1] - a[1] * b[0]])
  # planar: the plane, and one in-plane edge normal n* x g_k per generator
  edges, esq = _unit(jnp.stack([cross(plane, g[:, k]) for k in range(n)]), axis=1)  # (n, 3, *b)
  gsq = g[0] * g[0] + g[1] * g[1] + g[2] * g[2]
  edge_ok = rank2[None] & (esq > (_rtol(g.dtype) ** 2) * gsq)
  # linear: two planes through the segment, and its caps
  axis = jnp.where(jnp.abs(line[0]) < 0.6, 1.0, 0.0)
  ref = jnp.stack([axis, 1.0 - axis, jnp.zeros_like(axis)])
  side1, _ = _unit(cross(line, ref))
  side2 = cross(line, side1)
  eye = jnp.broadcast_to(linalg.pad_batch(jnp.eye(3, dtype=g.dtype), 2, nb),
                         (3, 3) + g.shape[2:])
  normals = jnp.concatenate([plane[None], edges, side1[None], side2[None], line[None], eye])
  valid = jnp.concatenate([rank2[None], edge_ok, rank1[None], rank1[None], rank1[None],
                           jnp.broadcast_to(rank0[None], (3,) + rank0.shape)])
  return _halfspaces_of(normals, z, valid)


def _facets_2d(z: Zonotope) -> HalfSpaces:
  """The H-representation of a zonotope in R^2, also of one whose generators are parallel (a
  segment: its line, both sides, and its caps) or zero (a point)."""
  g = z.generators  # (2, n, *batch)
  n = g.shape[1]
  nb = g.ndim - 2
  perp, psq = _unit(jnp.stack([jnp.stack([-g[1, k], g[0, k]]) for k in range(n)]), axis=1)
  gsq = g[0] * g[0] + g[1] * g[1]
  tol2 = _rtol(g.dtype) ** 2
  nonzero = psq > jnp.finfo(g.dtype).tiny  # (n, *batch)
  k = jnp.argmax(gsq, axis=0)
  line, lsq = _unit(jnp.take_along_axis(g, k[None, None], axis=1)[:, 0])
  side = jnp.stack([-line[1], line[0]])
  across = side[0][None] * g[0] + side[1][None] * g[1]
  rank2 = jnp.any(across * across > tol2 * gsq, axis=0)
  rank1 = ~rank2 & (lsq > jnp.finfo(g.dtype).tiny)
  rank0 = ~rank2 & ~rank1
  eye = jnp.broadcast_to(linalg.pad_batch(jnp.eye(2, dtype=g.dtype), 2, nb), (2, 2) + g.shape[2:])
  normals = jnp.concatenate([perp, side[None], line[None], eye])
  valid = jnp.concatenate([nonzero & rank2[None], rank1[None], rank1[None],
                           jnp.broadcast_to(rank0[None], (2,) + rank0.shape)])
  return _halfspaces_of(normals, z, valid)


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
  facet: jnp.ndarray | None = None


def ray_lengths(h: HalfSpaces, directions: jnp.ndarray, *, lower_rank: bool = False,
                binding: bool = False) -> Ray:
  """Ray shooting from the origin along each row of ``directions`` (r, d): the largest z >= 0 with
  ``z * d`` in the polytope.

  ``max{z >= 0 : a_k . (z d) <= h_k  for all k}``: facets ahead of the ray (``a.d > 0``) bound z from
  above by ``h/(a.d)``, facets behind it (``a.d < 0``) bound it from below, facets parallel to it
  require ``h >= 0``. The result is the upper bound where the bounds are consistent. Directions need
  not be unit: the answer is in units of their length.

  Args:
    h: H-representation of the polytope (K facets, any trailing batch).
    directions: (r, d, *batch) directions.
    lower_rank: the polytope may be lower-dimensional (``facets(..., lower_rank=True)``): a ray
      meets the two-sided planes of its hull at one z, where the upper and lower bounds agree but
      for rounding, and a ray in such a plane is parallel to it but for rounding; both are decided
      to ``1000 eps`` relative (``100 eps`` of the direction's length for parallel).

    binding: also return, per ray, the row of ``h`` whose half-space bounds it (``facet``).

  Returns:
    A :class:`Ray` with (r, *batch) ``length`` and ``hit`` (and int32 ``facet`` with ``binding``;
    meaningful where ``hit``).
  """
  nb = max(h.normals.ndim - 2, jnp.ndim(directions) - 2)
  if h.offsets.shape[0] == 0:  # no half-space: nothing bounds a ray
    shape = (jnp.shape(directions)[0],) + jnp.broadcast_shapes(h.offsets.shape[1:],
                                                               jnp.shape(directions)[2:])
    return Ray(jnp.zeros(shape, h.offsets.dtype), jnp.zeros(shape, bool))
  normals = linalg.pad_batch(h.normals, 2, nb)
  dirs = linalg.pad_batch(directions, 2, nb)
  ad = linalg.sum_leading(jnp.stack([dirs[:, None, c] * normals[None, :, c]
                                     for c in range(normals.shape[1])]))  # (r, K, *batch)
  valid = linalg.pad_batch(h.valid, 1, nb)[None]
  off = linalg.pad_batch(h.offsets, 1, nb)[None]
  eps = jnp.finfo(ad.dtype).eps
  if lower_rank:
    dlen = jnp.sqrt(linalg.sum_leading(jnp.moveaxis(dirs * dirs, 1, 0)))[:, None]  # (r, 1, *b)
    par = 100.0 * eps * dlen
    scale = jnp.max(jnp.where(valid, jnp.abs(off), 0.0), axis=1, keepdims=True)
    ahead, behind = valid & (ad > par), valid & (ad < -par)
    level = valid & ~ahead & ~behind
    level_ok = jnp.all(jnp.where(level, off >= -1000.0 * eps * scale, True), axis=1)
  else:
    ahead, behind, level = valid & (ad > 0), valid & (ad < 0), valid & (ad == 0)
    level_ok = jnp.all(jnp.where(level, off >= 0, True), axis=1)
  inf = jnp.asarray(jnp.inf, ad.dtype)
  bound = jnp.where(ahead, off / jnp.where(ahead, ad, 1.0), inf)  # (r, K, *batch)
  upper = jnp.min(bound, axis=1)
  lower = jnp.max(jnp.where(behind, off / jnp.where(behind, ad, 1.0), -inf), axis=1)
  lower = jnp.maximum(lower, 0.0)
  if lower_rank:
    slack = 1000.0 * eps * (jnp.abs(upper) + jnp.abs(lower))
    lower = lower - jnp.where(jnp.isfinite(slack), slack, 0.0)
  hit = jnp.isfinite(upper) & (upper >= lower) & level_ok
  length = jnp.where(hit, jnp.where(jnp.isfinite(upper), jnp.maximum(upper, 0.0), 0.0), 0.0)
  facet = jnp.argmin(bound, axis=1).astype(jnp.int32) if binding else None
  return Ray(length, hit, facet)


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
  if h.offsets.shape[0] == 0:  # fewer than d-1 generators: a flat set
    return jnp.zeros(h.offsets.shape[1:], h.offsets.dtype)
  inf = jnp.asarray(jnp.inf, h.offsets.dtype)
  r = jnp.min(jnp.where(h.valid, h.offsets, inf), axis=0)
  return jnp.where(jnp.isfinite(r), jnp.maximum(r, 0.0), 0.0)


def radius_upper_bound(h: HalfSpaces, slack=0.0) -> jnp.ndarray:
  """An upper bound of the inscribed radius from some of a polytope's supporting half-spaces.

  A ball of radius R about the origin inside P lies in every half-space ``a.x <= h`` containing P,
  so ``R <= h`` for each unit ``a``: ``max(0, min_k h_k + slack)`` over the valid rows, ``+inf``
  where none is valid.

  Args:
    h: unit-normal half-spaces containing the polytope (e.g. :func:`pair_facets`).
    slack: added to every offset (a rounding allowance, broadcast against the batch).

  Returns:
    (*batch) upper bounds of :func:`inscribed_radius` of the whole H-representation.
  """
  inf = jnp.asarray(jnp.inf, h.offsets.dtype)
  r = jnp.min(jnp.where(h.valid, h.offsets, inf), axis=0)
  return jnp.where(jnp.isfinite(r), jnp.maximum(r + slack, 0.0), inf)


def ray_upper_bounds(h: HalfSpaces, directions: jnp.ndarray, *, slack=0.0,
                     min_cosine: float = 1e-2) -> jnp.ndarray:
  """Upper bounds of the ray lengths ``max{z >= 0 : z d in P}`` from some of P's supporting
  half-spaces.

  ``z d`` in P implies ``z (a.d) <= h`` for each half-space ``a.x <= h`` containing P, so every row
  with ``a.d > 0`` bounds z by ``h / (a.d)``. Only rows with ``a.d >= min_cosine |d|`` are used
  (nearly parallel rows would amplify rounding); the bound is ``max(0, min (h_k + slack) / (a_k.d))``
  over them, ``+inf`` where none applies. An upper bound of :func:`ray_lengths` of any
  H-representation of P (0 where the ray misses P).

  The half-spaces are materialised first (an ``optimization_barrier``) and the minimum is a chain of
  elementwise ``minimum`` over the K rows, each row's ratios taken for every direction at once: XLA:CPU
  otherwise recomputes the offsets (a sum over the generators) for every direction. The same values
  as a ``min`` over the rows, bit for bit, in a fraction of the time of a ``lax.fori_loop`` over the
  directions (the earlier form; the map's bounds stage, ``benchmarks/bench_profile.py``).

  Args:
    h: unit-normal half-spaces containing the polytope (e.g. :func:`pair_facets`), K rows.
    directions: (r, d, *batch) directions (not necessarily unit).
    slack: added to every offset (a rounding allowance, broadcast against the batch).
    min_cosine: the smallest ``a.d / |d|`` of a row that is used.

  Returns:
    (r, *batch) upper bounds, in units of the directions' lengths.
  """
  nb = max(h.normals.ndim - 2, jnp.ndim(directions) - 2)
  normals = linalg.pad_batch(h.normals, 2, nb)  # (K, d, *batch)
  dirs = linalg.pad_batch(directions, 2, nb)  # (r, d, *batch)
  valid = linalg.pad_batch(h.valid, 1, nb)
  off = linalg.pad_batch(h.offsets, 1, nb) + slack  # (K, *batch)
  batch = jnp.broadcast_shapes(off.shape[1:], dirs.shape[2:])
  inf = jnp.asarray(jnp.inf, off.dtype)
  normals, off, valid = jax.lax.optimization_barrier((normals, off, valid))
  dlen = jnp.sqrt(linalg.sum_leading(jnp.moveaxis(dirs * dirs, 1, 0)))  # (r, *batch)
  z = jnp.full((dirs.shape[0],) + batch, inf, off.dtype)
  for k in range(off.shape[0]):
    ad = linalg.sum_leading(jnp.stack([dirs[:, c] * normals[k, c][None]
                                       for c in range(normals.shape[1])]))  # (r, *batch)
    use = valid[k][None] & (ad >= min_cosine * dlen) & (dlen > 0)
    z = jnp.minimum(z, jnp.where(use, off[k][None] / jnp.where(use, ad, 1.0), inf))
  return jnp.where(jnp.isfinite(z), jnp.maximum(z, 0.0), inf)


def contains_origin(h: HalfSpaces) -> jnp.ndarray:
  """True where the origin satisfies every valid facet inequality (``h_k >= 0``)."""
  return jnp.all(jnp.where(h.valid, h.offsets >= 0, True), axis=0)
