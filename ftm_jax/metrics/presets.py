"""The paper's Shadow Hand presets as data (Sec. IV, eqs. 25-31) and the settled choices of docs/conventions.md.

Rows of the coupling matrices run from the proximal joint to the distal one (row 1 is crossed by every
tendon); columns are tendons. Entries are signs; the moment arm (metres) scales them.

References:
  Li et al. 2024, eqs. 25 (C4), 29 (C5), 26/30/31 (FMVs), 27 (D), 28/31 (w). Moment arm 10 mm and
  the L1 weight norm: ``docs/conventions.md``.
"""

from __future__ import annotations

import numpy as np

from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS, rotate_directions
from ftm_jax.metrics.spec import FingerSpec

#: Eq. 25: 4-DoF fingers (index, middle, ring), 8 tendons, 2N routing.
C4 = np.array([
    [1, -1, 1, -1, 1, -1, 1, -1],
    [1, 1, 1, 0, -1, -1, -1, 0],
    [1, 1, 0, 0, -1, -1, 0, 0],
    [1, 0, 0, 0, -1, 0, 0, 0],
], dtype=np.float64)

#: Eq. 29: 5-DoF fingers (thumb, little), 10 tendons.
C5 = np.array([
    [1, -1, 1, -1, 1, 1, -1, 1, -1, 1],
    [1, 1, 1, 1, 0, -1, -1, -1, -1, 0],
    [-1, 1, -1, 0, 0, -1, 1, -1, 0, 0],
    [1, 1, 0, 0, 0, -1, -1, 0, 0, 0],
    [1, 0, 0, 0, 0, -1, 0, 0, 0, 0],
], dtype=np.float64)

COUPLINGS = {"C4": C4, "C5": C5}

#: docs/conventions.md: a 10 mm moment arm reproduces the paper's force scale.
MOMENT_ARM = 0.01
#: Sec. IV: every tendon between 0.5 N and 100 N.
F_MIN = 0.5
F_MAX = 100.0

_H = np.sqrt(2.0) / 2.0
#: Eqs. 26, 30, 31.
FMV = {
    "index": np.array([0.0, 0.0, -1.0]),
    "middle": np.array([0.0, 0.0, -1.0]),
    "ring": np.array([0.0, 0.0, -1.0]),
    "thumb": np.array([0.0, -_H, _H]),
    "little": np.array([0.0, _H, -_H]),
}
#: Which coupling each Shadow Hand finger uses (Sec. IV-2).
FINGER_COUPLING = {"index": "C4", "middle": "C4", "ring": "C4", "thumb": "C5", "little": "C5"}


def paper_directions(fmv) -> np.ndarray:
  """Eq. 27's D rotated so that ``D[0]`` is ``fmv`` (eq. 31: thumb and little finger)."""
  return rotate_directions(PAPER_DIRECTIONS, fmv)


def paper_finger_spec(finger: str, q_min, q_max, *, moment_arm: float = MOMENT_ARM) -> FingerSpec:
  """The paper's specification of a Shadow Hand finger with the given joint limits.

  Args:
    finger: one of ``index, middle, ring, thumb, little``.
    q_min: (m,) lower joint limits, proximal to distal.
    q_max: (m,) upper joint limits.
    moment_arm: metres per unit entry of C4/C5.

  Returns:
    A validated :class:`FingerSpec`.
  """
  if finger not in FMV:
    raise ValueError(f"unknown Shadow Hand finger {finger!r}; expected one of {sorted(FMV)}")
  fmv = FMV[finger]
  return FingerSpec(moment_arm * COUPLINGS[FINGER_COUPLING[finger]], F_MIN, F_MAX, fmv,
                    paper_directions(fmv), PAPER_WEIGHTS, q_min, q_max, name=finger)
