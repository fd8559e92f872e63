"""Direction sets for the Force Index (paper eq. 27) and their rotation to a finger's FMV.

References:
  Li et al. 2024, eqs. 27 and 31 (D for thumb and little finger is the index finger's D rotated).
"""

from __future__ import annotations

import numpy as np

_A = np.sqrt(2.0) / 2.0

#: The paper's nine directions for FMV ``[0, 0, -1]`` (eq. 27), one per row.
PAPER_DIRECTIONS = np.array([
    [0, 0, -1],
    [_A, 0, -_A], [-_A, 0, -_A],
    [0, _A, -_A], [0, -_A, -_A],
    [1, 0, 0], [-1, 0, 0],
    [0, 1, 0], [0, -1, 0],
], dtype=np.float64)

#: The paper's weights (eq. 28): the FMV counts double.
PAPER_WEIGHTS = np.array([2, 1, 1, 1, 1, 1, 1, 1, 1], dtype=np.float64)

DOWN = np.array([0.0, 0.0, -1.0])


def rotation_between(a, b) -> np.ndarray:
  """The smallest rotation R (3, 3) with ``R a = b`` for unit a, b (Rodrigues).

  For antiparallel vectors the rotation is by pi about the axis ``a x e`` with e the coordinate axis
  least aligned with a (about X for a = [0, 0, -1]).
  """
  a = np.asarray(a, np.float64) / np.linalg.norm(a)
  b = np.asarray(b, np.float64) / np.linalg.norm(b)
  v = np.cross(a, b)
  c = float(a @ b)
  if c < -1 + 1e-12:
    e = np.eye(3)[int(np.argmin(np.abs(a)))]
    axis = np.cross(a, e)
    axis /= np.linalg.norm(axis)
    return 2 * np.outer(axis, axis) - np.eye(3)
  vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
  return np.eye(3) + vx + vx @ vx / (1 + c)


def rotate_directions(directions, fmv, reference=DOWN) -> np.ndarray:
  """Rotate a direction set designed for FMV ``reference`` so that its FMV becomes ``fmv``.

  Args:
    directions: (r, 3) unit directions with ``directions[0] == reference``.
    fmv: (3,) target FMV.
    reference: (3,) the FMV the set was designed for (eq. 26's ``[0, 0, -1]``).

  Returns:
    (r, 3) rotated directions; row 0 equals ``fmv`` normalised.
  """
  r = rotation_between(reference, fmv)
  return np.asarray(directions, np.float64) @ r.T


def hemisphere_directions(fmv, rings: int, azimuths: int = 4) -> tuple[np.ndarray, np.ndarray]:
  """A documented family of direction sets over the FMV half-space that contains the paper's r = 9 set.

  Direction 0 is the FMV; ring k = 1..rings holds ``azimuths`` directions at polar angle
  ``k * 90 / rings`` degrees from the FMV, evenly spaced in azimuth from the +X side of the X-Z plane
  (before rotation to ``fmv``), so ``r = 1 + rings * azimuths``. ``(rings, azimuths) = (2, 4)`` holds
  exactly the directions of eq. 27 (in another order); (4, 4) gives r = 17, (4, 8) r = 33, (8, 8) r = 65.
  The weights are each direction's share of the hemisphere's solid angle (the cap around the FMV, then
  bands halfway between rings, split evenly in azimuth), so the weighted mean approximates the mean
  over directions.

  Args:
    fmv: (3,) unit FMV the set is rotated to.
    rings: number of rings, >= 1.
    azimuths: directions per ring, >= 1.

  Returns:
    ``(directions (r, 3), weights (r,))``, weights summing to ``2 pi``.
  """
  if rings < 1 or azimuths < 1:
    raise ValueError(f"rings and azimuths must be >= 1, got {rings}, {azimuths}")
  theta = np.arange(1, rings + 1) * (np.pi / 2) / rings
  edges = np.concatenate([[0.0], (np.concatenate([[0.0], theta[:-1]]) + theta)[0:] / 2, [np.pi / 2]])
  # edges[0] = 0, edges[k] = midpoint between ring k-1 and ring k (ring 0 = the FMV), edges[-1] = pi/2
  dirs = [DOWN.copy()]
  weights = [2 * np.pi * (1 - np.cos(edges[1]))]
  for k in range(rings):
    band = 2 * np.pi * (np.cos(edges[k + 1]) - np.cos(edges[k + 2])) / azimuths
    for j in range(azimuths):
      phi = 2 * np.pi * j / azimuths
      dirs.append([np.sin(theta[k]) * np.cos(phi), np.sin(theta[k]) * np.sin(phi), -np.cos(theta[k])])
      weights.append(band)
  return rotate_directions(np.asarray(dirs), fmv), np.asarray(weights)
