"""ftm_jax (MJX) kinematics equal MuJoCo's C API, for every finger of the bundled and the Menagerie
Shadow Hand, at 1,000 random configurations within the joint limits, in float32 and float64.

Oracle (hand_testlib.mujoco_oracle), float64 C API: qpos = qpos0 with the fingers' joints set, qvel = 0,
mj_forward; tip = site_xpos (bundled: tip = {site}) or xpos + xmat @ offset (Menagerie: tip = {body,
offset}); Jacobian = mj_jacSite / mj_jac at that point; mass = mj_fullM restricted to the finger's
dofs; gravity = qfrc_bias. Hand frame: x_hand = R^T (x_world - o), J_hand = R^T J_world with
R = hand.frame_rotation, o = hand.frame_origin. The ftm_jax side is one jit(vmap(...)) of
compiled_kinematics(hand, all fingers, gravity=True) per hand and float type, run in subprocesses
(conftest.results: float64 with JAX_ENABLE_X64=1, so x64 does not leak into this process).

Relative error (hand_testlib.rel_err): max|a - b| / max|b| over a finger's whole (1000, ...) array.
Tolerance 1e-5 (float32), 1e-10 (float64). Measured maxima over the fingers (seed 20240):

                  float32: tip     jac      mass     gravity   float64: tip     jac      mass     gravity
  bundled                  4.7e-7  5.0e-7   5.2e-7   4.9e-7             5.7e-16  1.6e-15  1.5e-15  1.5e-15
  Menagerie                7.4e-7  7.6e-7   3.0e-6   1.3e-6             1.3e-15  1.6e-15  6.6e-15  3.0e-15

Absolute float32 errors: tips <= 7.2e-8 m, gravity <= 3.8e-8 N m.
"""

from __future__ import annotations

import numpy as np
import pytest

from hand_testlib import FIELDS, FINGERS, N_CONFIGS, rel_err, rel_err_each

RTOL = {"float32": 1e-5, "float64": 1e-10}
HANDS = ["shadow", "menagerie"]
DTYPES = ["float32", "float64"]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("which", HANDS)
def test_configurations_cover_every_finger_within_limits(results, which, dtype):
  """1,000 distinct configurations per finger, all within the MJCF joint ranges; outputs typed."""
  r = results(which, dtype)
  assert tuple(r.hand.fingers) == FINGERS
  m = r.hand.mj_model
  for f in FINGERS:
    finger = r.hand.fingers[f]
    q = r.q[f]
    assert q.shape == (N_CONFIGS, finger.num_joints)
    jid = [m.joint(j).id for j in finger.joint_names]
    np.testing.assert_array_equal(finger.q_min, m.jnt_range[jid, 0])
    np.testing.assert_array_equal(finger.q_max, m.jnt_range[jid, 1])
    assert ((q >= finger.q_min - 1e-6) & (q <= finger.q_max + 1e-6)).all()
    assert len(np.unique(q, axis=0)) == N_CONFIGS
    for k in FIELDS:
      assert r.ftm[f][k].dtype == np.dtype(dtype), (f, k, r.ftm[f][k].dtype)
      assert r.ftm[f][k].shape == r.ref[f][k].shape, (f, k)


@pytest.mark.parametrize("field", ["tip", "jac", "mass"])
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("which", HANDS)
def test_matches_mujoco_c_api(results, which, dtype, field):
  """Tip, Jacobian, mass block of every finger: relative error <= 1e-5 (f32) / 1e-10 (f64).

  The Jacobian and mass block are well scaled in every configuration, so they must also meet the
  tolerance configuration by configuration (measured <= 1.3e-6 f32 / 7.6e-15 f64). The tip is not
  held to that: the thumb tip comes within 1.9 mm of the hand-frame origin (the index knuckle).
  """
  r = results(which, dtype)
  worst = {f: rel_err(r.ftm[f][field], r.ref[f][field]) for f in FINGERS}
  assert max(worst.values()) <= RTOL[dtype], worst
  if field != "tip":
    each = {f: float(rel_err_each(r.ftm[f][field], r.ref[f][field]).max()) for f in FINGERS}
    assert max(each.values()) <= RTOL[dtype], each
  for f in FINGERS:  # the oracle is not degenerate
    assert np.abs(r.ref[f][field]).max() > 1e-4


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("which", HANDS)
def test_gravity_torque_matches_qfrc_bias(results, which, dtype):
  """G(q) (gravity=True) equals the C API's qfrc_bias at qvel = 0: relative error <= 1e-5 / 1e-10.

  G passes close to zero inside the joint ranges (a finger hanging straight), so the scale is the
  finger's largest |G| over the batch (measured errors in the module docstring).
  """
  r = results(which, dtype)
  worst = {}
  for f in FINGERS:
    a, b = r.ftm[f]["gravity"], r.ref[f]["gravity"]
    assert np.abs(b).max() > 1e-3  # gravity is on: torques of order 0.01-0.1 N m
    worst[f] = rel_err(a, b)
  assert max(worst.values()) <= RTOL[dtype], worst
