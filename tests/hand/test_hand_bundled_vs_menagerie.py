"""The bundled Shadow Hand (assets/mjcf/shadow_hand.xml, in the paper's frame) and MuJoCo Menagerie's
Shadow Hand (through assets/examples/menagerie_shadow_hand.toml) give the same fingertip workspace.

Same joint configurations (the joint order and ranges match), tips in each hand's hand frame.
Measured (1,000 configurations, float32 ftm_jax): index max difference 7.5e-8 m (all fingers
<= 8.2e-8 m); the float64 C API of the two models agrees to 1.8e-16 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from hand_testlib import FINGERS, require_menagerie

COS30, SIN30 = np.cos(np.pi / 6), np.sin(np.pi / 6)


@pytest.fixture(scope="module")
def both(results):
  require_menagerie()
  return results("shadow", "float32"), results("menagerie", "float32")


def test_same_joint_order_and_ranges(both):
  s, m = both
  for f in FINGERS:
    fs, fm = s.hand.fingers[f], m.hand.fingers[f]
    assert tuple("rh_" + j for j in fs.joint_names) == fm.joint_names
    np.testing.assert_allclose(fs.q_min, fm.q_min, atol=1e-12)
    np.testing.assert_allclose(fs.q_max, fm.q_max, atol=1e-12)
    np.testing.assert_array_equal(s.q[f], m.q[f])  # the tests below use the same configurations


def test_index_fingertip_workspace_agrees_within_2e_7_m(both):
  """Index tips (hand frame) of the two models at the same 1,000 configurations: max diff <= 2e-7 m
  (measured 7.5e-8 m in float32: rounding only). The C API (float64) oracles agree to 1e-12 m."""
  s, m = both
  assert np.abs(s.ftm["index"]["tip"] - m.ftm["index"]["tip"]).max() <= 2e-7
  assert np.abs(s.ref["index"]["tip"] - m.ref["index"]["tip"]).max() <= 1e-12
  # the workspace is not trivial: the tips spread over centimetres
  assert np.ptp(s.ref["index"]["tip"], axis=0).min() > 0.02


@pytest.mark.parametrize("finger", FINGERS)
def test_every_finger_kinematics_agree(both, finger):
  """All fingers: tips and Jacobians agree to 2e-7 (m) in float32 (measured <= 9.7e-8), the mass
  blocks to 1e-5 relative (measured 3.1e-6; C API 7.2e-15): the bundled inertias are the
  Menagerie's."""
  s, m = both
  for k in ("tip", "jac"):
    assert np.abs(s.ftm[finger][k] - m.ftm[finger][k]).max() <= 2e-7, k
    assert np.abs(s.ref[finger][k] - m.ref[finger][k]).max() <= 1e-12, k
  ms, mm = s.ref[finger]["mass"], m.ref[finger]["mass"]
  assert np.abs(ms - mm).max() <= 1e-10 * np.abs(mm).max()
  ms, mm = s.ftm[finger]["mass"], m.ftm[finger]["mass"]
  assert np.abs(ms - mm).max() <= 1e-5 * np.abs(mm).max()


@pytest.mark.parametrize("which", ["shadow", "menagerie"])
def test_index_tip_at_zero_is_96_mm_at_30_degrees_down(results, which):
  """Hand-derived: at q = 0 the index finger is straight (45 + 25 + 26 = 96 mm from the knuckle, the
  hand-frame origin) along (cos30, 0, -sin30). Measured: 1.5e-8 m (bundled), 4.0e-8 m (Menagerie),
  float32; the C API to 1e-16 m."""
  r = results(which, "float32")
  assert not r.q["index"][2].any()  # row 2 of the configurations is q = 0
  want = 0.096 * np.array([COS30, 0.0, -SIN30])
  np.testing.assert_allclose(r.ftm["index"]["tip"][2], want, rtol=0, atol=2e-7)
  np.testing.assert_allclose(r.ref["index"]["tip"][2], want, rtol=0, atol=1e-12)
