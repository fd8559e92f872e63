"""assess_batch (trailing-batch layout, the map builder's path) equals vmap(assess) in float32.

Batch 20,000 crosses the 16,384-element threshold of the XLA:CPU fused-reduce miscompile that once
made assess_batch wrong by ~50% beyond n = 4096 (see ftm_jax/geometry/linalg.py); batch 2048 takes
the padded path.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.metrics import assess, assess_batch, presets


@pytest.mark.parametrize("n", [20000, 2048])
def test_assess_batch_matches_vmap_assess(n):
  """2048 (rows 8 KiB apart) is computed padded to 2064 and cut back (linalg.unaliased)."""
  rng = np.random.default_rng(0)
  m = 4
  spec = presets.paper_finger_spec("index", -np.ones(m), np.ones(m))
  jac = jnp.asarray(rng.normal(size=(n, 3, m)) * 0.05, jnp.float32)
  a = rng.normal(size=(n, m, m))
  mass = jnp.asarray((a @ np.swapaxes(a, 1, 2) + m * np.eye(m)) * 1e-5, jnp.float32)
  q = jnp.asarray(rng.uniform(-0.9, 0.9, (n, m)), jnp.float32)
  one = jax.jit(jax.vmap(lambda j, mm, qq: assess(spec, j, mm, qq)))(jac, mass, q)
  many = jax.jit(lambda j, mm, qq: assess_batch(spec, j, mm, qq))(jac, mass, q)
  for field in ("fi", "radius", "jli"):
    x, y = np.asarray(getattr(one, field)), np.asarray(getattr(many, field))
    rel = np.abs(x - y) / np.maximum(np.abs(x), 1e-6 * np.abs(x).max())
    assert np.quantile(rel, 0.999) < 1e-4, (field, np.quantile(rel, 0.999))
    assert np.median(rel) < 1e-5, field
  assert np.mean(np.asarray(one.hit) == np.asarray(many.hit)) > 0.999
  assert many.fi.shape == (n,) and many.peak_forces.shape == one.peak_forces.shape
