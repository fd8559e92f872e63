"""Invariants of the bundled hand's kinematics API (float32):

* differentiability: jax.jacfwd of the fingertip position w.r.t. q equals the Jacobian ftm_jax
  returns (two different computations of one derivative), and a finger's tip does not depend on
  another finger's joints (cross derivatives 0);
* hand_kinematics (all fingers in one MJX pass) equals finger_kinematics called finger by finger
  (other fingers at the reference configuration) at the same configuration: tip, Jacobian, mass
  block and gravity torque (the fingers are separate chains from the fixed palm); both equal the C
  API oracle there.

Everything is traced into one jit(vmap(...)) over five configurations of the shared batch (the lower
and upper limits and three random ones), so this module compiles once (a compile per finger would
dominate the suite's time). Measured: |jacfwd - jac| / max|jac| <= 2.2e-7 (also vs mj_jacSite),
cross derivatives exactly 0; hand vs finger <= 3.6e-7 relative (tips identical), each vs the C API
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

  def tips(q):
    return {f: k.tip for f, k in zip(FINGERS, tip_fn(hand.mjx_model, tuple(q[f] for f in FINGERS)))}

  def evaluate(q):
    whole = hand_kinematics(hand, q, gravity=True)
    each = {f: finger_kinematics(hand, f, q[f], gravity=True) for f in FINGERS}
    return whole, each, jax.jacfwd(tips)(q)

  q = {f: jnp.asarray(r.q[f][ROWS], jnp.float32) for f in FINGERS}
  whole, each, auto = jax.jit(jax.vmap(evaluate))(q)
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
