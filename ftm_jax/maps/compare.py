"""Maps compared: refinement against the random candidates alone, and maps of one finger built with
different candidate sets or designs on one DMI scale.

References:
  Li et al. 2024, Sec. III-E, eq. 20.
"""

from __future__ import annotations

import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.maps.refine import gain_statistics


def renormalised_ftm(m: FtmMap, r_ref: float) -> np.ndarray:
  """FtM of a map with the DMI normalised by ``r_ref`` instead of the map's ``R_max``
  (``ftm * r_max / r_ref``), to compare maps built with different candidate sets on one scale."""
  return np.asarray(m.ftm, np.float64) * (float(m.r_max) / float(r_ref))


def refinement_gain(before: FtmMap, after: FtmMap) -> dict:
  """How much refinement raised a map's FtM over the random candidates alone, per voxel.

  Args:
    before: the map as built.
    after: the refined map (same grid and R_max).

  Returns:
    :func:`~ftm_jax.maps.refine.gain_statistics` over the reachable voxels (mean/median/max relative
    gain, fraction improved, ``min_difference`` >= 0 since refinement never lowers FtM), with
    ``finger`` and ``accepted`` (voxels whose FtM changed).

  Raises:
    FtmError: if the maps differ in grid, reachability or R_max.
  """
  if (before.shape != after.shape or before.r_max != after.r_max
      or not np.array_equal(before.reachable, after.reachable)):
    raise FtmError("maps differ in grid, reachable voxels or R_max", finger=before.finger)
  r = before.reachable
  b, a = before.ftm[r], after.ftm[r]
  return {"finger": before.finger, "accepted": int((a != b).sum()), **gain_statistics(b, a)}


def common_voxel_means(maps: dict, r_ref: float) -> dict:
  """Mean FtM (normalised by ``r_ref``) of several maps of one finger over the voxels reachable in
  all of them.

  Args:
    maps: label -> FtmMap, all on the same grid.
    r_ref: common DMI reference.

  Returns:
    ``{"voxels": count, "means": {label: mean}}``.
  """
  ms = list(maps.values())
  if any(m.shape != ms[0].shape for m in ms):
    raise FtmError("maps are on different grids")
  common = np.logical_and.reduce([m.reachable for m in ms])
  return {"voxels": int(common.sum()),
          "means": {k: float(renormalised_ftm(m, r_ref)[common].mean()) if common.any() else 0.0
                    for k, m in maps.items()}}
