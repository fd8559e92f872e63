"""Small batched linear programs solved by a fixed number of interior-point iterations.

The problem, one per configuration (any trailing batch, see below)::

    minimise  c . x   subject to   A x = b,   lower <= x <= upper          (every bound finite)

Method: the homogeneous self-dual (HSD) embedding of Xu, Hung and Ye with bounded variables (as in
Tulip), solved by Mehrotra's predictor-corrector for a FIXED number of iterations, so the solver is
one ``lax.fori_loop`` with a static trip count: it jits, vmaps, and runs the same program for every
instance of a batch. The problem is first shifted and scaled so that ``0 <= x <= 1`` (columns scaled
by their bound widths), every row of A has max-abs entry 1 and ``max |c| = 1``. With every variable
bounded the dual is always feasible, so an instance is either optimal or primal infeasible; the HSD
variables ``tau`` (-> 1) and ``kappa`` (-> 0 unless infeasible) tell them apart without a big M or a
phase 1. Each Newton step solves the bounded-variable normal equations ``(A Theta A^T) dy = r``,
``Theta = (S/X + Z/W)^{-1}`` (M x M, M = number of equality rows), with an unrolled Cholesky
(:mod:`ftm_jax.geometry.linalg` style: no LAPACK custom calls, which hang under vmap on XLA:CPU,
``docs/conventions.md``), twice per iteration with one factorisation (plus the HSD ``tau`` column).

Status, from the last iterate (scaled problem, ``x~ = x/tau`` etc.):

* ``OPTIMAL`` when the relative primal residual ``|tau b - A x|_inf / (tau (1 + |b|_inf))`` (and the
  bound residual), the relative dual residual ``|tau c - A^T y - s + z|_inf / (tau (1 + |c|_inf))`` and
  the relative duality gap ``|c.x - (b.y - 1.z)| / (tau + |b.y - 1.z|)`` are all ``<= tol``;
* ``INFEASIBLE`` when the dual iterate is a Farkas certificate, checked directly:
  ``phi(y) = b.y - sum_j max(0, (A^T y)_j) > tol |y|_1 (1 + |b|_inf)``. ``phi(y) > 0`` proves that no
  ``0 <= x <= 1`` has ``A x = b`` (for such x, ``b.y = x.A^T y <= sum_j max(0, (A^T y)_j)``), whatever
  the iterate's quality;
* ``NOT_CONVERGED`` otherwise: too few iterations, or a numerical breakdown (the state is then frozen
  at its last finite value). An instance stops moving once it is optimal or certified infeasible, so
  the fixed iteration count costs no accuracy and never produces NaN.

Gradients: ``LPSolution.value`` carries the gradient of the optimal value by implicit differentiation
of the KKT conditions (the envelope theorem): with the optimal primal x*, equality duals y*, and the
lower/upper bound duals s*, z* (``A^T y* + s* - z* = c``),
``dV = x*.dc + y*.(db - dA x*) + s*.dlower - z*.dupper``. The iterations themselves are not
differentiated (their inputs are ``stop_gradient``-ed). The formula is the exact derivative wherever
the primal and dual solutions are unique, and a one-sided (directional) derivative otherwise.

Layout: ``c`` (N, *batch), ``a`` (M, N, *batch), ``b`` (M, *batch), ``lower``/``upper`` (N, *batch),
batch axes trailing as everywhere in ftm_jax (they broadcast against each other); internally the
batch is flattened to one trailing axis, so the arithmetic vectorises over programs (measured 3-4x
faster on CPU than vmapping a one-program solver, whose minor axis would be the tiny N). Sums and
maxima over structure axes are explicit chains of elementwise ops, never an XLA reduce (the XLA:CPU
fused multiply-reduce miscompile over a non-minor axis, :func:`ftm_jax.geometry.linalg.sum_leading`).
A per-configuration call has no batch axes and composes with ``jax.vmap``.

References:
  Xu, Hung, Ye, "A simplified homogeneous and self-dual linear programming algorithm and its
  implementation", Annals of Operations Research 62, 1996.
  Tanneau, Anjos, Lodi, "Design and implementation of a modular interior-point solver for linear
  optimization", Mathematical Programming Computation 13, 2021 (Tulip: HSD with upper bounds).
  Mehrotra, "On the implementation of a primal-dual interior point method", SIAM J. Optim. 2(4), 1992.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from ftm_jax.geometry import linalg

#: ``LPSolution.status`` codes.
OPTIMAL = 0
INFEASIBLE = 1
NOT_CONVERGED = 2

#: Default fixed iteration count: enough for the small metric LPs (<= ~20 variables, <= ~10 rows)
#: to reach the default tolerance in float64 (tests/geometry/test_lp.py measures the margin).
DEFAULT_ITERATIONS = 30

#: Programs solved together per inner batch (see :func:`solve`).
DEFAULT_CHUNK = 512

_STEP = 0.99  # fraction of the step to the boundary


def default_tol(dtype) -> float:
  """Default relative tolerance: 1e-10 in float64, 1e-4 in float32 (and lower precisions).

  float32 normal equations of degenerate programs stall between 1e-5 and 1e-4 in ~1% of the metric
  LPs (tests/geometry/test_lp.py), so 1e-4 is what float32 reaches reliably.
  """
  return 1e-10 if jnp.finfo(dtype).bits >= 64 else 1e-4


class LinearProgram(NamedTuple):
  """``min c.x  s.t.  A x = b,  lower <= x <= upper`` (bounds finite, ``lower < upper``).

  Attributes:
    c: (N, *batch) costs.
    a: (M, N, *batch) equality matrix (M may be 0).
    b: (M, *batch) right-hand side.
    lower: (N, *batch) finite lower bounds.
    upper: (N, *batch) finite upper bounds.
  """
  c: jnp.ndarray
  a: jnp.ndarray
  b: jnp.ndarray
  lower: jnp.ndarray
  upper: jnp.ndarray


class LPSolution(NamedTuple):
  """Solution of a :class:`LinearProgram` after a fixed number of iterations.

  Attributes:
    value: (*batch) ``c.x`` at the returned x, with the envelope-theorem gradient (see module doc).
      Meaningful only where ``status == OPTIMAL``.
    x: (N, *batch) primal solution.
    y: (M, *batch) duals of ``A x = b`` (``A^T y + s - z = c``).
    s: (N, *batch) duals of ``x >= lower`` (>= 0).
    z: (N, *batch) duals of ``x <= upper`` (>= 0).
    status: (*batch) int32: OPTIMAL, INFEASIBLE or NOT_CONVERGED.
    primal_residual: (*batch) relative primal (and bound) residual of the scaled problem.
    dual_residual: (*batch) relative dual residual of the scaled problem.
    gap: (*batch) relative duality gap of the scaled problem.
    iterations: (*batch) int32 iterations taken before the instance stopped moving.
  """
  value: jnp.ndarray
  x: jnp.ndarray
  y: jnp.ndarray
  s: jnp.ndarray
  z: jnp.ndarray
  status: jnp.ndarray
  primal_residual: jnp.ndarray
  dual_residual: jnp.ndarray
  gap: jnp.ndarray
  iterations: jnp.ndarray

  @property
  def optimal(self):
    """(*batch) bool: solved to the tolerance."""
    return self.status == OPTIMAL

  @property
  def converged(self):
    """(*batch) bool: the solver finished (optimal, or infeasibility certified)."""
    return self.status != NOT_CONVERGED

  @property
  def residual(self):
    """(*batch) the largest of the three relative convergence measures."""
    return jnp.maximum(jnp.maximum(self.primal_residual, self.dual_residual), self.gap)



# ------------------------------------------------------- structure-axis helpers (explicit, no reduce)

def _sum(x, axis=0):
  return linalg.fold(jnp.add, x, axis)


def _amax(v):
  return linalg.fold(jnp.maximum, jnp.abs(v))


def _dot(u, v):
  return _sum(u * v)


# ------------------------------------------------------------------------------------------ solver
# Internally every array is (structure..., B): one flattened trailing batch axis.

class _Scaled(NamedTuple):
  c: jnp.ndarray      # (N, B) max |c| = 1
  a: jnp.ndarray      # (M, N, B) rows with max-abs 1
  b: jnp.ndarray      # (M, B)
  width: jnp.ndarray  # (N, B) upper - lower
  row: jnp.ndarray    # (M, B) row scales
  obj: jnp.ndarray    # (B,) objective scale
  bnorm: jnp.ndarray  # (B,) |b|_inf


def _ax(a, x):
  return _sum(a * x[None], axis=1) if a.shape[0] else jnp.zeros((0,) + x.shape[1:], x.dtype)


def _aty(a, y):
  return _sum(a * y[:, None], axis=0) if a.shape[0] else jnp.zeros(a.shape[1:], y.dtype)


def _scale(c, a, b, lo, up) -> _Scaled:
  dtype = c.dtype
  eps = jnp.finfo(dtype).eps
  tiny = jnp.sqrt(jnp.finfo(dtype).tiny)
  width = jnp.maximum(up - lo, eps * (1.0 + jnp.abs(lo) + jnp.abs(up)))
  aw = a * width[None]
  bw = b - _ax(a, lo)
  rmax = linalg.fold(jnp.maximum, jnp.abs(aw), axis=1) if a.shape[0] else jnp.zeros(b.shape, dtype)
  row = jnp.where(rmax > tiny, 1.0 / jnp.where(rmax > tiny, rmax, 1.0), 1.0)
  cw = c * width
  cmax = _amax(cw)
  obj = jnp.where(cmax > tiny, 1.0 / jnp.where(cmax > tiny, cmax, 1.0), 1.0)
  b_s = bw * row
  return _Scaled(c=cw * obj, a=aw * row[:, None], b=b_s, width=width, row=row, obj=obj,
                 bnorm=_amax(b_s))


class _State(NamedTuple):
  x: jnp.ndarray
  w: jnp.ndarray
  s: jnp.ndarray
  z: jnp.ndarray
  y: jnp.ndarray
  tau: jnp.ndarray
  kappa: jnp.ndarray
  done: jnp.ndarray
  iterations: jnp.ndarray


class _Measures(NamedTuple):
  primal: jnp.ndarray
  dual: jnp.ndarray
  gap: jnp.ndarray
  optimal: jnp.ndarray
  infeasible: jnp.ndarray


def _residuals(p: _Scaled, st: _State, tol):
  """HSD residuals of the current iterate and its convergence measures."""
  aty = _aty(p.a, st.y)
  rp = st.tau * p.b - _ax(p.a, st.x)
  ru = st.tau - st.x - st.w
  rd = st.tau * p.c - aty - st.s + st.z
  pobj = _dot(p.c, st.x)
  by = _dot(p.b, st.y)
  dobj = by - _sum(st.z)
  rg = pobj - dobj + st.kappa
  ts = jnp.maximum(st.tau, jnp.finfo(st.x.dtype).tiny)
  primal = jnp.maximum(_amax(rp) / (ts * (1.0 + p.bnorm)), _amax(ru) / (2.0 * ts))
  dual = _amax(rd) / (2.0 * ts)  # 1 + |c|_inf = 2 after scaling (1 for c = 0: looser)
  gap = jnp.abs(pobj - dobj) / (ts + jnp.abs(dobj))
  optimal = (primal <= tol) & (dual <= tol) & (gap <= tol)
  # Farkas certificate: phi(y) = b.y - sum_j max(0, (A^T y)_j) > 0 proves 0 <= x <= 1, A x = b empty
  phi = by - _sum(jnp.maximum(aty, 0.0))
  infeasible = (phi > tol * _sum(jnp.abs(st.y)) * (1.0 + p.bnorm)) & ~optimal
  fin = lambda v: jnp.where(jnp.isfinite(v), v, jnp.inf)
  return (rp, ru, rd, rg), _Measures(fin(primal), fin(dual), fin(gap), optimal, infeasible)


def _ratio(v, dv):
  """Largest step ``alpha`` with ``v + alpha dv >= 0`` (inf if none binds), over the leading axis."""
  r = jnp.where(dv < 0, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
  return linalg.fold(jnp.minimum, r, empty=jnp.inf) if r.ndim > 1 else r


def _alpha(st, d):
  dx, dw, ds, dz, _, dtau, dk = d
  out = jnp.minimum(jnp.minimum(_ratio(st.x, dx), _ratio(st.w, dw)),
                    jnp.minimum(_ratio(st.s, ds), _ratio(st.z, dz)))
  return jnp.minimum(out, jnp.minimum(_ratio(st.tau, dtau), _ratio(st.kappa, dk)))


def _iterate(p: _Scaled, st: _State, tol) -> _State:
  """One Mehrotra predictor-corrector step of the HSD embedding (frozen once done)."""
  (rp, ru, rd, rg), meas = _residuals(p, st, tol)
  done = st.done | meas.optimal | meas.infeasible
  dtype = st.x.dtype
  tiny = jnp.finfo(dtype).tiny
  n, m = st.x.shape[0], st.y.shape[0]
  x, w, s, z, y, tau, kap = st.x, st.w, st.s, st.z, st.y, st.tau, st.kappa
  xs_, ws_ = jnp.maximum(x, tiny), jnp.maximum(w, tiny)
  zw = z / ws_
  theta = 1.0 / (s / xs_ + zw)
  if m:
    # A Theta A^T, Jacobi-scaled to unit diagonal and factored with a relative pivot floor: the
    # normal matrix is singular to working precision where the LP is degenerate (fewer than M
    # variables strictly inside their bounds), and float32 needs the floor per row
    nm = _sum(p.a[:, None] * (p.a * theta[None])[None], axis=2)  # (M, M, B)
    diag = jnp.stack([nm[i, i] for i in range(m)])
    dmax = linalg.fold(jnp.maximum, diag)
    js = 1.0 / jnp.sqrt(jnp.maximum(diag, jnp.finfo(dtype).eps * dmax + tiny))
    el = linalg.cholesky(nm * js[:, None] * js[None], reg=10.0 * jnp.finfo(dtype).eps, stack=False)
    solve_n = lambda r: js * linalg.cho_solve(el, js * r)
  else:
    solve_n = lambda r: r
  g = p.c - zw
  h = p.c + zw
  dy1 = solve_n(p.b + _ax(p.a, theta * g))
  dx1 = theta * (_aty(p.a, dy1) - g)
  den = -_dot(h, dx1) + _dot(p.b, dy1) + _sum(zw) + kap / tau

  def direction(eta, xi_xs, xi_wz, xi_tk):
    wz = (xi_wz - z * eta * ru) / ws_
    rdp = eta * rd - xi_xs / xs_ + wz
    dy0 = solve_n(eta * rp + _ax(p.a, theta * rdp))
    dx0 = theta * (_aty(p.a, dy0) - rdp)
    dtau = (eta * rg + _sum(wz) + xi_tk / tau + _dot(h, dx0) - _dot(p.b, dy0)) / den
    dx = dx0 + dtau * dx1
    dy = dy0 + dtau * dy1
    # one step of iterative refinement of the primal equation A dx - b dtau = eta rp, which the
    # normal equations lose as Theta spreads; (dy, dx) += (e, Theta A^T e) keeps the dual equation
    fix = solve_n(eta * rp + dtau * p.b - _ax(p.a, dx))
    dx = dx + theta * _aty(p.a, fix)
    dy = dy + fix
    dw = eta * ru - dx + dtau
    # each of ds, dz from its complementarity equation only where its divisor (x or w) is the larger
    # of the two, and the other from the dual equation A^T dy + ds - dz - c dtau = eta rd: dividing
    # by the vanishing one of x, w amplifies the rounding error of dx (a cancellation of terms of
    # size z/w) into the dual residual, which stalled ~1% of random LPs near 1e-10 (float64)
    ds_c = (xi_xs - s * dx) / xs_
    dz_c = (xi_wz - z * dw) / ws_
    aty = _aty(p.a, dy)
    use_x = x >= w
    ds = jnp.where(use_x, ds_c, eta * rd - aty + dz_c + p.c * dtau)
    dz = jnp.where(use_x, aty + ds_c - p.c * dtau - eta * rd, dz_c)
    dk = (xi_tk - kap * dtau) / tau
    return dx, dw, ds, dz, dy, dtau, dk

  mu = (_dot(x, s) + _dot(w, z) + tau * kap) / (2 * n + 1)
  aff = direction(1.0, -x * s, -w * z, -tau * kap)
  a_aff = jnp.minimum(1.0, _alpha(st, aff))
  dx, dw, ds, dz, _, dtau, dk = aff
  mu_aff = (_dot(x + a_aff * dx, s + a_aff * ds) + _dot(w + a_aff * dw, z + a_aff * dz)
            + (tau + a_aff * dtau) * (kap + a_aff * dk)) / (2 * n + 1)
  sigma = jnp.clip((mu_aff / jnp.maximum(mu, tiny)) ** 3, 0.0, 1.0)
  smu = sigma * mu
  cor = direction(1.0 - sigma, smu - x * s - dx * ds, smu - w * z - dw * dz,
                  smu - tau * kap - dtau * dk)
  alpha = jnp.minimum(1.0, _STEP * _alpha(st, cor))
  new = tuple(v + alpha * dv for v, dv in zip((x, w, s, z, y, tau, kap), cor))
  finite = jnp.isfinite(alpha) & (new[5] > 0)
  for v in new:
    ok = jnp.isfinite(v)
    finite = finite & (linalg.fold(jnp.logical_and, ok, empty=True) if v.ndim > 1 else ok)
  keep = done | ~finite
  old = (x, w, s, z, y, tau, kap)
  sel = [jnp.where(keep, o, nv) for o, nv in zip(old, new)]
  return _State(*sel, done=done | ~finite, iterations=st.iterations + (~keep).astype(jnp.int32))


def _solve_flat(c, a, b, lo, up, iterations, tol):
  """The fixed-iteration HSD solve of a flat batch (structure..., B), in original units."""
  dtype = c.dtype
  p = _scale(c, a, b, lo, up)
  n, m, bsz = c.shape[0], a.shape[0], c.shape[-1]
  half = jnp.full((n, bsz), 0.5, dtype)
  one = jnp.ones((n, bsz), dtype)
  st = _State(x=half, w=half, s=one, z=one, y=jnp.zeros((m, bsz), dtype),
              tau=jnp.ones((bsz,), dtype), kappa=jnp.ones((bsz,), dtype),
              done=jnp.zeros((bsz,), bool), iterations=jnp.zeros((bsz,), jnp.int32))
  st = jax.lax.fori_loop(0, iterations, lambda _, s_: _iterate(p, s_, tol), st)
  _, meas = _residuals(p, st, tol)
  status = jnp.where(meas.optimal, OPTIMAL, jnp.where(meas.infeasible, INFEASIBLE, NOT_CONVERGED))
  ts = jnp.maximum(st.tau, jnp.finfo(dtype).tiny)
  fin = lambda v: jnp.where(jnp.isfinite(v), v, 0.0)
  x = fin(lo + p.width * (st.x / ts))
  y = fin(p.row * (st.y / ts) / p.obj)
  sl = fin((st.s / ts) / (p.obj * p.width))
  su = fin((st.z / ts) / (p.obj * p.width))
  return (x, y, sl, su, status.astype(jnp.int32), meas.primal, meas.dual, meas.gap, st.iterations)


def _check(lp: LinearProgram):
  chex.assert_rank(lp.a, lp.c.ndim + 1)
  chex.assert_equal(lp.a.shape[0], lp.b.shape[0])
  chex.assert_equal(lp.a.shape[1], lp.c.shape[0])
  chex.assert_equal(lp.lower.shape[0], lp.c.shape[0])
  chex.assert_equal(lp.upper.shape[0], lp.c.shape[0])


def _chunked(flat, size, chunk, iterations, tol):
  """:func:`_solve_flat` over chunks of ``chunk`` programs in a ``lax.map`` loop: the working set of
  an iteration then stays in cache (the loop body is memory-bound; whole-batch iterations over
  ~1e5 programs were measured 3-5x slower per program on CPU)."""
  nc = -(-size // chunk)

  def prep(v):
    v = linalg.pad_trailing(v, nc * chunk)  # copies of the first program (finite; discarded)
    return jnp.moveaxis(v.reshape(v.shape[:-1] + (nc, chunk)), -2, 0)

  out = jax.lax.map(lambda args: _solve_flat(*args, iterations, tol), tuple(prep(v) for v in flat))
  return [jnp.moveaxis(v, 0, -2).reshape(v.shape[1:-1] + (nc * chunk,))[..., :size] for v in out]


def solve(lp: LinearProgram, *, iterations: int = DEFAULT_ITERATIONS, tol=None,
          chunk: int | None = DEFAULT_CHUNK) -> LPSolution:
  """Solve ``min c.x s.t. A x = b, lower <= x <= upper`` by a fixed number of HSD IPM iterations.

  Args:
    lp: the :class:`LinearProgram`; arrays with a common trailing batch (broadcastable), or none.
    iterations: the fixed number of predictor-corrector iterations: a Python int, or a traced integer
      scalar (one compiled program then serves every count).
    chunk: programs per inner batch: a batch larger than this is solved chunk by chunk in a
      ``lax.map`` loop (same results; bounded memory, cache-resident iterations). None: one batch.
    tol: relative tolerance of the OPTIMAL test and of the infeasibility certificate; default
      :func:`default_tol` of the dtype.

  Returns:
    An :class:`LPSolution`: the solution in the original units, its ``status`` and the three
    relative convergence measures beside it. ``value`` is differentiable (envelope theorem).
  """
  dtype = jnp.result_type(*lp, float)
  lp = LinearProgram(*(jnp.asarray(v, dtype) for v in lp))
  _check(lp)
  tol = default_tol(dtype) if tol is None else tol
  c, a, b, lo, up = lp
  batch = jnp.broadcast_shapes(c.shape[1:], a.shape[2:], b.shape[1:], lo.shape[1:], up.shape[1:])
  n, m = c.shape[0], a.shape[0]
  shapes = ((n,), (m, n), (m,), (n,), (n,))
  full = [jnp.broadcast_to(linalg.pad_batch(jax.lax.stop_gradient(v), len(sh), len(batch)),
                           sh + batch) for v, sh in zip(lp, shapes)]
  size = math.prod(batch)
  flat = [v.reshape(sh + (size,)) for v, sh in zip(full, shapes)]
  if chunk is None or size <= chunk:
    out = _solve_flat(*flat, iterations, tol)
  else:
    out = _chunked(flat, size, int(chunk), iterations, tol)
  x, y, sl, su, status, primal, dual, gap, iters = (v.reshape(v.shape[:-1] + batch) for v in out)
  value = _envelope_value(lp, x, y, sl, su, len(batch))
  return LPSolution(value=value, x=x, y=y, s=sl, z=su, status=status, primal_residual=primal,
                    dual_residual=dual, gap=gap, iterations=iters)


def _envelope_value(lp: LinearProgram, x, y, sl, su, nb):
  """``c.x*`` whose derivative in (c, A, b, lower, upper) is the envelope-theorem one:
  ``x*.dc + y*.(db - dA x*) + s*.dlower - z*.dupper``."""
  x, y, sl, su = (jax.lax.stop_gradient(v) for v in (x, y, sl, su))
  c, a, b, lo, up = (linalg.pad_batch(v, 2 if k == 1 else 1, nb) for k, v in enumerate(lp))
  ax = linalg.sum_leading(jnp.swapaxes(a * x[None], 0, 1)) if a.shape[1] else 0.0 * b
  dot = lambda u, v: linalg.sum_leading(u * v) if u.shape[0] else jnp.zeros(u.shape[1:], u.dtype)
  lag = dot(c, x) - dot(y, ax - b) - dot(sl, x - lo) - dot(su, up - x)
  primal = jax.lax.stop_gradient(dot(c, x))
  return primal + (lag - jax.lax.stop_gradient(lag))
