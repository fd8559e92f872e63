"""Closed-form support functions of a grasp's contact force sets: the wrench quality the searches
climb.

The exact wrench quality (:mod:`ftm_jax.grasp.wrench`) takes one LP per ray; a search evaluates
thousands of poses per step. Here the same sets are handled without an LP. Contact i applies forces
in ``K_i = P_i ∩ Pyr_i`` (its fingertip force zonotope and friction pyramid), and the support
function of the grasp's wrench set ``W = sum_i G_i K_i`` is

    h_W(u) = sum_i h_{K_i}(G_i^T u),       G_i^T u = u_f + (u_t x (p_i - x_c)) / L,

so ``Q = min_{|u| = 1} h_W(u)`` is the wrench quality (when 0 is in W; here every ``K_i`` contains 0,
so ``h_W >= 0``). ``h_K(b) = max {b.f : f in P ∩ Pyr}`` is computed exactly from the maximiser's
possible positions (:func:`contact_support`):

1. inside the pyramid: the vertex of P that maximises b, ``c + sum_l sign(b.g_l) g_l``, if it lies
   in the pyramid;
2. on a pyramid facet j (plane ``a_j . f = 0``): by LP duality
   ``max {b.f : f in P, a_j.f = 0} = min_lambda h_P(b - lambda a_j)``, a convex piecewise-linear
   function of lambda whose minimum lies at a breakpoint ``lambda_l = b.g_l / a_j.g_l``; its
   maximiser (on the zonotope edge along ``g_l*``, cut by the plane) counts if it lies in the facet;
3. on a pyramid edge ``e_j``: the far end of ``[0, rho_j e_j] = P ∩ ray`` (``rho_j`` by the engine's
   ray shooting on P's exact facets, :func:`ftm_jax.geometry.zonotope.ray_lengths`), or 0.

The largest valid candidate is ``h_K(b)`` (a maximiser interior to the pyramid is P's maximiser; one
interior to a facet maximises over that plane's section; otherwise it lies on an edge). The quality
over a direction set, ``min_{u in U} h_W(u)``, only bounds Q from above, and unboundedly so in
relative terms (``docs/methods.md``, LP path), which is why the searches also *track* directions:
each start keeps a few directions that descend ``h_W`` on the sphere by normalised subgradient steps
(the gradient of ``h_W`` at u is the support point ``w*(u)``), so that the minimum it climbs
follows the grasp's weakest wrench. Answers are re-evaluated with the exact LP.

References:
  Rockafellar, "Convex Analysis", 1970, Sec. 16 (support function of an intersection).
  Ferrari, Canny, "Planning optimal grasps", ICRA 1992 (the quality as a support-function minimum).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from ftm_jax.geometry import zonotope as zt
from ftm_jax.grasp import wrench as gw


def _dot(a, b):
  """``a . b`` over the last axis (size 3) as explicit adds."""
  return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def contact_support(b, zono: zt.Zonotope, edges, facets, rho):
  """``h_K(b)`` for ``K = P ∩ Pyr`` at directions b (D, 3), exactly (module docstring).

  Args:
    b: (D, 3) directions in force space (any length).
    zono: the force zonotope P (centre (3,), generators (3, n); zero generators allowed). P must
      contain 0.
    edges: (k, 3) pyramid edges.
    facets: (k, 3) unit outward facet normals (facet j between edges j and j+1).
    rho: (k,) ray lengths of P along the edges.

  Returns:
    (D,) ``h_K(b) >= 0``.
  """
  chex.assert_rank(b, 2)
  c, g = zono.center, zono.generators                        # (3,), (3, n)
  n = g.shape[1]
  k = edges.shape[0]
  dtype = b.dtype
  eps = jnp.finfo(dtype).eps
  scale = jnp.sum(jnp.abs(g)) + jnp.sum(jnp.abs(c)) + jnp.finfo(dtype).tiny
  tol = 1e3 * eps * scale
  neg = jnp.asarray(-jnp.inf, dtype)
  bg = b @ g                                                 # (D, n)
  bc = b @ c                                                 # (D,)
  # 1. P's maximiser, if inside the pyramid
  v1 = c[None] + jnp.sign(bg) @ g.T                          # (D, 3)
  in1 = jnp.max(v1 @ facets.T, axis=1) <= tol
  cand = [jnp.where(in1, bc + jnp.sum(jnp.abs(bg), axis=1), neg)]
  # 3. the edges' far ends (and the apex 0)
  cand.append(jnp.max(rho[None] * jnp.maximum(b @ edges.T, 0.0), axis=1))
  # 2. the facets: min over breakpoints of h_P(b - lambda a_j), if its maximiser is in the facet
  ag = facets @ g                                            # (k, n)
  ac = facets @ c                                            # (k,)
  gsq = jnp.sum(g * g, axis=0)                               # (n,)
  usable = ag * ag > (1e3 * eps) ** 2 * gsq[None]             # (k, n) a_j not parallel to g_l
  for j in range(k):
    a_j = facets[j]
    lam = bg / jnp.where(usable[j], ag[j], 1.0)[None]        # (D, n) breakpoints
    resid = bg[:, None, :] - lam[:, :, None] * ag[j][None, None, :]   # (D, n_l, n_m)
    phi = bc[:, None] - lam * ac[j] + jnp.sum(jnp.abs(resid), axis=2)
    phi = jnp.where(usable[j][None], phi, jnp.inf)
    best = jnp.argmin(phi, axis=1)                           # (D,)
    phi_min = jnp.min(phi, axis=1)
    sel = jax.nn.one_hot(best, n, dtype=dtype)               # (D, n)
    r_best = jnp.sum(resid * sel[:, :, None], axis=1)        # (D, n)
    s = jnp.sign(r_best) * (1.0 - sel)
    f0 = c[None] + s @ g.T                                   # (D, 3)
    g_best = sel @ g.T                                       # (D, 3)
    ag_best = sel @ ag[j]
    t = -(f0 @ a_j) / jnp.where(jnp.abs(ag_best) > 0, ag_best, 1.0)
    f = f0 + t[:, None] * g_best
    others = jnp.concatenate([facets[:j], facets[j + 1:]]) if k > 1 else facets[:0]
    inside = (jnp.abs(t) <= 1.0 + 1e3 * eps) & (jnp.max(f @ others.T, axis=1) <= tol)
    ok = inside & jnp.isfinite(phi_min)
    cand.append(jnp.where(ok, phi_min, neg))
  out = cand[0]
  for v in cand[1:]:
    out = jnp.maximum(out, v)
  return jnp.maximum(out, 0.0)


class ContactSets(NamedTuple):
  """A grasp's contact force sets, ready for :func:`wrench_support` (leading contact axis c).

  Attributes:
    zonotopes: the force zonotopes P_i (centre (c, 3), generators (c, 3, n)); {0} for a finger
      whose Jacobian is singular.
    edges: (c, k, 3) friction-pyramid edges.
    facets: (c, k, 3) their unit outward facet normals.
    rho: (c, k) ray lengths of P_i along the edges.
    points: (c, 3) contact points (m).
    centre: (3,) the wrench reference point (m).
    scale: () the torque scale L (m).
  """
  zonotopes: zt.Zonotope
  edges: jnp.ndarray
  facets: jnp.ndarray
  rho: jnp.ndarray
  points: jnp.ndarray
  centre: jnp.ndarray
  scale: jnp.ndarray


def contact_sets(points, normals, centre, scale, zonotopes: zt.Zonotope, ok, mu,
                 k: int = gw.PYRAMID_EDGES) -> ContactSets:
  """The :class:`ContactSets` of one grasp.

  Args:
    points: (c, 3) contact points (m).
    normals: (c, 3) inward unit normals.
    centre: (3,) wrench reference point.
    scale: torque scale L (m).
    zonotopes: the fingertip force zonotopes (centre (c, 3), generators (c, 3, n)), e.g.
      :func:`ftm_jax.grasp.wrench.force_zonotope` of each contact's polytope.
    ok: (c,) bool, False for a finger with a singular Jacobian (no force).
    mu: friction coefficient.
    k: pyramid edges.
  """
  c = points.shape[0]
  chex.assert_shape(normals, (c, 3))
  cen = jnp.where(ok[:, None], zonotopes.center, 0.0)
  gen = jnp.where(ok[:, None, None], zonotopes.generators, 0.0)
  edges, facets, rho = [], [], []
  for i in range(c):
    e, a = gw.pyramid(normals[i], mu, k)
    ray = zt.ray_lengths(zt.facets(zt.Zonotope(cen[i], gen[i])), e)
    edges.append(e)
    facets.append(a)
    rho.append(jnp.where(ray.hit & ok[i], ray.length, 0.0))
  return ContactSets(zt.Zonotope(cen, gen), jnp.stack(edges), jnp.stack(facets), jnp.stack(rho),
                     points, centre, jnp.asarray(scale, points.dtype))


def wrench_support(sets: ContactSets, u):
  """``h_W(u) = sum_i h_{K_i}(G_i^T u)`` at (D, 6) wrench directions u (force; torque / L)."""
  chex.assert_rank(u, 2)
  out = jnp.zeros(u.shape[:1], u.dtype)
  for i in range(sets.points.shape[0]):
    r = sets.points[i] - sets.centre
    b = u[:, :3] + jnp.cross(u[:, 3:], r[None]) / sets.scale
    z = zt.Zonotope(sets.zonotopes.center[i], sets.zonotopes.generators[i])
    out = out + contact_support(b, z, sets.edges[i], sets.facets[i], sets.rho[i])
  return out


def normalise(u):
  """Rows of u scaled to unit length."""
  return u / jnp.sqrt(jnp.sum(u * u, axis=-1, keepdims=True) + jnp.finfo(u.dtype).tiny)


def support_quality(sets: ContactSets, u):
  """``min_{u in U} h_W(u)`` over the rows of u (normalised here): an upper bound on the wrench
  quality Q, with the values and the index of the minimiser.

  Returns:
    ``(q, values (D,), argmin)``.
  """
  vals = wrench_support(sets, normalise(u))
  return jnp.min(vals), vals, jnp.argmin(vals)


def descend(sets: ContactSets, u, angle):
  """One normalised subgradient step of ``h_W`` on the unit sphere from each row of u (T, 6).

  The gradient of ``h_W`` at u is the support point ``w*(u)``; its tangential part
  ``w* - (u.w*) u`` is the steepest ascent on the sphere, so each direction turns by ``angle``
  (radians) away from it (rows without a tangential gradient stay).

  Returns:
    (T, 6) unit directions, never with a larger ``h_W`` than the ones given (a step that does not
    descend is not taken).
  """
  u = normalise(jax.lax.stop_gradient(u))
  sets = jax.tree_util.tree_map(jax.lax.stop_gradient, sets)
  grad = jax.grad(lambda x: jnp.sum(wrench_support(sets, x)))(u)
  tang = grad - jnp.sum(grad * u, axis=1, keepdims=True) * u
  tn = jnp.sqrt(jnp.sum(tang * tang, axis=1, keepdims=True))
  step = jnp.where(tn > 0, tang / jnp.where(tn > 0, tn, 1.0), 0.0)
  new = normalise(jnp.cos(angle) * u - jnp.sin(angle) * step)
  better = wrench_support(sets, new) < wrench_support(sets, u)
  return jnp.where(better[:, None], new, u)
