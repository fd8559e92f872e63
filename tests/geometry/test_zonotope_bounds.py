"""Upper bounds from a subset of a zonotope's facets (ftm_jax.geometry.zonotope.pair_facets,
radius_upper_bound, ray_upper_bounds): the chosen pairs' rows are the rows of the full
H-representation, every bound is at least the exact value (ray lengths checked against a HiGHS LP),
and with every pair the bounds are the exact values."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from ftm_jax.geometry import zonotope as zt


def _zonotope(rng, n, batch, dtype):
  g = rng.normal(size=(3, n, batch))
  c = 0.3 * rng.normal(size=(3, batch))  # the origin is inside most of them
  return zt.Zonotope(jnp.asarray(c, dtype), jnp.asarray(g, dtype))


def _lp_ray(c, g, d):
  """max z s.t. z d = c + G u, -1 <= u <= 1 (HiGHS); 0 where infeasible for z >= 0."""
  n = g.shape[1]
  res = linprog(np.r_[-1.0, np.zeros(n)], A_eq=np.c_[d[:, None], -g], b_eq=c,
                bounds=[(0, None)] + [(-1, 1)] * n, method="highs")
  return -res.fun if res.status == 0 else 0.0


@pytest.mark.parametrize("n", [3, 7])
def test_pair_rows_are_the_rows_of_the_full_h_representation(n):
  z = _zonotope(np.random.default_rng(n), n, 64, jnp.float64 if jax.config.x64_enabled else
                jnp.float32)
  full = zt.facets(z)
  all_pairs = list(itertools.combinations(range(n), 2))
  pick = [len(all_pairs) - 1, 0, 1]
  sub = zt.pair_facets(z, np.asarray([all_pairs[k] for k in pick]), margin=1.0)
  rows = np.r_[pick, np.asarray(pick) + len(all_pairs)]
  np.testing.assert_allclose(sub.normals, full.normals[rows], rtol=1e-6, atol=1e-6)
  np.testing.assert_allclose(sub.offsets, full.offsets[rows], rtol=1e-5, atol=1e-5)
  np.testing.assert_array_equal(sub.valid, full.valid[rows])


def test_parallel_pairs_are_not_valid_rows():
  g = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])  # columns: g_1 = 2 g_0
  z = zt.Zonotope(jnp.zeros(3), jnp.asarray(g))
  h = zt.pair_facets(z, np.array([[0, 1], [0, 2]]))
  assert h.valid.tolist() == [False, True, False, True]


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_bounds_are_upper_bounds_and_exact_with_every_pair(dtype, x64):
  rng = np.random.default_rng(3)
  n, batch = 6, 200
  z = _zonotope(rng, n, batch, dtype)
  d = rng.normal(size=(4, 3, batch))
  d /= np.linalg.norm(d, axis=1, keepdims=True)
  d = jnp.asarray(d, dtype)
  full = zt.facets(z)
  exact_r = np.asarray(zt.inscribed_radius(full))
  exact_z = np.asarray(zt.ray_lengths(full, d).length)
  all_pairs = np.asarray(list(itertools.combinations(range(n), 2)))
  tol = 1e-4 if dtype == jnp.float32 else 1e-10
  for k in (1, 3, 8):
    pairs = all_pairs[rng.choice(len(all_pairs), k, replace=False)]
    h = zt.pair_facets(z, pairs)
    assert (np.asarray(zt.radius_upper_bound(h)) >= exact_r * (1 - tol) - tol).all()
    assert (np.asarray(zt.ray_upper_bounds(h, d)) >= exact_z * (1 - tol) - tol).all()
  h = zt.pair_facets(z, all_pairs)
  np.testing.assert_allclose(zt.radius_upper_bound(h), exact_r, rtol=tol, atol=tol)
  ub = np.asarray(zt.ray_upper_bounds(h, d, min_cosine=1e-12))
  np.testing.assert_allclose(ub, exact_z, rtol=tol, atol=tol)
  # the LP optimum, an independent oracle of the exact ray lengths, never exceeds the bounds
  c64, g64, d64 = (np.asarray(x, np.float64) for x in (z.center, z.generators, d))
  for b in range(0, batch, 20):
    for i in range(d64.shape[0]):
      lp = _lp_ray(c64[:, b], g64[:, :, b], d64[i, :, b])
      assert ub[i, b] >= lp * (1 - 10 * tol) - 10 * tol
      assert abs(exact_z[i, b] - lp) <= 10 * tol * max(1.0, lp)


def test_no_applicable_row_is_no_bound():
  z = zt.Zonotope(jnp.zeros(3), jnp.eye(3))  # the unit cube; facets of the pair (0, 1): z = +-1
  h = zt.pair_facets(z, np.array([[0, 1]]))
  side = jnp.asarray([[1.0, 0.0, 0.0]])  # parallel to both rows: no bound
  up = jnp.asarray([[0.0, 0.0, 2.0]])  # the row z <= 1 bounds z (2 e_z) by 1/2
  assert float(zt.ray_upper_bounds(h, side)[0]) == np.inf
  assert float(zt.ray_upper_bounds(h, up)[0]) == pytest.approx(0.5)
  assert float(zt.radius_upper_bound(h)) == pytest.approx(1.0)
  none = zt.pair_facets(zt.Zonotope(jnp.zeros(3), jnp.asarray([[1.0, 2.0], [0, 0], [0, 0]])),
                        np.array([[0, 1]]))
  assert float(zt.radius_upper_bound(none)) == np.inf  # a parallel pair is no facet
