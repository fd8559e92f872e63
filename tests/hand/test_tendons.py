"""ftm_jax.hand.tendons and ftm_jax.hand.wrapping: tendon lengths, moment arms and spring torques of
chosen tendons on chosen dofs, against MuJoCo's C API and MJX.

Oracles:
* MuJoCo's C API (float64): ``ten_length``, ``ten_J`` (densified by ``mju_sparse2dense``) and
  ``qfrc_passive`` at ``qvel = 0`` after ``mj_forward``, at 300 random configurations of the
  Tetheria Aero Hand (20 spatial tendons: 68 sites, 42 cylinder wraps, 26 with side sites; tendon
  springs) in float64 (1e-10 relative) and float32 (1e-5 relative), float32 leaving out the
  configurations (5 of 300) where a wrap is within 2 um of tangency, which float32 rounding
  decides.
* MJX's own ``wrap`` (``mujoco.mjx._src.support.wrap``) on 4,000 random spheres and cylinders with and
  without side sites (float64, 1e-12): an implementation of MuJoCo's wrapping written apart from this
  one.
* MJX's ``tendon`` + ``passive`` path, which ``kinematics`` falls back on where ``supported`` fails:
  both paths give the same fingers' C(q) and springs.
* MuJoCo's C API ``qfrc_passive`` of a two-hinge model with joint springs and no tendon: the spring
  torque of an empty tendon selection.
Invariants: a sphere wrap whose plane is the cylinder's cross-section equals the cylinder wrap; a
wrapped path is never shorter than the straight segment; rows and columns of a selection equal the
full result's; ``touching`` holds every tendon with a moment on the dofs.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import tendon_oracle as T_oracle
from ftm_jax.hand import kinematics, rigid, tendons, wrapping

N = 300


def _load_aero():
  from ftm_jax.hand.model import load_hand
  T_oracle.require(T_oracle.AERO_XML)
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    return load_hand(str(T_oracle.AERO_SPEC))


def _c_api(m, qs):
  d = mujoco.MjData(m)
  out = {"length": [], "moment": [], "passive": [], "margin": []}
  for q in qs:
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    j = np.zeros((m.ntendon, m.nv))
    mujoco.mju_sparse2dense(j, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
    out["length"].append(d.ten_length.copy())
    out["moment"].append(j)
    out["passive"].append(d.qfrc_passive.copy())
    out["margin"].append(T_oracle.wrap_margin(m, d))
  return {k: np.asarray(v) for k, v in out.items()}


def _ours(mx, qs, tens, dofs, dtype):
  mjx = kinematics.mjx_import.mjx()

  def one(q):
    d = mjx.com_pos(mx, mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=q)))
    st = tendons.tendon_state(mx, tendons.frames_from_data(mx, d), q, tens, dofs)
    return st.length, st.moment, tendons.spring_torque(mx, q, st, tens, dofs)
  res = jax.jit(jax.vmap(one))(jnp.asarray(qs, dtype))
  return {k: np.asarray(v, np.float64) for k, v in zip(("length", "moment", "passive"), res)}


def _rel(a, b):
  return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_aero_tendons_equal_mujoco_c_api(dtype):
  with jax.enable_x64(dtype == "float64"):
    hand = _load_aero()
    m, mx = hand.mj_model, hand.mjx_model
    assert tendons.supported(mx, np.arange(m.nv)) is None
    rng = np.random.default_rng(5)
    qs = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1], (N, m.nq))
    qs = qs.astype(dtype).astype(np.float64)  # the oracle at exactly the q ftm_jax sees
    ours = _ours(mx, qs, tuple(range(m.ntendon)), np.arange(m.nv), dtype)
  ref = _c_api(m, qs)
  tol = 1e-10 if dtype == "float64" else 1e-5
  keep = np.ones(N, bool)
  if dtype == "float32":
    # within 2 um of tangency (a moving site or the straight segment that close to the cylinder's
    # surface) float32 rounding decides the wrap: e.g. whether the two tangent segments of a path
    # with a um-long arc cross, which makes it unwrapped; the moment arms of the two outcomes
    # differ by up to ~1e-4 relative (1.1e-4 at one of these 300 configurations). Those
    # configurations are left out of the float32 comparison (float64 takes every one).
    keep = ref["margin"] > 2e-6
    assert keep.sum() >= 0.97 * N, int((~keep).sum())
  for k in ("length", "moment", "passive"):
    assert _rel(ours[k][keep], ref[k][keep]) <= tol, (k, _rel(ours[k][keep], ref[k][keep]))
  # the configurations exercise both wrapped and unwrapped cylinders
  paths = tendons._paths(mx, tuple(range(m.ntendon)))
  assert len(paths.wraps) == 42 and int((paths.wraps[:, 3] >= 0).sum()) == 26


def test_selection_is_the_full_results_block_and_touching_is_complete(x64):
  hand = _load_aero()
  m, mx = hand.mj_model, hand.mjx_model
  rng = np.random.default_rng(6)
  qs = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1], (40, m.nq))
  full = _ours(mx, qs, tuple(range(m.ntendon)), np.arange(m.nv), "float64")
  dofs = np.asarray(hand.finger("thumb").chain.dof_adr)
  tens = tendons.touching(mx, dofs)
  part = _ours(mx, qs, tens, dofs, "float64")
  np.testing.assert_allclose(part["length"], full["length"][:, list(tens)], rtol=0, atol=1e-15)
  np.testing.assert_allclose(part["moment"], full["moment"][:, list(tens)][:, :, dofs], rtol=0,
                             atol=1e-15)
  # every tendon with a moment on the thumb's dofs (C API) is among those touching them
  ref = _c_api(m, qs)["moment"][:, :, dofs]
  moving = {int(t) for t in np.flatnonzero(np.abs(ref).max(axis=(0, 2)) > 0)}
  assert moving <= set(tens) and moving
  # ... so the spring torque on them from the selection is MuJoCo's qfrc_passive
  np.testing.assert_allclose(part["passive"], _c_api(m, qs)["passive"][:, dofs], rtol=0,
                             atol=1e-10 * np.abs(full["passive"]).max())
  # the thumb's springs are the touching tendons with stiffness: th_spring0, th_spring1
  chain = hand.finger("thumb").chain
  assert chain.springs == tuple(t for t in tens if m.tendon_stiffness[t] != 0)
  assert [m.tendon(t).name for t in chain.springs] == ["th_spring0", "th_spring1"]
  sel, _ = kinematics.tendon_selection(hand.chains(("thumb",)))
  spring_only = _ours(mx, qs, chain.springs, dofs, "float64")
  np.testing.assert_allclose(spring_only["passive"], part["passive"], rtol=0,
                             atol=1e-12 * np.abs(part["passive"]).max())
  assert set(sel) == set(chain.springs) | {i.index for i in chain.inputs if i.kind == "tendon"}


def test_fast_path_equals_mjx_tendon_and_passive(monkeypatch, x64):
  hand = _load_aero()
  names = tuple(hand.fingers)
  chains = hand.chains(names)
  rng = np.random.default_rng(7)
  qs = tuple(jnp.asarray(rng.uniform(hand.finger(n).q_min, hand.finger(n).q_max,
                                     (30, hand.finger(n).num_joints))) for n in names)

  def run():
    fn = jax.jit(jax.vmap(lambda mx, q: kinematics.chain_kinematics(mx, hand.frame, chains, q),
                          in_axes=(None, 0)))
    return fn(hand.mjx_model, qs)
  fast = run()
  monkeypatch.setattr(tendons, "supported", lambda mx, dofs: "forced off by the test")
  slow = run()
  for f, a, b in zip(names, fast, slow):
    for field in ("coupling", "passive", "jac", "mass"):
      x, y = np.asarray(getattr(a, field)), np.asarray(getattr(b, field))
      assert np.abs(x - y).max() <= 1e-12 * max(np.abs(y).max(), 1e-12), (f, field)


def test_supported_names_what_it_cannot_compute():
  xml = """<mujoco><worldbody><body name="a" gravcomp="1"><joint name="j" type="hinge"/>
    <geom size=".01" mass="1"/><site name="s0"/><site name="s1" pos="0 .1 0"/></body>
    </worldbody><tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial></tendon>
    </mujoco>"""
  mjx = kinematics.mjx_import.mjx()
  m = mujoco.MjModel.from_xml_string(xml)
  assert "gravity compensation" in tendons.supported(mjx.put_model(m), [0])
  m = mujoco.MjModel.from_xml_string(xml.replace(' gravcomp="1"', "").replace(
      'type="hinge"', 'type="ball"'))
  assert "hinge or slide" in tendons.supported(mjx.put_model(m), [0])
  m = mujoco.MjModel.from_xml_string(xml.replace(' gravcomp="1"', ""))
  assert tendons.supported(mjx.put_model(m), [0]) is None


def _random_wraps(rng, w, sphere):
  x0, x1 = rng.normal(size=(w, 3)) * 0.03, rng.normal(size=(w, 3)) * 0.03
  gpos = rng.normal(size=(w, 3)) * 0.005
  quat = rng.normal(size=(w, 4))
  quat /= np.linalg.norm(quat, axis=1, keepdims=True)
  gmat = np.asarray(rigid.quat_mats(jnp.asarray(quat)))
  r = rng.uniform(0.002, 0.01, w)
  side = rng.normal(size=(w, 3)) * 0.02
  has = rng.uniform(size=w) < 0.5
  return x0, x1, gpos, gmat, r, side, has


@pytest.mark.parametrize("sphere", [False, True])
def test_wrap_equals_mjx_wrap(sphere, x64):
  from mujoco.mjx._src import support  # MJX's own implementation, the reference
  rng = np.random.default_rng(8 + sphere)
  x0, x1, gpos, gmat, r, side, has = _random_wraps(rng, 4000, sphere)
  ref = jax.jit(jax.vmap(lambda *a: support.wrap(*a, False, 5, 1e-3, 0.0)))(
      x0, x1, gpos, gmat, r, side, has[:, None], np.full(len(r), sphere))
  ours = wrapping.wrap(x0, x1, gpos, gmat, r, side, jnp.asarray(has), sphere)
  wl = np.asarray(ref[0]).reshape(-1)
  assert 0.1 < (wl >= 0).mean() < 0.5  # both outcomes are exercised
  np.testing.assert_allclose(np.asarray(ours[0]), wl, rtol=0, atol=1e-12)
  for i in (1, 2):
    np.testing.assert_allclose(np.asarray(ours[i]), np.asarray(ref[i]), rtol=0, atol=1e-12)


def test_wrap_invariants(x64):
  rng = np.random.default_rng(10)
  x0, x1, gpos, gmat, r, side, has = _random_wraps(rng, 2000, False)
  # endpoints and side sites in the cylinder's cross-section through its centre: the sphere's
  # great circle through them is that cross-section, so both wraps agree
  flat = lambda x: x - np.einsum("wi,wi->w", x - gpos, gmat[:, :, 2])[:, None] * gmat[:, :, 2]
  x0, x1, side = flat(x0), flat(x1), flat(side)
  cyl = wrapping.wrap(x0, x1, gpos, gmat, r, side, jnp.asarray(has), False)
  sph = wrapping.wrap(x0, x1, gpos, gmat, r, side, jnp.asarray(has), True)
  np.testing.assert_allclose(np.asarray(cyl[0]), np.asarray(sph[0]), rtol=0, atol=1e-12)
  wrapped = np.asarray(cyl[0]) >= 0
  assert wrapped.any()
  t0, t1 = np.asarray(cyl[1]), np.asarray(cyl[2])
  path = (np.linalg.norm(t0 - x0, axis=1) + np.asarray(cyl[0]) + np.linalg.norm(x1 - t1, axis=1))
  straight = np.linalg.norm(x1 - x0, axis=1)
  assert np.all(path[wrapped] >= straight[wrapped] - 1e-12)
  # tangent points lie on the cylinder
  radial = lambda t: np.linalg.norm((t - gpos) - np.einsum("wi,wi->w", t - gpos, gmat[:, :, 2])[
      :, None] * gmat[:, :, 2], axis=1)
  np.testing.assert_allclose(radial(t0)[wrapped], r[wrapped], rtol=1e-12)
  np.testing.assert_allclose(radial(t1)[wrapped], r[wrapped], rtol=1e-12)


_SMALL = """<mujoco><compiler angle="radian"/><worldbody>
 <body name="base"><geom size=".01" mass=".1"/><site name="a0" pos="0 .01 0"/><site name="a1" pos="0 -.01 .0"/>
  <body name="l1" pos="0 0 .05"><joint name="j1" type="hinge" axis="1 0 0" range="-1 1" stiffness="0.3" springref="0.2"/>
   <geom type="capsule" fromto="0 0 0 0 0 .04" size=".005" mass=".05"/>
   <geom name="ball" type="sphere" size=".008" pos="0 0 0" contype="0" conaffinity="0"/>
   <site name="side1" pos="0 .02 0"/><site name="b0" pos="0 .006 .03"/><site name="b1" pos="0 -.006 .03"/>
   <body name="l2" pos="0 0 .04"><joint name="j2" type="hinge" axis="1 0 0" range="-1.2 1.2"/>
    <geom type="capsule" fromto="0 0 0 0 0 .03" size=".004" mass=".03"/>
    <geom name="cyl" type="cylinder" size=".006 .01" euler="0 90 0" contype="0" conaffinity="0"/>
    <site name="c0" pos="0 .005 .025"/><site name="c1" pos="0 -.005 .025"/>
   </body></body></body></worldbody>
 <tendon>
  <spatial name="wrap_sphere" stiffness="50" springlength="0.05 0.07">
   <site site="a0"/><geom geom="ball" sidesite="side1"/><site site="b0"/></spatial>
  <spatial name="pulley" stiffness="20" springlength="0.03">
   <site site="a1"/><site site="b1"/><pulley divisor="2"/><site site="b1"/><geom geom="cyl"/><site site="c1"/>
   <pulley divisor="2"/><site site="b1"/><site site="c0"/></spatial>
  <fixed name="fx" stiffness="5" springlength="-0.1 0.1"><joint joint="j1" coef="1"/><joint joint="j2" coef="-0.5"/></fixed>
 </tendon></mujoco>"""


def test_pulleys_spheres_fixed_tendons_and_springs_equal_c_api(x64):
  """A two-link model beside the Aero's cylinders: a sphere wrap with a side site, a branching
  spatial tendon with pulleys (divisor 2) and a cylinder wrap, a fixed tendon with a deadband
  spring (springlength -0.1 0.1) and a joint spring about springref: every length, ten_J entry and
  qfrc_passive equals the C API to 1e-12 relative, at 200 configurations."""
  m = mujoco.MjModel.from_xml_string(_SMALL)
  mjx = kinematics.mjx_import.mjx()
  mx = mjx.put_model(m)
  assert tendons.supported(mx, [0, 1]) is None
  rng = np.random.default_rng(11)
  qs = rng.uniform(m.jnt_range[:, 0], m.jnt_range[:, 1], (200, m.nq))
  ours = _ours(mx, qs, (0, 1, 2), np.arange(m.nv), "float64")
  ref = _c_api(m, qs)
  for k in ("length", "moment", "passive"):
    assert _rel(ours[k], ref[k]) <= 1e-12, (k, _rel(ours[k], ref[k]))
  # the deadband spring is slack at some configurations and pulls at others; the sphere is
  # wrapped at some (the C API's path of the tendon has its two tangent points) and not at others
  fixed_len = ref["length"][:, 2]
  assert np.any(np.abs(fixed_len) < 0.1) and np.any(np.abs(fixed_len) > 0.1)
  d = mujoco.MjData(m)
  wraps = []
  for q in qs:
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    wraps.append(int(d.ten_wrapnum[0]) > 2)
  assert 0 < sum(wraps) < len(wraps)


_SPRUNG = """
<mujoco>
  <worldbody>
    <body name="a">
      <joint name="j0" type="hinge" axis="0 0 1" stiffness="2.5" springref="0.3"/>
      <geom type="capsule" size="0.01" fromto="0 0 0 0.05 0 0" mass="0.1"/>
      <body name="b" pos="0.05 0 0">
        <joint name="j1" type="hinge" axis="0 1 0" stiffness="0.7" springref="-0.2"/>
        <geom type="capsule" size="0.01" fromto="0 0 0 0.04 0 0" mass="0.05"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_no_tendons_gives_empty_state_and_the_joint_springs(dtype):
  """A finger with joint springs and no tendon (``tendon_state`` of no tendons): empty lengths and
  moments, and the spring torque is MuJoCo's ``qfrc_passive`` (joint springs only, C API)."""
  m = mujoco.MjModel.from_xml_string(_SPRUNG)
  d = mujoco.MjData(m)
  rng = np.random.default_rng(3)
  with jax.enable_x64(dtype == "float64"):
    mx = kinematics.mjx_import.mjx().put_model(m)
    for q in rng.uniform(-1.0, 1.0, (5, 2)).astype(dtype).astype(np.float64):
      d.qpos[:] = q
      d.qvel[:] = 0.0
      mujoco.mj_forward(m, d)
      qj = jnp.asarray(q, dtype)
      frames = tendons.Frames({}, {}, {}, {})  # no tendon reads a pose
      st = tendons.tendon_state(mx, frames, qj, (), np.arange(2))
      assert st.length.shape == (0,) and st.moment.shape == (0, 2)
      assert st.length.dtype == qj.dtype
      torque = tendons.spring_torque(mx, qj, st, (), np.arange(2))
      tol = 1e-12 if dtype == "float64" else 1e-6
      np.testing.assert_allclose(np.asarray(torque, np.float64), d.qfrc_passive, rtol=tol,
                                 atol=tol)
