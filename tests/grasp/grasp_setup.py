"""Budgets shared by the grasp tests and their fixtures (a module of its own, not conftest:
tests/conftest.py is imported as "conftest" too, so ``from conftest import ...`` is ambiguous)."""

import numpy as np

#: The search budgets the tests use (the functions' defaults).
SEARCH = dict()
PSO = dict()
#: The verified search's budget (``optimize_grasp(..., hand=hand)``), here and in the command-line
#: test (``--starts 6 --steps 20``: the same compiled program).
SMALL = dict(starts=6, steps=20)


def check_answer(result, maps, problem):
  """Every returned pose satisfies eq. 33 and puts each contact in a reachable voxel; the reported
  objective is the product of the maps' FtM there (recomputed here in float64)."""
  assert result.feasible and result.pose is not None
  pose = result.pose
  assert np.isclose(np.linalg.norm(pose.quaternion), 1.0)
  x_o = pose.centre(problem)
  pts = pose.transform(problem.contacts)
  assert sorted(result.assignment) == sorted(problem.fingers)
  assert len(set(result.assignment.values())) == problem.num_fingers  # injective
  prod = 1.0
  for name, k in result.assignment.items():
    m = maps[name]
    x_c = pts[k]
    np.testing.assert_allclose(result.contacts[name], x_c, atol=1e-6)
    d0 = np.asarray(m.directions[0], np.float64)
    assert d0 @ (x_o - x_c) > 0, f"eq. 33 violated for {name}"
    idx, inside = m.voxel_of(x_c)
    assert inside and m.reachable[tuple(idx)]
    prod *= float(m.query(x_c))
  assert result.objective > 0
  np.testing.assert_allclose(result.objective, prod, rtol=1e-4)
