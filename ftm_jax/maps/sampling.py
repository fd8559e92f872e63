"""Quasi-random joint configurations: Roberts' R_d sequence with a random Cranley-Patterson shift.

``u_i = frac(s + i * alpha)``, ``alpha_j = frac(phi_d^{-(j+1)})`` where ``phi_d`` is the unique positive
root of ``x^{d+1} = x + 1``. Low discrepancy in every dimension d, every prefix and every coordinate
subset; the shift ``s`` comes from a JAX key, so a map is deterministic for a given key. Indices are
computed in 32-bit fixed point, exact for every index below 2^32.

References:
  Roberts, "The unreasonable effectiveness of quasirandom sequences", 2018.
  Cranley, Patterson, "Randomization of number theoretic methods for multiple integration", SIAM J.
  Numer. Anal. 13(6), 1976.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def rd_alpha(dim: int) -> np.ndarray:
  """The R_d step vector ``alpha`` (dim,) in float64."""
  phi = 2.0
  for _ in range(100):
    phi = (1.0 + phi) ** (1.0 / (dim + 1))
  return np.mod(1.0 / phi ** np.arange(1, dim + 1), 1.0)


def rd_points(key, start, count: int, dim: int, dtype=None) -> jnp.ndarray:
  """Points ``start .. start+count-1`` of the shifted R_d sequence in ``[0, 1)^dim``.

  Computed in 32-bit fixed point (``alpha`` and the shift as multiples of 2^-32, products wrapping mod
  2^32), so every index below 2^32 is exact in float32 and float64 alike.

  Args:
    key: JAX PRNG key for the shift.
    start: first index (may be traced).
    count: number of points (static).
    dim: dimension (static).
    dtype: float dtype (default: the default float).

  Returns:
    (count, dim) points.
  """
  dtype = dtype or jnp.result_type(float)
  a = jnp.asarray(np.round(rd_alpha(dim) * 2.0 ** 32).astype(np.uint64).astype(np.uint32))
  shift = jax.random.bits(key, (dim,), dtype=jnp.uint32)
  i = jnp.asarray(start, jnp.uint32) + jnp.arange(count, dtype=jnp.uint32)
  x = i[:, None] * a[None, :] + shift[None, :]  # wraps mod 2^32
  return ((x >> 8).astype(dtype) + 0.5) * (2.0 ** -24)


def configurations(u, q_min, q_max):
  """Map points of ``[0, 1)^m`` to joint configurations strictly inside ``[q_min, q_max]``."""
  q_min = jnp.asarray(q_min, u.dtype)
  q_max = jnp.asarray(q_max, u.dtype)
  return q_min + u * (q_max - q_min)
