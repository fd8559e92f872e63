"""Eq. 16, the area-weighted mean of ||x|| over the surface of the truncated force zonotope.

Checked against things that share none of its code:

* a box (J = I or a rotation, C diagonal, bilateral limits: P is a box, truncated to a box): every face
  of P_FMP is a rectangle, and ∫∫ sqrt(h^2 + x^2 + y^2) over a rectangle has a closed form
  (:func:`_rect_integral`, derived by hand and checked against a Richardson-extrapolated midpoint
  rule); agreement to 1e-12 relative;
* an independent construction: all 2^n vertices of P, their crossings with the plane, scipy's
  ConvexHull of those, and a degree-5 (7-point Dunavant) rule on 16^2 subtriangles of every hull
  triangle; for the paper's C4 and C5 (generator triples that are coplanar: zonogon facets), a random
  coupling and a hexagonal prism; agreement to 1e-9 relative without the cut face and 2e-6 with it
  (the reference's error there: |x| has a cone point at the origin inside the cut face), areas to
  1e-9 (also at cond(J) = 1e3, where the reference's quadrature of needle-shaped triangles does not
  settle below ~1e-6 while ftm_jax's orders 16-64 agree to 1e-15);
* convergence in the quadrature order: order 16 agrees with order 32 to 1e-10 relative, also at
  cond(J) = 1e3, and the reported ``error`` bounds the actual error of every order;
* additivity: ``S(d0) + S(-d0) = ∂P`` (areas and integrals), and the total area equals
  ``sum_{i<j} 8 |g_i x g_j|``.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import ftm_jax
from ftm_jax.metrics import surface
from ftm_jax.metrics.directions import (PAPER_DIRECTIONS, PAPER_WEIGHTS, hemisphere_directions,
                                        rotate_directions)
from ftm_lp_oracle import (PAPER_C4, PAPER_C5, orthogonal, random_coupling, random_jacobian,
                           random_limits)

ORDERS = (4, 8, 16, 32)
#: Rows per batch everywhere: groups of one shape share a compile.
BATCH = 4
DOWN = np.array([0.0, 0.0, -1.0])


# --------------------------------------------------------------------------- independent references

def _rect_antiderivative(x, y, h):
  """F with d^2F/dxdy = sqrt(x^2 + y^2 + h^2) (terms in x alone are kept; they cancel)."""
  r = np.sqrt(x * x + y * y + h * h)
  a = y * y + h * h
  lxr, lyr = np.log(x + r), np.log(y + r)
  at1 = h ** 3 * np.arctan(x / h) if h > 0 else 0.0
  at2 = h ** 3 * np.arctan(x * y / (h * r)) if h > 0 else 0.0
  inner = ((x ** 3 / 9 + 2 * h * h * x / 3 - 2 * at1 / 3)
           - (y / 3) * ((x * r - a * lxr) / 2 + 2 * h * h * lxr) + 2 * at2 / 3)
  return 0.25 * y * (x * r + a * lxr) + 0.5 * ((x ** 3 / 3 + h * h * x) * lyr - inner)


def _rect_integral(h, x0, x1, y0, y1):
  """∫_{x0}^{x1} ∫_{y0}^{y1} sqrt(h^2 + x^2 + y^2) dy dx, closed form."""
  f = lambda x, y: _rect_antiderivative(x, y, abs(h))
  return f(x1, y1) - f(x0, y1) - f(x1, y0) + f(x0, y0)


def _midpoint(h, x0, x1, y0, y1, n):
  xs = x0 + (np.arange(n) + 0.5) * (x1 - x0) / n
  ys = y0 + (np.arange(n) + 0.5) * (y1 - y0) / n
  x, y = np.meshgrid(xs, ys, indexing="ij")
  return np.sqrt(h * h + x * x + y * y).sum() * (x1 - x0) * (y1 - y0) / n / n


def box_reference(lo, hi, axis, sign):
  """Eq. 16 for the box [lo, hi] truncated to ``sign * x[axis] >= 0``: (mean without the cut face,
  its area, mean with it, its area), from the closed-form rectangle integrals."""
  lo, hi = np.array(lo, float), np.array(hi, float)
  keep_lo, keep_hi = lo.copy(), hi.copy()
  if sign > 0:
    keep_lo[axis] = 0.0
  else:
    keep_hi[axis] = 0.0
  total, area = 0.0, 0.0
  for ax in range(3):
    u, v = [k for k in range(3) if k != ax]
    for side in (keep_lo, keep_hi):
      h = side[ax]
      if ax == axis and h == 0.0:
        continue  # the cut face
      total += _rect_integral(h, keep_lo[u], keep_hi[u], keep_lo[v], keep_hi[v])
      area += (keep_hi[u] - keep_lo[u]) * (keep_hi[v] - keep_lo[v])
  u, v = [k for k in range(3) if k != axis]
  cut_i = _rect_integral(0.0, keep_lo[u], keep_hi[u], keep_lo[v], keep_hi[v])
  cut_a = (keep_hi[u] - keep_lo[u]) * (keep_hi[v] - keep_lo[v])
  return total / area, area, (total + cut_i) / (area + cut_a), area + cut_a


def _dunavant(k):
  """Barycentric-free points (s, t) and weights of the 7-point degree-5 rule on the k^2 subtriangles
  of the reference triangle (weights sum to 1)."""
  a1, b1, a2, b2 = 0.059715871789770, 0.470142064105115, 0.797426985353087, 0.101286507323456
  pts = [(1 / 3, 1 / 3, 1 / 3), (a1, b1, b1), (b1, a1, b1), (b1, b1, a1), (a2, b2, b2), (b2, a2, b2),
         (b2, b2, a2)]
  w = [0.225] + [0.132394152788506] * 3 + [0.125939180544827] * 3
  st, wt = [], []
  for i in range(k):
    for j in range(k - i):
      tris = [np.array([[i, j], [i + 1, j], [i, j + 1]]) / k]
      if i + j < k - 1:
        tris.append(np.array([[i + 1, j], [i + 1, j + 1], [i, j + 1]]) / k)
      for v in tris:
        for p, ww in zip(pts, w):
          st.append(p[0] * v[0] + p[1] * v[1] + p[2] * v[2])
          wt.append(ww / k ** 2)
  return np.array(st), np.array(wt)


def hull_reference(jac, coupling, f_min, f_max, d0, k=16):
  """Eq. 16 by vertex enumeration + ConvexHull + subdivided Dunavant quadrature (numpy, SVD pinv):
  (mean without the cut face, its area, mean with it, its area)."""
  a = np.linalg.pinv(jac).T
  gens = a @ coupling * ((f_max - f_min) / 2)
  centre = a @ coupling @ ((f_max + f_min) / 2)
  n = gens.shape[1]
  signs = np.array(list(itertools.product([-1.0, 1.0], repeat=n)))
  verts = centre + signs @ gens.T
  phi = verts @ d0
  # every edge of P is the image of a cube edge (sign vectors differing in one place): P ∩ H is the
  # hull of the kept vertices and of those edges' crossings with the plane
  idx = np.arange(len(signs))
  a = np.concatenate([idx[signs[:, k] < 0] for k in range(n)])
  b = np.concatenate([idx[signs[:, k] < 0] + 2 ** (n - 1 - k) for k in range(n)])
  crossing = (phi[a] >= 0) != (phi[b] >= 0)
  a, b = a[crossing], b[crossing]
  lam = (phi[a] / (phi[a] - phi[b]))[:, None]
  pts = np.concatenate([verts[phi >= 0], verts[a] + lam * (verts[b] - verts[a])])
  hull = ConvexHull(pts)
  st, wt = _dunavant(k)
  scale = np.abs(pts).max()
  acc = np.zeros(4)  # integral and area without, then of, the cut face
  for simp, eq in zip(hull.simplices, hull.equations):
    t = pts[simp]
    area = 0.5 * np.linalg.norm(np.cross(t[1] - t[0], t[2] - t[0]))
    q = t[0] + st[:, :1] * (t[1] - t[0]) + st[:, 1:] * (t[2] - t[0])
    val = area * (np.linalg.norm(q, axis=1) * wt).sum()
    cut = np.allclose(eq[:3], -d0, atol=1e-9) and abs(eq[3]) < 1e-9 * scale
    acc += [0, 0, val, area] if cut else [val, area, 0, 0]
  return acc[0] / acc[1], acc[1], (acc[0] + acc[2]) / (acc[1] + acc[3]), acc[1] + acc[3]


# ------------------------------------------------------------------------------------ ftm_jax side

@functools.partial(jax.jit, static_argnames=("orders",))
def _evaluate(jac, coupling, f_min, f_max, d0, orders=ORDERS):
  """For a batch of (jac, d0): the surface integrals at every order, vmapped (one compile per shape
  and dtype)."""
  fn = lambda j, d: surface.surface_integrals(j, coupling, f_min, f_max, d, orders=orders)
  return jax.vmap(fn)(jac, d0)


@jax.jit
def _force_indices(jac, coupling, f_min, f_max, directions):
  """force_index by eq. 16 (method="surface") and by eq. 17 (paper weights), and the peak forces."""
  def one(j, d):
    return (ftm_jax.force_index(j, coupling, f_min, f_max, d, PAPER_WEIGHTS, method="surface"),
            ftm_jax.force_index(j, coupling, f_min, f_max, d, PAPER_WEIGHTS),
            ftm_jax.peak_forces(j, coupling, f_min, f_max, d))
  return jax.vmap(one)(jac, directions)


def _np(t, orders=ORDERS):
  """``{(order, cut_face): SurfaceMean}`` (NumPy); ``error`` is the difference from the next lower
  order (the first order's is inf)."""
  t = jax.tree_util.tree_map(np.asarray, t)
  out = {}
  for cut in (False, True):
    integral = t.integral + (t.cut_integral if cut else 0.0)
    area = t.area + (t.cut_area if cut else 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
      mean = np.where(t.ok[:, None] & (area > 0), integral / area, 0.0)
    for k, o in enumerate(orders):
      err = np.abs(mean[:, k] - mean[:, k - 1]) if k else np.full(len(mean), np.inf)
      out[o, cut] = surface.SurfaceMean(mean=mean[:, k], area=area[:, k], integral=integral[:, k],
                                        error=err, cut_area=t.cut_area[:, k],
                                        cut_integral=t.cut_integral[:, k], ok=t.ok)
  return out


def _hexagonal_prism():
  """J = I and 4 generators, three of them coplanar: P is a hexagonal prism (two zonogon facets)."""
  c = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
  return np.eye(3), c, np.array([-1.0, -0.5, -2.0, -1.5]), np.array([2.0, 1.5, 1.0, 0.5])


def test_rectangle_closed_form_matches_midpoint_rule():
  for args in [(0.7, -0.5, 0.8, -0.6, 1.2), (1.35, -0.2, 0.9, 0.3, 1.1), (0.0, -0.5, 0.8, -0.6, 1.2)]:
    a, b = _midpoint(*args, 600), _midpoint(*args, 1200)
    assert _rect_integral(*args) == pytest.approx((4 * b - a) / 3, rel=1e-9)


def test_box_matches_closed_form(x64):
  """P = J^{+T} C [f_min, f_max]^4 with C's columns along the axes (two along X: parallel generators,
  which give no facet) is a box (J = I), or its rotation by R (J = R orthogonal, J^{+T} = R, with d0
  rotated too); six truncations (+-X, +-Y, +-Z)."""
  c = np.array([[0.01, 0.0, 0.0, 0.004], [0.0, 0.02, 0.0, 0.0], [0.0, 0.0, 0.015, 0.0]])
  f_min, f_max = np.array([-50.0, -30.0, -90.0, -20.0]), np.array([80.0, 60.0, 40.0, 10.0])
  lo = np.array([0.01 * -50 + 0.004 * -20, 0.02 * -30, 0.015 * -90])
  hi = np.array([0.01 * 80 + 0.004 * 10, 0.02 * 60, 0.015 * 40])
  rot = orthogonal(np.random.default_rng(3), 3)
  rot = rot * np.sign(np.linalg.det(rot))
  cases = [(axis, sign) for axis in range(3) for sign in (1, -1)]
  d0 = np.array([sign * np.eye(3)[axis] for axis, sign in cases])
  jac = np.concatenate([np.repeat(np.eye(3)[None], len(cases), 0),
                        np.repeat(rot[None], len(cases), 0)])
  d0 = np.concatenate([d0, d0 @ rot.T])
  parts = [_evaluate(jac[k:k + BATCH], c, f_min, f_max, d0[k:k + BATCH])
           for k in range(0, len(jac), BATCH)]  # batches of BATCH rows share one compile
  res = _np(jax.tree_util.tree_map(lambda *x: np.concatenate(x), *parts))
  for k, (axis, sign) in enumerate(cases + cases):
    m0, a0, m1, a1 = box_reference(lo, hi, axis, sign)
    s, sc = res[16, False], res[16, True]
    assert s.ok[k] and sc.ok[k]
    assert s.mean[k] == pytest.approx(m0, rel=1e-12), (axis, sign)
    assert s.area[k] == pytest.approx(a0, rel=1e-12)
    assert sc.mean[k] == pytest.approx(m1, rel=1e-12)
    assert sc.area[k] == pytest.approx(a1, rel=1e-12)
    assert s.cut_area[k] == pytest.approx(a1 - a0, rel=1e-12)
    assert s.error[k] < 1e-12 * m0


def _groups(rng):
  """(name, jac (B, 3, m), coupling, f_min, f_max, d0 (B, 3)) of configurations to check; the last
  C4 row has cond(J) = 1e3 (the hull reference is not accurate to 1e-9 there: it is left out of that
  comparison)."""
  out = []
  jac = np.stack([random_jacobian(rng, 4) for _ in range(3)] + [random_jacobian(rng, 4, cond=1e3)])
  d0 = np.stack([DOWN] * 3 + [np.array([0.6, 0.0, -0.8])])
  out.append(("C4", jac, PAPER_C4, np.full(8, 0.5), np.full(8, 100.0), d0))
  jac = np.stack([random_jacobian(rng, 5) for _ in range(BATCH)])
  thumb = np.array([0.0, -np.sqrt(0.5), np.sqrt(0.5)])
  out.append(("C5", jac, PAPER_C5, np.full(10, 0.5), np.full(10, 100.0), np.stack([thumb] * BATCH)))
  c = random_coupling(rng, 4, 8)
  lo, hi = random_limits(rng, 8)
  jac = np.stack([random_jacobian(rng, 4) for _ in range(BATCH)])
  out.append(("r4x8", jac, c, lo, hi, np.stack([DOWN, -DOWN, np.array([0.0, 1.0, 0.0]),
                                                 np.array([0.0, -0.6, -0.8])])))
  j, c, lo, hi = _hexagonal_prism()
  rot = orthogonal(rng, 3)
  out.append(("hexprism", np.stack([j, j, rot, rot]), c, lo, hi,
              np.stack([DOWN, np.array([0.8, 0.6, 0.0]), rot @ DOWN, np.array([0.0, 0.6, 0.8])])))
  return out


@functools.lru_cache(maxsize=None)
def _checked():
  """The ftm_jax results and the hull references of :func:`_groups` (float64)."""
  with jax.enable_x64(True):
    rows = []
    for name, jac, c, lo, hi, d0 in _groups(np.random.default_rng(20240617)):
      res = _np(_evaluate(jac, c, lo, hi, d0))
      neg = _np(_evaluate(jac, c, lo, hi, -d0))
      ref = [hull_reference(j, c, lo, hi, d) for j, d in zip(jac, d0)]
      rows.append((name, jac, c, lo, hi, d0, res, neg, np.array(ref)))
  return rows


def test_coplanar_generators_are_exercised():
  """The paper's couplings have coplanar generator triples (c3 + c7 = -2 c4 in C4), so P has zonogon
  facets and the tie-breaking rule is what makes the tiling right."""
  for c, expected in ((PAPER_C4, 6), (PAPER_C5, 2)):
    g = random_jacobian(np.random.default_rng(0), c.shape[0]) @ c  # W-space up to a linear map
    ties = 0
    for t in itertools.combinations(range(c.shape[1]), 3):
      sub = g[:, list(t)]
      norms = np.linalg.norm(sub, axis=0)
      pairs_ok = all(np.linalg.norm(np.cross(sub[:, a], sub[:, b])) > 1e-6 * norms[a] * norms[b]
                     for a, b in itertools.combinations(range(3), 2))
      ties += pairs_ok and abs(np.linalg.det(sub)) < 1e-12 * np.prod(norms)
    assert ties == expected


def test_matches_independent_hull_reference(x64):
  for name, jac, _, _, _, _, res, _, ref in _checked():
    s, sc = res[32, False], res[32, True]
    assert s.ok.all(), name
    well = np.linalg.cond(jac) < 10
    np.testing.assert_allclose(s.mean[well], ref[well, 0], rtol=1e-9, err_msg=name)
    np.testing.assert_allclose(sc.mean[well], ref[well, 2], rtol=2e-6, err_msg=name)
    np.testing.assert_allclose(s.area, ref[:, 1], rtol=1e-9, err_msg=name)
    np.testing.assert_allclose(sc.area, ref[:, 3], rtol=1e-9, err_msg=name)


def test_quadrature_converges_and_error_estimate_bounds_it(x64):
  """Order 16 (the default) agrees with order 32 to 1e-10 relative (also at cond(J) = 1e3), with and
  without the cut face; the reported error (S without the cut face) bounds every order's actual
  error."""
  worst = {o: 0.0 for o in ORDERS}
  for name, _, _, _, _, _, res, _, _ in _checked():
    for cut in (False, True):
      ref = res[ORDERS[-1], cut].mean
      for o in ORDERS[:-1]:
        actual = np.abs(res[o, cut].mean - ref)
        if not cut:
          assert np.all(actual <= res[o, cut].error + 1e-13 * ref), (name, o)
        worst[o] = max(worst[o], float(np.max(actual / ref)))
  assert worst[16] <= 1e-10
  assert worst[4] > worst[8] > worst[16]


def test_truncations_by_d0_and_minus_d0_make_up_the_whole_boundary(x64):
  for name, jac, c, lo, hi, d0, res, neg, _ in _checked():
    s, n = res[16, False], neg[16, False]
    for k, j in enumerate(jac):
      g = np.linalg.pinv(j).T @ c * ((hi - lo) / 2)
      total = sum(8 * np.linalg.norm(np.cross(g[:, a], g[:, b]))
                  for a, b in itertools.combinations(range(g.shape[1]), 2))
      assert s.area[k] + n.area[k] == pytest.approx(total, rel=1e-11), name
      assert s.cut_area[k] == pytest.approx(n.cut_area[k], rel=1e-11), name


def test_force_index_surface_method_is_eq16(x64):
  _, jac, c, lo, hi, d0, res, _, _ = _checked()[0]
  dirs = np.stack([rotate_directions(PAPER_DIRECTIONS, d) for d in d0])  # D[0] = the FMV d0
  fi16, fi17, z = (np.asarray(x) for x in _force_indices(jac, c, lo, hi, dirs))
  np.testing.assert_allclose(fi16, res[16, False].mean, rtol=1e-13)
  np.testing.assert_allclose(fi17, z @ PAPER_WEIGHTS / PAPER_WEIGHTS.sum(), rtol=1e-13)
  assert np.all(np.abs(fi16 / fi17 - 1) > 0.05)  # eq. 16 and eq. 17 are different quantities
  with pytest.raises(ValueError):
    ftm_jax.force_index(jac[0], c, lo, hi, dirs[0], PAPER_WEIGHTS, method="exact")


def test_direction_sampled_eq16_converges_and_eq17_does_not(x64):
  """With solid-angle weights, sum w z^4/h / sum w z^3/h converges to eq. 16 (1 % at r = 1025) and
  sum w z^3/h to Area(S); eq. 17 converges to the direction mean, > 5 % away from eq. 16."""
  _, jac, c, lo, hi, _, res, _, _ = _checked()[0]
  exact, area = float(res[16, False].mean[0]), float(res[16, False].area[0])
  sets = [hemisphere_directions(DOWN, rings, az) for rings, az in ((2, 4), (8, 8), (32, 32))]
  r = max(len(d) for d, _ in sets)  # padded with zero-weight copies of the FMV: one compile
  d = np.stack([np.concatenate([d, np.repeat(d[:1], r - len(d), 0)]) for d, _ in sets])
  w = np.stack([np.concatenate([w, np.zeros(r - len(w))]) for _, w in sets])
  e = jax.jit(jax.vmap(lambda d, w: surface.surface_mean_from_directions(jac[0], c, lo, hi, d, w)))(
      d, w)
  errs = np.abs(np.asarray(e.surface_mean) / exact - 1)
  fis = np.asarray(e.force_index)
  area_err = abs(float(e.area[-1]) / area - 1)
  assert errs[-1] < 0.01 and errs[-1] < errs[0] and area_err < 0.01
  assert abs(fis[-1] / exact - 1) > 0.05


def test_float32_and_singular_configurations():
  c = 0.01 * np.asarray(PAPER_C4)
  rng = np.random.default_rng(9)
  jac = np.stack([random_jacobian(rng, 4) for _ in range(BATCH - 1)] + [np.zeros((3, 4))])
  d0 = np.stack([DOWN] * 4)
  got = _np(_evaluate(jnp.asarray(jac, jnp.float32), c, 0.5, 100.0, d0, orders=(16,)), orders=(16,))
  s = got[16, False]
  assert s.mean.dtype == np.float32
  assert np.all(np.isfinite(s.mean)) and np.all(np.isfinite(s.integral))
  assert s.ok[:3].all() and not s.ok[3] and s.mean[3] == 0.0 and s.area[3] == 0.0
  ref = np.array([hull_reference(j, c, np.full(8, 0.5), np.full(8, 100.0), DOWN, k=8)[0]
                  for j in jac[:3]])
  np.testing.assert_allclose(s.mean[:3], ref, rtol=2e-5)
