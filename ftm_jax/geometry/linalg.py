"""Small fixed-size linear algebra, unrolled.

The matrices ftm_jax meets per configuration are tiny (3x3 Gram matrices, m x m finger mass matrices
with m <= 7). Batched LAPACK custom calls for such sizes are slow under ``vmap`` and, fused with MJX
kinematics on XLA:CPU, have been seen to hang (``NOTES.md``). Everything here is written with Python
loops over static sizes, so XLA sees plain elementwise arithmetic that vectorises over any batch.

References:
  Golub, Van Loan, "Matrix Computations", 4th ed., Sec. 4.2 (Cholesky).
"""

from __future__ import annotations

import itertools
import math

import jax.numpy as jnp


def mm(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """``a @ b`` for tiny matrices as a broadcast multiply-sum, which XLA fuses into one loop nest.

  Batched tiny ``dot_general``s (3x4 times 4x8, say) are slow on XLA:CPU under ``vmap``; this form
  is plain elementwise arithmetic plus a reduction.
  """
  if b.ndim == 1:
    return jnp.sum(a * b, axis=-1)
  return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def det3(a: jnp.ndarray) -> jnp.ndarray:
  """Determinant of a (..., 3, 3) matrix by the rule of Sarrus."""
  return (a[..., 0, 0] * (a[..., 1, 1] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 1])
          - a[..., 0, 1] * (a[..., 1, 0] * a[..., 2, 2] - a[..., 1, 2] * a[..., 2, 0])
          + a[..., 0, 2] * (a[..., 1, 0] * a[..., 2, 1] - a[..., 1, 1] * a[..., 2, 0]))


def adjugate3(a: jnp.ndarray) -> jnp.ndarray:
  """Adjugate (transposed cofactor matrix) of a (..., 3, 3) matrix: ``adj(a) @ a = det(a) I``."""
  c = lambda i, j, k, l: a[..., i, j] * a[..., k, l] - a[..., i, l] * a[..., k, j]
  rows = [
      [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
      [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
      [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
  ]
  return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def det(a: jnp.ndarray) -> jnp.ndarray:
  """Determinant of a (..., k, k) matrix by cofactor expansion (unrolled; k <= 7).

  Exact in the sense of using no pivoting decisions, so it is smooth in every entry; used once per
  finger specification (not per configuration) for the R^m facets of the torque zonotope.
  """
  k = a.shape[-1]
  if k == 1:
    return a[..., 0, 0]
  if k == 2:
    return a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
  if k == 3:
    return det3(a)
  if k > 7:
    return jnp.linalg.det(a)
  total = 0.0
  for j in range(k):
    minor = jnp.delete(jnp.delete(a, 0, axis=-2), j, axis=-1)
    total = total + (-1.0) ** j * a[..., 0, j] * det(minor)
  return total


def cholesky(a: jnp.ndarray) -> jnp.ndarray:
  """Lower Cholesky factor L of a (..., m, m) SPD matrix, ``L @ L.T = a``, unrolled over m."""
  m = a.shape[-1]
  cols: list[list[jnp.ndarray]] = [[None] * m for _ in range(m)]  # cols[i][j] = L[i, j]
  for j in range(m):
    s = a[..., j, j]
    for k in range(j):
      s = s - cols[j][k] ** 2
    d = jnp.sqrt(s)
    cols[j][j] = d
    for i in range(j + 1, m):
      s = a[..., i, j]
      for k in range(j):
        s = s - cols[i][k] * cols[j][k]
      cols[i][j] = s / d
  zero = jnp.zeros_like(a[..., 0, 0])
  return jnp.stack([jnp.stack([cols[i][j] if j <= i else zero for j in range(m)], axis=-1)
                    for i in range(m)], axis=-2)


def cho_solve(l: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Solve ``(L L^T) x = b`` for x, with L from :func:`cholesky`; b is (..., m, p)."""
  m = l.shape[-1]
  y = [None] * m
  for i in range(m):
    s = b[..., i, :]
    for k in range(i):
      s = s - l[..., i, k, None] * y[k]
    y[i] = s / l[..., i, i, None]
  x = [None] * m
  for i in reversed(range(m)):
    s = y[i]
    for k in range(i + 1, m):
      s = s - l[..., k, i, None] * x[k]
    x[i] = s / l[..., i, i, None]
  return jnp.stack(x, axis=-2)


def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Solve ``a x = b`` for a symmetric positive definite (..., m, m) ``a`` and (..., m, p) ``b``."""
  return cho_solve(cholesky(a), b)


def subsets(n: int, k: int) -> jnp.ndarray:
  """All k-subsets of range(n), as a static (C(n, k), k) integer array in lexicographic order."""
  if k == 0 or k > n:
    return jnp.zeros((0, k), dtype=jnp.int32)
  combos = list(itertools.combinations(range(n), k))
  assert len(combos) == math.comb(n, k)
  return jnp.asarray(combos, dtype=jnp.int32)


def generalized_cross(vectors: jnp.ndarray) -> jnp.ndarray:
  """Generalised cross product of d-1 vectors in R^d.

  For the columns ``v_1..v_{d-1}`` of ``vectors`` (..., d, d-1), returns n (..., d) with
  ``n_i = (-1)^i det(V without row i)``, so that ``n . v_j = 0`` for every j and ``|n|`` is the
  (d-1)-volume of the parallelotope they span. For d = 3 this is the ordinary cross product.
  """
  d = vectors.shape[-2]
  if vectors.shape[-1] != d - 1:
    raise ValueError(f"generalized_cross needs (..., d, d-1) input, got {vectors.shape}")
  if d == 3:
    u, v = vectors[..., 0], vectors[..., 1]
    return jnp.cross(u, v)
  comps = []
  for i in range(d):
    minor = jnp.delete(vectors, i, axis=-2)
    comps.append((-1.0) ** i * det(minor))
  return jnp.stack(comps, axis=-1)
