"""How well a map's candidates cover the finger's workspace, and when to warn that they do not.

A voxel is reachable in a map only if at least one candidate's fingertip fell in it, and its FtM is
the best of the candidates that did. Two things can go wrong with too few candidates: reachable
voxels are marked unreachable, and reached voxels hold the best of very few poses. Both are
measured:

* candidates per reachable voxel (min, median, mean), and the share of reachable voxels reached by
  a single candidate;
* against a fresh sample of fingertips independent of the map's candidates (the fixed pre-pass that
  also sizes the grid): ``missed_mass``, the fraction of the fresh tips that land in voxels the map
  marks unreachable (an estimate of the share of the finger's fingertip distribution the map misses),
  and ``missed_voxels``, the fraction of the distinct voxels the fresh sample reaches that the map
  marks unreachable;
* ``singleton_mass`` (Good and Turing): the number of voxels reached exactly once divided by the
  number of candidates that landed on the grid, a second estimate of the missed mass from the map
  alone.

References:
  Good, "The population frequencies of species and the estimation of population parameters",
  Biometrika 40(3-4), 1953.
"""

from __future__ import annotations

import numpy as np

from ftm_jax.maps.grid import Grid

#: Warn when more than this fraction of the voxels a fresh sample reaches are unreachable in a map.
MISSED_VOXELS_WARNING = 0.05
#: Warn when reachable voxels hold fewer candidates than this, at the median.
CANDIDATES_PER_VOXEL_WARNING = 8


def coverage(grid: Grid, reachable, counts, fresh_tips) -> dict:
  """Coverage statistics of one finger's map (plain Python numbers).

  Args:
    grid: the map's grid.
    reachable: (nx, ny, nz) bool.
    counts: (nx, ny, nz) candidates whose tip fell in each voxel.
    fresh_tips: (K, 3) fingertips of configurations independent of the map's candidates.

  Returns:
    dict with ``candidates_per_voxel`` (min, median, mean over reachable voxels),
    ``single_candidate_voxels`` (fraction of reachable voxels reached once), ``singleton_mass``,
    ``fresh_samples``, ``missed_mass`` and ``missed_voxels`` (see the module docstring).
  """
  reach = np.asarray(reachable, bool)
  c = np.asarray(counts)[reach]
  landed = int(np.asarray(counts).sum())
  flat, inside = grid.flat_index_of(np.asarray(fresh_tips, np.float64))
  hit = np.zeros(len(flat), bool)
  hit[inside] = reach.reshape(-1)[flat[inside]]
  fresh_voxels = np.unique(flat[inside])
  out = {
      "candidates_per_voxel": {"min": int(c.min()) if c.size else 0,
                               "median": float(np.median(c)) if c.size else 0.0,
                               "mean": float(c.mean()) if c.size else 0.0},
      "single_candidate_voxels": float((c == 1).mean()) if c.size else 0.0,
      "singleton_mass": float((c == 1).sum() / landed) if landed else 1.0,
      "fresh_samples": int(len(flat)),
      "missed_mass": float(1.0 - hit.mean()) if len(hit) else 0.0,
      "missed_voxels": (float(1.0 - reach.reshape(-1)[fresh_voxels].mean())
                        if fresh_voxels.size else 0.0),
      "fresh_outside_grid": float((~inside).mean()) if len(inside) else 0.0,
  }
  return out


def warnings(cov: dict | None) -> list[str]:
  """The warnings a map's coverage statistics call for (empty when it is well covered)."""
  if not cov:
    return []
  out = []
  if cov["missed_voxels"] > MISSED_VOXELS_WARNING:
    out.append(f"{100 * cov['missed_voxels']:.0f} % of the voxels a fresh sample of "
               f"{cov['fresh_samples']} fingertips reaches are marked unreachable (they hold "
               f"{100 * cov['missed_mass']:.0f} % of that sample): raise the candidates or the "
               "voxel size")
  median = cov["candidates_per_voxel"]["median"]
  if median < CANDIDATES_PER_VOXEL_WARNING:
    out.append(f"a median of {median:g} candidates per reachable voxel: each voxel's FtM is the best "
               "of few poses; raise the candidates or the voxel size")
  return out
