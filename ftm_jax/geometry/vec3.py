"""3-vectors as tuples of scalars, and (3, 3) matrices as rows of them.

The hand's per-configuration terms (:mod:`ftm_jax.hand.rigid`, :mod:`ftm_jax.hand.tendons`,
:mod:`ftm_jax.hand.wrapping`) are written on these instead of (3,) and (3, 3) arrays, and
:mod:`ftm_jax.metrics.surface` uses them on (3, ...) arrays (an entry is then a row): vmapped over
a batch, every operation is then elementwise over the batch, which XLA fuses into a few loops. The
array form makes each small product a batched dot, each stack a copy and each component a strided
slice; on XLA:CPU, nested stacks of such expressions are several times slower. Only a function's
outputs are stacked, by one concatenate (:func:`pack`).

An entry may be any scalar: a Python float (a constant), a traced scalar, or an array of one
shape for all entries of a call (elementwise).

References:
  The note in ``docs/conventions.md`` ("XLA on CPU").
"""

from __future__ import annotations

import jax.numpy as jnp


def vec(x):
  """A (3,) array (or any indexable of 3) as a 3-tuple."""
  return (x[0], x[1], x[2])


def rows(m):
  """A (3, 3) array as rows of scalars."""
  return tuple(vec(m[i]) for i in range(3))


def add(a, b):
  return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a, b):
  return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(s, a):
  return (s * a[0], s * a[1], s * a[2])


def cross(a, b):
  return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def dot(a, b):
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a):
  """The Euclidean length ``sqrt(a . a)``."""
  return jnp.sqrt(dot(a, a))


def matvec(m, v):
  """``m v`` for m given as rows."""
  return (dot(m[0], v), dot(m[1], v), dot(m[2], v))


def tmatvec(m, v):
  """``m^T v`` for m given as rows."""
  return tuple(m[0][i] * v[0] + m[1][i] * v[1] + m[2][i] * v[2] for i in range(3))


def matmul(a, b):
  """``a b`` for matrices given as rows."""
  cols = ((b[0][0], b[1][0], b[2][0]), (b[0][1], b[1][1], b[2][1]), (b[0][2], b[1][2], b[2][2]))
  return tuple((dot(r, cols[0]), dot(r, cols[1]), dot(r, cols[2])) for r in a)


def where(c, a, b):
  """Componentwise ``jnp.where(c, a, b)`` of two 3-tuples."""
  return tuple(jnp.where(c, x, y) for x, y in zip(a, b))


def pack(entries, dtype):
  """Scalars as one (n,) array of ``dtype``, by one concatenate ((0,) for none)."""
  if not entries:
    return jnp.zeros((0,), dtype)
  return jnp.concatenate([jnp.asarray(x, dtype)[None] for x in entries])
