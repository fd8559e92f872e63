"""ftm_jax.geometry.vec3: the 3-tuple helpers against numpy's array products (the oracle), on random
vectors and matrices, and elementwise over a shared shape."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from ftm_jax.geometry import vec3


@pytest.fixture
def arrays():
  rng = np.random.default_rng(5)
  return rng.normal(size=3), rng.normal(size=3), rng.normal(size=(3, 3)), rng.normal(size=(3, 3))


@pytest.fixture(autouse=True)
def float64():
  with jax.enable_x64(True):  # jnp.sqrt / jnp.where keep numpy's float64
    yield


def test_products_equal_numpy(arrays):
  a, b, m, n = arrays
  va, vb, rm, rn = vec3.vec(a), vec3.vec(b), vec3.rows(m), vec3.rows(n)
  np.testing.assert_allclose(vec3.add(va, vb), a + b, rtol=1e-14)
  np.testing.assert_allclose(vec3.sub(va, vb), a - b, rtol=1e-14)
  np.testing.assert_allclose(vec3.scale(1.7, va), 1.7 * a, rtol=1e-14)
  np.testing.assert_allclose(vec3.cross(va, vb), np.cross(a, b), rtol=1e-12)
  np.testing.assert_allclose(vec3.dot(va, vb), a @ b, rtol=1e-12)
  np.testing.assert_allclose(vec3.norm(va), np.linalg.norm(a), rtol=1e-12)
  np.testing.assert_allclose(vec3.matvec(rm, va), m @ a, rtol=1e-12)
  np.testing.assert_allclose(vec3.tmatvec(rm, va), m.T @ a, rtol=1e-12)
  np.testing.assert_allclose(np.asarray(vec3.matmul(rm, rn)), m @ n, rtol=1e-12)


def test_elementwise_over_a_shape_and_pack():
  rng = np.random.default_rng(6)
  a, b = rng.normal(size=(3, 7)), rng.normal(size=(3, 7))
  got = np.asarray(vec3.cross(vec3.vec(a), vec3.vec(b)))  # each entry (7,)
  np.testing.assert_allclose(got, np.cross(a.T, b.T).T, rtol=1e-12)
  cond = a[0] > 0
  np.testing.assert_array_equal(np.asarray(vec3.where(cond, vec3.vec(a), vec3.vec(b))),
                                np.where(cond[None], a, b))
  packed = vec3.pack([1.0, np.float32(2.0), 3], np.float32)
  assert packed.dtype == np.float32 and packed.shape == (3,)
  np.testing.assert_array_equal(packed, [1.0, 2.0, 3.0])
  assert vec3.pack([], np.float32).shape == (0,)
