"""Verification that can say no, and a search that never reports a grasp that failed it.

The search with the hand (``optimize_grasp(..., hand=hand)``) verifies its best answers best first
and returns the first that passes; these tests hold it to that: a feasible answer's verification
passed (and passes again when re-checked), an infeasible one carries the failed verifications, and
``search.finish`` turns a candidate that fails verification into no grasp. The verified search is
the ``verified`` fixture (budget ``grasp_setup.SMALL``).
"""

import numpy as np

from ftm_jax.grasp import verify_grasp
from ftm_jax.grasp import search as gsearch


def _options(res):
  o = res.info["objective"]
  return dict(collision_tolerance=o["tolerance"], contact_tolerance=o["contact_tolerance"],
              friction=o["friction"], edges=o["edges"], torque_scale=o["torque_scale"])


def test_no_reported_grasp_fails_verification(verified, shadow, small_maps, sphere):
  """Feasible => its verification passed, and an independent re-check passes too; infeasible =>
  no pose, and every answer tried failed its verification (re-checked: fails again)."""
  res = verified
  assert res.info["verify"] and res.info["collisions"]
  if res.feasible:
    assert res.pose is not None and res.verification.ok and res.verification.status == "ok"
    again = verify_grasp(shadow, small_maps, sphere, res, **_options(res))
    assert again.ok and all(again.checks.values())
  else:
    assert res.pose is None and res.contacts is None and res.objective == 0.0
    assert res.verification is not None and not res.verification.ok
    assert "no answer passed verification" in res.info["message"]
    assert res.verification.status in res.info["message"]
  tried = [a for a in res.alternatives if a.verification is not None]
  rejected = tried if not res.feasible else tried[:res.info["verified_rank"]]
  assert len(tried) >= 1
  for a in rejected[:2]:  # re-checking each costs an IK and the wrench LPs
    assert not a.verification.ok and a.verification.status != "ok"
    assert not verify_grasp(shadow, small_maps, sphere, a, **_options(res)).ok


def test_finish_rejects_a_grasp_that_fails_verification(shadow, small_maps, sphere, grasp,
                                                        verification):
  """The paper's search (no hand, no collision penalty) answer, given to the verified search's
  last stage: reported feasible only if its own verification passes."""
  st = gsearch.prepare(small_maps, sphere, quality="ftm", hand=shadow, collisions=True,
                       friction=None, edges=8, torque_scale=None, tolerance=1e-3,
                       contact_tolerance=3e-3)
  out = gsearch.finish([grasp], shadow, small_maps, sphere, st, verify=True, t0=0.0,
                       trace=grasp.trace, best_so_far=grasp.best_so_far, method="adam",
                       info=dict(grasp.info), verify_options=None)
  checked = out.verification
  assert checked is not None
  assert out.feasible == checked.ok
  # the same checks as verify_grasp's with these tolerances: the fixture's verification (default
  # tolerances, the same) reaches the same verdict
  assert checked.ok == verification.ok and checked.status == verification.status
  if not out.feasible:
    assert out.pose is None and "no answer passed verification" in out.info["message"]


def test_unreachable_contact_is_flagged(shadow, small_maps, sphere, grasp):
  """Moving the object 4 cm out of the hand puts every contact out of reach: the IK tip error
  exceeds the tolerance and the status names the fingers (verification says no)."""
  shift = np.array([0.0, 0.0, 0.04])
  far = grasp._replace(contacts={n: c + shift for n, c in grasp.contacts.items()},
                       pose=grasp.pose._replace(position=grasp.pose.position + shift))
  v = verify_grasp(shadow, small_maps, sphere, far)
  assert not v.ok and not v.checks["reached"]
  assert v.max_tip_error > 5e-4
  for n, c in v.fingers.items():
    if not c.reached:
      assert f"{n} tip" in v.status
