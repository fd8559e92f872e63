"""The fixed-iteration HSD interior-point LP solver (ftm_jax.geometry.lp) against HiGHS.

Random bounded LPs ``min c.x s.t. A x = b, lower <= x <= upper`` (N = 10 variables, M = 4 rows), a
quarter of them with a perturbed right-hand side (mostly infeasible), a quarter degenerate (b = A x0
with x0 at a vertex of the box). Everything in float64, one compiled program per shape (the
iteration count is traced).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from ftm_jax.geometry import lp as lpm

N, M, B = 10, 4, 400
HIGHS = dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10)


def _random_lps(seed=0):
  rng = np.random.default_rng(seed)
  out = []
  for i in range(B):
    a = rng.normal(size=(M, N))
    lo = rng.uniform(-2.0, 0.0, N)
    up = lo + rng.uniform(0.5, 3.0, N)
    if i % 4 == 1:  # degenerate: a vertex of the box is feasible
      x0 = np.where(rng.uniform(size=N) < 0.5, lo, up)
    else:
      x0 = rng.uniform(lo, up)
    b = a @ x0
    if i % 4 == 0:
      b = b + 20.0 * rng.normal(size=M)
    c = rng.normal(size=N) * (i % 7 != 3)  # some c = 0 (every feasible x optimal)
    out.append((c, a, b, lo, up))
  return out


def _highs(c, a, b, lo, up):
  res = linprog(c, A_eq=a, b_eq=b, bounds=list(zip(lo, up)), method="highs", options=HIGHS)
  return res.status, (res.fun if res.status == 0 else np.nan)


def _stack(lps):
  return lpm.LinearProgram(*(jnp.asarray(np.moveaxis(np.array([p[k] for p in lps]), 0, -1))
                             for k in range(5)))


@pytest.fixture(scope="module")
def case():
  with jax.enable_x64(True):
    lps = _random_lps()
    ref = [_highs(*p) for p in lps]
    prog = _stack(lps)
    solve = jax.jit(lambda p, it: lpm.solve(p, iterations=it))
    sols = {it: jax.tree.map(np.asarray, solve(prog, it)) for it in (3, lpm.DEFAULT_ITERATIONS)}
    yield dict(lps=lps, status=np.array([r[0] for r in ref]),
               value=np.array([r[1] for r in ref]), prog=prog, sols=sols, solve=solve)


def test_status_and_value_match_highs(case):
  sol = case["sols"][lpm.DEFAULT_ITERATIONS]
  st, val = case["status"], case["value"]
  assert set(st) <= {0, 2}, "the random LPs are bounded: HiGHS says optimal or infeasible"
  assert (st == 2).sum() > 50 and (st == 0).sum() > 250
  np.testing.assert_array_equal(sol.status, np.where(st == 0, lpm.OPTIMAL, lpm.INFEASIBLE))
  opt = st == 0
  err = np.abs(sol.value[opt] - val[opt]) / (1.0 + np.abs(val[opt]))
  assert err.max() < 1e-9, err.max()
  # the default iteration count has a margin: every program stopped well before it
  assert sol.iterations.max() <= lpm.DEFAULT_ITERATIONS - 10, sol.iterations.max()
  # the returned x is feasible to the tolerance
  c, a, b, lo, up = (np.asarray(v) for v in case["prog"])
  ax = np.einsum("mnb,nb->mb", a, sol.x)
  assert np.abs(ax - b)[:, opt].max() < 1e-8
  assert (sol.x[:, opt] >= lo[:, opt] - 1e-9).all() and (sol.x[:, opt] <= up[:, opt] + 1e-9).all()
  # dual feasibility: A^T y + s - z = c with s, z >= 0
  res_d = np.einsum("mnb,mb->nb", a, sol.y) + sol.s - sol.z - c
  assert np.abs(res_d[:, opt]).max() < 1e-7
  assert (sol.s >= 0).all() and (sol.z >= 0).all()


def test_too_few_iterations_reported_not_a_wrong_number(case):
  sol = case["sols"][3]
  st, val = case["status"], case["value"]
  # 3 iterations solve no feasible program (gross infeasibility is certified at once)
  assert (sol.status[st == 0] == lpm.NOT_CONVERGED).mean() > 0.9
  ok = sol.status == lpm.OPTIMAL
  if ok.any():  # whatever is flagged optimal is optimal
    assert (st[ok] == 0).all()
    assert (np.abs(sol.value[ok] - val[ok]) / (1.0 + np.abs(val[ok]))).max() < 1e-9
  assert (st[sol.status == lpm.INFEASIBLE] == 2).all()
  assert (sol.residual[sol.status == lpm.NOT_CONVERGED] > 1e-10).all()


def test_no_nan(case):
  for sol in case["sols"].values():
    for name, v in sol._asdict().items():
      assert np.isfinite(v).all(), name


def test_vmap_matches_batch(case):
  with jax.enable_x64(True):
    prog = jax.tree.map(lambda v: jnp.moveaxis(v[..., :16], -1, 0), case["prog"])
    one = jax.jit(jax.vmap(lambda p: lpm.solve(p)))(prog)
    batch = case["sols"][lpm.DEFAULT_ITERATIONS]
    np.testing.assert_array_equal(np.asarray(one.status), batch.status[:16])
    np.testing.assert_allclose(np.asarray(one.value), batch.value[:16], rtol=1e-12, atol=1e-12)
    # chunked solving (lax.map over chunks, padded) gives the same answer
    chunked = lpm.solve(jax.tree.map(lambda v: v[..., :100], case["prog"]), chunk=32)
    np.testing.assert_array_equal(np.asarray(chunked.status), batch.status[:100])
    np.testing.assert_allclose(np.asarray(chunked.value), batch.value[:100], rtol=1e-12,
                               atol=1e-12)


def test_envelope_gradient_matches_finite_differences(case):
  """d(optimal value) by the envelope theorem vs central differences of the solver's own value
  (the perturbed programs are solved as one batch of the compiled shape)."""
  with jax.enable_x64(True):
    # non-degenerate optimal programs (unique primal and dual: strictly complementary)
    idx = [i for i in range(B) if i % 4 in (2, 3) and case["status"][i] == 0 and i % 7 != 3][:4]
    assert len(idx) == 4
    value = lambda c, a, b, lo, up: lpm.solve(lpm.LinearProgram(c, a, b, lo, up)).value
    grad = jax.jit(jax.vmap(jax.grad(value, argnums=(0, 1, 2, 3, 4))))
    lps = [case["lps"][i] for i in idx]
    g = grad(*(jnp.asarray(np.array([p[k] for p in lps])) for k in range(5)))
    rng = np.random.default_rng(1)
    h = 1e-6
    perturbed, analytic = [], []
    for j, p in enumerate(lps):
      for k in range(5):
        dv = rng.normal(size=p[k].shape)
        analytic.append(float(np.sum(np.asarray(g[k][j]) * dv)))
        for sign in (1.0, -1.0):
          perturbed.append(tuple(v + sign * h * dv if kk == k else v for kk, v in enumerate(p)))
    perturbed += [perturbed[0]] * (B - len(perturbed))
    vals = np.asarray(case["solve"](_stack(perturbed), lpm.DEFAULT_ITERATIONS).value)
    fd = (vals[0:40:2] - vals[1:40:2]) / (2 * h)
    np.testing.assert_allclose(analytic, fd, rtol=1e-5, atol=1e-5)


def test_no_equality_rows_float32():
  # M = 0: a box LP, min c.x over [lo, up]: x* at the bound picked by the sign of c
  rng = np.random.default_rng(2)
  c = rng.normal(size=(5, 8))
  lo, up = -rng.uniform(0.1, 1, (5, 8)), rng.uniform(0.1, 1, (5, 8))
  f32 = jnp.float32
  sol = lpm.solve(lpm.LinearProgram(jnp.asarray(c, f32), jnp.zeros((0, 5, 8), f32),
                                    jnp.zeros((0, 8), f32), jnp.asarray(lo, f32),
                                    jnp.asarray(up, f32)))
  ref = np.where(c > 0, c * lo, c * up).sum(0)
  assert sol.value.dtype == f32
  assert (np.asarray(sol.status) == lpm.OPTIMAL).all()
  np.testing.assert_allclose(np.asarray(sol.value), ref, rtol=1e-3, atol=1e-3)
