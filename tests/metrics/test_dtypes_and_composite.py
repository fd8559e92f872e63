"""float32 by default, float64 under x64 (same values to float32 precision); FtM and DMI by hand."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ftm_jax
import ftm_programs as programs
from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS
from ftm_lp_oracle import random_coupling, random_jacobian, random_mass

RNG = np.random.default_rng(21)
# numpy float64 inputs, as users pass them; index-finger shapes (the shared compiled program)
ARGS = (random_jacobian(RNG, 4), random_mass(RNG, 4), random_coupling(RNG, 4, 8), np.full(8, 1.0),
        np.full(8, 50.0), PAPER_DIRECTIONS, PAPER_WEIGHTS, np.zeros(4))
Q, Q_MIN, Q_MAX = np.array([0.1, 0.5, 1.0, 1.2]), np.zeros(4), np.full(4, 1.5)
_jli = jax.jit(ftm_jax.joint_limit_index)


def _run():
  out = {k: np.asarray(v) for k, v in programs.everything(*ARGS).items()}
  out["jli"] = np.asarray(_jli(Q, Q_MIN, Q_MAX))
  return out


def test_float32_by_default_float64_with_x64():
  assert not jax.config.jax_enable_x64, "x64 leaked into this test from another one"
  out32 = _run()
  for k, v in out32.items():
    assert v.dtype == (np.bool_ if k.endswith("hit") else np.float32), (k, v.dtype)
  with jax.enable_x64(True):
    out64 = _run()
  for k, v in out64.items():
    assert v.dtype == (np.bool_ if k.endswith("hit") else np.float64), (k, v.dtype)
  assert not jax.config.jax_enable_x64  # the context restored the setting
  for k in out32:
    if k.endswith("hit"):
      np.testing.assert_array_equal(out32[k], out64[k], err_msg=k)
    else:
      np.testing.assert_allclose(out32[k], out64[k], rtol=1e-4, err_msg=k)
  assert np.all(out64["projection"] > 0) and out64["R(P_acc)"] > 0 and 0 < out64["jli"] < 1


def test_integer_inputs_become_floats():
  c = np.array([[1, -1, 0, 0], [0, 0, 1, -1], [1, 1, -1, -1]])  # int64, positively spanning
  z = jax.jit(ftm_jax.peak_forces)(np.eye(3), c, 1, 50, np.eye(3)[:1])
  assert z.dtype == jnp.float32
  # J = I: P = C [1, 50]^4; along +x the limit is tendon 1 at 50 N and tendon 2 at 1 N only if the
  # other rows stay balanced: x = f1 - f2 with f3 - f4 = 0 and f1 + f2 - f3 - f4 = 0, so
  # f1 + f2 = 2 f3 <= 100, f1 - f2 is largest at f1 = 50, f2 = 1 (f3 = f4 = 25.5): 49 N.
  assert float(z[0]) == pytest.approx(49.0, rel=1e-6)


def test_fingertip_manipulability_and_dmi_by_hand():
  assert float(ftm_jax.fingertip_manipulability(40.0, 0.5, 0.8)) == pytest.approx(16.0)
  dmi = ftm_jax.dynamic_manipulability_index(jnp.array([0.0, 1.0, 2.0]), 4.0)
  np.testing.assert_allclose(dmi, [0.0, 0.25, 0.5])
  assert float(ftm_jax.dynamic_manipulability_index(1.0, 0.0)) == 0.0  # R_max = 0 -> DMI 0
  a = ftm_jax.Assessment(peak_forces=jnp.ones(2), hit=jnp.ones(2, bool), fi=jnp.array(30.0),
                         radius=jnp.array(2.0), jli=jnp.array(0.5))
  assert float(a.score()) == pytest.approx(30.0)  # JLI * R * FI = FtM * R_max
