"""Coupled and underactuated MJCF fingers: ftm_jax's peak forces, FI and R(P_acc) (the map's path,
``composite.assess_batch`` on ``FingerKinematics`` from MJX) equal HiGHS LPs written in the FULL
joint coordinates with the coupling as an equality constraint, in float64 (1e-9).

Fingers:
  * Tetheria Aero Hand index/middle/ring/little (3 joints, pip = dip: k = 2 coordinates, 1 tendon:
    rank 1, the force set a segment) and thumb (4 joints, mcp = ip: k = 3; a joint actuator and 2
    pulling tendons: rank 3), spatial tendons with cylinder wrapping, springs and gravity, at random
    configurations of the nominal routing and of 3 random routings: every site on a tendon path
    moved by up to 2 mm per axis and every wrapping cylinder's radius changed by -1..+2 mm (at least
    1 mm), in the C model and, by ``mjx.put_model``, in the MJX model passed to the one compiled
    kinematics program.
  * A synthetic MJCF hand written here (random seed): finger ``a`` fully actuated and coupled (4
    hinges, dip = c0 + a (pip - pip0) + dip0 with random c0, a and non-zero joint refs, 4 fixed
    tendons whose moment arms S^T C positively span R^3, force limits from the motors' forcerange
    and gears, joint and tendon springs); finger ``b`` underactuated (the same with a quadratic
    coupling term and 2 tendons: rank 2, planar force sets). Configurations: u uniform in the free
    joints' ranges, q = q(u); those whose dependent joint leaves its range are skipped (asserted to
    happen, and never to be used).

Oracle, per configuration, from MuJoCo's C API only (tests/hand/tendon_oracle.py): the finger's
full Jacobian J (3, m), inputs C (m, n) from ``actuator_moment`` (tendon columns negated: f >= 0
pulls), bias b = qfrc_bias - qfrc_passive (qvel = 0), the equality's constraint Jacobian A (efc_J
rows, (m-k, m)), S = dq/du from the polycoef, and K, the (m, m) block of [[M, A^T], [A, 0]]^-1.

  projection (eq. 14):  max z  s.t.  J^T (z d) = C F - b + A^T lam,  N^T (z d) = 0,
                        f_min <= F <= f_max, lam free, z >= 0
  equilibrium:          max z  s.t.  J^T (z d) = C F - b + A^T lam,  lam free (constraint forces)

The projection set's ``z d = (J_u^T)^+ S^T tau`` (J_u = J S) is written without S: ``J_u^T f =
S^T tau`` iff ``J^T f - tau`` is in range(A^T) = null(S^T) (the first rows, lam free), and ``f`` in
range(J_u) iff f is orthogonal to {g : J^T g in range(A^T)} (N: an orthonormal basis of that space,
the force parts of the null space of ``[J^T, -A^T]`` by SVD, 1e-9 relative rank; empty for k = 3
and an invertible J_u). S enters only the choice of directions and the scales below.
  FI (eq. 17):          sum_i w_i z_i / sum_i w_i,  z_i = 0 where the LP is infeasible/unbounded
  R(P_acc) (eq. 20):    P_acc = {J K (C F - b)} (the constrained finger's tip accelerations at
                        qvel = 0); 0 if its generators have rank < 3 (SVD, 1e-9 relative), else
                        max(0, min over the generators' pair normals of the HiGHS support value)

The LP returns nan where infeasible (the ray never meets P), inf where unbounded (a z above 1e6
times the set's extent counts as unbounded: a direction J_u^T d = 0 up to rounding), 0 where only
z = 0 is in P (the ray leaves P at once). ftm_jax's documented values: 0 with hit False for nan and
inf, 0 for a ray leaving at once, never NaN; R = 0 for a flat P_acc (rank < 3).

Directions: each case is expressed in a hand frame rotated so that two directions the oracle builds
from the set itself become the fixed extra directions E1 = x, E2 = y of the spec (E3 = (E1 +
0.5 E2)/|.|, E4 = z follow): for the Aero fingers E1 points at a point of the segment (an interior
point or the f_max end) and E2 along the null space of J_u^T; for full-dimensional sets E1 points
at the set's centre or a random point of it; for planar sets E1 points at a point of the set and E2
along its normal. So one compiled assess_batch (the map's path) per finger shape evaluates the
paper's 9 directions plus rays that cross, touch, leave at once, miss and are unbounded. Every case
is evaluated with the real bias (gravity minus springs) and with zero bias (origin on the set: rays
from a corner or end of it). With zero bias a flat set's plane holds the origin, and a ray in that
plane is ill-posed (its value jumps to 0 at any tilt): there E1 is tilted 0.3 rad out of the plane
(``TILT``), so it leaves the set at once.

Projection model with k < 3 coordinates (the Aero fingers, k = 2): ``J_u J_u^T`` is singular, and
ftm_jax's documented value (README, docs/conventions.md: "every peak force where J J^T is singular
to working precision is 0 with hit = False") is 0 for every direction, where eq. 14 read with
``(J_u^T)^+ = J_u (J_u^T J_u)^-1`` gives the LP's positive peak forces for the rays E1 built to
cross the segment. That family is checked against the documented value (and the LP is asserted to
differ there, so the convention is seen to bind); the equilibrium model of the same fingers is
checked against the LP.

Errors: pure relative |z - z_lp| / z_lp where z_lp > 1e-6 E (E: the set's extent, the sum of the
projected generators' lengths plus the centre's), absolute |z| <= 1e-9 E where z_lp <= 1e-6 E.

Cases: 96 segment (4 Aero fingers x 4 routings x 3 configurations x 2 biases), 64 thumb (4 x 8 x
2), 60 solid and 60 planar (30 configurations x 2 biases); each family has tens to hundreds of rays
of every kind test_case_mix asks for (the least: 31 thumb configurations with R > 0, 48 unbounded
rays).

Measured (float64, this 2-core host): peak forces 4.0e-13 (segment, equilibrium), 2.2e-13
(thumb), 3.7e-14 (solid), 7.8e-12 (planar) relative; FI 7.8e-12 relative at most (planar);
R(P_acc) 3.0e-14 relative (solid), 5.8e-13 (thumb), exactly 0 for the flat families. Runtime:
~30 s alone after tests/hand/test_tendon_kinematics_vs_mujoco.py in the same session (that module
compiles the Aero hand's float64 kinematics program at the same shapes, which this one reuses),
~55 s alone.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
import sys
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from ftm_lp_oracle import lp_support, pair_normals, random_coupling, ray_block_lp

REPO = Path(__file__).resolve().parents[2]
MODELS = ("projection", "equilibrium")
N_BATCH = 1000  # the kinematics batch: the shape tests/hand/test_tendon_kinematics_vs_mujoco uses
ROUTINGS = 4  # nominal + 3 random
PER_ROUTING = {"finger": 3, "thumb": 8}  # LP configurations per Aero finger and routing
SYNTH_CONFIGS = 30
E = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0.5, 0] / np.sqrt(1.25), [0, 0, 1.0]])
RTOL = 1e-9
ZERO = 1e-6  # z_lp <= ZERO * extent: the ray leaves P at once
UNBOUNDED = 1e6


def _tendon_oracle():
  """tests/hand/tendon_oracle.py, loaded by path (tests/hand is not on sys.path here)."""
  path = REPO / "tests" / "hand" / "tendon_oracle.py"
  spec = importlib.util.spec_from_file_location("_tendon_oracle_for_metrics", path)
  mod = importlib.util.module_from_spec(spec)
  sys.modules[spec.name] = mod  # dataclasses look their module up there
  spec.loader.exec_module(mod)
  return mod


T = _tendon_oracle()


# ----------------------------------------------------------------------------- the LP oracle


def lp_peak_forces_full(case, directions, model):
  """HiGHS peak forces in full joint coordinates (see the module docstring); (r,)."""
  jac, a, c, b = case["jac_full"], case["eq_jac"], case["c_full"], case["b_full"]
  n = c.shape[1]
  p = a.shape[0]
  maps, rhs = [], []
  if model == "projection":
    big = np.concatenate([jac.T, -a.T], axis=1)  # (m, 3 + p): J^T g = A^T mu
    _, sv, vt = np.linalg.svd(big)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    null = vt[rank:, :3].T  # (3, .): the g parts; orthonormalised below
    null = np.linalg.svd(null, full_matrices=False)[0] if null.size else np.zeros((3, 0))
    bounds = [(0.0, None)] + list(zip(case["f_min"], case["f_max"])) + [(None, None)] * p
    for d in directions:  # variables z, F (n), lam (p)
      top = np.concatenate([(jac.T @ d)[:, None], -c, -a.T], axis=1)
      bottom = np.concatenate([(null.T @ d)[:, None], np.zeros((null.shape[1], n + p))], axis=1)
      maps.append(np.concatenate([top, bottom], axis=0))
      rhs.append(np.concatenate([-b, np.zeros(null.shape[1])]))
  else:
    bounds = [(0.0, None)] + list(zip(case["f_min"], case["f_max"])) + [(None, None)] * p
    for d in directions:  # variables z, F (n), lam (p)
      maps.append(np.concatenate([(jac.T @ d)[:, None], -c, -a.T], axis=1))
      rhs.append(-b)
  z = ray_block_lp(maps, rhs, bounds)
  z[np.isfinite(z) & (z > UNBOUNDED * case["extent"])] = np.inf
  return z


def lp_radius_full(case):
  """R(P_acc) of the constrained finger (KKT in full coordinates), see the module docstring, and
  the set's scale |x_0| + sum_j |g_j| (x_0 its point at f_min); (radius, scale, flat)."""
  jk = case["jac_full"] @ case["kkt"]
  gen_map, offset = jk @ case["c_full"], -jk @ case["b_full"]
  gens = gen_map * ((case["f_max"] - case["f_min"]) / 2)[None]
  scale = float(np.linalg.norm(gen_map @ case["f_min"] + offset)
                + 2.0 * np.linalg.norm(gens, axis=0).sum())
  sv = np.linalg.svd(gens, compute_uv=False)
  if len(sv) < 3 or sv[2] <= 1e-9 * sv[0]:
    return 0.0, scale, True
  h = lp_support(gen_map, offset, case["f_min"], case["f_max"], pair_normals(gens))
  return max(0.0, float(h.min())), scale, False


def extent(case):
  """Bound on |x| over the projection set: |x_0| + sum_j |g_j| (x_0 at f_min)."""
  ju = case["jac_full"] @ case["s"]
  pp = np.linalg.pinv(ju.T)
  cu = case["s"].T @ case["c_full"]
  bu = case["s"].T @ case["b_full"]
  return float(np.linalg.norm(pp @ (cu @ case["f_min"] - bu))
               + np.sum(np.linalg.norm(pp @ cu, axis=0) * (case["f_max"] - case["f_min"])))


# ----------------------------------------------------------------------------- cases


def _rotation(a, b):
  """The rotation R with R a = E1, R b = E2 (a, b orthonormal)."""
  return np.stack([a, b, np.cross(a, b)])


def _unit(v):
  return v / np.linalg.norm(v)


def _frame_directions(rng, case, kind, choice):
  """The two orthonormal directions (a, b) to map onto E1, E2 (see the module docstring)."""
  ju = case["jac_full"] @ case["s"]
  pp = np.linalg.pinv(ju.T)
  cu = case["s"].T @ case["c_full"]
  bu = case["s"].T @ case["b_full"]
  lo, hi = case["f_min"], case["f_max"]
  if kind == "segment":  # k = 2, n = 1
    f = hi if choice else lo + rng.uniform(0.1, 0.9) * (hi - lo)
    a = _unit(pp @ (cu @ f - bu))
    null = np.linalg.svd(ju.T)[2][-1]
    if case["zero_bias"]:  # the sets' plane span(a, null) holds the origin: leave it (see below)
      a = _tilt(a, np.cross(a, null))
    return a, _unit(null - (null @ a) * a)
  if kind in ("solid", "thumb"):
    f = (lo + hi) / 2 if choice else lo + rng.uniform(size=len(lo)) * (hi - lo)
    a = _unit(pp @ (cu @ f - bu))
    r = rng.normal(size=3)
    return a, _unit(r - (r @ a) * a)
  # planar: P in a plane with normal nrm
  g = pp @ cu
  nrm = _unit(np.cross(g[:, 0], g[:, 1]))
  f = lo + rng.uniform(0.05, 0.95, size=len(lo)) * (hi - lo)
  a = _unit(pp @ (cu @ f - bu))
  if case["zero_bias"]:
    a = _tilt(a, nrm)
  b = nrm - (nrm @ a) * a
  return a, _unit(b)


#: Out-of-plane tilt (rad) of E1 for a flat set whose plane holds the origin (zero bias: f = f_min
#: = 0 is a corner). A ray exactly in that plane is ill-posed: its peak force jumps from the in-plane
#: exit to 0 at any tilt, and whether a computed ray is in the plane is decided by rounding (seen:
#: a set with cond(J_u) = 400 and generators 1.2 degrees apart, in-plane to 7e-15 in float64, read
#: as crossing the plane at z = 0.012 N where the exit is 1144 N). Tilted, the ray leaves P at once
#: (z = 0, hit True), a well-posed value. With the real bias the plane misses the origin and a ray
#: towards a point of P pierces it there (well-posed): those rays stay as they are.
TILT = 0.3


def _tilt(a, normal):
  return _unit(np.cos(TILT) * a + np.sin(TILT) * _unit(normal))


def _cases_of(rng, ref, ftm, fm, spec_limits, idx, kind):
  """Per configuration index in idx, two cases (real bias, zero bias) in rotated frames."""
  out = []
  for i in idx:
    for zero_bias in (False, True):
      case = dict(jac_full=ref["jac_full"][i], s=ref["s"][i], eq_jac=ref["eq_jac"][i],
                  c_full=ref["c_full"][i], kkt=ref["kkt"][i], f_min=spec_limits[0],
                  f_max=spec_limits[1],
                  b_full=(0.0 if zero_bias else 1.0) * (ref["bias_full"][i] - ref["passive_full"][i]),
                  q=ref["q"][i], zero_bias=zero_bias)
      a, b = _frame_directions(rng, case, kind, choice=(i % 2 == 0))
      rot = _rotation(a, b)
      case["jac_full"] = rot @ case["jac_full"]
      case["extent"] = extent(case)
      bias = ftm["gravity"][i] - ftm["passive"][i]
      case["ftm"] = dict(jac=rot @ ftm["jac"][i], mass=ftm["mass"][i], coupling=ftm["coupling"][i],
                         bias=np.zeros_like(bias) if zero_bias else bias, q=ref["q"][i])
      out.append(case)
  return out


def _limits(spec_toml, finger, n):
  """(f_min, f_max) (n,) the spec file gives a finger's n inputs (its own, else the defaults)."""
  d, f = spec_toml.get("defaults", {}), spec_toml["fingers"][finger]
  return tuple(np.broadcast_to(np.asarray(f.get(k, d.get(k)), np.float64), (n,)).copy()
               for k in ("f_min", "f_max"))


def _perturbed(m0, rng):
  """A copy of the C model with a random routing: every site on a tendon path that is no wrap's
  sidesite moved by up to 2 mm per axis, every wrapping cylinder's radius changed by -1..+2 mm (at
  least 1 mm) but kept on the same side of its sidesites (distance from the axis at qpos0 +- 0.1
  mm): MJX fixes at put_model which sidesites are inside their cylinder (a static part of its
  program), so a routing that moved one across would need another compiled program."""
  m = copy.deepcopy(m0)
  wraps = range(m.nwrap)
  side = {int(m.wrap_prm[w]) for w in wraps
          if m.wrap_type[w] == int(mujoco.mjtWrap.mjWRAP_CYLINDER) and m.wrap_prm[w] >= 0}
  sites = sorted({int(m.wrap_objid[w]) for w in wraps
                  if m.wrap_type[w] == int(mujoco.mjtWrap.mjWRAP_SITE)} - side)
  m.site_pos[sites] += rng.uniform(-0.002, 0.002, size=(len(sites), 3))
  d = mujoco.MjData(m0)
  mujoco.mj_kinematics(m0, d)
  for w in wraps:
    if m.wrap_type[w] != int(mujoco.mjtWrap.mjWRAP_CYLINDER):
      continue
    g = int(m.wrap_objid[w])
    if m.geom_size[g, 0] != m0.geom_size[g, 0]:
      continue  # this geom was done for another wrap
    r = max(m0.geom_size[g, 0] + rng.uniform(-0.001, 0.002), 0.001)
    for v in wraps:  # every sidesite of this geom keeps its side
      if m.wrap_objid[v] == g and m.wrap_type[v] == m.wrap_type[w] and m.wrap_prm[v] >= 0:
        local = d.geom_xmat[g].reshape(3, 3).T @ (d.site_xpos[int(m.wrap_prm[v])] - d.geom_xpos[g])
        dist = float(np.hypot(local[0], local[1]))
        r = max(r, dist + 1e-4) if dist < m0.geom_size[g, 0] else min(r, dist - 1e-4)
    m.geom_size[g, 0] = r
  moved = np.abs(m.site_pos - m0.site_pos).max(), np.abs(m.geom_size - m0.geom_size).max()
  assert moved[0] > 1e-3 and moved[1] > 5e-4, moved
  return m


def _mjx_of(m):
  from mujoco import mjx
  k = copy.deepcopy(m)
  k.geom_contype[:] = 0
  k.geom_conaffinity[:] = 0
  return mjx.put_model(k)


def _ftm_kinematics(hand, mx, qs):
  from ftm_jax.hand.kinematics import compiled_kinematics
  names = tuple(hand.fingers)
  fn = compiled_kinematics(hand, names, gravity=True)
  res = jax.vmap(fn, in_axes=(None, 0))(mx, tuple(jnp.asarray(qs[n]) for n in names))
  return {n: {f: np.asarray(getattr(r, f)) for f in ("jac", "mass", "gravity", "coupling",
                                                      "passive")} for n, r in zip(names, res)}


SYNTH_XML = """<mujoco model="synthetic_coupled">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 -9.81"/>
  <default><joint damping="0.01" armature="0.0005"/><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="palm">
      <geom type="box" size="0.03 0.03 0.005" mass="0.2"/>
{fingers}
    </body>
  </worldbody>
  <tendon>
{tendons}
  </tendon>
  <equality>
{equalities}
  </equality>
  <actuator>
{actuators}
  </actuator>
</mujoco>
"""

SYNTH_TOML = """schema = 1
name = "synthetic_coupled"
mjcf = "{xml}"

[defaults]
coupling = "mjcf"
directions = "paper"

[fingers.a]
joints = ["a_abd", "a_mcp", "a_pip", "a_dip"]
tip = {{ site = "a_tip" }}
fmv = [0, 0, -1]

[fingers.b]
joints = ["b_abd", "b_mcp", "b_pip", "b_dip"]
tip = {{ site = "b_tip" }}
fmv = [0, 0, -1]
"""


def _f(x) -> str:
  return repr(float(x))


def synthetic_hand_files(tmp: Path, seed: int = 4):
  """Write the synthetic hand (MJCF and spec) with random couplings, moment arms and springs."""
  rng = np.random.default_rng(seed)
  fingers, tendons, eqs, acts = [], [], [], []
  for name, y, n, quad in (("a", 0.015, 4, 0.0), ("b", -0.015, 2, rng.uniform(-0.3, 0.3))):
    ref = np.array([rng.uniform(-0.2, 0.2), rng.uniform(0.0, 0.4), rng.uniform(0.0, 0.4),
                    rng.uniform(0.0, 0.4)])
    c0, slope = rng.uniform(-0.1, 0.1), rng.uniform(0.6, 1.2)
    spring_ref = ref[:2] + rng.uniform(-0.3, 0.3, 2)
    fingers.append(f"""      <body name="{name}0" pos="0.03 {y} 0">
        <joint name="{name}_abd" axis="0 0 1" range="-0.5 0.5" ref="{_f(ref[0])}" stiffness="0.02" springref="{_f(spring_ref[0])}"/>
        <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.007" mass="0.03"/>
        <body name="{name}1" pos="0.045 0 0">
          <joint name="{name}_mcp" axis="0 1 0" range="-0.3 1.5" ref="{_f(ref[1])}" stiffness="0.05" springref="{_f(spring_ref[1])}"/>
          <geom type="capsule" fromto="0 0 0 0.04 0 0" size="0.006" mass="0.02"/>
          <body name="{name}2" pos="0.04 0 0">
            <joint name="{name}_pip" axis="0 1 0" range="-0.1 1.6" ref="{_f(ref[2])}"/>
            <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.005" mass="0.012"/>
            <body name="{name}3" pos="0.025 0 0">
              <joint name="{name}_dip" axis="0 1 0" range="-0.2 1.5" ref="{_f(ref[3])}"/>
              <geom type="capsule" fromto="0 0 0 0.02 0 0" size="0.005" mass="0.008"/>
              <site name="{name}_tip" pos="0.022 0 0"/>
            </body>
          </body>
        </body>
      </body>""")
    eqs.append(f'    <joint joint1="{name}_dip" joint2="{name}_pip" '
               f'polycoef="{_f(c0)} {_f(slope)} {_f(quad)} 0 0"/>')
    gears = rng.uniform(0.5, 2.0, n)
    if n == 4:  # S^T C = a positively spanning random C_u (S is constant: linear coupling)
      c_u = random_coupling(rng, 3, 4)
      dep = 0.01 * rng.normal(size=4)
      c_full = np.concatenate([c_u - np.outer([0, 0, slope], dep), dep[None]], axis=0)
    else:
      c_full = 0.01 * rng.normal(size=(4, n))
    for j in range(n):
      coef = -c_full[:, j] / gears[j]  # column of C = -gear * ten_J^T
      stiff = (f' stiffness="20" springlength="{_f(float(coef @ ref) + rng.uniform(-0.002, 0.002))}"'
               if j == 0 else "")
      tendons.append(f'    <fixed name="{name}_t{j}"{stiff}>'
                     + "".join(f'<joint joint="{name}_{jn}" coef="{_f(coef[i])}"/>'
                               for i, jn in enumerate(("abd", "mcp", "pip", "dip")))
                     + "</fixed>")
      fmax = rng.uniform(20.0, 60.0)
      acts.append(f'    <motor name="{name}_m{j}" tendon="{name}_t{j}" gear="{_f(gears[j])}" '
                  f'forcelimited="true" forcerange="{_f(-fmax)} 0"/>')
  xml = tmp / "synthetic_coupled.xml"
  xml.write_text(SYNTH_XML.format(fingers="\n".join(fingers), tendons="\n".join(tendons),
                                  equalities="\n".join(eqs), actuators="\n".join(acts)))
  spec = tmp / "synthetic_coupled.toml"
  spec.write_text(SYNTH_TOML.format(xml=str(xml)))
  return xml, spec


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
  """Per family ("segment", "thumb", "solid", "planar"): (spec for assess_batch, list of cases)."""
  T.require(T.AERO_XML)
  from ftm_jax.hand.model import load_hand
  rng = np.random.default_rng(2024)
  fams = {"segment": [], "thumb": [], "solid": [], "planar": []}
  specs, info = {}, {}
  with jax.enable_x64(True), warnings.catch_warnings():
    warnings.simplefilter("ignore")
    hand = load_hand(T.AERO_SPEC)
    toml = T.read_spec(T.AERO_SPEC)
    m0 = mujoco.MjModel.from_xml_path(str(T.AERO_XML))
    fms = T.finger_models(m0, toml)
    rot, org = T.hand_frame(m0, toml)
    structure = jax.tree_util.tree_structure(hand.mjx_model)
    for routing in range(ROUTINGS):
      m = m0 if routing == 0 else _perturbed(m0, rng)
      mx = hand.mjx_model if routing == 0 else _mjx_of(m)
      # the same MJX program structure (no sidesite changed sides): one compiled program
      assert jax.tree_util.tree_structure(mx) == structure
      qs = {f: T.sample(rng, fm, N_BATCH)[1] for f, fm in fms.items()}
      ftm = _ftm_kinematics(hand, mx, qs)
      most = max(PER_ROUTING.values())
      sub = {g: qs[g][:most] for g in fms}
      refs = T.evaluate(m, fms, sub, rot, org, with_eq=True)
      for f, fm in fms.items():
        kind = "thumb" if f == "thumb" else "segment"
        count = PER_ROUTING["thumb" if f == "thumb" else "finger"]
        ref = dict(refs[f], q=sub[f])
        fams[kind] += _cases_of(rng, ref, ftm[f], fm, _limits(toml, f, len(fm.actuators)), range(count),
                                kind)
    specs["segment"], specs["thumb"] = hand.finger("index").spec, hand.finger("thumb").spec
    # the synthetic hand
    xml, spec_path = synthetic_hand_files(tmp_path_factory.mktemp("synthetic"))
    shand = load_hand(spec_path)
    ms = mujoco.MjModel.from_xml_path(str(xml))
    stoml = T.read_spec(spec_path)
    sfms = T.finger_models(ms, stoml)
    qs, skipped = {}, {}
    for f, fm in sfms.items():
      _, q, legal = T.sample(rng, fm, 4 * SYNTH_CONFIGS)
      qs[f], skipped[f] = q[legal][:SYNTH_CONFIGS], int((~legal).sum())
      assert len(qs[f]) == SYNTH_CONFIGS
    ftm = _ftm_kinematics(shand, shand.mjx_model, qs)
    ref_all = T.evaluate(ms, sfms, qs, np.eye(3), np.zeros(3), with_eq=True)
    for f, kind in (("a", "solid"), ("b", "planar")):
      fm = sfms[f]
      lims = (-ms.actuator_forcerange[list(fm.actuators), 1],
              -ms.actuator_forcerange[list(fm.actuators), 0])  # f = -actuator force
      ref = dict(ref_all[f], q=qs[f])
      fams[kind] += _cases_of(rng, ref, ftm[f], fm, lims, range(SYNTH_CONFIGS), kind)
      specs[kind] = shand.finger(f).spec
      # ftm_jax read the same limits from the motors (forcerange, f = -actuator force)
      np.testing.assert_array_equal(specs[kind].f_min, lims[0])
      np.testing.assert_array_equal(specs[kind].f_max, lims[1])
    info = dict(skipped=skipped, synth_hand=shand, synth_fms=sfms, aero_hand=hand, synth_q=qs)
  for kind, sp in specs.items():
    w = np.concatenate([np.asarray(sp.weights), np.ones(len(E))])
    specs[kind] = sp.replace(directions=np.concatenate([np.asarray(sp.directions), E]),
                             weights=w, validate=False)
  return specs, fams, info


@functools.lru_cache(maxsize=None)
def _assess_program():
  from ftm_jax.metrics import composite

  def run(spec, jac, mass, q, bias, coupling):
    return {mo: composite.assess_batch(spec, jac, mass, q, bias=bias, model=mo, coupling=coupling)
            for mo in MODELS}
  return jax.jit(run)


@pytest.fixture(scope="module")
def results(cases):
  """Per family: ftm_jax's assessments and the oracle's values."""
  specs, fams, _ = cases
  out = {}
  for kind, cs in fams.items():
    spec = specs[kind]
    stack = lambda key: np.stack([c["ftm"][key] for c in cs])
    with jax.enable_x64(True):
      res = _assess_program()(spec, stack("jac"), stack("mass"), stack("q"), stack("bias"),
                              stack("coupling"))
      res = {mo: {f: np.asarray(getattr(a, f)) for f in a._fields} for mo, a in res.items()}
    dirs = np.asarray(spec.directions)
    lp = {mo: np.stack([lp_peak_forces_full(c, dirs, mo) for c in cs]) for mo in MODELS}
    radius, radius_scale, flat = (np.array(x) for x in zip(*(lp_radius_full(c) for c in cs)))
    ext = np.array([c["extent"] for c in cs])
    out[kind] = dict(ftm=res, lp=lp, radius=radius, radius_scale=radius_scale, flat=flat,
                     extent=ext, weights=np.asarray(spec.weights),
                     zero_bias=np.array([c["zero_bias"] for c in cs]))
  return out


def _check(z, hit, lp, ext, what):
  """ftm_jax's (z, hit) against the LP's z (nan/inf/0/positive); returns the max relative error."""
  assert np.all(np.isfinite(z)), f"{what}: never NaN"
  e = ext[:, None] * np.ones_like(lp)
  miss = ~np.isfinite(lp)
  assert np.all(z[miss] == 0.0) and not hit[miss].any(), (
      f"{what}: rays that miss P or are unbounded must be 0 with hit False: "
      f"{np.argwhere(miss & ((z != 0) | hit))[:5].tolist()}")
  zero = np.isfinite(lp) & (lp <= ZERO * e)
  bad = zero & (np.abs(z) > RTOL * e)
  assert not bad.any(), f"{what}: rays that leave P at once must be 0: {z[bad][:5]} vs {lp[bad][:5]}"
  pos = np.isfinite(lp) & (lp > ZERO * e)
  assert hit[pos].all(), f"{what}: hit False where the LP finds a ray crossing P: " \
                         f"{np.argwhere(pos & ~hit)[:5].tolist()}"
  rel = np.abs(z[pos] - lp[pos]) / lp[pos]
  worst = int(np.argmax(rel)) if rel.size else 0
  assert not rel.size or rel[worst] <= RTOL, (
      f"{what}: relative error {rel[worst]:.3g}: ftm {z[pos][worst]!r} vs HiGHS {lp[pos][worst]!r}")
  return float(rel.max()) if rel.size else 0.0


def test_case_mix(cases, results):
  """The cases cover what they are meant to: every family has rays that cross P (z > 0); the flat
  families (segment, planar) have rays that miss P and rays that leave it at once; the thumb (its
  pulling tendons put the origin on P's boundary without bias) has rays that leave at once; the
  fully actuated synthetic finger's P surrounds the origin (every ray crosses it); the Aero fingers'
  equilibrium sets have unbounded rays (zero bias, along the null space of J_u^T); the synthetic
  hand skipped configurations whose dependent joint left its range; full-dimensional families have
  R > 0 somewhere."""
  _, fams, info = cases
  assert sum(info["skipped"].values()) > 0
  for f, fm in info["synth_fms"].items():
    assert np.all((info["synth_q"][f] >= fm.lo) & (info["synth_q"][f] <= fm.hi))
  for kind, r in results.items():
    for mo in MODELS:
      lp = r["lp"][mo]
      e = r["extent"][:, None]
      assert (np.isfinite(lp) & (lp > ZERO * e)).sum() >= 20, (kind, mo)
      if kind in ("segment", "planar"):
        assert np.isnan(lp).sum() >= 10, (kind, mo)
      if kind != "solid":
        assert (np.isfinite(lp) & (lp <= ZERO * e)).sum() >= 10, (kind, mo)
      else:
        assert np.all(np.isfinite(lp) & (lp > ZERO * e)), (kind, mo)
  assert np.isinf(results["segment"]["lp"]["equilibrium"]).sum() >= 10
  assert (results["solid"]["radius"] > 0).sum() >= 20
  assert (results["thumb"]["radius"] > 0).sum() >= 5


PEAK_CASES = [(k, mo) for k in ("segment", "thumb", "solid", "planar") for mo in MODELS]
#: the documented convention applies (J_u J_u^T singular: k = 2 < 3), see the module docstring
CONVENTION = {("segment", "projection")}


@pytest.mark.parametrize("kind,model", PEAK_CASES)
def test_peak_forces_equal_full_coordinate_lp(results, kind, model):
  """Peak forces and hit flags of every direction equal the full-coordinate HiGHS LP (1e-9)."""
  r = results[kind]
  a = r["ftm"][model]
  if (kind, model) in CONVENTION:
    assert np.all(a["peak_forces"] == 0.0) and not a["hit"].any()
    lp = r["lp"][model]  # the LP does find rays crossing the segment: the convention binds
    assert (np.isfinite(lp) & (lp > ZERO * r["extent"][:, None])).sum() >= 20
    return
  worst = _check(a["peak_forces"], a["hit"], r["lp"][model], r["extent"], f"{kind}/{model}")
  print(f"[{kind}/{model}] peak forces: max relative error {worst:.2e}")


@pytest.mark.parametrize("kind,model", PEAK_CASES)
def test_force_index_equals_lp(results, kind, model):
  """FI = the weighted mean of the LP's peak forces (0 where infeasible/unbounded): 1e-9 of the
  set's extent everywhere, and 1e-9 relative where the LP's FI exceeds 1e-6 of the extent; where
  every ray misses P or leaves it at once (flat sets), FI is 0 to 1e-9 of the extent, never NaN."""
  r = results[kind]
  lp = np.where(np.isfinite(r["lp"][model]), r["lp"][model], 0.0)
  if (kind, model) in CONVENTION:
    lp = np.zeros_like(lp)
  w = r["weights"]
  want = lp @ w / w.sum()
  got = r["ftm"][model]["fi"]
  assert np.all(np.isfinite(got))
  err = np.abs(got - want) / r["extent"]
  pos = want > ZERO * r["extent"]
  rel = np.abs(got[pos] - want[pos]) / want[pos]
  print(f"[{kind}/{model}] FI: max error / extent {err.max():.2e}, max relative error "
        f"{rel.max(initial=0.0):.2e} ({pos.sum()} of {len(pos)} positive)")
  assert err.max() <= RTOL, (kind, model, err.max())
  assert rel.max(initial=0.0) <= RTOL, (kind, model, rel.max())


@pytest.mark.parametrize("kind", ["segment", "thumb", "solid", "planar"])
def test_acceleration_radius_equals_lp(results, kind):
  """R(P_acc) equals the KKT/LP oracle: 1e-9 relative where the oracle's R exceeds 1e-9 of the
  set's scale, at most 1e-9 of the scale where it does not (the origin on or near the boundary:
  the LP's own R there is rounding, ~1e-16), exactly 0 where the oracle finds P_acc flat (the Aero
  fingers' rank 1 and finger b's rank 2); the same for both force models (R does not depend on
  them), never NaN."""
  r = results[kind]
  want, scale, flat = r["radius"], r["radius_scale"], r["flat"]
  for mo in MODELS:
    got = r["ftm"][mo]["radius"]
    assert np.all(np.isfinite(got))
    pos = want > RTOL * scale
    np.testing.assert_allclose(got[pos], want[pos], rtol=RTOL, err_msg=f"{kind}/{mo}")
    if pos.any():
      print(f"[{kind}/{mo}] R: max relative error {np.max(np.abs(got[pos] / want[pos] - 1)):.2e}"
            f" ({pos.sum()} positive)")
    assert np.all(np.abs(got[~pos]) <= RTOL * scale[~pos]), f"{kind}/{mo}"
    np.testing.assert_array_equal(got[flat], 0.0, err_msg=f"{kind}/{mo}")
  assert np.all(flat) if kind in ("segment", "planar") else not np.any(flat)


def test_equilibrium_model_support(cases):
  """actuation.check_model_supported: the Aero fingers (k <= 3) and the synthetic hand are
  supported; the Menagerie Shadow Hand driven by its MJCF (k = 4 coordinates, rank 3) is refused
  for every finger but the fully actuated thumb, naming the finger."""
  from ftm_jax.errors import FtmError
  from ftm_jax.hand import actuation
  from ftm_jax.hand.model import load_hand
  _, _, info = cases
  actuation.check_model_supported(info["aero_hand"], tuple(info["aero_hand"].fingers), "equilibrium")
  actuation.check_model_supported(info["synth_hand"], ("a", "b"), "equilibrium")
  T.require(T.SHADOW_XML)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    shadow = load_hand(T.SHADOW_MJCF_SPEC)
  actuation.check_model_supported(shadow, ("thumb",), "equilibrium")
  for f in ("index", "middle", "ring", "little"):
    with pytest.raises(FtmError) as e:
      actuation.check_model_supported(shadow, (f,), "equilibrium")
    assert e.value.finger == f
