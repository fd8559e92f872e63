"""MJCF tendon hands: ftm_jax's per-finger kinematics in independent coordinates (MJX) equal MuJoCo's
C API, at 1,000 random configurations per finger, in float64 and float32.

Hands: the Tetheria Aero Hand (assets/examples/tetheria_aero_hand.toml: spatial tendons with
cylinder wrapping, tendon springs, joint equalities pip = dip and thumb mcp = ip) and the Menagerie
Shadow Hand driven by its own actuators (assets/examples/menagerie_shadow_mjcf.toml: fixed tendon
J0 = J1 + J2 per finger, joint actuators, no equality, no springs).

Oracle (tests/hand/tendon_oracle.py, MuJoCo C API only, float64, the MJCF compiled by MuJoCo from
the fixture file): qpos = qpos0 with every finger's joints set, qvel = 0, mj_forward. The finger's
independent coordinates u are its joints that no joint equality makes dependent; q = q(u) and
S = dq/du come from the equality's polycoef (``eq_data``) and ``qpos0``; S is checked against
MuJoCo's own equality constraint Jacobian (efc_J rows: A S = 0). The inputs are the actuators with
a moment arm on the finger (MuJoCo's ``actuator_moment``); C's column is ``-actuator_moment`` for a
tendon (f >= 0 pulls) and ``+actuator_moment`` for a joint actuator. Then

  coupling = S^T C            passive = S^T qfrc_passive     gravity = S^T qfrc_bias (qvel = 0)
  jac = R^T J_world S         mass = S^T M S                  tip = R^T (x_world - o)

with J_world from mj_jacSite / mj_jac, M from mj_fullM, ``ten_J`` densified by mju_sparse2dense
(``coupling`` is also checked against ``-gear ten_J^T`` directly), and the hand frame (R, o) computed
from the spec's [frame] here.

Sampling: u uniform in the free joints' MJCF ranges (rows 0 and 1 at the lower and upper limits),
q = q(u). Configurations whose dependent joints would leave their ranges are skipped (none do on
these hands: pip = dip and mcp = ip have equal ranges; the test asserts it). All fingers are set at
once per configuration; the ftm_jax side is one ``jax.vmap`` of
``compiled_kinematics(hand, all fingers, gravity=True)`` per hand and float type, given the full q.
float32 runs in a subprocess (JAX_ENABLE_X64=0) in parallel with float64 in this process; the oracle
is evaluated at exactly the (float32-rounded) q ftm_jax saw.

Relative error: ``max|a - b| / max|b|`` over one finger's whole (1000, ...) array of a field; for
``coupling`` per input column of C (a joint actuator's column of ones would otherwise hide the
tendon columns, of ~0.01 m). Tolerance 1e-10 (float64), 1e-5 (float32); float32 coupling and
passive are compared away from wrap transitions (:data:`TANGENCY`) and bounded apart near them.

Measured (seed 17, 2-core CPU host, jax/mujoco of .venv; rigid-body terms by ftm_jax.hand.rigid,
tendons, ten_J and springs by ftm_jax.hand.tendons on the same poses):
  float64 (max over fingers): tip 1.0e-15, jac 1.6e-15, mass 2.8e-16, gravity 1.5e-15,
          coupling 5.9e-15 (Aero), 0 (Shadow: constant moment arms), passive 2.7e-14 (Aero; the
          Shadow has no spring: 0 on both sides).
  float32: tip 7.9e-7, jac 6.6e-7, mass 6.0e-7, gravity 6.2e-7, coupling 2.4e-6 (Aero, 2.2e-4
          within 5 um of a wrap transition); passive (Aero) 8.0e-6 (index; thumb 3.4e-6), where
          MJX's own float32 ``mjx.passive`` at the same q is 5.6e-6 .. 1.2e-5 off
          (test_float32_passive_error_is_mjx_own).
Runtime: ~80 s on a 2-core host, most of it compiling (2 hands x 2 float types; float32 in the
subprocess runs beside float64 here, with MJX's own passive program); the 1,000 configurations
themselves take < 1 s in ftm_jax and ~2 s in the C API oracle (both hands, both float types), so
N is not what costs time.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import tendon_oracle as T

N = 1000
SEED = 17
RTOL = {"float32": 1e-5, "float64": 1e-10}
HANDS = {"aero": (T.AERO_SPEC, T.AERO_XML), "shadow_mjcf": (T.SHADOW_MJCF_SPEC, T.SHADOW_XML)}
FIELDS = ("tip", "jac", "mass", "gravity", "coupling", "passive")
DTYPES = ("float32", "float64")

# float32 side, in a subprocess: argv = out_dir, then (hand key, spec path) pairs; configurations
# are read from out_dir/<hand>.q.npz, results written to out_dir/<hand>.npz.
_SCRIPT = """
import sys, warnings
from pathlib import Path
import numpy as np
import jax, jax.numpy as jnp
from ftm_jax.hand.model import load_hand
from ftm_jax.hand.kinematics import compiled_kinematics
assert not jax.config.jax_enable_x64
out = Path(sys.argv[1])
args = sys.argv[2:]
for key, spec in zip(args[::2], args[1::2]):
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    hand = load_hand(spec)
  names = tuple(hand.fingers)
  with np.load(out / (key + ".q.npz")) as z:
    qs = tuple(jnp.asarray(z[n], jnp.float32) for n in names)
  res = jax.vmap(compiled_kinematics(hand, names, gravity=True), in_axes=(None, 0))(
      hand.mjx_model, qs)
  arrays = {}
  for n, r in zip(names, res):
    for f in r._fields:
      v = getattr(r, f)
      if v is not None:
        arrays[n + "/" + f] = np.asarray(v)
  if key == "aero":  # MJX's own float32 qfrc_passive at the same configurations
    from mujoco import mjx
    mx = hand.mjx_model
    qpos = np.tile(hand.qpos0, (len(qs[0]), 1))
    for n, q in zip(names, qs):
      qpos[:, np.asarray(hand.finger(n).chain.qpos_adr)] = np.asarray(q)

    def one(qpos):
      d = mjx.make_data(mx).replace(qpos=qpos)
      d = mjx.tendon(mx, mjx.com_pos(mx, mjx.kinematics(mx, d)))
      return mjx.passive(mx, d).qfrc_passive
    arrays["raw_passive"] = np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(qpos, jnp.float32)))
  np.savez(out / (key + ".tmp.npz"), **arrays)
  (out / (key + ".tmp.npz")).rename(out / (key + ".npz"))
"""


def _ftm(hand, qs: dict[str, np.ndarray], dtype) -> dict[str, dict]:
  from ftm_jax.hand.kinematics import compiled_kinematics
  names = tuple(hand.fingers)
  fn = compiled_kinematics(hand, names, gravity=True)
  res = jax.vmap(fn, in_axes=(None, 0))(hand.mjx_model,
                                       tuple(jnp.asarray(qs[n], dtype) for n in names))
  return {n: {f: (None if getattr(r, f) is None else np.asarray(getattr(r, f)))
              for f in r._fields} for n, r in zip(names, res)}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
  """``{(hand, dtype): (fingers, ftm, ref, q)}`` for both hands and float types."""
  for _, xml in HANDS.values():
    T.require(xml)
  import warnings

  from ftm_jax.hand.model import load_hand
  rng = np.random.default_rng(SEED)
  out_dir = tmp_path_factory.mktemp("tendon_f32")
  setup = {}
  for key, (spec_path, xml) in HANDS.items():
    m = mujoco.MjModel.from_xml_path(str(xml))
    spec = T.read_spec(spec_path)
    fingers = T.finger_models(m, spec)
    q64, skipped = {}, {}
    for f, fm in fingers.items():
      _, q, legal = T.sample(rng, fm, N)
      q64[f], skipped[f] = q[legal], int((~legal).sum())
    q32 = {f: q.astype(np.float32).astype(np.float64) for f, q in q64.items()}
    np.savez(out_dir / f"{key}.q.npz", **q32)
    setup[key] = (m, spec, fingers, q64, q32, skipped)
  env = {**os.environ, "JAX_ENABLE_X64": "0", "JAX_PLATFORMS": "cpu",
         "PYTHONPATH": str(T.REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""),
         "PYTHONWARNINGS": "ignore"}
  args = [a for key, (spec_path, _) in HANDS.items() for a in (key, str(spec_path))]
  log = open(out_dir / "worker.log", "w+b")
  proc = subprocess.Popen([sys.executable, "-c", _SCRIPT, str(out_dir), *args], cwd=T.REPO,
                          env=env, stdout=log, stderr=subprocess.STDOUT)
  try:
    out = {}
    with jax.enable_x64(True), warnings.catch_warnings():
      warnings.simplefilter("ignore")
      for key, (spec_path, _) in HANDS.items():
        m, spec, fingers, q64, q32, skipped = setup[key]
        hand = load_hand(spec_path)
        rot, org = T.hand_frame(m, spec)
        ref = T.evaluate(m, fingers, q64, rot, org, with_eq=True)
        out[key, "float64"] = dict(fingers=fingers, hand=hand, q=q64, ref=ref, skipped=skipped,
                                   ftm=_ftm(hand, q64, jnp.float64), m=m)
        out[key, "float32"] = dict(fingers=fingers, hand=hand, q=q32, skipped=skipped,
                                   ref=T.evaluate(m, fingers, q32, rot, org), m=m)
    proc.wait(timeout=900)
    for key in HANDS:
      path = out_dir / f"{key}.npz"
      if not path.is_file():
        log.seek(0)
        raise AssertionError(f"float32 subprocess failed (rc {proc.returncode}):\n"
                             + log.read().decode(errors="replace")[-4000:])
      with np.load(path) as z:
        ftm = {}
        for f in out[key, "float32"]["fingers"]:
          ftm[f] = {name: (z[f"{f}/{name}"] if f"{f}/{name}" in z else None)
                    for name in ("tip", "jac", "mass", "gravity", "coupling", "passive")}
        out[key, "float32"]["ftm"] = ftm
        if "raw_passive" in z:
          out[key, "float32"]["raw_passive"] = z["raw_passive"]
  finally:
    if proc.poll() is None:
      proc.kill()
      proc.wait()
    log.close()
  return out


#: float32 coupling and passive torques are held to 1e-5 away from wrap/no-wrap transitions: more
#: than this distance (m) from one (:func:`tendon_oracle.wrap_margin`; 5.5 % of these 1,000
#: configurations are closer). Nearer, a cylinder's moment arm is ill-conditioned in float32: the
#: rounding of the geom-frame coordinates (~2e-8 m) moves the tangent points by a fraction of the
#: um-sized margin (and can decide whether the cylinder wraps at all): 2.2e-4 relative measured, at
#: 2.7 um; :func:`test_float32_near_tangency_bounded` bounds those configurations apart.
TANGENCY = 5e-6
NEAR_TANGENCY_RTOL = 5e-4


def _kept(r, f, field, near: bool = False) -> np.ndarray:
  """Which configurations a field is compared at: in float32, coupling and passive only those away
  from tangency (``near``: only those near it); otherwise all."""
  margin = r["ref"][f]["margin"]
  if r["ftm"][f][field].dtype == np.float32 and field in ("coupling", "passive"):
    keep = margin > TANGENCY
    assert keep.sum() >= 0.9 * len(keep), (f, int((~keep).sum()))
    return ~keep if near else keep
  return np.zeros(len(margin), bool) if near else np.ones(len(margin), bool)


def _err(r, f, field, near: bool = False) -> float:
  """max|a - b| over the compared configurations / max|b| over all (per input column for C)."""
  keep = _kept(r, f, field, near)
  a, b = r["ftm"][f][field], r["ref"][f][field]
  if not keep.any():
    return 0.0
  rel = lambda x, y: T.rel_err(x, y) * np.abs(y[keep]).max() / np.abs(y).max()
  if field == "coupling":  # per input column
    return max(rel(a[keep][..., j], b[..., j]) if False else
               float(np.abs(a[keep][..., j] - b[keep][..., j]).max() / np.abs(b[..., j]).max())
               for j in range(b.shape[-1]))
  return float(np.abs(a[keep] - b[keep]).max() / np.abs(b).max())


@pytest.mark.parametrize("hand", list(HANDS))
def test_configurations_inputs_and_coupling_basis(results, hand):
  """The configurations are 1,000 per finger within every real joint's range, none skipped; the
  oracle's S spans the null space of MuJoCo's own equality Jacobian (A S = 0, S has the identity on
  the free joints); ftm_jax found the same free joints, dependent joints and inputs (by name) as
  the oracle read from the MJCF, and its q(u) is the oracle's."""
  r = results[hand, "float64"]
  expected_dep = {"aero": {"index": 1, "middle": 1, "ring": 1, "little": 1, "thumb": 1},
                  "shadow_mjcf": {}}[hand]
  m = r["m"]
  for f, fm in r["fingers"].items():
    q = r["q"][f]
    assert r["skipped"][f] == 0 and q.shape == (N, fm.m), f
    assert ((q >= fm.lo) & (q <= fm.hi)).all(), f
    assert len(np.unique(q, axis=0)) == N, f
    assert len(fm.deps) == expected_dep.get(f, 0), f
    a, s = r["ref"][f]["eq_jac"], r["ref"][f]["s"]
    assert a.shape == (N, len(fm.deps), fm.m)
    if fm.deps:  # MuJoCo's constraint Jacobian annihilates the oracle's S
      assert np.abs(np.einsum("nij,njk->nik", a, s)).max() <= 1e-12, f
    np.testing.assert_array_equal(s[:, list(fm.free)], np.broadcast_to(np.eye(fm.k), (N, fm.k, fm.k)))
    finger = r["hand"].finger(f)
    chain = finger.chain
    assert tuple(finger.joint_names) == tuple(m.joint(j).name for j in fm.jids)
    assert [i.name for i in chain.inputs] == [m.actuator(a).name for a in fm.actuators], f
    if fm.deps:
      assert tuple(chain.coupling.free) == fm.free, f
      u = q[:, list(fm.free)]
      with jax.enable_x64(True):
        qu = np.asarray(jax.vmap(chain.expand)(jnp.asarray(u)))
      np.testing.assert_allclose(qu, q, rtol=0, atol=1e-15)
    else:
      assert chain.coupling is None, f


@pytest.mark.parametrize("hand", list(HANDS))
def test_oracle_coupling_is_minus_gear_ten_j(results, hand):
  """Oracle self-check: MuJoCo's actuator moment arms equal gear * ten_J for tendon actuators, so
  the oracle's C is the documented ``-gear ten_J^T`` (tendons) / ``gear e_j`` (joints)."""
  r = results[hand, "float64"]
  m = r["m"]
  for f, fm in r["fingers"].items():
    c = r["ref"][f]["c_full"]
    for col, a in enumerate(fm.actuators):
      gear = m.actuator_gear[a, 0]
      if m.actuator_trntype[a] == int(mujoco.mjtTrn.mjTRN_TENDON):
        want = -gear * r["ref"][f]["ten_j"][:, m.actuator_trnid[a, 0]]
      else:
        want = np.zeros((N, fm.m))
        want[:, list(fm.jids).index(m.actuator_trnid[a, 0])] = gear
      np.testing.assert_allclose(c[:, :, col], want, rtol=0, atol=1e-15)


CASES = [pytest.param(h, dt, f, id=f"{h}-{dt}-{f}") for h in HANDS for dt in DTYPES for f in FIELDS]


@pytest.mark.parametrize("hand,dtype,field", CASES)
def test_matches_mujoco_c_api(results, hand, dtype, field):
  """Every field of every finger: relative error <= 1e-10 (float64) / 1e-5 (float32)."""
  r = results[hand, dtype]
  worst = {}
  for f in r["fingers"]:
    got, ref = r["ftm"][f][field], r["ref"][f][field]
    if field == "passive" and hand == "shadow_mjcf":
      # no spring in the model: MuJoCo's passive torque is exactly 0 and ftm_jax adds none
      assert np.all(ref == 0.0) and got is None, f
      continue
    assert got is not None and got.dtype == np.dtype(dtype), (f, field)
    assert np.abs(ref).max() > 1e-4, (f, field)  # the oracle is not degenerate
    worst[f] = _err(r, f, field)
  print(f"[{hand}/{dtype}/{field}] max relative error {max(worst.values(), default=0.0):.2e}")
  assert not worst or max(worst.values()) <= RTOL[dtype], worst


@pytest.mark.parametrize("field", ["coupling", "passive"])
def test_float32_near_tangency_bounded(results, field):
  """The float32 Aero configurations within :data:`TANGENCY` of a wrap transition (left out of
  :func:`test_matches_mujoco_c_api`): relative error <= 5e-4, finger by finger."""
  r = results["aero", "float32"]
  assert any(_kept(r, f, field, near=True).any() for f in r["fingers"])  # not vacuous
  worst = {f: _err(r, f, field, near=True) for f in r["fingers"]}
  print(f"[aero/float32/{field}/near tangency] max relative error {max(worst.values()):.2e}")
  assert max(worst.values()) <= NEAR_TANGENCY_RTOL, worst


def test_float32_passive_error_is_mjx_own(results):
  """The Aero float32 passive error against MJX's own: a direct float32 ``mjx.passive`` at the
  same q (computed in the float32 subprocess, mapped by the oracle's S), over the same
  configurations (not near tangency, :data:`TANGENCY`), differs from the C API by
  more than 1e-5 relative (the spring forces k (L - L0), k up to 4000 N/m, amplify the rounding of
  the tendon lengths), and ftm_jax's float32 passive (:mod:`ftm_jax.hand.tendons`, not MJX's) is
  within 1.5x that error of the C API, finger by finger."""
  r = results["aero", "float32"]
  raw = r["raw_passive"].astype(np.float64)
  mjx_err = {}
  for f, fm in r["fingers"].items():
    direct = np.einsum("nmk,nm->nk", r["ref"][f]["s"], raw[:, fm.dof])
    keep = _kept(r, f, "passive")  # the configurations ftm_jax's error is taken over
    mjx_err[f] = T.rel_err(direct[keep], r["ref"][f]["passive"][keep])
    print(f"[aero/float32/passive/{f}] ftm_jax {_err(r, f, 'passive'):.2e}, "
          f"MJX's own {mjx_err[f]:.2e}")
    assert _err(r, f, "passive") <= 1.5 * mjx_err[f] + 1e-6, (f, _err(r, f, "passive"), mjx_err[f])
  assert max(mjx_err.values()) > RTOL["float32"], mjx_err
