"""Exact H-representations of zonotopes against independent oracles.

Oracles: scipy's Qhull on all 2^n vertices of the zonotope (independent of hyperplane shifting), and
pycapacity's ``hyper_plane_shift_method`` (the reference implementation of the same method).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pycapacity.algorithms import hyper_plane_shift_method
from scipy.spatial import ConvexHull

from ftm_jax.geometry import zonotope as zt
from ftm_jax.metrics.presets import C4, C5


def _rng(seed):
  return np.random.default_rng(seed)


def _jac(rng, m):
  """Well-conditioned (3, m) Jacobian, singular values in [0.015, 0.05]."""
  u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
  v, _ = np.linalg.qr(rng.normal(size=(m, m)))
  return u @ np.diag(0.05 * rng.uniform(0.3, 1.0, 3)) @ v[:3]


def _force_map(rng, coupling):
  """J^{+T} C (3, n) for a random J: the map from tendon forces to the paper's P_fft (eq. 14)."""
  return np.linalg.pinv(_jac(rng, coupling.shape[0])).T @ coupling


def _vertices(gen_map, f_min, f_max):
  n = gen_map.shape[1]
  corners = np.array(list(itertools.product([0, 1], repeat=n)), dtype=np.float64)
  return (f_min + corners * (f_max - f_min)) @ gen_map.T


def _unique_halfspaces(normals, offsets, tol):
  """Rows (a, h) with duplicates (|da| + |dh| / max(1, |h|) < tol) removed."""
  normals, offsets = np.asarray(normals), np.asarray(offsets)
  keep = []
  for k in range(len(offsets)):
    if keep:
      kn, ko = normals[keep], offsets[keep]
      dup = (np.abs(kn - normals[k]).max(axis=1) < tol) & (
          np.abs(ko - offsets[k]) < tol * max(1.0, abs(offsets[k])))
      if dup.any():
        continue
    keep.append(k)
  return normals[keep], offsets[keep]


def _assert_same_halfspaces(ours, theirs, tol, scale):
  """Every half-space of ``theirs`` is one of ``ours`` and vice versa (normals unit, offsets/scale).

  ``ours`` and ``theirs`` are (normals (K, d), offsets (K,)) pairs.
  """
  (na, oa), (nb, ob) = ours, theirs
  err = np.maximum(np.abs(na[:, None, :] - nb[None, :, :]).max(axis=-1),
                   np.abs(oa[:, None] - ob[None, :]) / scale)  # (K_ours, K_theirs)
  for name, closest, normals, offsets in (("ours", err.min(axis=1), na, oa),
                                          ("reference", err.min(axis=0), nb, ob)):
    k = int(np.argmax(closest))
    assert closest[k] < tol, (f"{name} half-space a={normals[k]}, h={offsets[k]} has no match "
                              f"(closest error {closest[k]:.3g})")


@jax.jit
def _facets_of_box_image(gen_map, f_min, f_max):
  z = zt.box_zonotope(gen_map, f_min, f_max)
  return zt.facets_3d(z) if gen_map.shape[0] == 3 else zt.facets_nd(z)


def _ours(gen_map, f_min, f_max):
  """Valid (normals, offsets) of ``{gen_map f : f_min <= f <= f_max}``, and the valid mask."""
  n = gen_map.shape[1]
  h = _facets_of_box_image(jnp.asarray(gen_map), jnp.broadcast_to(jnp.asarray(f_min), (n,)),
                           jnp.broadcast_to(jnp.asarray(f_max), (n,)))
  valid = np.asarray(h.valid)
  return np.asarray(h.normals)[valid], np.asarray(h.offsets)[valid], valid


CASES = {
    "C4 index (cols 4 and 8 equal)": (0.01 * C4, np.full(8, 0.5), np.full(8, 100.0)),
    "C5 thumb (cols 5 and 10 equal)": (0.01 * C5, np.full(10, 0.5), np.full(10, 100.0)),
    "random 4x6, offset limits": (None, None, None),
}


def _case(name, rng):
  c, lo, hi = CASES[name]
  if c is None:
    c = 0.01 * rng.normal(size=(4, 6))
    lo, hi = rng.uniform(0, 5, 6), rng.uniform(20, 100, 6)
  return c, lo, hi


@pytest.mark.parametrize("name", list(CASES))
def test_facets_3d_equal_convex_hull_of_vertices(x64, name):
  rng = _rng(1)
  for _ in range(3):
    c, lo, hi = _case(name, rng)
    gmap = _force_map(rng, c)
    normals, offsets, _ = _ours(gmap, lo, hi)
    hull = ConvexHull(_vertices(gmap, lo, hi))
    ref = _unique_halfspaces(hull.equations[:, :3], -hull.equations[:, 3], 1e-7)
    mine = _unique_halfspaces(normals, offsets, 1e-9)
    scale = np.abs(offsets).max()
    _assert_same_halfspaces(mine, ref, 1e-8, scale)  # Qhull's own rounding is ~1e-10 here
    assert len(mine) == len(ref)


def _pair_normals(gens, skip=()):
  """Unit normals +-(g_i x g_j) of every unordered pair of columns except those in ``skip``."""
  out = []
  for i, j in itertools.combinations(range(gens.shape[1]), 2):
    if (i, j) not in skip:
      a = np.cross(gens[:, i], gens[:, j])
      out += [a / np.linalg.norm(a), -a / np.linalg.norm(a)]
  return np.asarray(out)


def _assert_same_normals(ours, expected, tol):
  """Same multiset of unit normals (the row layout of ``facets`` is not part of its contract)."""
  assert len(ours) == len(expected), (len(ours), len(expected))
  used = np.zeros(len(expected), bool)
  for a in ours:
    err = np.abs(expected - a).max(axis=1) + used * 10.0
    k = int(np.argmin(err))
    assert err[k] < tol, f"normal {a} is not one of the expected pair normals ({err[k]:.3g})"
    used[k] = True


def test_parallel_generators_are_masked_and_nothing_else(x64):
  """C4 has identical columns 4 and 8 (and C5 columns 5 and 10): exactly that pair gives no facet."""
  assert np.array_equal(C4[:, 3], C4[:, 7]) and np.array_equal(C5[:, 4], C5[:, 9])
  rng = _rng(2)
  for coupling, pair in ((0.01 * C4, (3, 7)), (0.01 * C5, (4, 9))):
    n = coupling.shape[1]
    gmap = _force_map(rng, coupling)
    normals, offsets, _ = _ours(gmap, 0.5, 100.0)
    # One valid half-space per sign of every non-parallel pair: 2 (C(n, 2) - 1).
    _assert_same_normals(normals, _pair_normals(gmap, skip={pair}), 1e-12)
    # Each valid offset is the exact support value: max over the 2^n vertices.
    support = (normals @ _vertices(gmap, np.full(n, 0.5), np.full(n, 100.0)).T).max(axis=1)
    np.testing.assert_allclose(offsets, support, rtol=1e-12, atol=1e-12 * support.max())


def test_zero_generator_is_masked_and_changes_nothing(x64):
  rng = _rng(3)
  gmap = _force_map(rng, 0.01 * rng.normal(size=(4, 5)))
  with_zero = np.concatenate([gmap, np.zeros((3, 1))], axis=1)
  n1, o1, _ = _ours(gmap, 1.0, 50.0)
  n2, o2, _ = _ours(with_zero, 1.0, 50.0)
  _assert_same_normals(n2, _pair_normals(gmap), 1e-13)
  _assert_same_halfspaces((n2, o2), (n1, o1), 1e-13, np.abs(o1).max())


def test_facets_nd_equal_convex_hull_of_torque_zonotope(x64):
  """P_tau = 0.01 C4 [0.5, 100]^8 in R^4: generalised cross products of column triples vs Qhull."""
  c, lo, hi = 0.01 * C4, np.full(8, 0.5), np.full(8, 100.0)
  normals, offsets, valid = _ours(c, lo, hi)
  # Hand count: of the 56 column triples, those with cols 4 and 8 together (6) and those with
  # c_i + c_{i+4} = +-2 e_1 and one of cols 4, 8 (3 pairs x 2) are dependent: 56 - 12 = 44.
  assert valid.sum() == 2 * 44
  hull = ConvexHull(_vertices(c, lo, hi))
  ref = _unique_halfspaces(hull.equations[:, :4], -hull.equations[:, 4], 1e-7)
  mine = _unique_halfspaces(normals, offsets, 1e-9)
  _assert_same_halfspaces(mine, ref, 1e-8, np.abs(offsets).max())


@pytest.mark.parametrize("name", list(CASES))
def test_facets_3d_equal_pycapacity_hyperplane_shifting(x64, name):
  rng = _rng(4)
  for _ in range(4):
    c, lo, hi = _case(name, rng)
    gmap = _force_map(rng, c)
    h_ref, d_ref = hyper_plane_shift_method(gmap, lo, hi)
    h_ref, d_ref = np.asarray(h_ref), np.asarray(d_ref).ravel()
    norm = np.linalg.norm(h_ref, axis=1)
    ref = (h_ref / norm[:, None], d_ref / norm)
    normals, offsets, _ = _ours(gmap, lo, hi)
    _assert_same_halfspaces((normals, offsets), ref, 1e-9, np.abs(offsets).max())


def test_facets_nd_equal_pycapacity_torque_polytope(x64):
  rng = _rng(5)
  for c in (0.01 * C5, 0.01 * rng.normal(size=(4, 7))):
    n = c.shape[1]
    lo, hi = rng.uniform(0, 5, n), rng.uniform(20, 100, n)
    h_ref, d_ref = hyper_plane_shift_method(c, lo, hi)
    h_ref, d_ref = np.asarray(h_ref), np.asarray(d_ref).ravel()
    norm = np.linalg.norm(h_ref, axis=1)
    normals, offsets, _ = _ours(c, lo, hi)
    _assert_same_halfspaces((normals, offsets), (h_ref / norm[:, None], d_ref / norm), 1e-9,
                            np.abs(offsets).max())


def test_box_zonotope_centre_and_generators_thumb():
  """docs/conventions.md: C5 (f_min + f_max)/2 = (100.5, 0, -100.5, 0, 0) times the moment arm: not centred."""
  z = zt.box_zonotope(jnp.asarray(0.01 * C5), 0.5, 100.0)
  np.testing.assert_allclose(z.center, [1.005, 0, -1.005, 0, 0], atol=1e-6)
  np.testing.assert_allclose(z.generators, 0.01 * C5 * 49.75, rtol=1e-6)
  zb = zt.box_zonotope(jnp.asarray(0.01 * C5), 0.5, 100.0, bias=jnp.array([1.0, 2, 3, 4, 5]))
  np.testing.assert_allclose(zb.center, [0.005, -2, -4.005, -4, -5], atol=1e-6)


def test_support_equals_vertex_maximum(x64):
  rng = _rng(6)
  gmap = _force_map(rng, 0.01 * C4)
  lo, hi = rng.uniform(0, 5, 8), rng.uniform(20, 100, 8)
  z = zt.box_zonotope(jnp.asarray(gmap), lo, hi)
  a = rng.normal(size=(20, 3))
  np.testing.assert_allclose(zt.support(z, jnp.asarray(a)), (a @ _vertices(gmap, lo, hi).T).max(1),
                             rtol=1e-12)


def _box(lo, hi):
  """Axis-aligned box [lo, hi] as a zonotope (3 generators, so every box shares one program)."""
  lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
  return zt.Zonotope(jnp.asarray((lo + hi) / 2), jnp.asarray(np.diag((hi - lo) / 2)))


@jax.jit
def _shoot(z, directions):
  """Facets of z, rays along each row of directions, inscribed radius, origin test."""
  h = zt.facets_3d(z)
  rays = jax.vmap(lambda d: zt.ray_length(h, d))(directions)
  return rays, zt.inscribed_radius(h), zt.contains_origin(h)


def _rays(z, directions):
  rays, radius, inside = _shoot(z, jnp.asarray(directions, jnp.float64))
  return np.asarray(rays.length), np.asarray(rays.hit), float(radius), bool(inside)


def test_ray_length_hand_values(x64):
  d = np.array([[1, 0, 0], [0, 0, -1], [1, 1, 0], [2, 0, 0], np.array([1, 1, 1]) / np.sqrt(3)])
  length, hit, radius, inside = _rays(_box([-1, -1, -1], [1, 1, 1]), d)
  assert hit.all() and inside and radius == pytest.approx(1.0, rel=1e-14)
  # (2, 0, 0): the answer is in units of the direction's length.
  np.testing.assert_allclose(length, [1.0, 1.0, 1.0, 0.5, np.sqrt(3)], rtol=1e-14)


def test_ray_length_origin_outside(x64):
  """Box [2, 4] x [-1, 1] x [-1, 1]: +x enters at 2 and leaves at 4; -x and +y miss; (3, 0.5, 0)
  enters at x = 2 (y = 1/3) and leaves through x = 4 (y = 2/3), i.e. at 4/3 of its length;
  (1, 1, 0) leaves y <= 1 before it reaches x >= 2."""
  d = np.array([[1.0, 0, 0], [3.0, 0.5, 0], [-1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0]])
  length, hit, radius, inside = _rays(_box([2, -1, -1], [4, 1, 1]), d)
  assert not inside and radius == 0.0
  np.testing.assert_array_equal(hit, [True, True, False, False, False])
  np.testing.assert_allclose(length, [4.0, 4 / 3, 0, 0, 0], rtol=1e-14)


def test_ray_length_flat_polytope(x64):
  """Square [-1, 1]^2 x {0}: its pair normals are only +-e_z, so the H-representation is the plane
  z = 0 and does not bound in-plane rays (hit False, length 0, the documented fallback); a ray that
  leaves the plane has length exactly 0 and does hit (only the origin is in P)."""
  flat = zt.Zonotope(jnp.zeros(3), jnp.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0]]))
  length, hit, radius, inside = _rays(flat, [[0.0, 1, 0], [0.0, 0.6, 0.8]])
  np.testing.assert_array_equal(hit, [False, True])
  np.testing.assert_array_equal(length, [0.0, 0.0])
  assert radius == 0.0 and inside


def test_inscribed_radius_and_contains_origin(x64):
  _, _, radius, inside = _rays(_box([-1, -3, -0.5], [2, 3, 4]), [[1.0, 0, 0]])
  assert radius == pytest.approx(0.5, rel=1e-14) and inside


def test_shift_equals_facets_of_translated_zonotope(x64):
  rng = _rng(7)
  gmap = rng.normal(size=(3, 6))
  off = rng.normal(size=3)
  lo, hi = np.zeros(6), np.ones(6)
  shifted = zt.shift(_facets_of_box_image(jnp.asarray(gmap), lo, hi), jnp.asarray(off))
  moved = jax.jit(zt.facets_3d)(zt.box_zonotope(jnp.asarray(gmap), lo, hi)._replace(
      center=jnp.asarray(gmap @ (lo + hi) / 2 + off)))
  np.testing.assert_allclose(shifted.offsets, moved.offsets, rtol=1e-13, atol=1e-13)


def test_facets_3d_rejects_other_dimensions():
  with pytest.raises(ValueError, match="R\\^3"):
    zt.facets_3d(zt.Zonotope(jnp.zeros(4), jnp.eye(4)))


def test_facets_float32_by_default():
  gmap = np.random.default_rng(9).normal(size=(3, 6))  # float64 numpy input
  h = _facets_of_box_image(jnp.asarray(gmap), jnp.zeros(6), jnp.ones(6))
  assert h.normals.dtype == jnp.float32 and h.offsets.dtype == jnp.float32
  with jax.enable_x64(True):
    h64 = _facets_of_box_image(jnp.asarray(gmap), jnp.zeros(6), jnp.ones(6))
  assert h64.offsets.dtype == jnp.float64
  np.testing.assert_allclose(h.offsets, h64.offsets, rtol=1e-5, atol=1e-5)  # [0, 1]^6: some h = 0
