"""Exact eq. 16: the area-weighted mean distance over the surface of the truncated force polytope.

The paper defines the mean peak force of ``P_FMP = P ∩ {d0 . x >= 0}`` (eqs. 14-15) as

    J~_f(q) = (1 / Area(S)) ∫∫_S ||x|| dσ                                                    (eq. 16)

and approximates it by the weighted mean of peak forces along r directions (eq. 17, FI). This module
computes eq. 16 itself for the projection model ``P = J^{+T} (C [f_min, f_max]^n - bias)``.

What S is. ``∂P_FMP`` consists of (a) the part of ``∂P`` on the FMV side, ``∂P ∩ {d0 . x >= 0}``,
and (b) the cut face ``P ∩ {d0 . x = 0}``. Only points of (a) are peak forces along their own
direction (``x = z(ω) ω`` with ``z(ω)`` the ray length of eq. 17): a point of the cut face lies
strictly inside P along its direction. Eq. 16's text ("each point represents the maximum force in
the relevant direction") therefore fixes the default ``cut_face=False``: S = (a). ``cut_face=True``
integrates over the whole boundary (a) + (b), the literal "surface of P_FMP". Both areas are
returned.

How. P is a zonotope in R^3 with generators ``g_k = J^{+T} C e_k (f_max - f_min)_k / 2``. Its
boundary is tiled by parallelograms, one per pair ``i < j`` of non-parallel generators and sign ``σ
= ±1``: ``c + σ sum_{k != i,j} ε_k g_k + s g_i + t g_j`` (s, t in [-1, 1]) with ``ε_k = sign(a_ij .
g_k)``, ``a_ij = g_i x g_j``. Where three or more generators are coplanar (the paper's C4 and C5
have such triples: ``c3 + c7 = -2 c4`` for C4's columns) the facet is a zonogon and ``a_ij . g_k =
0`` for the coplanar ``g_k``; ties are broken by a fixed symbolic perturbation of the generators,
``g_k -> g_k + δ t_k v`` (``t_k = sqrt(prime_k)``, v a fixed generic unit vector), whose first-order
term ``v . (t_i g_j x g_k + t_j g_k x g_i + t_k g_i x g_j)`` decides ``ε_k``. The perturbed zonotope
is in general position, so its parallelograms tile its boundary; as δ -> 0 they tile every zonogon
facet of P exactly (a fine zonotopal tiling). No generic-position assumption is needed. The tiling
is computed in ``W = Q^T P_tau`` (``J^T = Q R``), which is well conditioned, and mapped to P by
``R^{-1}`` (a linear map preserves the tiling).

Each tile is clipped by the plane ``d0 . x = 0`` (a convex polygon of at most 5 vertices). For a
planar polygon F with outward unit normal n, at distance h = n . x from the origin, the fan from the
foot of the perpendicular and the exact radial integral give, over its edges p -> q
counter-clockwise about n,

    ∫_F ||x|| dA = sum n.(p x q) ∫_0^1 g(||p + v (q - p)||) dv,   Area(F) = sum n.(p x q) / 2,
    g(a) = (a^2 + a h + h^2) / (3 (a + h)),

valid for any position of the foot (the fan's triangles are signed). The 1D integrals along edges
are analytic; after the substitution ``v - v0 = (ρ/L) sinh(τ)`` (ρ the distance from the origin to
the edge's line, L its length; Johnston and Elliott's sinh transformation) the integrand's nearest
singularity is at ``|Im τ| >= π/2`` above ``τ = 0``, whatever the edge's aspect ratio, so
Gauss-Legendre on two panels split at ``τ = 0`` converges exponentially. ``error`` is the difference
from the same computation with half the nodes per panel: an estimate of the lower-order error, so
(for exponentially converging quadrature) a generous bound on the returned value's error.

The cut face is a polygon in the plane through the origin (h = 0, g(a) = a/3); its edges are the clip
segments of the tiles, each fanned from the origin with the sign of the tile's offset, so no ordering
is needed.

Direction-sampled form. The radial map ``ω -> z(ω) ω`` from the hemisphere ``{d0 . ω >= 0}`` onto S
= (a) has area element ``dσ = z^2 / (n . ω) dω = z^3 / h dω`` (n, h the normal and offset of the
facet hit), so ``∫_S ||x|| dσ = ∫ z^4/h dω`` and ``Area(S) = ∫ z^3/h dω``: with solid-angle weights
:func:`surface_mean_from_directions` converges to eq. 16 (``cut_face=False``) as the direction set
is refined, while eq. 17 with the same weights converges to the direction mean ``(1/2π) ∫ z dω``, a
different quantity.

Batching: per-configuration functions (no batch axes); compose with ``jax.vmap``.

References:
  Li, Ganguly, Figueredo, Haddadin, "The Fingertip Manipulability Assessment of Tendon-driven
  Multi-fingered Hands", IEEE RA-L 9(3), 2024, eqs. 14-17.
  Ziegler, "Lectures on Polytopes", Springer 1995, Ch. 7 (zonotopes, zonotopal tilings).
  Johnston, Elliott, "A sinh transformation for evaluating nearly singular boundary element
  integrals", Int. J. Numer. Meth. Engng 62, 2005.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.geometry import linalg, vec3
from ftm_jax.geometry import zonotope as zt
from ftm_jax.metrics import force

#: Fixed generic perturbation direction and coefficients of the tie-breaking rule (module docstring).
_PERTURB_DIRECTION = np.array([0.5773502691896258, 0.7071067811865476, -0.4082482904638631])
_PERTURB_DIRECTION = _PERTURB_DIRECTION / np.linalg.norm(_PERTURB_DIRECTION)


def _primes(n: int) -> list[int]:
  """The first n primes (the perturbation coefficients are their square roots: linearly independent
  over the rationals, so no rational relation among the generators can cancel them)."""
  out, k = [], 2
  while len(out) < n:
    if all(k % p for p in out if p * p <= k):
      out.append(k)
    k += 1
  return out


class SurfaceMean(NamedTuple):
  """Eq. 16 for one configuration.

  Attributes:
    mean: ``(1/Area(S)) ∫_S ||x|| dσ`` (N); 0 where ``ok`` is False.
    area: ``Area(S)`` (N^2).
    integral: ``∫_S ||x|| dσ`` (N^3).
    error: estimated absolute error of ``mean`` (N): its difference from the rule with half the nodes.
    cut_area: area of the cut face ``P ∩ {d0 . x = 0}`` (N^2), whether or not S includes it.
    cut_integral: ``∫ ||x|| dσ`` over the cut face (N^3), whether or not S includes it (so both
      choices of S come from one call: ``(integral ± cut_integral) / (area ± cut_area)``).
    ok: False where J is singular to working precision (``J^{+T}`` undefined, as for
      :func:`ftm_jax.peak_forces`).
  """
  mean: jnp.ndarray
  area: jnp.ndarray
  integral: jnp.ndarray
  error: jnp.ndarray
  cut_area: jnp.ndarray
  cut_integral: jnp.ndarray
  ok: jnp.ndarray


class DirectionEstimate(NamedTuple):
  """Direction-sampled estimates from the peak forces along r directions.

  Attributes:
    force_index: eq. 17, ``sum w z / sum w`` (N).
    surface_mean: ``sum w z^4/h / sum w z^3/h`` (N), the direction-sampled eq. 16 (S without the cut
      face); converges to :func:`mean_peak_force_surface` as the set is refined (solid-angle weights).
    area: ``sum w z^3/h`` (N^2), an estimate of ``Area(S)`` when the weights are solid angles (sr).
    forces: (r,) peak forces z (N).
    offsets: (r,) distance h = n . x of the facet each ray hits (N).
  """
  force_index: jnp.ndarray
  surface_mean: jnp.ndarray
  area: jnp.ndarray
  forces: jnp.ndarray
  offsets: jnp.ndarray


@functools.lru_cache(maxsize=None)
def _gauss(order: int):
  """Gauss-Legendre nodes and weights on [-1, 1] (NumPy float64, static)."""
  if order < 1:
    raise ValueError(f"order must be >= 1, got {order}")
  return np.polynomial.legendre.leggauss(order)


def _pairs(n: int):
  i, j = np.triu_indices(n, 1)
  return i, j


def _tile_signs(g):
  """Signs ``ε`` (S, n) of the other generators on the "+" facet of every pair i < j, and validity.

  Args:
    g: (3, n) generators (in a well-conditioned frame: W = Q^T P_tau).

  Returns:
    ``(eps, valid)``: eps in {-1, 0, 1} with 0 at k = i, j; valid (S,) False for parallel pairs.
  """
  n = g.shape[1]
  pi, pj = _pairs(n)
  dt = g.dtype
  eps_m = float(jnp.finfo(dt).eps)
  gi, gj = g[:, pi], g[:, pj]  # (3, S)
  a = jnp.stack(vec3.cross(gi, gj))  # (3, S), a_ij = g_i x g_j
  norm = jnp.sqrt(vec3.dot(g, g))  # (n,)
  sq = vec3.dot(a, a)
  valid = sq > (1000.0 * eps_m) ** 2 * (norm[pi] * norm[pj]) ** 2
  det = jnp.einsum("cs,cn->sn", a, g)  # det(g_i, g_j, g_k), (S, n)
  scale = (norm[pi] * norm[pj])[:, None] * norm[None, :]
  tie = jnp.abs(det) <= 1000.0 * eps_m * scale
  # first-order term of det(g_i + δ t_i v, g_j + δ t_j v, g_k + δ t_k v)
  v = jnp.asarray(_PERTURB_DIRECTION, dt)
  vg = jnp.stack(vec3.cross(jnp.broadcast_to(v[:, None], g.shape), g))  # v x g_b, (3, n)
  vmat = jnp.einsum("ca,cb->ab", vg, g)  # V[a, b] = v . (g_a x g_b)  (since (v x g_a).g_b)
  t = jnp.asarray(np.sqrt(_primes(n)), dt)
  ti, tj = t[pi][:, None], t[pj][:, None]
  first = ti * vmat[pj, :] + tj * vmat[:, pi].T + t[None, :] * vmat[pi, pj][:, None]
  eps = jnp.where(tie, jnp.sign(first), jnp.sign(det))
  own = (np.arange(n)[None, :] == pi[:, None]) | (np.arange(n)[None, :] == pj[:, None])
  eps = jnp.where(jnp.asarray(own), 0.0, eps)
  return eps.astype(dt), valid


def _edge_integrals(p, q, h, rules):
  """``∫_0^1 g_h(||p + v (q - p)||) dv`` for edges p -> q (3, ...), h (...) >= 0 (module docstring).

  Two Gauss-Legendre panels in τ (``v - v0 = (ρ/L) sinh τ``) split at ``τ = 0`` (at the midpoint if
  0 is outside the interval). Degenerate edges (L = 0) give finite values (their weight n.(p x q) is
  0).

  Args:
    p: (3, ...) edge starts.
    q: (3, ...) edge ends.
    h: (...) distances of the edges' planes from the origin.
    rules: sequence of (nodes, weights) Gauss-Legendre rules on [-1, 1]; all are evaluated in one pass.

  Returns:
    A tuple with one (...) array per rule.
  """
  dt = p.dtype
  tiny = jnp.finfo(dt).tiny
  e = q - p
  l2 = vec3.dot(e, e)
  deg = l2 <= tiny
  l2 = jnp.where(deg, 1.0, l2)
  ln = jnp.sqrt(l2)
  cr = vec3.cross(p, e)
  scale = jnp.sqrt(vec3.dot(p, p)) + jnp.sqrt(vec3.dot(q, q)) + tiny
  rho = jnp.maximum(jnp.sqrt(vec3.dot(cr, cr)) / ln, jnp.finfo(dt).eps * scale)
  t0 = jnp.arcsinh(vec3.dot(p, e) / (ln * rho))
  t1 = jnp.arcsinh(vec3.dot(q, e) / (ln * rho))
  mid = jnp.where((t0 < 0) & (t1 > 0), 0.0, 0.5 * (t0 + t1))
  x = jnp.asarray(np.concatenate([r[0] for r in rules]), dt)
  w = jnp.asarray(np.concatenate([r[1] for r in rules]), dt)
  hh = h[..., None]
  total = 0.0
  for lo, hi in ((t0, mid), (mid, t1)):
    half = 0.5 * (hi - lo)
    tau = (0.5 * (hi + lo))[..., None] + half[..., None] * x  # (..., sum of orders)
    ch = jnp.cosh(tau)
    a = rho[..., None] * ch
    g = (a * a + a * hh + hh * hh) / (3.0 * jnp.maximum(a + hh, tiny))
    total = total + (half * rho / ln)[..., None] * (w * g * ch)
  out, start = [], 0
  for r in rules:
    k = len(r[0])
    out.append(jnp.where(deg, 0.0, jnp.sum(total[..., start:start + k], axis=-1)))
    start += k
  return tuple(out)


def _clip(v, phi):
  """Clip the quadrilateral with vertices v (4, 3, ...) by ``phi >= 0`` (phi (4, ...) its values at
  the vertices), keeping the vertex order.

  Returns:
    ``(poly, cross_a, cross_b, crosses)``: poly (8, 3, ...) the clipped polygon as 8 points in order
    (repeats where fewer; edges between repeated points have length 0), the two points where the
    boundary crosses the plane (3, ...) and whether it does.
  """
  inside = phi >= 0
  slots, valid, xs, xc = [], [], [], []
  for k in range(4):
    k1 = (k + 1) % 4
    slots.append(v[k])
    valid.append(inside[k])
    cross = inside[k] != inside[k1]
    den = phi[k] - phi[k1]
    lam = jnp.where(cross, phi[k] / jnp.where(cross, den, 1.0), 0.0)
    pt = v[k] + lam[None] * (v[k1] - v[k])
    slots.append(pt)
    valid.append(cross)
    xs.append(pt)
    xc.append(cross)
  slots = jnp.stack(slots)  # (8, 3, ...)
  valid = jnp.stack(valid)  # (8, ...)
  idx = jnp.arange(8).reshape((8,) + (1,) * (valid.ndim - 1))
  last = jnp.where(valid, idx, -1)
  run = jax.lax.cummax(last, axis=0)
  fill = jnp.where(run >= 0, run, jnp.max(last, axis=0, keepdims=True))
  fill = jnp.maximum(fill, 0)
  poly = jnp.take_along_axis(slots, fill[:, None], axis=0)
  xc = jnp.stack(xc)  # (4, ...)
  xs = jnp.stack(xs)  # (4, 3, ...)
  first = jnp.argmax(xc, axis=0)
  last_x = 3 - jnp.argmax(xc[::-1], axis=0)
  pa = jnp.take_along_axis(xs, first[None, None], axis=0)[0]
  pb = jnp.take_along_axis(xs, last_x[None, None], axis=0)[0]
  return poly, pa, pb, jnp.any(xc, axis=0)


def _surface(c_p, g_p, r, g_w, d0, rules):
  """Integral and area of S = ∂P ∩ {d0 . x >= 0} and of the cut face, for ``P = {c_p + g_p u}``
  whose tiling is computed from ``g_w = R g_p``, once per quadrature rule.

  Returns:
    One ``(integral, area, cut_integral, cut_area)`` tuple per rule.
  """
  n = g_p.shape[1]
  pi, pj = _pairs(n)
  eps, valid = _tile_signs(g_w)  # (S, n), (S,)
  shift = jnp.einsum("cn,sn->cs", g_p, eps)  # (3, S)
  a_w = jnp.stack(vec3.cross(g_w[:, pi], g_w[:, pj]))
  u = jnp.einsum("kc,ks->cs", r, a_w)  # R^T a_w: outward normal of the "+" tile in P, (3, S)
  u = u / jnp.sqrt(jnp.maximum(vec3.dot(u, u), jnp.finfo(u.dtype).tiny))
  # both tiles of every pair side by side: "+" (centre c + shift), then "-" (c - shift), (3, 2S)
  sigma = jnp.concatenate([jnp.ones_like(valid, u.dtype), -jnp.ones_like(valid, u.dtype)])
  c = c_p[:, None] + sigma[None] * jnp.concatenate([shift, shift], axis=1)
  u2 = jnp.concatenate([u, u], axis=1)
  e1 = jnp.concatenate([g_p[:, pi], g_p[:, pi]], axis=1)
  e2 = jnp.concatenate([g_p[:, pj], g_p[:, pj]], axis=1)
  valid = jnp.concatenate([valid, valid])
  verts = jnp.stack([c - e1 - e2, c + e1 - e2, c + e1 + e2, c - e1 + e2])  # (4, 3, 2S), ccw about u
  phi = jnp.einsum("c,kcs->ks", d0, verts)
  poly, pa, pb, crosses = _clip(verts, phi)
  p = jnp.moveaxis(poly, 1, 0)  # (3, 8, 2S): the clipped polygon's edges p -> q
  q = jnp.roll(p, -1, axis=1)
  h = sigma * vec3.dot(u2, c)  # (2S,) signed offsets of the tiles' planes
  wgt = vec3.dot(u2[:, None], vec3.cross(p, q))  # (8, 2S): u . (p x q), = n . (p x q) in n's
  # orientation
  wgt = jnp.where(valid[None], wgt, 0.0)
  cut_w = jnp.where(valid & crosses,
                    jnp.sign(h) * jnp.abs(vec3.dot(d0[:, None], vec3.cross(pa, pb))), 0.0)
  tiles = _edge_integrals(p, q, jnp.broadcast_to(jnp.abs(h)[None], wgt.shape), rules)
  cuts = _edge_integrals(pa, pb, jnp.zeros_like(h), rules)
  area, cut_area = 0.5 * jnp.sum(wgt), 0.5 * jnp.sum(cut_w)
  return tuple((jnp.sum(wgt * gi), area, jnp.sum(cut_w * gc), cut_area)
               for gi, gc in zip(tiles, cuts))


def _check(jac, coupling, fmv):
  chex.assert_rank([jac, coupling, fmv], [2, 2, 1])
  chex.assert_axis_dimension(jac, 0, 3)
  chex.assert_shape(fmv, (3,))
  chex.assert_equal(jac.shape[1], coupling.shape[0])


class SurfaceIntegrals(NamedTuple):
  """The raw integrals of eq. 16 for one configuration, one entry per quadrature order.

  Attributes:
    integral: (k,) ``∫ ||x|| dσ`` over ``∂P ∩ {d0 . x >= 0}`` (N^3).
    area: (k,) its area (N^2); exact (rule-independent) up to rounding.
    cut_integral: (k,) ``∫ ||x|| dσ`` over the cut face ``P ∩ {d0 . x = 0}`` (N^3).
    cut_area: (k,) the cut face's area (N^2).
    ok: () False where J is singular to working precision (then every entry is 0).
  """
  integral: jnp.ndarray
  area: jnp.ndarray
  cut_integral: jnp.ndarray
  cut_area: jnp.ndarray
  ok: jnp.ndarray


def surface_integrals(jac, coupling, f_min, f_max, fmv, *, orders=(16, 8), model: str = "projection",
                      bias=None) -> SurfaceIntegrals:
  """The integrals and areas behind :func:`mean_peak_force_surface`, for several quadrature orders at
  once (the tiling and clipping are shared; only the edge quadratures differ). For convergence
  studies; arguments as for :func:`mean_peak_force_surface`, ``orders`` a tuple of static ints.

  Returns:
    A :class:`SurfaceIntegrals` with one entry per order.
  """
  jac, coupling, fmv = linalg.as_float(jac), linalg.as_float(coupling), linalg.as_float(fmv)
  _check(jac, coupling, fmv)
  if model not in force.MODELS:
    raise ValueError(f"model must be one of {force.MODELS}, got {model!r}")
  if model == "equilibrium" and jac.shape[1] != 3:
    raise ValueError("eq. 16 is implemented for the projection model (eq. 14); the equilibrium set "
                     "is a zonotope (and equal to it) only for m = 3")
  if bias is not None:
    bias = linalg.as_float(bias)
    chex.assert_shape(bias, (jac.shape[1],))
  qt, r, ok = linalg.thin_qr(jac)
  p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
  w = zt.linear_image(qt, p_tau)  # W = Q^T P_tau; P = R^{-1} W
  diag = [jnp.where(ok, r[k, k], 1.0) for k in range(3)]  # J^{+T} = R^{-1} Q^T (back substitution)
  a2 = qt[2] / diag[2]
  a1 = (qt[1] - r[1, 2] * a2) / diag[1]
  a0 = (qt[0] - r[0, 1] * a1 - r[0, 2] * a2) / diag[0]
  p = zt.linear_image(jnp.stack([a0, a1, a2]), p_tau)
  d0 = fmv / jnp.linalg.norm(fmv)
  res = _surface(p.center, p.generators, r, w.generators, d0, tuple(_gauss(int(o)) for o in orders))
  stacked = [jnp.where(ok, jnp.stack([acc[k] for acc in res]), 0.0) for k in range(4)]
  return SurfaceIntegrals(integral=stacked[0], area=stacked[1], cut_integral=stacked[2],
                          cut_area=stacked[3], ok=ok)


def mean_peak_force_surface(jac, coupling, f_min, f_max, fmv, *, model: str = "projection",
                            bias=None, cut_face: bool = False, order: int = 16) -> SurfaceMean:
  """The mean peak force of eq. 16, ``(1/Area(S)) ∫_S ||x|| dσ``, by exact tiling and quadrature.

  ``P = J^{+T} (C [f_min, f_max]^n - bias)`` (eq. 14) truncated to ``d0 . x >= 0`` (eq. 15). S is
  ``∂P ∩ {d0 . x >= 0}`` (the points that are peak forces along their direction; default) or, with
  ``cut_face=True``, the whole boundary of ``P_FMP`` including the cut face ``P ∩ {d0 . x = 0}``.
  The module docstring gives the method; no generic-position assumption on the generators is made.

  Args:
    jac: (3, m) translational fingertip Jacobian.
    coupling: (m, n) coupling matrix C (metres); the identity for a torque-driven finger.
    f_min: scalar or (n,) minimal tendon forces (N) (joint torques, N m, for a torque-driven finger).
    f_max: scalar or (n,) maximal tendon forces.
    fmv: (3,) unit FMV d0.
    model: ``"projection"`` (eq. 14). ``"equilibrium"`` is accepted only for m = 3, where the two
      sets coincide; for m > 3 the equilibrium set is not a zonotope.
    bias: optional (m,) joint-torque bias (gravity), shifting ``P_tau`` by ``-bias``.
    cut_face: include the cut face in S.
    order: Gauss-Legendre nodes per panel (two panels per polygon edge); ``error`` compares with
      ``order // 2``.

  Returns:
    A :class:`SurfaceMean`. Where J is singular to working precision everything is 0 and ``ok`` False.

  References:
    Li et al. 2024, eqs. 14-16.
  """
  if order < 2:
    raise ValueError(f"order must be >= 2, got {order}")
  t = surface_integrals(jac, coupling, f_min, f_max, fmv, orders=(order, order // 2), model=model,
                        bias=bias)
  integral = t.integral + (t.cut_integral if cut_face else 0.0)
  area = t.area + (t.cut_area if cut_face else 0.0)
  good = t.ok & (area > 0)
  means = jnp.where(good, integral / jnp.where(good, area, 1.0), 0.0)
  return SurfaceMean(mean=means[0], area=area[0], integral=integral[0],
                     error=jnp.abs(means[0] - means[1]), cut_area=t.cut_area[0],
                     cut_integral=t.cut_integral[0], ok=t.ok)


def surface_mean_from_directions(jac, coupling, f_min, f_max, directions, weights, *,
                                 bias=None) -> DirectionEstimate:
  """Eq. 17 and the direction-sampled eq. 16 from the same r rays (projection model).

  With ``z_i`` the peak force along ``d_i`` and ``h_i`` the offset (distance from the origin) of the
  facet of P the ray hits, the radial map's area element is ``dσ = z^3/h dω``, so

    eq. 17:                      sum w_i z_i / sum w_i
    direction-sampled eq. 16:    sum w_i z_i^4 / h_i  /  sum w_i z_i^3 / h_i

  With solid-angle weights (:func:`ftm_jax.metrics.directions.hemisphere_directions`) the second
  converges to :func:`mean_peak_force_surface` (``cut_face=False``) as r grows, the first to the
  direction mean ``(1/2π) ∫ z dω``.

  Args:
    jac: (3, m) Jacobian.
    coupling: (m, n) coupling matrix.
    f_min: scalar or (n,) minimal forces.
    f_max: scalar or (n,) maximal forces.
    directions: (r, 3) unit directions in the FMV half-space.
    weights: (r,) non-negative weights.
    bias: optional (m,) joint-torque bias.

  Returns:
    A :class:`DirectionEstimate`; rays that miss P (or a singular J) contribute 0.

  References:
    Li et al. 2024, eqs. 16-17.
  """
  jac, coupling = linalg.as_float(jac), linalg.as_float(coupling)
  directions, weights = linalg.as_float(directions), linalg.as_float(weights)
  chex.assert_rank([jac, coupling, directions, weights], [2, 2, 2, 1])
  chex.assert_equal(weights.shape[0], directions.shape[0])
  qt, r, ok = linalg.thin_qr(jac)
  p_tau = zt.box_zonotope(coupling, f_min, f_max, bias)
  h = zt.facets(zt.linear_image(qt, p_tau))  # facets of W
  rd = directions @ r.T  # rows R d_i
  ad = rd @ h.normals.T  # (r, K)
  ahead = h.valid[None] & (ad > 0)
  ratio = jnp.where(ahead, h.offsets[None] / jnp.where(ahead, ad, 1.0), jnp.inf)
  k = jnp.argmin(ratio, axis=1)
  rays = zt.ray_lengths(h, rd)
  hit = rays.hit & ok
  z = jnp.where(hit, rays.length, 0.0)
  n_w = h.normals[k]  # (r, 3)
  scale = jnp.linalg.norm(n_w @ r, axis=1)  # |R^T n_w|: P's facet is (R^T n_w) . x <= h_w
  h_p = h.offsets[k] / jnp.where(scale > 0, scale, 1.0)
  good = hit & (h_p > 0)
  jac_w = jnp.where(good, z ** 3 / jnp.where(good, h_p, 1.0), 0.0)
  area = jnp.sum(weights * jac_w)
  fi = jnp.sum(weights * z) / jnp.sum(weights)
  sm = jnp.where(area > 0, jnp.sum(weights * jac_w * z) / jnp.where(area > 0, area, 1.0), 0.0)
  return DirectionEstimate(force_index=fi, surface_mean=sm, area=area, forces=z,
                           offsets=jnp.where(good, h_p, 0.0))
