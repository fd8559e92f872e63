"""Direct re-evaluation of the answer (IK + metrics, no map) against the map's interpolation."""

import numpy as np
import pytest

from ftm_jax import FtmError
from ftm_jax.grasp import interpolation_bound, verify_grasp
from ftm_jax.grasp.verify import BOUND_FACTOR


def test_ik_reaches_the_contacts(verification, grasp):
  assert verification.max_tip_error < 1e-5
  for name, c in verification.fingers.items():
    np.testing.assert_allclose(c.point, grasp.contacts[name])
    assert c.contact == grasp.assignment[name]


def test_direct_ftm_agrees_with_the_map_within_the_interpolation_bound(verification, small_maps):
  """|direct - interpolated| <= (3 + sqrt 3) * Delta, Delta the largest FtM step between
  face-adjacent voxels around the contact (ftm_jax.grasp.verify's docstring derives it)."""
  for name, c in verification.fingers.items():
    m = small_maps[name]
    assert c.bound == pytest.approx(interpolation_bound(m, c.point))
    assert c.bound > 0
    assert abs(c.ftm - c.map_ftm) <= c.bound, (name, c.ftm, c.map_ftm, c.bound)
    assert c.within_bound
    # the direct FtM is its parts' product, its DMI normalised by the map's R_max
    assert c.ftm == pytest.approx(c.fi * c.dmi * c.jli, rel=1e-5)
    assert 0 < c.dmi <= 1.5 and 0 < c.jli <= 1
  assert verification.within_bound
  assert verification.objective_map == pytest.approx(
      np.prod([c.map_ftm for c in verification.fingers.values()]), rel=1e-6)


def test_bound_is_zero_on_a_flat_map(small_maps):
  m = small_maps["index"]
  far = m.origin - 10 * m.voxel_size  # off the grid: all zero around
  assert interpolation_bound(m, far) == 0.0
  assert BOUND_FACTOR == pytest.approx(3 + 3 ** 0.5)


def test_infeasible_result_cannot_be_verified(shadow, small_maps):
  import jax
  from ftm_jax.grasp import optimize_grasp, sphere_problem
  big = sphere_problem(0.5)
  res = optimize_grasp(small_maps, big, key=jax.random.key(0))
  with pytest.raises(FtmError, match="not feasible"):
    verify_grasp(shadow, small_maps, big, res)
