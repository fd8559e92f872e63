"""The problem: the sphere's contacts, bad problems, the assignments."""

import math

import numpy as np
import pytest

from ftm_jax import FtmError
from ftm_jax.grasp import problem as gp


def test_sphere_contacts_are_on_the_sphere_and_a_tripod(shadow):
  p = gp.sphere_problem(0.025)
  assert p.contacts.shape == (3, 3) and p.fingers == ("thumb", "index", "middle")
  np.testing.assert_allclose(np.linalg.norm(p.contacts, axis=1), 0.025, atol=1e-12)
  np.testing.assert_allclose(p.normals * 0.025, p.contacts, atol=1e-12)
  # index-middle chord is the finger spacing; all three on one great circle (coplanar with centre)
  assert math.isclose(np.linalg.norm(p.contacts[1] - p.contacts[2]), 0.022, abs_tol=1e-12)
  assert abs(np.linalg.det(p.contacts)) < 1e-12
  # at the identity pose every finger's FMV points into the sphere (eq. 33 holds)
  for k, name in enumerate(p.fingers):
    d0 = np.asarray(shadow.fingers[name].spec.fmv)
    assert d0 @ (p.centre - p.contacts[k]) > 0
  # the thumb's FMV points at the centre
  d0 = np.asarray(shadow.fingers["thumb"].spec.fmv)
  np.testing.assert_allclose(-p.contacts[0] / 0.025, d0, atol=1e-12)


def test_bad_problems_raise_ftm_error():
  with pytest.raises(FtmError, match="contacts"):
    gp.make_problem(np.zeros((3, 2)), ["thumb"])
  with pytest.raises(FtmError, match="twice"):
    gp.make_problem(np.eye(3), ["thumb", "thumb"])
  with pytest.raises(FtmError, match="only 1 contacts"):
    gp.make_problem(np.ones((1, 3)), ["thumb", "index"])
  with pytest.raises(FtmError, match="radius"):
    gp.sphere_problem(-1.0)


def test_assignments_are_all_injective_maps():
  a = gp.assignments(2, 3)
  assert a.shape == (6, 2) == (gp.num_assignments(2, 3), 2)
  assert len({tuple(r) for r in a}) == 6 and all(r[0] != r[1] for r in a)
