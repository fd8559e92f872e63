"""FingerSpec validation (one test per error, each naming the field) and the paper's presets."""

from __future__ import annotations

import jax
import numpy as np
import pytest

import ftm_jax
from ftm_jax import FingerSpec, FtmError
from ftm_jax.metrics import presets
from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS, rotation_between

C4 = 0.01 * presets.C4
C5 = 0.01 * presets.C5
H = np.sqrt(2) / 2


def _base(**changes):
  kw = dict(coupling=C4, f_min=0.5, f_max=100.0, fmv=PAPER_DIRECTIONS[0],
            directions=PAPER_DIRECTIONS, weights=PAPER_WEIGHTS, q_min=-0.3 * np.ones(4),
            q_max=1.5 * np.ones(4))
  kw.update(changes)
  return kw


def _fails(field, match=None, **changes):
  with pytest.raises(FtmError) as info:
    FingerSpec(**_base(**changes), name="index")
  err = info.value
  assert err.field == field, f"error names field {err.field!r}, expected {field!r}: {err}"
  assert f"field '{field}'" in str(err) and "finger 'index'" in str(err)
  if match:
    assert match in str(err), str(err)
  return err


def test_base_spec_is_valid():
  s = FingerSpec(**_base())
  assert s.num_joints == 4 and s.num_tendons == 8
  np.testing.assert_array_equal(s.f_min, np.full(8, 0.5))  # scalar limits broadcast per tendon


def test_error_is_a_value_error_with_source():
  with pytest.raises(ValueError, match="hand.toml"):
    FingerSpec(**_base(weights=np.zeros(9)), source="hand.toml")


# --- shapes ------------------------------------------------------------------------------------


def test_coupling_not_a_matrix():
  _fails("coupling", "(m, n) matrix", coupling=np.ones(8))


def test_coupling_fewer_than_three_joints():
  _fails("coupling", "at least 3 joints", coupling=C4[:2], q_min=np.zeros(2), q_max=np.ones(2))


def test_coupling_fewer_tendons_than_joints():
  _fails("coupling", "n >= m", coupling=C4[:, :3])


def test_f_min_wrong_shape():
  _fails("f_min", "one per tendon", f_min=np.full(3, 0.5))


def test_f_max_wrong_shape():
  _fails("f_max", "one per tendon", f_max=np.full((2, 8), 100.0))


def test_fmv_wrong_shape():
  _fails("fmv", "3 values", fmv=[0.0, -1.0])


def test_directions_wrong_shape():
  _fails("directions", "(r, 3)", directions=PAPER_DIRECTIONS[:, :2])


def test_weights_wrong_length():
  _fails("weights", "one per direction", weights=PAPER_WEIGHTS[:8])


def test_q_min_wrong_shape():
  _fails("q_min", "one per joint", q_min=np.zeros(5))


def test_q_max_wrong_shape():
  _fails("q_max", "one per joint", q_max=np.ones(3))


def test_non_numeric_and_non_finite_values():
  _fails("f_max", "numbers", f_max="lots")
  _fails("weights", "finite", weights=np.r_[np.nan, PAPER_WEIGHTS[1:]])


# --- values ------------------------------------------------------------------------------------


def test_f_min_not_below_f_max():
  err = _fails("f_max", "tendon 2", f_min=np.r_[0.5, 0.5, 100.0, np.full(5, 0.5)])
  assert "100.0 >= 100.0" in str(err)
  _fails("f_max", f_min=50.0, f_max=10.0)


def test_negative_tendon_force():
  _fails("f_min", "negative", f_min=-0.1)


def test_negative_weight():
  _fails("weights", "negative", weights=np.r_[2.0, -1.0, np.ones(7)])


def test_all_zero_weights():
  _fails("weights", "all zero", weights=np.zeros(9))


def test_fmv_not_unit():
  _fails("fmv", "unit", fmv=[0.0, 0.0, -2.0], directions=np.r_[[[0.0, 0.0, -2.0]],
                                                                PAPER_DIRECTIONS[1:]])


def test_direction_not_unit():
  d = PAPER_DIRECTIONS.copy()
  d[3] *= 1.01
  _fails("directions", "row 3", directions=d)


def test_first_direction_is_not_the_fmv():
  d = PAPER_DIRECTIONS[[1, 0, 2, 3, 4, 5, 6, 7, 8]]
  _fails("directions", "must be the FMV", directions=d)


def test_direction_leaving_the_fmv_half_space():
  d = PAPER_DIRECTIONS.copy()
  d[5] = [0.6, 0.0, 0.8]  # d0 . d = -0.8 < 0: above the fingertip, eq. 15 excludes it
  _fails("directions", "half-space", directions=d)


def test_q_min_not_below_q_max():
  _fails("q_max", "q_min must be < q_max", q_max=np.r_[1.5, 1.5, -0.3, 1.5])


def test_all_positive_coupling_cannot_produce_every_torque():
  _fails("coupling", "positively span", coupling=np.abs(C4))


def test_rank_deficient_coupling():
  c = C4.copy()
  c[3] = c[2]  # two joints always see the same torque
  _fails("coupling", "positively span", coupling=c)


def test_zero_torque_outside_the_torque_polytope():
  """Row 4 of C4 is f1 - f5 = 0: impossible with f1 <= 50 < 60 <= f5."""
  _fails("f_min", "cannot hold itself", f_min=np.r_[np.full(4, 0.5), np.full(4, 60.0)],
         f_max=np.r_[np.full(4, 50.0), np.full(4, 100.0)])


def test_unknown_actuation():
  with pytest.raises(FtmError) as info:
    FingerSpec(**_base(), actuation="pneumatic")
  assert info.value.field == "actuation"


def test_torque_actuation_allows_bilateral_limits():
  """Torque-driven finger (paper Sec. VI): C = I, limits are joint torques and may be negative."""
  s = FingerSpec(**_base(coupling=np.eye(4), f_min=-0.5, f_max=0.5), actuation="torque")
  assert s.actuation == "torque"
  # Still validated: zero torque must lie inside the limits.
  with pytest.raises(FtmError) as info:
    FingerSpec(**_base(coupling=np.eye(4), f_min=0.1, f_max=0.5), actuation="torque")
  assert info.value.field == "f_min"


def test_spec_is_an_immutable_pytree():
  s = FingerSpec(**_base())
  with pytest.raises(AttributeError):
    s.coupling = C4
  leaves, tree = jax.tree_util.tree_flatten(s)
  assert len(leaves) == 8
  back = jax.tree_util.tree_unflatten(tree, leaves)
  np.testing.assert_array_equal(back.coupling, s.coupling)
  with pytest.raises(FtmError):
    s.replace(f_min=200.0)
  assert s.replace(f_min=1.0).f_min[0] == 1.0


# --- presets -----------------------------------------------------------------------------------

LIMITS = {4: (np.array([-0.35, 0.0, 0.0, 0.0]), np.array([0.35, 1.57, 1.57, 1.57])),
          5: (np.array([-1.05, 0.0, -0.21, -0.7, -0.26]), np.array([1.05, 1.22, 0.21, 0.7, 1.57]))}


@pytest.mark.parametrize("finger", ["index", "middle", "ring", "thumb", "little"])
def test_paper_finger_spec_validates(finger):
  m = 5 if finger in ("thumb", "little") else 4
  s = presets.paper_finger_spec(finger, *LIMITS[m])
  assert s.num_joints == m and s.num_tendons == 2 * m
  np.testing.assert_array_equal(s.coupling, C5 if m == 5 else C4)
  np.testing.assert_array_equal(s.f_min, 0.5) and np.testing.assert_array_equal(s.f_max, 100.0)
  np.testing.assert_allclose(s.directions[0], s.fmv, atol=1e-15)
  np.testing.assert_array_equal(s.weights, [2, 1, 1, 1, 1, 1, 1, 1, 1])
  assert s.directions.shape == (9, 3)


def test_unknown_finger():
  with pytest.raises(ValueError, match="unknown Shadow Hand finger"):
    presets.paper_finger_spec("pinky", *LIMITS[5])


def test_thumb_torque_centre_is_not_zero_but_origin_is_inside():
  """docs/conventions.md: C5 (f_min + f_max)/2 = (100.5, 0, -100.5, 0, 0) times the moment arm, and
  f = (0.5, 1, 0.5, 0.5, 0.5, 0.5, 1, 0.5, 0.5, 0.5) N balances it (zero torque)."""
  s = presets.paper_finger_spec("thumb", *LIMITS[5])
  centre = s.coupling @ ((s.f_min + s.f_max) / 2)
  np.testing.assert_allclose(centre, 0.01 * np.array([100.5, 0, -100.5, 0, 0]), atol=1e-12)
  f = np.array([0.5, 1, 0.5, 0.5, 0.5, 0.5, 1, 0.5, 0.5, 0.5])
  assert np.all((s.f_min <= f) & (f <= s.f_max))
  np.testing.assert_allclose(s.coupling @ f, 0.0, atol=1e-15)


def test_paper_fmvs():
  np.testing.assert_allclose(presets.FMV["thumb"], [0, -H, H])
  np.testing.assert_allclose(presets.FMV["little"], -presets.FMV["thumb"])  # eq. 31
  for f in ("index", "middle", "ring"):
    np.testing.assert_array_equal(presets.FMV[f], [0, 0, -1])


@pytest.mark.parametrize("finger", ["thumb", "little"])
def test_rotated_directions_for_thumb_and_little(finger):
  s = presets.paper_finger_spec(finger, *LIMITS[5])
  d = s.directions
  np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
  np.testing.assert_allclose(d[0], presets.FMV[finger], atol=1e-15)
  assert np.all(d @ s.fmv >= -1e-12)
  # A rotation of eq. 27's D: all angles between directions are preserved ...
  np.testing.assert_allclose(d @ d.T, PAPER_DIRECTIONS @ PAPER_DIRECTIONS.T, atol=1e-14)
  # ... and it is the smallest rotation taking [0, 0, -1] to the FMV: about the X axis (docs/conventions.md),
  # by 45 degrees (little) or 135 degrees (thumb).
  r = rotation_between([0, 0, -1], s.fmv)
  np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
  assert np.linalg.det(r) == pytest.approx(1.0)
  np.testing.assert_allclose(r @ [1.0, 0, 0], [1.0, 0, 0], atol=1e-15)
  angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
  assert angle == pytest.approx(135.0 if finger == "thumb" else 45.0)
  np.testing.assert_allclose(d, PAPER_DIRECTIONS @ r.T, atol=1e-15)
  # The X-axis directions of eq. 27 (rows 5 and 6) are unchanged by a rotation about X.
  np.testing.assert_allclose(d[5:7], [[1, 0, 0], [-1, 0, 0]], atol=1e-15)


def test_rotation_between_antiparallel():
  r = rotation_between([0, 0, -1], [0, 0, 1])
  np.testing.assert_allclose(r @ [0, 0, -1], [0, 0, 1], atol=1e-15)
  np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
  assert np.linalg.det(r) == pytest.approx(1.0)


def test_hemisphere_directions_contain_the_paper_set():
  d, w = ftm_jax.hemisphere_directions([0, 0, -1], rings=2, azimuths=4)
  assert d.shape == (9, 3)
  for row in PAPER_DIRECTIONS:
    assert np.min(np.abs(d - row).max(axis=1)) < 1e-12, row
  assert w.sum() == pytest.approx(2 * np.pi)  # solid angle of the hemisphere
  d, w = ftm_jax.hemisphere_directions(presets.FMV["thumb"], rings=4, azimuths=8)
  assert d.shape == (33, 3) and w.sum() == pytest.approx(2 * np.pi)
  np.testing.assert_allclose(d[0], presets.FMV["thumb"], atol=1e-15)
  assert np.all(d @ presets.FMV["thumb"] >= -1e-12)
  FingerSpec(**_base(fmv=d[0], directions=d, weights=w))  # validates
