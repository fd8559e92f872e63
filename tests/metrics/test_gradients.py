"""jax.grad of FI, R(P_acc) and JLI against central finite differences (float64).

The metrics are piecewise smooth: FI is a weighted sum of minima over facets, R a minimum over facets.
Points are accepted only where a numpy oracle (independent of ftm_jax) shows that the active facet
leads the runner-up by a relative gap far larger than the finite-difference step, so the active facet
cannot change within the step.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ftm_jax
from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS
import ftm_programs as programs
from ftm_lp_oracle import PAPER_C4, pair_normals, random_coupling, random_jacobian, random_mass

STEP = 1e-6  # relative to the largest entry of the differentiated argument
RTOL = 1e-5
MIN_GAP = 1e-3


def _gen_cross(sub):
  """Generalised cross product of the m-1 columns of sub (m, m-1)."""
  m = sub.shape[0]
  return np.array([(-1) ** i * np.linalg.det(np.delete(sub, i, axis=0)) for i in range(m)])


def _support_facets(gens, centre):
  """Unit facet normals and offsets of the zonotope {centre + gens u} (numpy, all subsets)."""
  d, n = gens.shape
  if d == 3:
    a = pair_normals(gens)
  else:
    rows = []
    for cols in itertools.combinations(range(n), d - 1):
      v = _gen_cross(gens[:, cols])
      if np.linalg.norm(v) > 1e-10 * np.prod(np.linalg.norm(gens[:, cols], axis=0)):
        rows += [v / np.linalg.norm(v), -v / np.linalg.norm(v)]
    a = np.asarray(rows)
  return a, a @ centre + np.abs(a @ gens).sum(axis=1)


def _relative_gap(values):
  """(second smallest distinct value - smallest) / smallest; duplicates within 1e-9 merged."""
  v = np.sort(values)
  distinct = v[v > v[0] * (1 + 1e-9) + 1e-300]
  return np.inf if distinct.size == 0 else (distinct[0] - v[0]) / abs(v[0])


def _fi_gap(jac, c, lo, hi, dirs, model):
  mid, half = (lo + hi) / 2, (hi - lo) / 2
  if model == "projection":
    a_map = np.linalg.pinv(jac).T @ c
    normals, h = _support_facets(a_map * half, a_map @ mid)
    rays = dirs
  else:
    normals, h = _support_facets(c * half, c @ mid)
    rays = dirs @ jac  # rows J^T d
  gaps = []
  for u in rays:
    au = normals @ u
    gaps.append(_relative_gap(h[au > 1e-12] / au[au > 1e-12]))
  return min(gaps)


def _radius_gap(jac, mass, c, lo, hi):
  g = np.linalg.solve(mass, jac.T).T @ c
  _, h = _support_facets(g * ((hi - lo) / 2), g @ ((lo + hi) / 2))
  return _relative_gap(h)


def _check_gradient(grads, name, args, k, what):
  """jit(jax.grad) ``grads[GRAD_ARGNUMS.index(k)]`` of metric ``name`` against central differences of
  every entry of args[k] (for M every symmetric pair (i, j), (j, i) together, keeping M symmetric),
  step STEP times the largest entry (1e-6 absolute for a zero bias)."""
  x = np.asarray(args[k])
  h = STEP * (np.abs(x).max() if np.any(x) else 1.0)
  g = np.asarray(grads[programs.GRAD_ARGNUMS.index(k)])
  analytic, numeric = [], []
  for idx in np.ndindex(x.shape):
    if k == 1 and idx[0] > idx[1]:
      continue
    e = np.zeros_like(x)
    e[idx] = h
    if k == 1:
      e[idx[::-1]] = h
    plus = [a if i != k else a + e for i, a in enumerate(args)]
    minus = [a if i != k else a - e for i, a in enumerate(args)]
    numeric.append((float(programs.everything(*plus)[name])
                    - float(programs.everything(*minus)[name])) / (2 * h))
    analytic.append(g[idx] + (g[idx[::-1]] if k == 1 and idx[0] != idx[1] else 0.0))
  analytic, numeric = np.asarray(analytic), np.asarray(numeric)
  scale = np.abs(analytic).max()
  assert scale > 0, f"{what}: zero gradient w.r.t. {programs.ARGS[k]}"
  err = np.abs(analytic - numeric).max() / scale
  assert err < RTOL, (f"{what}: jit(jax.grad) w.r.t. {programs.ARGS[k]} vs central differences, "
                      f"relative error {err:.3g}")


def _points(make, gap, count, seed=0):
  """The first ``count`` random points whose active facets lead by a relative gap > MIN_GAP."""
  rng = np.random.default_rng(seed)
  out = []
  for _ in range(200):
    p = make(rng)
    if gap(*p) > MIN_GAP:
      out.append(p)
      if len(out) == count:
        return out
  raise AssertionError("could not find enough points with a unique active facet")


def _gap(jac, mass, c, lo, hi):
  return min(_fi_gap(jac, c, lo, hi, PAPER_DIRECTIONS, "projection"),
             _fi_gap(jac, c, lo, hi, PAPER_DIRECTIONS, "equilibrium"),
             _radius_gap(jac, mass, c, lo, hi))


# C4 has identical columns 4 and 8: a perturbation of C that separates them splits a facet, so FI and
# R are not differentiable in C at C4; only J and M are checked there. A random 4x8 coupling (same
# shapes, so the same compiled programs) checks every argument, the joint-torque bias included.
CASES = [("C4", PAPER_C4, (0, 1), 5), ("random 4x8", None, (0, 1, 2, 3, 4, 7), 2)]


@pytest.mark.parametrize("name,coupling,which,count", CASES, ids=[c[0] for c in CASES])
def test_metric_gradients_match_central_differences(x64, name, coupling, which, count):
  def make(rng):
    c = coupling if coupling is not None else random_coupling(rng, 4, 8)
    lo, hi = rng.uniform(0.2, 2.0, 8), rng.uniform(50.0, 100.0, 8)
    return random_jacobian(rng, 4), random_mass(rng, 4), c, lo, hi

  for point in _points(make, _gap, count=count):
    args = point + (PAPER_DIRECTIONS, PAPER_WEIGHTS, np.zeros(4))
    j, m, c, lo, hi = point
    values = programs.everything(*args)
    for metric in programs.METRICS:
      grads = programs.GRADS[metric](*args)  # w.r.t. J, M, C, f_min, f_max, bias
      g = dict(zip(programs.GRAD_ARGNUMS, (np.asarray(x) for x in grads)))
      what = f"{name} {metric}"
      for x in g.values():
        assert np.all(np.isfinite(x)), what
      for k in which:
        if k == 1 and metric.startswith("FI"):  # FI does not depend on the mass matrix
          assert np.all(g[1] == 0.0), what
          continue
        _check_gradient(grads, metric, args, k, what)
      # Euler's identities (positive homogeneity, no bias): degree 1 in C and in (f_min, f_max)
      # jointly; R has degree 1 in J and -1 in M, FI (projection) degree -1 in J.
      v = float(values[metric])
      assert float(np.sum(g[2] * c)) == pytest.approx(v, rel=1e-10), what
      assert float(g[3] @ lo + g[4] @ hi) == pytest.approx(v, rel=1e-10), what
      if metric == "R(P_acc)":
        assert float(np.sum(g[0] * j)) == pytest.approx(v, rel=1e-10)
        assert float(np.sum(g[1] * m)) == pytest.approx(-v, rel=1e-10)
      if metric == "FI projection":
        assert float(np.sum(g[0] * j)) == pytest.approx(-v, rel=1e-10)


_jli_grad = jax.jit(jax.grad(ftm_jax.joint_limit_index))
_jli_batched = jax.jit(jax.vmap(ftm_jax.joint_limit_index, in_axes=(0, None, None)))


def test_joint_limit_index_gradient_wrt_q(x64):
  rng = np.random.default_rng(2)
  lo = np.array([-0.35, 0.0, -0.2, -0.7, -0.26])
  hi = np.array([0.35, 1.57, 0.2, 0.7, 1.57])
  for _ in range(5):
    t = rng.uniform(0.05, 0.9, 5) * rng.choice([-1, 1], 5)  # away from mid-range and the limits
    q = (lo + hi) / 2 + t * (hi - lo) / 2
    h = STEP * np.abs(q).max()
    e = h * np.eye(5)
    fd = (np.asarray(_jli_batched(q + e, lo, hi)) - np.asarray(_jli_batched(q - e, lo, hi))) / (2 * h)
    g = np.asarray(_jli_grad(q, lo, hi))
    assert np.abs(g - fd).max() < RTOL * np.abs(g).max()
  # Hand value, one joint in [0, 2]: P = sqrt(den / (den + num)) with den = 4 (2 - q)^2 q^2 and
  # num = 4 |2q - 2|. At q = 1.5: den = 2.25, num = 4, den' = 8 q (2 - q) (2 - 2q) = -6, num' = 8,
  # dP/dq = (den' num - den num') / (2 P (den + num)^2) = (-24 - 18) / (2 * 0.6 * 6.25^2).
  g = float(jax.grad(ftm_jax.joint_limit_index)(jnp.array([1.5]), jnp.array([0.0]),
                                                jnp.array([2.0]))[0])
  assert g == pytest.approx(-42.0 / (1.2 * 6.25 ** 2), rel=1e-12)
