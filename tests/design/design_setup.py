"""Settings of the small index-finger design problem shared by tests/design (imported by the tests and
by this folder's conftest.py; a module of its own so that ``import`` finds it unambiguously)."""

import mujoco
import numpy as np

FINGER = "index"
VOXEL = 0.004
CANDIDATES = 1 << 12
#: A box under the palm (hand frame, metres): the palm faces -Z; the index fingertip reaches this
#: box by flexing back under the palm's distal half (x from -60 to -10 mm), 4-8 cm below the knuckle.
UNDER_PALM = ((-0.06, -0.02, -0.08), (-0.01, 0.02, -0.04))


def tip_bounds(hand, finger, samples=4096, seed=0):
  """Bounding box of the fingertip over random configurations, from MuJoCo's C kinematics."""
  m, d = hand.mj_model, mujoco.MjData(hand.mj_model)
  f = hand.finger(finger)
  rng = np.random.default_rng(seed)
  lo, hi = np.asarray(f.q_min), np.asarray(f.q_max)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  tips = np.empty((samples, 3))
  for k in range(samples):
    d.qpos[:] = hand.qpos0
    d.qpos[f.qpos_adr] = lo + (hi - lo) * rng.uniform(size=lo.shape)
    mujoco.mj_kinematics(m, d)
    x = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset
    tips[k] = rot.T @ (x - org)
  return tips.min(0), tips.max(0)


def central_difference_errors(rebuild, score, design, field, e, analytic, steps, base):
  """Relative errors ``|fd - analytic| / |analytic|`` of central differences of rebuilt maps along
  ``e`` in design field ``field``, per step ``h``; steps at which some voxel's best candidate
  switches (``q`` differs from ``base.q``: the score is not smooth across them) are skipped.

  Args:
    rebuild: ``design -> FtmMap`` with the candidate set held fixed.
    score: ``FtmMap -> float``.
    design: the design (a NamedTuple) at which the gradient was taken.
    field: the perturbed field.
    e: the direction (shape of the field).
    analytic: the gradient's directional derivative along ``e``.
    steps: the steps h.
    base: ``rebuild(design)``.

  Returns:
    dict h -> relative error (empty when every step switched a voxel).
  """
  x = np.asarray(getattr(design, field))
  errors = {}
  for h in steps:
    plus = rebuild(design._replace(**{field: x + h * e}))
    minus = rebuild(design._replace(**{field: x - h * e}))
    if not (np.array_equal(plus.q, base.q) and np.array_equal(minus.q, base.q)):
      continue  # a voxel's best candidate switched within the step
    fd = (score(plus) - score(minus)) / (2 * h)
    errors[h] = abs(fd - analytic) / abs(analytic)
  return errors
