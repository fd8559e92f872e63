"""General tendon-force constraints (ftm_jax.metrics.lp_path): the LP path.

* Box limits (no extra rows): the LP path equals the exact zonotope path (peak forces of both models,
  FI, R(P_acc)) to 1e-6 relative in float64 on 1,000 random fingers (4 joints, 8 tendons, a fifth with
  cond(J) = 1e3, half with a bias).
* General polytopes (a shared-motor row ``f_i + f_j <= F`` and a sum budget ``sum f <= S``): peak
  forces equal HiGHS; R(P_acc) equals an enumeration oracle: the edge directions of F are the null
  vectors of (n-1)-subsets of its constraint normals {e_1..e_n, rows of A}, their images under
  ``G = J M^{-1} C`` contain every edge direction of P_acc, so the cross products of image pairs
  contain every facet normal of P_acc and ``R = min h(a)`` over them (every unit a has h(a) >= R),
  h by HiGHS.
* Non-convergence and runtime infeasibility are flagged (value 0), spec-time errors name the
  file, finger and field.

Everything compiles once per shape: the random cases are vmapped through one jitted program.
"""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

import ftm_jax
from ftm_jax.errors import FtmError
from ftm_jax.geometry import rays
from ftm_jax.metrics import lp_path as g

sys.path.insert(0, str(Path(__file__).parent))
import ftm_lp_oracle as o  # noqa: E402

M_J, N_T, R_D = 4, 8, 9
ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "assets" / "examples" / "shared_actuator_index.toml"
HIGHS = o.HIGHS


def _fingers(rng, count, bias_scale=0.05):
  out = []
  for i in range(count):
    jac = o.random_jacobian(rng, M_J, cond=(None if i % 5 else 1e3))
    mass = o.random_mass(rng, M_J)
    c = o.random_coupling(rng, M_J, N_T)
    lo, hi = o.random_limits(rng, N_T)
    d = o.unit_vectors(rng, R_D)
    bias = rng.normal(size=M_J) * bias_scale * (i % 2)
    out.append((jac, mass, c, lo, hi, d, bias))
  return [np.array(v) for v in zip(*out)]


def _lp_metrics(jac, mass, c, lo, hi, d, bias, a, b, iterations=30):
  lim = g.TendonPolytope(a, b, lo, hi)
  pp = g.peak_forces_batched(jac, c, lim, d, model="projection", bias=bias, iterations=iterations)
  pe = g.peak_forces_batched(jac, c, lim, d, model="equilibrium", bias=bias, iterations=iterations)
  ra = g.acceleration_radius_batched(jac, mass, c, lim, bias=bias, iterations=iterations)
  return pp, pe, ra


def _exact_metrics(jac, mass, c, lo, hi, d, bias):
  zp, hp = ftm_jax.peak_forces(jac, c, lo, hi, d, model="projection", bias=bias, with_hit=True)
  ze, he = ftm_jax.peak_forces(jac, c, lo, hi, d, model="equilibrium", bias=bias, with_hit=True)
  return zp, hp, ze, he, ftm_jax.acceleration_radius(jac, mass, c, lo, hi, bias=bias)


@jax.jit
def _lp(iterations, *args):
  return jax.vmap(lambda *a: _lp_metrics(*a, iterations=iterations))(*args)


def LP(*args):  # noqa: N802
  """The LP metrics of a batch; a tenth argument sets the iterations (default 30). The iteration
  count is traced, so 30 and 3 iterations share one compiled program per shape."""
  iterations = args[9] if len(args) == 10 else 30
  return _lp(jnp.asarray(iterations, jnp.int32), *args[:9])


def _rel(a, b):
  a, b = np.asarray(a), np.asarray(b)
  return np.abs(a - b) / np.maximum(np.abs(b), 1e-12)


# ------------------------------------------------------------------------------------------- box

@pytest.fixture(scope="module")
def box():
  with jax.enable_x64(True):
    data = _fingers(np.random.default_rng(10), 1000)
    args = [jnp.asarray(v) for v in data]
    empty = (jnp.zeros((1000, 0, N_T)), jnp.zeros((1000, 0)))
    lp = jax.tree.map(np.asarray, LP(*args, *empty))
    ex = jax.tree.map(np.asarray, jax.jit(jax.vmap(_exact_metrics))(*args))
    # under jit: one program each (called eagerly, the LP path's loop compiles op by op, ~8 s)
    fi = jax.jit(ftm_jax.force_index)
    fi_lp = fi(*(args[k][0] for k in (0, 2, 3, 4, 5)), jnp.ones(R_D),
               constraints=(jnp.zeros((0, N_T)), jnp.zeros((0,))))
    fi_ex = fi(*(args[k][0] for k in (0, 2, 3, 4, 5)), jnp.ones(R_D))
    yield dict(lp=lp, ex=ex, fi=(float(fi_lp), float(fi_ex)))


def test_box_peak_forces_equal_exact_path(box):
  pp, pe, _ = box["lp"]
  zp, hp, ze, he, _ = box["ex"]
  for sol, z, hit in ((pp, zp, hp), (pe, ze, he)):
    assert sol.converged.all()
    np.testing.assert_array_equal(sol.hit, hit)
    assert hit.mean() > 0.9
    assert _rel(sol.forces, z)[hit].max() < 1e-6
    assert (sol.forces[~hit] == 0).all()


def test_box_force_index_equals_exact_path(box):
  pp, pe, _ = box["lp"]
  zp, _, ze, _, _ = box["ex"]
  w = np.random.default_rng(3).uniform(0.5, 2.0, R_D)
  for z_lp, z_ex in ((pp.forces, zp), (pe.forces, ze)):
    fi_lp, fi_ex = z_lp @ w / w.sum(), z_ex @ w / w.sum()
    assert _rel(fi_lp, fi_ex).max() < 1e-6
  fi_lp, fi_ex = box["fi"]  # the public hook: force_index(..., constraints=(A, b))
  assert abs(fi_lp - fi_ex) <= 1e-6 * fi_ex


def test_box_radius_equals_exact_path(box):
  ra = box["lp"][2]
  r = box["ex"][4]
  assert ra.converged.all()
  assert (r > 0).mean() > 0.9
  assert _rel(ra.radius, r)[r > 0].max() < 1e-6
  assert np.abs(ra.radius[r <= 0]).max(initial=0.0) < 1e-9
  assert np.isfinite(ra.plane).all() and (ra.plane <= ra.radius * (1 + 1e-9) + 1e-12).all()


# ------------------------------------------------------------------------------ general polytopes

def _rows(rng, count):
  """A shared-motor row f_i + f_j <= F and a sum budget sum f <= S per finger; the holding forces
  10 lam (lam in [0.5, 2], ftm_lp_oracle.random_coupling) stay strictly feasible (<= 40, <= 160)."""
  a = np.zeros((count, 2, N_T))
  b = np.zeros((count, 2))
  for k in range(count):
    i, j = rng.choice(N_T, 2, replace=False)
    a[k, 0, [i, j]] = 1.0
    a[k, 1] = 1.0
    b[k] = rng.uniform(45.0, 90.0), rng.uniform(170.0, 300.0)
  return a, b


def _highs_rays(maps, rhs, lo, hi, a_ub, b_ub):
  """max z s.t. maps[i] [z; f] = rhs[i], A f <= b, box; one LP per ray (nan: the ray misses)."""
  out = []
  for mp, rh in zip(maps, rhs):
    cost = np.zeros(1 + N_T)
    cost[0] = -1.0
    res = linprog(cost, A_eq=mp, b_eq=rh, A_ub=np.concatenate([np.zeros((len(b_ub), 1)), a_ub], 1),
                  b_ub=b_ub, bounds=[(0, None)] + list(zip(lo, hi)), method="highs", options=HIGHS)
    out.append(res.x[0] if res.status == 0 else np.nan)
  return np.array(out)


def _highs_peak(jac, c, lo, hi, d, bias, a, b):
  maps, rhs = o._peak_force_blocks(jac, c, d, "projection", bias)
  return _highs_rays(maps, rhs, lo, hi, a, b)


def _edge_directions(a):
  normals = np.concatenate([np.eye(N_T), a], axis=0)
  out = []
  for sub in itertools.combinations(range(len(normals)), N_T - 1):
    _, s, vt = np.linalg.svd(normals[list(sub)])
    if s[-1] > 1e-9:
      out.append(vt[-1])
  return np.array(out)


def _highs_support(gen, off, lo, hi, a, b, normals):
  """max over F of a.(G f + o) for every row of normals, as one block-diagonal HiGHS LP."""
  k = len(normals)
  cost = -(normals @ gen).ravel()
  res = linprog(cost, A_ub=sp.kron(sp.eye(k), sp.csr_matrix(a), format="csr"), b_ub=np.tile(b, k),
                bounds=list(zip(lo, hi)) * k, method="highs", options=HIGHS)
  assert res.status == 0, res.message
  f = res.x.reshape(k, N_T)
  return np.einsum("kd,kd->k", normals, f @ gen.T) + normals @ off


def _oracle_radius(jac, mass, c, lo, hi, bias, a, b):
  jm = np.linalg.solve(mass, jac.T).T
  gen, off = jm @ c, -jm @ bias
  img = _edge_directions(a) @ gen.T  # (E, 3)
  img = img[np.linalg.norm(img, axis=1) > 1e-12 * np.abs(img).max()]
  i, j = np.triu_indices(len(img), 1)
  nrm = np.cross(img[i], img[j])
  ln = np.linalg.norm(nrm, axis=1)
  keep = ln > 1e-10 * np.linalg.norm(img[i], axis=1) * np.linalg.norm(img[j], axis=1)
  nrm = nrm[keep] / ln[keep, None]
  nrm = np.unique(np.round(nrm, 12), axis=0)
  nrm = np.concatenate([nrm, -nrm])
  return max(0.0, float(_highs_support(gen, off, lo, hi, a, b, nrm).min()))


@pytest.fixture(scope="module")
def general():
  with jax.enable_x64(True):
    count = 24
    rng = np.random.default_rng(20)
    data = _fingers(rng, count, bias_scale=0.02)
    a, b = _rows(rng, count)
    args = [jnp.asarray(v) for v in data] + [jnp.asarray(a), jnp.asarray(b)]
    lp = jax.tree.map(np.asarray, LP(*args))
    few = jax.tree.map(np.asarray, LP(*args, 3))
    yield dict(data=data, a=a, b=b, lp=lp, few=few)


def test_general_peak_forces_equal_highs(general):
  pp = general["lp"][0]
  jac, _, c, lo, hi, d, bias = general["data"]
  ref = np.array([_highs_peak(jac[k], c[k], lo[k], hi[k], d[k], bias[k], general["a"][k],
                              general["b"][k]) for k in range(len(jac))])
  assert pp.converged.all()
  hit = np.isfinite(ref)
  np.testing.assert_array_equal(pp.hit, hit)
  assert _rel(pp.forces, ref)[hit].max() < 1e-6
  # the constraints bind: some peak forces are below the box ones
  zbox = np.array([ftm_jax.peak_forces(jac[k], c[k], lo[k], hi[k], d[k], bias=bias[k])
                   for k in range(4)])
  assert (pp.forces[:4] <= zbox * (1 + 1e-9)).all() and (pp.forces[:4] < zbox * 0.999).any()


def test_general_ray_lengths_equal_highs(general):
  """The ray LP behind R, along arbitrary directions, against HiGHS."""
  jac, mass, c, lo, hi, _, bias = general["data"]
  rng = np.random.default_rng(5)
  solve = jax.jit(lambda *a: rays.shoot(*a, iterations=30)[:3])  # one compile for the three cases
  with jax.enable_x64(True):
    for k in range(3):
      jm = np.linalg.solve(mass[k], jac[k].T).T
      gen, off = jm @ c[k], -jm @ bias[k]
      u = o.unit_vectors(rng, 6)
      lim = g.TendonPolytope(*(jnp.asarray(v) for v in (general["a"][k], general["b"][k], lo[k],
                                                       hi[k])))
      z, hit, conv = solve(jnp.asarray(u.T), jnp.asarray(gen), jnp.asarray(off), lim)
      maps = [np.concatenate([v[:, None], -gen], axis=1) for v in u]
      ref = _highs_rays(maps, [off] * 6, lo[k], hi[k], general["a"][k], general["b"][k])
      assert np.asarray(conv).all()
      np.testing.assert_array_equal(np.asarray(hit), np.isfinite(ref))
      assert _rel(np.asarray(z), ref)[np.isfinite(ref)].max() < 1e-6


def test_general_radius_equals_enumeration_oracle(general):
  ra = general["lp"][2]
  jac, mass, c, lo, hi, _, bias = general["data"]
  ref = np.array([_oracle_radius(jac[k], mass[k], c[k], lo[k], hi[k], bias[k], general["a"][k],
                                 general["b"][k]) for k in range(8)])
  assert ra.converged.all() and (ref > 0).all()
  assert _rel(ra.radius[:8], ref).max() < 1e-6


def test_non_convergence_is_flagged_not_a_wrong_number(general):
  pp, pe, ra = general["few"]
  good_pp, _, good_ra = general["lp"]
  for sol in (pp, pe):
    assert (~sol.converged).mean() > 0.5
    assert (sol.forces[~sol.converged] == 0).all() and not sol.hit[~sol.converged].any()
  # whatever 3 iterations flag as a hit is right
  assert _rel(pp.forces, good_pp.forces)[pp.hit].max(initial=0.0) < 1e-6
  assert not ra.converged.any() and (ra.radius == 0).all()
  for sol in general["few"]:
    for v in sol:
      assert np.isfinite(v).all()
  del good_ra


def test_runtime_infeasible_is_flagged():
  """A bias far outside C F (the finger cannot hold it), box limits (extra rows that never bind):
  the rays that miss are certified misses (converged, value 0, as the exact path's hit flags say)
  and R = 0, converged."""
  count = 24  # the shapes of the ``general`` fixture: its compiled program is reused
  rng = np.random.default_rng(10)
  jac, mass, c, lo, hi, d, _ = _fingers(rng, count)
  a, b = _rows(rng, count)
  with jax.enable_x64(True):
    bias = np.tile([50.0, 0.0, 0.0, 0.0], (count, 1))  # 50 N m >> |C| f_max
    args = [jnp.asarray(v) for v in (jac, mass, c, lo, hi, d, bias)]
    slack = (jnp.asarray(a), jnp.asarray(b + 1e6))  # rows that never bind: the box polytope
    pp, pe, ra = jax.tree.map(np.asarray, LP(*args, *slack))
    _, hp, _, he, r = jax.tree.map(np.asarray, jax.jit(jax.vmap(_exact_metrics))(*args))
  for sol, hit in ((pp, hp), (pe, he)):
    assert sol.converged.all()
    np.testing.assert_array_equal(sol.hit, hit)
    assert (sol.forces[~hit] == 0).all()
  assert (~he).mean() > 0.5
  assert (r == 0).all() and ra.converged.all() and (ra.radius == 0).all()


# ---------------------------------------------------------------------------------- specs, files

def _spec(constraints, name="index"):
  return ftm_jax.FingerSpec(o.PAPER_C4, 0.5, 100.0, [0, 0, -1], np.eye(3)[[2]] * -1, [1.0],
                            [-0.3] * 4, [1.5] * 4, name=name, source="hand.toml",
                            constraints=constraints)


def test_spec_time_errors_name_file_finger_field():
  ok = _spec((np.array([[1, 0, 0, 0, 1, 0, 0, 0]]), np.array([100.0])))
  assert ok.constraints[0].shape == (1, 8)
  cases = {
      "empty": (np.full((1, 8), -1.0), np.array([-1000.0])),  # sum f >= 1000 > 8 * 100
      "strictly inside": (np.array([[1.0, 0, 0, 0, 0, 0, 0, 0]]), np.array([0.5])),  # f1 = f_min
      "column per tendon": (np.ones((1, 7)), np.array([1.0])),
  }
  for words, cons in cases.items():
    with pytest.raises(FtmError) as err:
      _spec(cons)
    msg = str(err.value)
    assert words in msg and "hand.toml" in msg and "index" in msg and "constraints" in msg, msg


def test_spec_file_errors(tmp_path):
  text = EXAMPLE.read_text().replace("../mjcf/", str(EXAMPLE.parent.parent / "mjcf") + "/")
  bad = tmp_path / "bad.toml"
  bad.write_text(text.replace("b = [100.0]", "b = [0.9]"))  # f1 + f5 <= 0.9 < 2 f_min: empty
  with pytest.raises(FtmError) as err:
    ftm_jax.load_hand(bad)
  msg = str(err.value)
  assert "bad.toml" in msg and "index" in msg and "constraints" in msg and "empty" in msg, msg
  bad.write_text(text.replace("A = [[1, 0, 0, 0, 1, 0, 0, 0]]", "A = [[1, 0, 0, 1]]"))
  with pytest.raises(FtmError, match="columns"):
    ftm_jax.load_hand(bad)


def test_example_loads_and_uses_the_lp_path(shadow):
  hand = ftm_jax.load_hand(EXAMPLE)
  spec = hand.finger("index").spec
  a, b = spec.constraints
  np.testing.assert_array_equal(a, [[1, 0, 0, 0, 1, 0, 0, 0]])
  np.testing.assert_array_equal(b, [100.0])
  ref = shadow.finger("index").spec
  np.testing.assert_array_equal(spec.coupling, ref.coupling)
  np.testing.assert_array_equal(spec.directions, ref.directions)
  np.testing.assert_array_equal(spec.weights, ref.weights)
