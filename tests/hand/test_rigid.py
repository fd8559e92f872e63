"""ftm_jax.hand.rigid: fingertips, point Jacobians, mass-matrix blocks and gravity torques of the
finger chains, against MuJoCo's C API.

Oracle: the C API in float64 after ``mj_forward`` at ``qvel = 0``: the tip ``xpos + xmat offset``,
``mj_jac`` at the tip, ``mj_fullM`` of ``qM`` and ``qfrc_bias`` (at zero velocity the gravity
torque), restricted to each chain's dofs; at 64 random configurations of the bundled Shadow Hand,
the Menagerie Shadow Hand and the Tetheria Aero Hand, float64 to 1e-10 and float32 to 1e-5
(relative to each quantity's largest entry). A small MJCF with a slide joint, two joints on one body,
an off-axis inertia frame and armature covers what the hands do not. Invariant: the mass block is
symmetric positive definite. Gradients in q and in ``body_pos`` against central differences
(float64). ``chain_kinematics`` (hand frame, coupled coordinates) against the same built from MJX's
whole-model pass (the path taken where :func:`supported` fails).
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import tendon_oracle as T_oracle
from ftm_jax.hand import kinematics, rigid
from ftm_jax.hand.chain import FingerChain
from ftm_jax.hand.model import load_hand

N = 64

SMALL = """
<mujoco>
  <option gravity="0.3 -2 -9.81"/>
  <worldbody>
    <body name="base" pos="0.01 0.02 0.03" quat="0.9 0.1 0.3 0.2">
      <joint name="slide" type="slide" axis="0.2 1 0.1" range="-0.02 0.03"/>
      <inertial pos="0.01 0 0" mass="0.3" diaginertia="0.001 0.002 0.0015"/>
      <body name="a" pos="0 0.05 0">
        <joint name="a1" axis="1 0 0" pos="0.003 0 0.002" range="-1 1" armature="0.01"/>
        <joint name="a2" axis="0 0.6 0.8" pos="0 -0.004 0" range="-1 1"/>
        <inertial pos="0.002 0.02 0.001" quat="0.8 0.2 0.5 0.1" mass="0.05"
                  diaginertia="2e-5 3e-5 1e-5"/>
        <body name="b" pos="0.001 0.04 0.002" quat="0.95 0 0.3 0">
          <joint name="b1" axis="0 0 1" range="-1 1" armature="0.002"/>
          <inertial pos="0 0.015 0" mass="0.02" diaginertia="4e-6 2e-6 3e-6"/>
          <body name="tip" pos="0 0.03 0"/>
        </body>
        <body name="side" pos="0 0.01 0.02">
          <joint name="s1" axis="1 0 0" range="-1 1"/>
          <inertial pos="0 0.01 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        </body>
      </body>
    </body>
    <body name="object" pos="0.3 0 0">
      <freejoint/>
      <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>
    </body>
  </worldbody>
</mujoco>
"""


def _small():
  m = mujoco.MjModel.from_xml_string(SMALL)
  dofs = tuple(int(m.jnt_dofadr[m.joint(n).id]) for n in ("slide", "a1", "a2", "b1"))
  chain = FingerChain(name="small", qpos_adr=tuple(int(m.jnt_qposadr[m.joint(n).id])
                                                   for n in ("slide", "a1", "a2", "b1")),
                      dof_adr=dofs, tip_body=m.body("tip").id, tip_offset=(0.002, 0.01, -0.001))
  return m, (chain,)


def _hands():
  out = {"shadow": lambda: load_hand("shadow")}
  for name, spec, xml in (("menagerie", T_oracle.SHADOW_MJCF_SPEC, T_oracle.SHADOW_XML),
                          ("aero", T_oracle.AERO_SPEC, T_oracle.AERO_XML)):
    def load(spec=spec, xml=xml):
      T_oracle.require(xml)
      with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_hand(str(spec))
    out[name] = load
  return out


HANDS = _hands()


def _random_qpos(m, rng, n):
  lo, hi = m.jnt_range[:, 0], m.jnt_range[:, 1]
  out = np.tile(m.qpos0, (n, 1))
  for j in range(m.njnt):
    if m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
      a, b = (lo[j], hi[j]) if m.jnt_limited[j] else (-1.0, 1.0)
      out[:, m.jnt_qposadr[j]] = rng.uniform(a, b, n)
  return out


def _c_api(m, chains, qpos):
  """Per configuration and chain: tip, jac (3, m), mass (m, m), gravity (m,)."""
  d = mujoco.MjData(m)
  full = np.zeros((m.nv, m.nv))
  jacp = np.zeros((3, m.nv))
  out = []
  for q in qpos:
    d.qpos[:] = q
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    mujoco.mj_fullM(m, d, full)
    rows = []
    for f in chains:
      tip = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ np.asarray(f.tip_offset)
      mujoco.mj_jac(m, d, jacp, None, tip, f.tip_body)
      dof = np.asarray(f.dof_adr)
      rows.append((tip, jacp[:, dof].copy(), full[np.ix_(dof, dof)].copy(), d.qfrc_bias[dof].copy()))
    out.append(rows)
  return [tuple(np.stack([o[c][k] for o in out]) for k in range(4)) for c in range(len(chains))]


def _poses(mx, chains, q):
  return rigid.body_poses(mx, rigid.bodies(mx, chains), lambda j: q[int(mx.jnt_qposadr[j])])


def _mine(mx, chains, qpos, dtype):
  one = lambda q: rigid.chain_terms(mx, chains, _poses(mx, chains, q), gravity=True)
  out = jax.jit(jax.vmap(one))(jnp.asarray(qpos, dtype))
  return [tuple(np.asarray(x, np.float64) for x in t) for t in out]


def _rel(a, b) -> float:
  return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _check(m, mx, chains, dtype, tol, seed=0):
  qpos = _random_qpos(m, np.random.default_rng(seed), N)
  ref = _c_api(m, chains, qpos)
  got = _mine(mx, chains, qpos, dtype)
  for f, r, g in zip(chains, ref, got):
    for name, a, b in zip(("tip", "jac", "mass", "gravity"), g, r):
      assert _rel(a, b) < tol, (f.name, name, _rel(a, b))


@pytest.mark.parametrize("hand", sorted(HANDS))
def test_hands_against_c_api_float64(hand, x64):
  h = HANDS[hand]()
  chains = h.chains()
  assert rigid.supported(h.mjx_model, chains) is None
  _check(h.mj_model, h.mjx_model, chains, jnp.float64, 1e-10)


@pytest.mark.parametrize("hand", sorted(HANDS))
def test_hands_against_c_api_float32(hand):
  h = HANDS[hand]()
  _check(h.mj_model, h.mjx_model, h.chains(), jnp.float32, 1e-5)


def _small_mjx(dtype):
  from ftm_jax.hand import mjx_import
  m, chains = _small()
  return m, chains, mjx_import.mjx().put_model(m)


def test_small_model_against_c_api(x64):
  m, chains, mx = _small_mjx(jnp.float64)
  assert rigid.supported(mx, chains) is None  # the free joint is not on the chain's bodies
  _check(m, mx, chains, jnp.float64, 1e-10)


def test_gravity_disabled(x64):
  m, chains = _small()
  m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_GRAVITY)
  from ftm_jax.hand import mjx_import
  mx = mjx_import.mjx().put_model(m)
  got = _mine(mx, chains, _random_qpos(m, np.random.default_rng(1), 4), jnp.float64)
  assert np.all(got[0][3] == 0.0)


def test_unsupported_joint_named():
  m = mujoco.MjModel.from_xml_string(SMALL.replace(
      'type="slide" axis="0.2 1 0.1" range="-0.02 0.03"', 'type="ball"'))
  chain = FingerChain(name="x", qpos_adr=(4,), dof_adr=(3,), tip_body=m.body("tip").id,
                      tip_offset=(0.0, 0.0, 0.0))
  assert "ball" in rigid.supported(m, (chain,))


def test_mass_symmetric_positive_definite(x64):
  h = load_hand("shadow")
  qpos = _random_qpos(h.mj_model, np.random.default_rng(2), 32)
  for _, _, mass, _ in _mine(h.mjx_model, h.chains(), qpos, jnp.float64):
    np.testing.assert_allclose(mass, np.swapaxes(mass, 1, 2), rtol=0, atol=1e-18)
    assert np.all(np.linalg.eigvalsh(mass) > 0)


def test_gradients_against_central_differences(x64):
  m, chains, mx = _small_mjx(jnp.float64)
  q0 = jnp.asarray(_random_qpos(m, np.random.default_rng(3), 1)[0])

  def scalar(q, body_pos):
    mb = mx.replace(body_pos=body_pos)
    t = rigid.chain_terms(mb, chains, _poses(mb, chains, q), gravity=True)[0]
    w = jnp.arange(1.0, 1.0 + t.mass.size).reshape(t.mass.shape)
    return jnp.sum(t.tip ** 2) + jnp.sum(jnp.sin(t.jac)) + jnp.sum(w * t.mass) + jnp.sum(t.gravity)
  gq, gb = jax.grad(scalar, argnums=(0, 1))(q0, mx.body_pos)
  h = 1e-6
  for i in range(m.nq):
    e = jnp.zeros(m.nq).at[i].set(h)
    cd = (scalar(q0 + e, mx.body_pos) - scalar(q0 - e, mx.body_pos)) / (2 * h)
    assert abs(float(gq[i]) - float(cd)) < 1e-6 * max(1.0, abs(float(cd)))
  for b in (1, 2, 3):
    for k in range(3):
      e = jnp.zeros_like(mx.body_pos).at[b, k].set(h)
      cd = (scalar(q0, mx.body_pos + e) - scalar(q0, mx.body_pos - e)) / (2 * h)
      assert abs(float(gb[b, k]) - float(cd)) < 1e-6 * max(1.0, abs(float(cd)))


@pytest.mark.parametrize("hand", ["shadow", "menagerie"])
def test_chain_kinematics_equals_the_mjx_path(hand, x64):
  """What the maps use (rigid terms, then the hand frame and the couplings' coordinates) against the
  same steps from MJX's whole-model pass."""
  h = HANDS[hand]()
  names = tuple(h.fingers)
  chains, mx = h.chains(names), h.mjx_model
  rng = np.random.default_rng(4)
  qs = []
  for n, f in zip(names, chains):
    s = h.finger(n).spec
    u = rng.uniform(0, 1, (16, f.num_coordinates))
    lo, hi = np.asarray(s.q_min), np.asarray(s.q_max)
    if f.coupling is None:
      qs.append(jnp.asarray(lo + u * (hi - lo)))
    else:
      free = np.asarray(f.coupling.free)
      qs.append(jax.vmap(f.expand)(jnp.asarray(lo[free] + u * (hi[free] - lo[free]))))
  fast = jax.jit(jax.vmap(lambda *q: kinematics.chain_kinematics(mx, h.frame, chains, q,
                                                                  gravity=True)))(*qs)
  d = jax.jit(jax.vmap(lambda *q: kinematics.mjx_chain_terms(
      mx, _mjx_data(mx, h.frame, chains, q), chains, True, True)))(*qs)
  for f, k, t, q in zip(chains, fast, d, qs):
    ref = jax.vmap(lambda qf, tip, jac, mm, g: kinematics.in_hand_frame(
        f, qf, tip, jac, mm, g, None, None, h.frame.rotation, h.frame.origin))(q, *t)
    for name in ("tip", "jac", "mass", "gravity"):
      np.testing.assert_allclose(getattr(k, name), getattr(ref, name), rtol=1e-10, atol=1e-14,
                                 err_msg=f"{f.name} {name}")


def _mjx_data(mx, frame, chains, qs):
  from ftm_jax.hand import mjx_import
  from ftm_jax.hand.chain import assemble_qpos
  mjx = mjx_import.mjx()
  qpos = assemble_qpos(frame, chains, qs, mx.body_pos.dtype)
  return mjx.com_pos(mx, mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos)))
