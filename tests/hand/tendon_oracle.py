"""MuJoCo C API oracle for fingers driven by MJCF tendons and actuators, with joints coupled by
``<equality><joint>``: everything here is numpy and the ``mujoco`` C bindings, nothing of ftm_jax.

From the compiled model alone (not from ftm_jax's chains or couplings):

* A finger's joints, tip and hand frame come from its spec file, read with tomllib.
* Coupled coordinates: every active joint equality whose ``joint1`` is a joint of the finger makes
  that joint dependent, ``q1 = q1_0 + sum_i a_i (q2 - q2_0)^i`` (``eq_data[:5]`` is polycoef, q_0
  is ``qpos0``: MuJoCo's ``mj_instantiateEquality``). The independent coordinates u are the other
  joints in chain order. ``q(u)`` and ``S = dq/du`` are evaluated from that polynomial here.
* ``A``: the rows of MuJoCo's own constraint Jacobian ``efc_J`` of those equalities (after
  mj_forward), restricted to the finger's dofs; ``A S = 0`` is checked by the tests.
* Inputs: every actuator whose moment arm (``actuator_moment``, MuJoCo's transmission, densified)
  is nonzero on the finger's dofs at the probe configurations, in actuator order. The input's column
  of ``C`` is ``-actuator_moment`` for a tendon transmission (f >= 0 pulls: f = -actuator force,
  torque ``-gear ten_J^T f``) and ``+actuator_moment`` for a joint transmission.
* Per configuration (qpos = qpos0 with the fingers' joints set, qvel = 0, mj_forward): the tip
  (site_xpos, or xpos + xmat @ offset), its Jacobian (mj_jacSite / mj_jac), the mass block
  (mj_fullM), ``qfrc_bias`` (gravity: qvel = 0), ``qfrc_passive`` and ``ten_J`` (mju_sparse2dense).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = REPO / "assets" / "examples"
FIXTURES = REPO / "tests" / "fixtures" / "menagerie"
AERO_SPEC = EXAMPLES / "tetheria_aero_hand.toml"
AERO_XML = FIXTURES / "tetheria_aero_hand_open" / "right_hand.xml"
SHADOW_MJCF_SPEC = EXAMPLES / "menagerie_shadow_mjcf.toml"
SHADOW_XML = FIXTURES / "shadow_hand" / "right_hand.xml"
_EQ = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)


def require(xml: Path):
  """Skip the calling test when a third-party fixture (a link into ../shared) is absent."""
  import pytest
  if not Path(xml).is_file():
    pytest.skip(f"MJCF fixture {xml} not found (../shared is absent)")


@dataclass
class Dep:
  """``q[pos] = ref + sum_i coef[i] (q[src] - src_ref)^i`` (positions within the finger)."""
  pos: int
  src: int
  coef: np.ndarray
  ref: float
  src_ref: float
  eq: int


@dataclass
class FingerModel:
  name: str
  jids: np.ndarray
  qadr: np.ndarray
  dof: np.ndarray
  lo: np.ndarray
  hi: np.ndarray
  site: int = -1
  body: int = -1
  offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
  free: tuple = ()
  deps: tuple = ()
  actuators: tuple = ()
  signs: tuple = ()

  @property
  def m(self):
    return len(self.jids)

  @property
  def k(self):
    return len(self.free)


def read_spec(path: Path) -> dict:
  return tomllib.loads(Path(path).read_text(encoding="utf-8"))


def hand_frame(m, spec: dict):
  """(R, o) of the spec's [frame] (x_world = R x_hand + o), from the body's pose at qpos0."""
  fr = spec.get("frame", {})
  rot = np.asarray(fr.get("rotation", np.eye(3)), np.float64)
  org = np.asarray(fr.get("origin", np.zeros(3)), np.float64)
  if "body" not in fr:
    return rot, org
  d = mujoco.MjData(m)
  mujoco.mj_kinematics(m, d)
  b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, fr["body"])
  assert b >= 0
  rb = d.xmat[b].reshape(3, 3)
  return rb @ rot, rb @ org + d.xpos[b]


def dense_moments(m, d) -> np.ndarray:
  """MuJoCo's actuator moment arms (nu, nv), densified."""
  out = np.zeros((m.nu, m.nv))
  mujoco.mju_sparse2dense(out, d.actuator_moment, d.moment_rownnz, d.moment_rowadr,
                          d.moment_colind)
  return out


def dense_ten_j(m, d) -> np.ndarray:
  out = np.zeros((m.ntendon, m.nv))
  mujoco.mju_sparse2dense(out, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
  return out


def finger_models(m, spec: dict) -> dict[str, FingerModel]:
  """Every finger of the spec, with its couplings and inputs read from the compiled model."""
  out = {}
  d = mujoco.MjData(m)
  for name, t in spec["fingers"].items():
    jids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in t["joints"]])
    assert (jids >= 0).all(), t["joints"]
    pos = {int(j): i for i, j in enumerate(jids)}
    fm = FingerModel(name, jids, m.jnt_qposadr[jids].copy(), m.jnt_dofadr[jids].copy(),
                     m.jnt_range[jids, 0].copy(), m.jnt_range[jids, 1].copy())
    tip = t["tip"]
    if "site" in tip:
      fm.site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tip["site"])
      assert fm.site >= 0
    else:
      fm.body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tip["body"])
      fm.offset = np.asarray(tip.get("offset", [0, 0, 0]), np.float64)
    deps = []
    for e in range(m.neq):
      if m.eq_type[e] != int(mujoco.mjtEq.mjEQ_JOINT) or not m.eq_active0[e]:
        continue
      j1, j2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
      if j1 not in pos:
        continue
      assert j2 in pos, "the oracle handles couplings within one finger"
      deps.append(Dep(pos[j1], pos[j2], np.array(m.eq_data[e, :5], np.float64),
                      float(m.qpos0[m.jnt_qposadr[j1]]), float(m.qpos0[m.jnt_qposadr[j2]]), e))
    assert len({x.pos for x in deps}) == len(deps)
    assert not {x.src for x in deps} & {x.pos for x in deps}, "chained couplings: not needed here"
    fm.deps = tuple(deps)
    fm.free = tuple(i for i in range(len(jids)) if i not in {x.pos for x in deps})
    # inputs: actuators with a moment arm on the finger at mid-range and at two other probes
    hits = np.zeros(m.nu, bool)
    for frac in (0.5, 0.25, 0.75):
      u = fm.lo[list(fm.free)] + frac * (fm.hi - fm.lo)[list(fm.free)]
      d.qpos[:] = m.qpos0
      d.qpos[fm.qadr] = expand(fm, u[None])[0]
      mujoco.mj_forward(m, d)
      hits |= np.any(dense_moments(m, d)[:, fm.dof] != 0.0, axis=1)
    fm.actuators = tuple(int(a) for a in np.flatnonzero(hits))
    fm.signs = tuple(-1.0 if m.actuator_trntype[a] == _TRN_TENDON else 1.0 for a in fm.actuators)
    assert all(m.actuator_trntype[a] in (_TRN_TENDON, _TRN_JOINT) for a in fm.actuators)
    out[name] = fm
  return out


def expand(fm: FingerModel, u: np.ndarray) -> np.ndarray:
  """q(u) (N, m) of independent coordinates u (N, k), by the equalities' polynomials."""
  u = np.asarray(u, np.float64)
  q = np.zeros((len(u), fm.m))
  q[:, list(fm.free)] = u
  for x in fm.deps:
    t = q[:, x.src] - x.src_ref
    q[:, x.pos] = x.ref + sum(c * t ** i for i, c in enumerate(x.coef))
  return q


def s_matrix(fm: FingerModel, q: np.ndarray) -> np.ndarray:
  """S = dq/du (m, k) at the full configuration q (m,), from the polynomials' derivatives."""
  s = np.zeros((fm.m, fm.k))
  for col, p in enumerate(fm.free):
    s[p, col] = 1.0
  for x in fm.deps:
    t = q[x.src] - x.src_ref
    slope = sum(i * c * t ** (i - 1) for i, c in enumerate(x.coef) if i >= 1)
    s[x.pos] = slope * s[x.src]
  return s


def sample(rng, fm: FingerModel, n: int):
  """n configurations: u uniform in the free joints' MJCF ranges (rows 0, 1 at the lower and upper
  limits), q = q(u); rows whose dependent joints leave their ranges are dropped (returned mask)."""
  lo, hi = fm.lo[list(fm.free)], fm.hi[list(fm.free)]
  u = lo + rng.uniform(size=(n, fm.k)) * (hi - lo)
  u[0], u[1] = lo, hi
  q = expand(fm, u)
  legal = np.all((q >= fm.lo) & (q <= fm.hi), axis=1)
  return u, q, legal


def evaluate(m, fingers: dict[str, FingerModel], qs: dict[str, np.ndarray], rot, org,
             with_eq: bool = False) -> dict[str, dict[str, np.ndarray]]:
  """The C API quantities of every finger at N configurations (all fingers set at once).

  Full joint coordinates (m of the finger): ``jac_full`` (3, m), ``mass_full``, ``bias_full``
  (qfrc_bias), ``passive_full``, ``c_full`` (m, n) from actuator_moment; in u (via the oracle's S):
  ``tip``, ``jac`` = J S, ``mass`` = S^T M S, ``gravity`` = S^T qfrc_bias, ``passive`` =
  S^T qfrc_passive, ``coupling`` = S^T C, ``s`` itself and ``margin`` (N,): :func:`wrap_margin` of
  each configuration (the same for every finger); with ``with_eq`` also ``eq_jac``
  (m - k, m): MuJoCo's efc_J rows of the finger's equalities, and ``kkt`` (m, m): the upper-left
  block of ``[[M, A^T], [A, 0]]^{-1}`` (qdd = kkt tau for the constrained finger at qvel = 0).
  """
  assert not mujoco.mj_isSparse(m), "dense efc_J expected"
  d = mujoco.MjData(m)
  n = len(next(iter(qs.values())))
  out = {}
  for f, fm in fingers.items():
    ni = len(fm.actuators)
    o = dict(tip=np.zeros((n, 3)), jac=np.zeros((n, 3, fm.k)), mass=np.zeros((n, fm.k, fm.k)),
             gravity=np.zeros((n, fm.k)), passive=np.zeros((n, fm.k)),
             coupling=np.zeros((n, fm.k, ni)), s=np.zeros((n, fm.m, fm.k)),
             jac_full=np.zeros((n, 3, fm.m)), mass_full=np.zeros((n, fm.m, fm.m)),
             bias_full=np.zeros((n, fm.m)), passive_full=np.zeros((n, fm.m)),
             c_full=np.zeros((n, fm.m, ni)), ten_j=np.zeros((n, m.ntendon, fm.m)))
    if with_eq:
      o["eq_jac"] = np.zeros((n, fm.m - fm.k, fm.m))
      o["kkt"] = np.zeros((n, fm.m, fm.m))
    out[f] = o
  full = np.zeros((m.nv, m.nv))
  jacp = np.zeros((3, m.nv))
  margin = np.zeros(n)
  for i in range(n):
    d.qpos[:] = m.qpos0
    for f, fm in fingers.items():
      d.qpos[fm.qadr] = qs[f][i]
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    margin[i] = wrap_margin(m, d)
    mujoco.mj_fullM(m, d, full)
    moments = dense_moments(m, d)
    ten_j = dense_ten_j(m, d)
    efc_j = d.efc_J.reshape(d.nefc, m.nv) if with_eq else None
    for f, fm in fingers.items():
      if fm.site >= 0:
        x = d.site_xpos[fm.site].copy()
        mujoco.mj_jacSite(m, d, jacp, None, fm.site)
      else:
        x = d.xpos[fm.body] + d.xmat[fm.body].reshape(3, 3) @ fm.offset
        mujoco.mj_jac(m, d, jacp, None, x, fm.body)
      dof = fm.dof
      s = s_matrix(fm, np.asarray(qs[f][i], np.float64))
      jw = rot.T @ jacp[:, dof]
      mm = full[np.ix_(dof, dof)]
      c = np.stack([sg * moments[a, dof] for a, sg in zip(fm.actuators, fm.signs)], axis=1)
      o = out[f]
      o["tip"][i] = rot.T @ (x - org)
      o["jac_full"][i], o["mass_full"][i], o["c_full"][i] = jw, mm, c
      o["bias_full"][i], o["passive_full"][i] = d.qfrc_bias[dof], d.qfrc_passive[dof]
      o["ten_j"][i] = ten_j[:, dof]
      o["s"][i] = s
      o["jac"][i], o["mass"][i] = jw @ s, s.T @ mm @ s
      o["gravity"][i], o["passive"][i] = s.T @ d.qfrc_bias[dof], s.T @ d.qfrc_passive[dof]
      o["coupling"][i] = s.T @ c
      if with_eq:
        rows = [r for r in range(d.nefc) if d.efc_type[r] == _EQ
                and d.efc_id[r] in {x.eq for x in fm.deps}]
        a = efc_j[rows][:, dof]
        o["eq_jac"][i] = a
        kkt = np.block([[mm, a.T], [a, np.zeros((len(rows), len(rows)))]])
        o["kkt"][i] = np.linalg.inv(kkt)[:fm.m, :fm.m]
  for o in out.values():
    o["margin"] = margin
  return out


def wrap_margin(m, d) -> float:
  """How far (m) the cylinder wraps are from a wrap/no-wrap transition, from the C API's positions:
  the smallest | distance from the cylinder's axis - r | of a site that moves relative to the
  cylinder (inside: no wrap) and of the straight site-site segment's closest point, where that is
  inside the segment (clear of the cylinder: no wrap). Wraps whose sites are all on the cylinder's
  body are the same at every configuration and are not counted."""
  out = np.inf
  for w in np.flatnonzero(m.wrap_type == int(mujoco.mjtWrap.mjWRAP_CYLINDER)):
    s0, g, s1 = m.wrap_objid[w - 1], m.wrap_objid[w], m.wrap_objid[w + 1]
    moving = [m.site_bodyid[s] != m.geom_bodyid[g] for s in (s0, s1)]
    if not any(moving):
      continue
    rot, c, r = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g, 0]
    a, b = (rot.T @ (d.site_xpos[s0] - c))[:2], (rot.T @ (d.site_xpos[s1] - c))[:2]
    for p, mv in zip((a, b), moving):
      if mv:
        out = min(out, abs(np.linalg.norm(p) - r))
    h = -np.dot(b - a, a) / max(np.dot(b - a, b - a), 1e-30)
    if 0.0 < h < 1.0:
      out = min(out, abs(np.linalg.norm(a + h * (b - a)) - r))
  return out


def rel_err(a, b) -> float:
  """max|a - b| / max|b| over a whole (N, ...) array (one finger, one field)."""
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  assert a.shape == b.shape, (a.shape, b.shape)
  return float(np.abs(a - b).max() / np.abs(b).max())
