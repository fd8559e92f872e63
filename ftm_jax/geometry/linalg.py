"""Small fixed-size linear algebra, unrolled, in a leading-matrix / trailing-batch layout.

The matrices ftm_jax meets per configuration are tiny (3x3 Gram matrices, m x m finger mass matrices
with m <= 7). Batched LAPACK custom calls for such sizes are slow under ``vmap`` and, fused with MJX
kinematics on XLA:CPU, have been seen to hang (``docs/conventions.md``, "XLA on CPU"); tiny batched
``dot_general``s are slow too. Everything here is elementwise arithmetic over Python loops of static size.

Layout: a matrix argument is ``(p, q, *batch)`` - the matrix axes first, any batch axes after them
("structure of arrays"). For a single matrix that is the usual ``(p, q)``; with a trailing batch the
innermost, contiguous axis is the batch, so the arithmetic vectorises over configurations on CPU and
coalesces on GPU. Operands with fewer batch axes broadcast against ones with more.

References:
  Golub, Van Loan, "Matrix Computations", 4th ed., Sec. 4.2 (Cholesky).
"""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp


def as_float(x) -> jnp.ndarray:
  """``x`` as an array of JAX's default float type (float32, or float64 with ``jax_enable_x64``)."""
  return jnp.asarray(x, dtype=jnp.result_type(float))


def pad_batch(x: jnp.ndarray, core: int, nbatch: int) -> jnp.ndarray:
  """Give ``x`` (``core`` structure axes, then batch axes) exactly ``nbatch`` batch axes, adding
  trailing singleton axes, so it broadcasts against arrays with a trailing batch."""
  x = jnp.asarray(x)
  extra = core + nbatch - x.ndim
  if extra < 0:
    raise ValueError(f"array of shape {x.shape} has more than {nbatch} batch axes")
  return x.reshape(x.shape + (1,) * extra)


def nbatch(x: jnp.ndarray, core: int) -> int:
  """Number of batch axes of ``x`` after its ``core`` structure axes."""
  return jnp.ndim(x) - core


#: A trailing batch whose rows are a multiple of this many bytes apart is padded (:func:`unaliased`).
ALIAS_BYTES = 4096

#: Elements added to such a batch: one 64-byte cache line of float32.
ALIAS_PAD = 16


def unaliased(n: int) -> int:
  """The batch size to compute ``n`` configurations at in the trailing layout: ``n``, or
  ``n + ALIAS_PAD`` where rows of ``n`` float64 would be a multiple of ``ALIAS_BYTES`` apart.

  The rows of a (k, n) array are ``n * itemsize`` bytes apart. Where that is a multiple of 4 KiB
  (n a multiple of 1024 in float32, of 512 in float64) the dozens of rows an unrolled loop reads
  at once fall into the same L1 cache sets and evict one another: on a 2-core AMD EPYC the thumb's
  metrics took 2.4x as long per configuration at n = 16384 as at 16400
  (``benchmarks/results/profile-cpu-f32.json``, ``unpadded_cost_per_config_ratio``). The padded
  entries are computed and dropped (:func:`pad_trailing`); a few more configurations cost less than
  the conflicts.
  """
  n = int(n)
  return n + ALIAS_PAD if n > 0 and (n * 8) % ALIAS_BYTES == 0 else n


def pad_trailing(x: jnp.ndarray, size: int) -> jnp.ndarray:
  """``x`` with its last axis extended to ``size`` by copies of its first entry along that axis
  (finite inputs for the entries a caller drops again; see :func:`unaliased`)."""
  extra = size - x.shape[-1]
  if extra <= 0:
    return x
  fill = jnp.broadcast_to(x[..., :1], x.shape[:-1] + (extra,))
  return jnp.concatenate([x, fill], axis=-1)


def sum_leading(x: jnp.ndarray) -> jnp.ndarray:
  """Sum over the leading (structure) axis as an explicit chain of adds.

  XLA:CPU in jax/jaxlib 0.10.2 miscompiles a multiply fused with a ``reduce_sum`` over a non-minor
  axis once the minor (batch) axis reaches 16384 elements (wrong values, no error; reproduced in
  ``tests/geometry/test_linalg.py``). Explicit adds avoid the reduce, fuse into one elementwise loop,
  and are as fast for the small static sizes used here.
  """
  return fold(jnp.add, x)


def prod_leading(x: jnp.ndarray) -> jnp.ndarray:
  """Product over the leading axis as an explicit chain of multiplies (see :func:`sum_leading`)."""
  return fold(jnp.multiply, x)


def fold(op, x: jnp.ndarray, axis: int = 0, empty=0.0) -> jnp.ndarray:
  """Reduce axis ``axis`` of x with a chain of elementwise ``op`` (no XLA reduce; see
  :func:`sum_leading`); ``empty`` fills the result of a zero-length axis."""
  if x.shape[axis] == 0:
    return jnp.full(x.shape[:axis] + x.shape[axis + 1:], empty, x.dtype)
  part = lambda i: jax.lax.index_in_dim(x, i, axis, keepdims=False)
  out = part(0)
  for i in range(1, x.shape[axis]):
    out = op(out, part(i))
  return out


def norm_leading(v: jnp.ndarray) -> jnp.ndarray:
  """Euclidean norm over the leading (structure) axis."""
  return jnp.sqrt(sum_leading(v * v))


def matmul(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """``a @ b`` for (p, k, *batch) and (k, q, *batch) as explicit multiply-adds."""
  nb = max(nbatch(a, 2), nbatch(b, 2))
  a, b = pad_batch(a, 2, nb), pad_batch(b, 2, nb)
  return sum_leading(jnp.stack([a[:, k, None] * b[None, k] for k in range(a.shape[1])]))


def matvec(a: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
  """``a @ x`` for (p, k, *batch) and (k, *batch)."""
  nb = max(nbatch(a, 2), nbatch(x, 1))
  a, x = pad_batch(a, 2, nb), pad_batch(x, 1, nb)
  return sum_leading(jnp.stack([a[:, k] * x[k] for k in range(a.shape[1])]))


def transpose(a: jnp.ndarray) -> jnp.ndarray:
  """Swap the two matrix axes of (p, q, *batch)."""
  return jnp.swapaxes(a, 0, 1)


def det3(a: jnp.ndarray) -> jnp.ndarray:
  """Determinant of (3, 3, *batch) by the rule of Sarrus; shape (*batch)."""
  return (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
          - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
          + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))


def adjugate3(a: jnp.ndarray) -> jnp.ndarray:
  """Adjugate of (3, 3, *batch): ``adj(a) @ a = det(a) I``."""
  c = lambda i, j, k, l: a[i, j] * a[k, l] - a[i, l] * a[k, j]
  rows = [
      [c(1, 1, 2, 2), -c(0, 1, 2, 2), c(0, 1, 1, 2)],
      [-c(1, 0, 2, 2), c(0, 0, 2, 2), -c(0, 0, 1, 2)],
      [c(1, 0, 2, 1), -c(0, 0, 2, 1), c(0, 0, 1, 1)],
  ]
  return jnp.stack([jnp.stack(r, axis=0) for r in rows], axis=0)


def cholesky(a: jnp.ndarray, *, reg=None, stack: bool = True):
  """Lower Cholesky factor L of an SPD (m, m, *batch) matrix, ``L L^T = a``, unrolled over m.

  Args:
    a: (m, m, *batch) symmetric positive definite matrix.
    reg: optional pivot regularisation: the factor of ``a + reg I`` with every pivot floored at
      ``sqrt(reg)`` (for normal matrices that lose rank, as in :mod:`ftm_jax.geometry.lp`).
    stack: return L as one (m, m, *batch) array (default), or as nested lists ``L[i][j]`` of
      (*batch) arrays for ``j <= i`` (what an unrolled solve reads; no stacking copies).

  Returns:
    L, in either form; :func:`cho_solve` takes both.
  """
  m = a.shape[0]
  el: list[list] = [[None] * m for _ in range(m)]
  for j in range(m):
    s = a[j, j] if reg is None else a[j, j] + reg
    for k in range(j):
      s = s - el[j][k] * el[j][k]
    d = jnp.sqrt(s) if reg is None else jnp.sqrt(jnp.maximum(s, reg))
    el[j][j] = d
    for i in range(j + 1, m):
      s = a[i, j]
      for k in range(j):
        s = s - el[i][k] * el[j][k]
      el[i][j] = s / d
  if not stack:
    return el
  zero = jnp.zeros_like(a[0, 0])
  return jnp.stack([jnp.stack([el[i][j] if j <= i else zero for j in range(m)], axis=0)
                    for i in range(m)], axis=0)


def cho_solve(l, b: jnp.ndarray) -> jnp.ndarray:
  """Solve ``(L L^T) x = b`` for x; L from :func:`cholesky` (an (m, m, *batch) array or nested
  lists), b (m, ...) with the batch of L trailing."""
  m = len(l)
  if m == 0:
    return b
  y = [None] * m
  for i in range(m):
    s = b[i]
    for k in range(i):
      s = s - l[i][k] * y[k]
    y[i] = s / l[i][i]
  x = [None] * m
  for i in reversed(range(m)):
    s = y[i]
    for k in range(i + 1, m):
      s = s - l[k][i] * x[k]
    x[i] = s / l[i][i]
  return jnp.stack(x, axis=0)


def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
  """Solve ``a x = b`` for SPD ``a`` (m, m, *batch) and ``b`` (m, p, *batch)."""
  nb = max(nbatch(a, 2), nbatch(b, 2))
  return cho_solve(cholesky(pad_batch(a, 2, nb)), pad_batch(b, 2, nb))


def thin_qr(jac: jnp.ndarray):
  """Unrolled thin QR ``J^T = Q R`` of a (3, m, *batch) J by Gram-Schmidt applied twice.

  Returns:
    ``(qt, r, ok)``: ``qt = Q^T`` (3, m, *batch) with orthonormal rows (a row is 0 where J has no
    component beyond the previous rows), ``r`` (3, 3, *batch) upper triangular, and ``ok`` (*batch)
    False where ``J J^T`` is singular to working precision
    (``det(J J^T) = det(R)^2 <= 10 eps (tr(J J^T)/3)^3``). Everything stays finite, with finite
    derivatives, also for rank-deficient J.

  References:
    Giraud, Langou, Rozloznik, "The loss of orthogonality in the Gram-Schmidt orthogonalization
    process", Comput. Math. Appl. 50, 2005 ("twice is enough").
  """
  eps = jnp.finfo(jac.dtype).eps
  sq_norm = sum_leading(sum_leading(jac * jac))  # tr(J J^T)
  zero = jnp.zeros(jac.shape[2:], jac.dtype)
  q, r = [], [[zero] * 3 for _ in range(3)]  # row k of J = sum_j r[j][k] q_j
  for k in range(3):
    v = jac[k]
    coef = [zero] * k
    for _ in range(2):  # "twice is enough": Q orthonormal to working precision
      for j in range(k):
        c = sum_leading(q[j] * v)
        v = v - c * q[j]
        coef[j] = coef[j] + c
    n2 = sum_leading(v * v)
    pos = n2 > 100.0 * eps * eps * sq_norm  # more than rounding noise
    nrm = jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)
    q.append(jnp.where(pos, v, 0.0) / jnp.where(pos, nrm, 1.0))
    for j in range(k):
      r[j][k] = coef[j]
    r[k][k] = nrm
  det = (r[0][0] * r[1][1] * r[2][2]) ** 2
  ok = det > 10.0 * eps * (sq_norm / 3.0) ** 3
  return jnp.stack(q), jnp.stack([jnp.stack(row) for row in r]), ok


def pinv_transpose(jac: jnp.ndarray):
  """``J^{+T} = (J J^T)^{-1} J = R^{-1} Q^T`` for a full-row-rank (3, m, *batch) J, from
  ``J^T = Q R`` (:func:`thin_qr`).

  The QR route keeps the error at ~``cond(J) eps``; inverting ``J J^T`` would square the condition
  number (relative errors ~1e-7 at ``cond(J) = 1e5`` in float64).

  Args:
    jac: (3, m, *batch) translational Jacobian.

  Returns:
    ``(A, ok)``: A (3, m, *batch) with ``A^T = J^+``, and ``ok`` (*batch) False where ``J J^T`` is
    singular to working precision; A is then finite but meaningless.
  """
  qt, r, ok = thin_qr(jac)
  diag = [jnp.where(ok, r[k, k], 1.0) for k in range(3)]
  a2 = qt[2] / diag[2]  # back substitution for R A = Q^T
  a1 = (qt[1] - r[1, 2] * a2) / diag[1]
  a0 = (qt[0] - r[0, 1] * a1 - r[0, 2] * a2) / diag[0]
  return jnp.stack([a0, a1, a2]), ok


# --- unbatched helpers for the R^m facets of the torque zonotope (built once per finger) ------------

def det(a: jnp.ndarray) -> jnp.ndarray:
  """Determinant of (..., k, k) matrices (matrix axes LAST) by cofactor expansion, unrolled, k <= 7.

  Uses no pivoting decisions, so it is smooth in every entry; used once per finger specification (not
  per configuration) for the R^m facets of the torque zonotope.
  """
  k = a.shape[-1]
  if k == 1:
    return a[..., 0, 0]
  if k == 2:
    return a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
  if k > 7:
    return jnp.linalg.det(a)
  total = 0.0
  for j in range(k):
    minor = jnp.delete(jnp.delete(a, 0, axis=-2), j, axis=-1)
    total = total + (-1.0) ** j * a[..., 0, j] * det(minor)
  return total


def subsets(n: int, k: int) -> jnp.ndarray:
  """All k-subsets of range(n), as a static (C(n, k), k) integer array in lexicographic order."""
  if k == 0 or k > n:
    return jnp.zeros((0, k), dtype=jnp.int32)
  combos = list(itertools.combinations(range(n), k))
  assert len(combos) == math.comb(n, k)
  return jnp.asarray(combos, dtype=jnp.int32)


def generalized_cross(vectors: jnp.ndarray) -> jnp.ndarray:
  """Generalised cross product of d-1 vectors in R^d (matrix axes LAST).

  For the columns ``v_1..v_{d-1}`` of ``vectors`` (..., d, d-1), returns n (..., d) with
  ``n_i = (-1)^i det(V without row i)``, so that ``n . v_j = 0`` for every j and ``|n|`` is the
  (d-1)-volume of the parallelotope they span. For d = 3 this is the ordinary cross product.
  """
  d = vectors.shape[-2]
  if vectors.shape[-1] != d - 1:
    raise ValueError(f"generalized_cross needs (..., d, d-1) input, got {vectors.shape}")
  comps = []
  for i in range(d):
    minor = jnp.delete(vectors, i, axis=-2)
    comps.append((-1.0) ** i * det(minor))
  return jnp.stack(comps, axis=-1)
