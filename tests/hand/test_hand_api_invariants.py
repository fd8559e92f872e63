"""Invariants of the bundled hand's kinematics API (float32):

* differentiability: jax.jacfwd of the fingertip position w.r.t. q equals the Jacobian ftm_jax
  returns (two different computations of one derivative), and a finger's tip does not depend on
  another finger's joints (cross derivatives 0);
* hand_kinematics (all fingers in one MJX pass) equals finger_kinematics called finger by finger
  (other fingers at the reference configuration) at the same configuration: tip, Jacobian, mass
  block and gravity torque (the fingers are separate chains from the fixed palm); both equal the C
  API oracle there.

Each of the three computations is one jit(vmap(...)) over five configurations of the shared batch
(the lower and upper limits and three random ones), with the MJX model passed in as an argument
(``mx=``) rather than read from the hand inside the trace. Measured: |jacfwd - jac| / max|jac| <=
2.2e-7 (also vs mj_jacSite), cross derivatives exactly 0; hand vs finger <= 3.6e-7 relative (tips identical), each vs the C API
<= 5.3e-7.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hand_testlib import FIELDS, FINGERS, rel_err

from ftm_jax.hand.kinematics import compiled_kinematics, finger_kinematics, hand_kinematics

ROWS = [0, 1, 3, 4, 5]  # lower limits, upper limits, three random configurations of the batch


@pytest.fixture(scope="module")
def evaluated(shadow_hand, results):
  hand = shadow_hand
  r = results.reference("shadow", "float32")  # configurations + C API oracle; no ftm_jax batch

  tip_fn = compiled_kinematics(hand, FINGERS, mass=False)  # the mass matrix is not needed here

  def tips(mx, q):
    return {f: k.tip for f, k in zip(FINGERS, tip_fn(mx, tuple(q[f] for f in FINGERS)))}

  q = {f: jnp.asarray(r.q[f][ROWS], jnp.float32) for f in FINGERS}
  # the model is an argument of each program (not a constant folded into it)
  batched = lambda fn: jax.jit(jax.vmap(fn, in_axes=(None, 0)))(hand.mjx_model, q)  # noqa: E731
  whole = batched(lambda mx, q: hand_kinematics(hand, q, gravity=True, mx=mx))
  each = batched(lambda mx, q: {f: finger_kinematics(hand, f, q[f], gravity=True, mx=mx)
                                for f in FINGERS})
  auto = batched(lambda mx, q: jax.jacfwd(tips, argnums=1)(mx, q))
  np_ = lambda t: jax.tree.map(np.asarray, t)  # noqa: E731
  return r, np_(whole), np_(each), np_(auto)


def test_jacfwd_of_tip_equals_returned_jacobian(evaluated):
  r, whole, _, auto = evaluated
  for fi in FINGERS:
    jac = whole[fi].jac  # (5, 3, m)
    assert jac.shape == (len(ROWS), 3, len(r.q[fi][0]))
    assert np.abs(jac).max() > 1e-2
    for fj in FINGERS:
      d = auto[fi][fj]  # d tip_fi / d q_fj: (5, 3, m_fj)
      if fi == fj:
        assert rel_err(d, jac) <= 1e-5, (fi, rel_err(d, jac))
        assert rel_err(d, r.ref[fi]["jac"][ROWS]) <= 1e-5, fi
      else:
        assert d.shape == (len(ROWS), 3, len(r.q[fj][0]))
        assert np.abs(d).max() <= 1e-9, (fi, fj)


def test_hand_kinematics_equals_finger_kinematics(evaluated):
  r, whole, each, _ = evaluated
  assert set(whole) == set(each) == set(FINGERS)  # (dicts leave jit with sorted keys)
  for f in FINGERS:
    for fld in FIELDS:
      a, b = getattr(whole[f], fld), getattr(each[f], fld)
      ref = r.ref[f][fld][ROWS]
      assert a.shape == b.shape == ref.shape, (f, fld)
      assert rel_err(a, b) <= 1e-5, (f, fld, rel_err(a, b))
      assert rel_err(a, ref) <= 1e-5, (f, fld, rel_err(a, ref))
      assert rel_err(b, ref) <= 1e-5, (f, fld, rel_err(b, ref))
    assert np.abs(whole[f].gravity).max() > 1e-4  # gravity was asked for


def test_eager_calls_check_q_shapes(shadow_hand):
  """The eager API (no tracing here: only argument checks before any compile)."""
  hand = shadow_hand
  with pytest.raises(ValueError, match="index"):
    finger_kinematics(hand, "index", jnp.zeros(5))
  with pytest.raises(ValueError, match="thumb"):
    hand_kinematics(hand, {"thumb": jnp.zeros(4)})


def test_mjx_model_first_built_inside_a_trace_is_concrete():
  """The MJX model is built on first use; a first use inside jit must not cache that trace's
  tracers (a later use outside would then fail with a leaked-tracer error)."""
  import copy
  import dataclasses

  from ftm_jax import cache
  from ftm_jax.hand.model import load_hand
  base = load_hand("shadow")
  mj = copy.deepcopy(base.mj_model)
  mj.body_pos[1, 0] += 1e-9  # a model no earlier test has put on the device
  hand = dataclasses.replace(base, mj_model=mj, fingerprint="")
  assert ("hand.mjx_model", hand.fingerprint, "float32") not in cache.PROGRAMS
  inside = jax.jit(lambda: hand.mjx_model.body_pos.sum())()
  outside = np.asarray(hand.mjx_model.body_pos)  # raises on a leaked tracer
  np.testing.assert_allclose(float(inside), outside.sum(), rtol=1e-6)
  np.testing.assert_array_equal(outside, hand.mj_model.body_pos.astype(outside.dtype))
