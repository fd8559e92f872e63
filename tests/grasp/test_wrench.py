"""The grasp wrench quality and resistance (ftm_jax.grasp.wrench) against an LP formulated here
independently and solved by HiGHS (scipy.optimize.linprog, method="highs"), in float64.

The oracle's variables are the contact forces themselves, ``f_i`` in R^3, constrained by

* the friction pyramid in H-form: ``a_ij . f_i <= 0`` for the k facets between consecutive edges
  ``e_j = n + mu (cos t_j u + sin t_j v)`` (the pyramid's definition, not the library's LP);
* the fingertip force zonotope in H-form: ``P = {J^{+T} (C t) : f_min <= t <= f_max}`` is the 3-D
  zonotope with centre ``c = J^{+T} C mid`` and generators ``g_k = J^{+T} C_k half_k``; its facets
  are normal to the cross products ``m = g_a x g_b`` of generator pairs, so
  ``P = {f : |m . (f - c)| <= sum_k |m . g_k| for every pair}`` (the raw columns of C, unmerged);

and the object wrench is ``w = sum_i G_i f_i``. ``ray(u) = max {t : t u = w}`` is one LP. Then

* resistance to a disturbance d is ``ray(-d)`` (0 and "not resisted" when infeasible);
* the wrench quality: 0 when one of the 12 rays ``+-e_j`` is infeasible or of zero length (the
  origin is interior to the convex W iff all 12 are positive: their end points' hull is a
  neighbourhood of 0); otherwise ``min over |u| = 1 of ray(u)``, found here by a search of our own:
  rays along 12 axes, 64 cube diagonals and 400 random directions, then the 16 shortest restarted
  along the normal of the supporting plane their LP's duals give, until the length stops changing.
  Each ray length bounds the quality from above; the restarts end on a facet's nearest point.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog

from ftm_jax.grasp import hold as gh
from ftm_jax.grasp import wrench as gw
from ftm_jax.hand.mujoco_c import mujoco_kinematics

FINGERS = ("thumb", "index", "middle")
OPTS = dict(primal_feasibility_tolerance=1e-10, dual_feasibility_tolerance=1e-10)


# ------------------------------------------------------------------------------------ the oracle

def tangents(n):
  k = int(np.argmin(np.abs(n)))
  u = np.cross(n, np.eye(3)[k])
  u /= np.linalg.norm(u)
  return u, np.cross(n, u)


def pyramid_h(n, mu, k):
  """Rows A (k, 3) with Pyr = {f : A f <= 0}."""
  u, v = tangents(n)
  t = 2 * np.pi * np.arange(k) / k
  e = n + mu * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
  a = np.cross(e, np.roll(e, -1, axis=0))
  a *= np.where(a @ n > 0, -1.0, 1.0)[:, None]
  return a / np.linalg.norm(a, axis=1, keepdims=True)


def zonotope_h(jac, spec):
  """Rows A, b with the force zonotope = {f : A f <= b}."""
  cpl = np.asarray(spec.coupling, np.float64)
  lo = np.broadcast_to(np.asarray(spec.f_min, np.float64), (cpl.shape[1],))
  hi = np.broadcast_to(np.asarray(spec.f_max, np.float64), (cpl.shape[1],))
  jpt = np.linalg.solve(jac @ jac.T, jac)                      # J^{+T} (3, m)
  c = jpt @ cpl @ ((lo + hi) / 2)
  g = jpt @ cpl * ((hi - lo) / 2)
  g = g[:, np.linalg.norm(g, axis=0) > 0]
  rows, rhs = [], []
  for a, b in itertools.combinations(range(g.shape[1]), 2):
    m = np.cross(g[:, a], g[:, b])
    if np.linalg.norm(m) < 1e-9 * np.linalg.norm(g[:, a]) * np.linalg.norm(g[:, b]):
      continue  # parallel generators span no facet
    m /= np.linalg.norm(m)
    h = np.sum(np.abs(m @ g))
    rows += [m, -m]
    rhs += [h + m @ c, h - m @ c]
  return np.array(rows), np.array(rhs)


class Oracle:
  """The LP of one grasp (module docstring)."""

  def __init__(self, pts, nrm, centre, scale, jacs, specs, mu, k):
    c = len(pts)
    blocks, b = [], []
    for i in range(c):
      ap = pyramid_h(nrm[i], mu, k)
      az, bz = zonotope_h(jacs[i], specs[i])
      a = np.vstack([ap, az])
      blk = np.zeros((a.shape[0], 3 * c + 1))
      blk[:, 3 * i:3 * i + 3] = a
      blocks.append(blk)
      b.append(np.concatenate([np.zeros(k), bz]))
    self.a_ub, self.b_ub = np.vstack(blocks), np.concatenate(b)
    g = np.zeros((6, 3 * c))
    for i in range(c):
      r = pts[i] - centre
      cross = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
      g[:3, 3 * i:3 * i + 3] = np.eye(3)
      g[3:, 3 * i:3 * i + 3] = cross / scale
    self.g = g
    self.n = 3 * c + 1

  def ray(self, u):
    """``(length, dual normal)`` of ``max {t : t u in W}``; ``(None, None)`` when infeasible."""
    u = np.asarray(u, np.float64)
    a_eq = np.hstack([self.g, -u[:, None]])                   # G f - t u = 0
    cost = np.zeros(self.n)
    cost[-1] = -1.0
    bounds = [(None, None)] * (self.n - 1) + [(0, None)]
    res = linprog(cost, A_ub=self.a_ub, b_ub=self.b_ub, A_eq=a_eq, b_eq=np.zeros(6),
                  bounds=bounds, method="highs", options=OPTS)
    if res.status == 2:
      return None, None
    assert res.status == 0, res.message
    return -res.fun, np.asarray(res.eqlin.marginals)

  def quality(self, rng):
    axes = np.concatenate([np.eye(6), -np.eye(6)])
    for u in axes:
      t, _ = self.ray(u)
      if t is None or t <= 1e-12:
        return 0.0
    diag = np.array(list(itertools.product((-1.0, 1.0), repeat=6))) / np.sqrt(6)
    rnd = rng.normal(size=(400, 6))
    dirs = np.concatenate([axes, diag, rnd / np.linalg.norm(rnd, axis=1, keepdims=True)])
    found = [(self.ray(u), u) for u in dirs]
    best = min(t for (t, _), _ in found)
    for (t, y), u in sorted(found, key=lambda x: x[0][0])[:16]:
      for _ in range(30):
        y = -y if y @ u < 0 else y      # the supporting plane's outward normal
        u = y / np.linalg.norm(y)
        t_new, y = self.ray(u)
        best = min(best, t_new)
        if abs(t_new - t) <= 1e-14 * t:
          break
        t = t_new
    return best


# ------------------------------------------------------------------------------- random grasps

def random_grasp(rng, shadow, kind):
  """Contacts on a 25 mm sphere, the three fingers at random configurations in their limits.

  kind "spread": contacts spread over the sphere, inward normals tilted up to 20 degrees;
  kind "one_side": every contact in the upper cap with its inward normal pointing down (-z), so no
  contact force has an upward component: no disturbance pushing the object down is resisted
  (quality 0).
  """
  q = {}
  for n in FINGERS:
    s = shadow.finger(n).spec
    lo, hi = np.asarray(s.q_min), np.asarray(s.q_max)
    q[n] = lo + (hi - lo) * rng.uniform(0.1, 0.9, size=lo.shape)
  kin = mujoco_kinematics(shadow, q)
  jacs = [np.asarray(kin[n][1], np.float64) for n in FINGERS]
  specs = [shadow.finger(n).spec for n in FINGERS]
  if kind == "spread":
    phi = rng.uniform(0, 2 * np.pi) + np.array([0, 2.1, 4.2]) + rng.normal(0, 0.2, 3)
    z = rng.uniform(-0.5, 0.5, 3)
    out = np.stack([np.sqrt(1 - z ** 2) * np.cos(phi), np.sqrt(1 - z ** 2) * np.sin(phi), z], 1)
    nrm = -out + rng.normal(0, 0.2, (3, 3))
  else:
    phi = rng.uniform(0, 2 * np.pi, 3)
    z = rng.uniform(0.8, 0.95, 3)
    out = np.stack([np.sqrt(1 - z ** 2) * np.cos(phi), np.sqrt(1 - z ** 2) * np.sin(phi), z], 1)
    nrm = np.tile([0.0, 0.0, -1.0], (3, 1))
  nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
  pts = 0.025 * out + np.array([0.01, -0.02, 0.3])
  centre = np.array([0.01, -0.02, 0.3])
  mu = rng.uniform(0.3, 1.0)
  k = gw.PYRAMID_EDGES  # the default pyramid: one compiled program, shared with verify_grasp
  return pts, nrm, centre, 0.025, jacs, specs, q, mu, k


def library(shadow, pts, nrm, centre, scale, q, mu, k, disturbances):
  with jax.enable_x64(True):
    f = lambda x: jnp.asarray(x, jnp.float64)
    polys = gh.polytopes(shadow, FINGERS, q, jnp.float64)
    qual, res = jax.device_get(gh._program(
        f(pts), f(nrm), f(centre), f(scale), polys, f(mu), f(disturbances), f(gw.DIRECTIONS),
        edges=k, refine=gw.REFINE, iterations=gw.ITERATIONS))
  return qual, res


@pytest.fixture(scope="module")
def grasps(shadow):
  rng = np.random.default_rng(18)
  out = []
  for i, kind in enumerate(["spread"] * 8 + ["one_side"] * 2):
    g = random_grasp(rng, shadow, kind)
    pts, nrm, centre, scale, jacs, specs, q, mu, k = g
    oracle = Oracle(pts, nrm, centre, scale, jacs, specs, mu, k)
    dist = gw.force_directions()  # the weight's six directions: the program verify_grasp runs
    qual, res = library(shadow, pts, nrm, centre, scale, q, mu, k, dist)
    out.append(dict(kind=kind, oracle=oracle, rng=np.random.default_rng(i), qual=qual, res=res,
                    dist=dist))
  return out


def test_resistance_equals_highs(grasps):
  """Largest resisted disturbance along the six force directions (random wrench directions are
  compared through the quality's rays): ``ray(-d)`` of the oracle, 1e-9 relative (1e-9 N absolute below 1 N; 0 and not resisted where
  the LP is infeasible)."""
  checked = 0
  for g in grasps:
    for d, v, ok in zip(g["dist"], g["res"].value, g["res"].resisted):
      t, _ = g["oracle"].ray(-d)
      if t is None:
        assert not ok and v == 0.0
      else:
        assert ok
        assert abs(v - t) <= 1e-9 * max(t, 1.0), (v, t)  # relative; 1e-9 N below 1 N
        checked += 1
  assert checked >= 30  # most directions are resisted, so values were compared


def test_wrench_quality_equals_highs(grasps):
  """The wrench quality equals the oracle's ball radius, 1e-9 relative, on grasps that resist
  every wrench and on grasps that cannot (quality 0: contacts that only push down)."""
  kinds = {"positive": 0, "zero": 0}
  for g in grasps:
    ref = g["oracle"].quality(g["rng"])
    got = float(g["qual"].radius)
    assert bool(g["qual"].converged)
    if ref == 0.0:
      # the origin is on W's boundary: the library's shortest ray is 0 up to the LP's rounding
      assert 0.0 <= got <= 1e-12
      kinds["zero"] += 1
    else:
      assert abs(got - ref) <= 1e-9 * ref, (g["kind"], got, ref, got / ref - 1)
      kinds["positive"] += 1
  # both cases occur: the "one_side" grasps (and spread ones that happen to miss a wrench) are 0
  assert kinds["positive"] >= 4 and kinds["zero"] >= 2, kinds


def test_one_sided_grasp_resists_no_upward_push(grasps):
  """Contacts that only push down (-z) apply no upward force, so a disturbance pushing the object
  down (-z, force direction 5) is not resisted: the oracle's ray along +z is infeasible or 0, and
  the library says not resisted (value 0) and quality 0."""
  for g in grasps:
    if g["kind"] != "one_side":
      continue
    t, _ = g["oracle"].ray(np.array([0, 0, 1.0, 0, 0, 0]))
    assert t is None or t <= 1e-12
    assert 0.0 <= float(g["qual"].radius) <= 1e-12
    assert 0.0 <= float(g["res"].value[5]) <= 1e-12


def test_pyramid_is_inscribed_in_the_cone():
  """The pyramid's edges lie on the friction cone (tangential part mu times the normal part) and
  its facets are at ``mu cos(pi / k)`` from the axis: the largest cone inside it, so the pyramid
  keeps cos(pi / k) of mu (92.4 % at k = 8, 50 % at k = 3) and is conservative."""
  rng = np.random.default_rng(3)
  for k in (3, 8):
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    mu = 0.6
    edges, facets = (np.asarray(a) for a in gw.pyramid(jnp.asarray(n), mu, k))
    normal = edges @ n
    tangential = np.linalg.norm(edges - normal[:, None] * n, axis=1)
    np.testing.assert_allclose(tangential, mu * normal, rtol=1e-6)
    # every edge inside every facet's half-space, and the facets' own edges on them
    assert np.all(edges @ facets.T <= 1e-6)
    # each facet plane makes the angle alpha = asin(-a.n) with the axis: the inscribed cone's
    # half-angle, tan(alpha) = mu cos(pi / k)
    tan_in = np.tan(np.pi / 2 - np.arccos(np.clip(-(facets @ n), -1, 1)))
    np.testing.assert_allclose(tan_in, mu * np.cos(np.pi / k), rtol=1e-5)


def test_the_stated_covering_angle_is_that_of_the_direction_set():
  """wrench.COVERING_ANGLE (the bound R <= radius <= R / cos(theta) of the quality) equals the
  covering angle of wrench.DIRECTIONS computed from Qhull's facets."""
  from ftm_jax.geometry import rays
  from ftm_jax.grasp import wrench
  assert abs(rays.covering_angle(wrench.DIRECTIONS) - wrench.COVERING_ANGLE) < 1e-4
