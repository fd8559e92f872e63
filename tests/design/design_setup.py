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
