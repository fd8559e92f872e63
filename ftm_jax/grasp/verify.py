"""Check a grasp answer without the map: inverse kinematics to the exact contacts, metrics computed
directly, side by side with the map's interpolated values.

For every finger: start from the configuration the map stored for the voxel containing the contact
(the best of that voxel's candidates, paper Sec. III-E), run damped-least-squares IK to the exact
point on MuJoCo's C-API kinematics (:func:`ftm_jax.hand.mujoco_c.solve_ik`: independent of the MJX
kinematics the maps are built with, and free of compilation), then evaluate FI (eq. 17), DMI
(eq. 20, with the map's ``R_max``), JLI (eq. 23) and FtM (eq. 24) at the solution with the library's
metric code (:func:`ftm_jax.metrics.assess`).

Interpolation error bound. Let ``v0`` be the voxel containing the contact ``p``, ``F(v)`` the map's
FtM of voxel ``v`` (0 where unreachable, as the interpolation uses it), and ``Delta`` the largest
``|F(v) - F(v')|`` over face-adjacent voxels ``v, v'`` of the 4 x 4 x 4 block around ``p`` (the 8
interpolation corners and their face neighbours). Then

* the map's value ``m(p)`` is a convex combination of the 8 corners of the cell holding ``p``, each at
  most 3 face steps from ``v0``, so ``|m(p) - F(v0)| <= 3 Delta``;
* the direct value starts from ``v0``'s stored configuration, whose tip lies in ``v0``'s cube, as does
  ``p``: the IK moves the tip by at most the cube's diagonal ``sqrt(3) h``; if FtM varies along the
  way no faster than between neighbouring voxels (``Delta / h`` per metre),
  ``|direct - F(v0)| <= sqrt(3) Delta``;

so ``|direct - m(p)| <= (3 + sqrt(3)) Delta``: :func:`interpolation_bound`. The first part is exact;
the second assumes the map resolves FtM's variation (a finer voxel or more candidates lowers Delta).

References:
  Li et al. 2024, Sec. III-E (per-voxel best pose), eqs. 17, 20, 23, 24.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp.search import GraspResult
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mujoco_kinematics, solve_ik
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.metrics import composite

#: ``|direct - interpolated| <= BOUND_FACTOR * Delta`` (see the module docstring).
BOUND_FACTOR = 3.0 + math.sqrt(3.0)


class FingerCheck(NamedTuple):
  """One finger's contact, checked.

  Attributes:
    finger: finger name.
    contact: contact index (into ``problem.contacts``).
    point: (3,) the contact point, hand frame (m).
    q_start: (m,) the map's stored configuration of the voxel containing the point.
    q: (m,) the IK solution.
    tip: (3,) the fingertip at ``q`` (m).
    tip_error: ``|tip - point|`` (m).
    fi, dmi, jli, ftm: the metrics computed directly at ``q`` (N, -, -, N).
    map_fi, map_dmi, map_jli, map_ftm: the map's trilinear values at the point.
    bound: the interpolation error bound on FtM, :func:`interpolation_bound` (N).
    within_bound: ``|ftm - map_ftm| <= bound``.
  """
  finger: str
  contact: int
  point: np.ndarray
  q_start: np.ndarray
  q: np.ndarray
  tip: np.ndarray
  tip_error: float
  fi: float
  dmi: float
  jli: float
  ftm: float
  map_fi: float
  map_dmi: float
  map_jli: float
  map_ftm: float
  bound: float
  within_bound: bool


class Verification(NamedTuple):
  """A grasp answer checked finger by finger.

  Attributes:
    fingers: finger name -> :class:`FingerCheck`.
    objective_direct: eq. 32 with the direct FtM values.
    objective_map: eq. 32 with the map's values.
    max_tip_error: the largest IK tip error (m).
    within_bound: every finger's FtM agrees within its bound.
  """
  fingers: dict
  objective_direct: float
  objective_map: float
  max_tip_error: float
  within_bound: bool


def interpolation_bound(m: FtmMap, point) -> float:
  """``(3 + sqrt(3)) * Delta``: the bound on ``|direct FtM - interpolated FtM|`` at a point.

  ``Delta`` is the largest FtM difference between face-adjacent voxels of the 4 x 4 x 4 block around
  the point (unreachable voxels count as 0, and so do voxels off the grid); see the module docstring.

  Args:
    m: the finger's map.
    point: (3,) hand-frame point (m).

  Returns:
    The bound (N).
  """
  x = (np.asarray(point, np.float64) - m.origin) / m.voxel_size
  base = np.floor(x).astype(int)
  ftm = np.where(m.reachable, m.ftm, 0.0)
  pad = np.pad(ftm, 2)  # off-grid voxels are 0
  lo = base - 1 + 2
  block = pad[lo[0]:lo[0] + 4, lo[1]:lo[1] + 4, lo[2]:lo[2] + 4]
  if block.shape != (4, 4, 4):  # far off the grid: everything there is 0
    return 0.0
  delta = max(float(np.abs(np.diff(block, axis=a)).max()) for a in range(3))
  return BOUND_FACTOR * delta


#: Compiled once per finger size and shared by every call (the metric kernel takes seconds to
#: compile; the kinematics come from MuJoCo's C API, which needs no compilation).
_assess = jax.jit(composite.assess)


def verify_grasp(hand: Hand, maps: dict, problem: gp.GraspProblem, result: GraspResult, *,
                 iterations: int = 100, damping: float = 1e-2) -> Verification:
  """Re-evaluate a grasp answer directly: IK per finger, then FI, DMI, JLI, FtM at the solution.

  Args:
    hand: the hand the maps were built for.
    maps: finger name -> :class:`FtmMap`.
    problem: the problem that was solved.
    result: a feasible :class:`~ftm_jax.grasp.search.GraspResult`.
    iterations: IK iterations.
    damping: IK damping.

  Returns:
    A :class:`Verification`.

  Raises:
    FtmError: the result is not feasible (it has no pose to check), or a finger has no map.
  """
  if not result.feasible or result.contacts is None:
    raise FtmError("the grasp result is not feasible: there is no pose to verify",
                   field="result")
  missing = [n for n in problem.fingers if n not in maps]
  if missing:
    raise FtmError(f"no map for finger(s) {missing}", field="fingers")
  points = {n: np.asarray(result.contacts[n], np.float64) for n in problem.fingers}
  q0 = {n: maps[n].stored_q(points[n]) for n in points}
  qs = solve_ik(hand, points, q0, iterations=iterations, damping=damping)
  kin = mujoco_kinematics(hand, qs, mass=True)
  tips = {n: kin[n][0] for n in qs}
  checks = {}
  for n in problem.fingers:
    m, p = maps[n], points[n]
    _, jac, mass = kin[n]
    dt = jnp.result_type(float)
    a = jax.device_get(_assess(hand.finger(n).spec, jnp.asarray(jac, dt), jnp.asarray(mass, dt),
                               jnp.asarray(qs[n], dt)))
    dmi = float(a.radius) / m.r_max if m.r_max > 0 else 0.0  # eq. 20, in float64
    ftm = float(composite.fingertip_manipulability(float(a.fi), dmi, float(a.jli)))
    mv = {f: float(m.query(p, f)) for f in ("fi", "dmi", "jli", "ftm")}
    bound = interpolation_bound(m, p)
    checks[n] = FingerCheck(
        finger=n, contact=int(result.assignment[n]), point=p, q_start=q0[n], q=qs[n], tip=tips[n],
        tip_error=float(np.linalg.norm(tips[n] - p)), fi=float(a.fi), dmi=dmi, jli=float(a.jli),
        ftm=ftm, map_fi=mv["fi"], map_dmi=mv["dmi"], map_jli=mv["jli"], map_ftm=mv["ftm"],
        bound=bound, within_bound=bool(abs(ftm - mv["ftm"]) <= bound))
  return Verification(
      fingers=checks, objective_direct=float(np.prod([c.ftm for c in checks.values()])),
      objective_map=float(np.prod([c.map_ftm for c in checks.values()])),
      max_tip_error=max(c.tip_error for c in checks.values()),
      within_bound=all(c.within_bound for c in checks.values()))


def format_table(v: Verification) -> str:
  """A text table of a :class:`Verification`: map vs direct values per finger."""
  head = (f"{'finger':<8} {'contact':>7} {'tip err':>9} {'FI map':>8} {'FI dir':>8} {'DMI map':>8} "
          f"{'DMI dir':>8} {'JLI map':>8} {'JLI dir':>8} {'FtM map':>8} {'FtM dir':>8} {'bound':>7}")
  rows = [head, "-" * len(head)]
  for c in v.fingers.values():
    rows.append(f"{c.finger:<8} {c.contact:>7d} {1000 * c.tip_error:>6.3f} mm {c.map_fi:>8.2f} "
                f"{c.fi:>8.2f} {c.map_dmi:>8.4f} {c.dmi:>8.4f} {c.map_jli:>8.4f} {c.jli:>8.4f} "
                f"{c.map_ftm:>8.3f} {c.ftm:>8.3f} {c.bound:>7.3f}" + ("" if c.within_bound
                                                                      else "  (outside bound)"))
  rows.append(f"eq. 32 product: map {v.objective_map:.4g}, direct {v.objective_direct:.4g}")
  return "\n".join(rows)
