"""Unrolled small linear algebra in the trailing-batch layout, against numpy.

The batch sizes include 20,000: XLA:CPU (jaxlib 0.10.2) miscompiles a fused multiply + reduce_sum
over a non-minor axis once the minor axis reaches 16,384 elements, which is why ``linalg`` sums with
explicit adds. These tests would catch a regression to ``jnp.sum`` there.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.geometry import linalg


@pytest.mark.parametrize("batch", [(), (7,), (20000,)])
def test_matmul_matvec_match_numpy(batch):
  rng = np.random.default_rng(0)
  a = rng.normal(size=(3, 4) + batch).astype(np.float32)
  b = rng.normal(size=(4, 5) + batch).astype(np.float32)
  x = rng.normal(size=(4,) + batch).astype(np.float32)
  got = jax.jit(linalg.matmul)(a, b)
  want = np.einsum("ik...,kj...->ij...", a, b)
  np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
  np.testing.assert_allclose(jax.jit(linalg.matvec)(a, x), np.einsum("ik...,k...->i...", a, x),
                             rtol=1e-5, atol=1e-5)


def test_matmul_broadcasts_unbatched_operand():
  rng = np.random.default_rng(1)
  a = rng.normal(size=(3, 4, 20000)).astype(np.float32)
  c = rng.normal(size=(4, 6)).astype(np.float32)
  got = jax.jit(linalg.matmul)(a, c)
  np.testing.assert_allclose(got, np.einsum("ikb,kj->ijb", a, c), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("m", [3, 4, 5, 6])
def test_cholesky_solve_det_adjugate(m):
  rng = np.random.default_rng(m)
  batch = 20000
  r = rng.normal(size=(batch, m, m))
  spd = r @ np.swapaxes(r, 1, 2) + m * np.eye(m)
  rhs = rng.normal(size=(batch, m, 3))
  soa = lambda x: jnp.asarray(np.moveaxis(x, 0, -1), jnp.float32)
  x = np.moveaxis(np.asarray(jax.jit(linalg.spd_solve)(soa(spd), soa(rhs))), -1, 0)
  np.testing.assert_allclose(x, np.linalg.solve(spd, rhs), rtol=2e-3, atol=2e-4)
  l = np.moveaxis(np.asarray(jax.jit(linalg.cholesky)(soa(spd))), -1, 0)
  np.testing.assert_allclose(l, np.linalg.cholesky(spd), rtol=1e-4, atol=1e-4)
  g = rng.normal(size=(batch, 3, 3))
  np.testing.assert_allclose(jax.jit(linalg.det3)(soa(g)), np.linalg.det(g), rtol=1e-4, atol=1e-4)
  adj = np.moveaxis(np.asarray(jax.jit(linalg.adjugate3)(soa(g))), -1, 0)
  np.testing.assert_allclose(adj @ g, np.linalg.det(g)[:, None, None] * np.eye(3), atol=1e-4)


def test_generalized_cross_is_orthogonal_and_has_volume_norm():
  rng = np.random.default_rng(3)
  for d in (3, 4, 5, 6):
    v = rng.normal(size=(d, d - 1))
    n = np.asarray(linalg.generalized_cross(jnp.asarray(v)))
    np.testing.assert_allclose(n @ v, 0.0, atol=1e-5)
    vol = np.sqrt(np.linalg.det(v.T @ v))  # (d-1)-volume of the parallelotope
    np.testing.assert_allclose(np.linalg.norm(n), vol, rtol=1e-4)


@pytest.mark.parametrize("n, expected", [(16384, 16400), (1024, 1040), (512, 528), (16000, 16000),
                                         (1000, 1000), (256, 256), (1, 1)])
def test_unaliased_pads_only_batches_with_4kib_rows(n, expected):
  """n is padded by one cache line exactly where n float64 (hence also n float32 at every second
  row) are a multiple of 4096 bytes; the padded size has no such rows."""
  got = linalg.unaliased(n)
  assert got == expected
  assert (got * 8) % 4096 != 0


def test_pad_trailing_keeps_the_batch_and_fills_with_its_first_entry():
  x = jnp.arange(2 * 3 * 5, dtype=jnp.float32).reshape(2, 3, 5)
  y = np.asarray(linalg.pad_trailing(x, 8))
  assert y.shape == (2, 3, 8)
  np.testing.assert_array_equal(y[..., :5], np.asarray(x))
  np.testing.assert_array_equal(y[..., 5:], np.repeat(np.asarray(x)[..., :1], 3, axis=-1))
  assert linalg.pad_trailing(x, 5) is x
