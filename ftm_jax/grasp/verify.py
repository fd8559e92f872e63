"""Check a grasp answer without the map, and say no when it fails: inverse kinematics to the exact
contacts, reach, joint limits, collisions by MuJoCo, the quality computed directly, and, on request,
the grasp held in simulation.

For every finger: start from the configuration the map stored for the voxel containing the contact
(the best of that voxel's candidates, paper Sec. III-E), run damped-least-squares IK to the exact
point on MuJoCo's C-API kinematics (:func:`ftm_jax.hand.mujoco_c.solve_ik`: independent of the MJX
kinematics the maps are built with, and free of compilation), then evaluate FI (eq. 17), DMI
(eq. 20, with the map's ``R_max``), JLI (eq. 23) and FtM (eq. 24) at the solution with the library's
metric code (:func:`ftm_jax.metrics.assess`). Then the checks, each a flag in
:attr:`Verification.checks`, and the ``status``: ``"ok"``, or the reasons it failed:

* ``reached``: every tip within ``tip_tolerance`` (default 0.5 mm) of its contact;
* ``joint_limits``: no joint beyond its limits; a finger whose tip is not reached with a joint at a
  limit (within 1e-4 rad) is reported as "unreachable within the joint limits";
* ``collisions``: MuJoCo's collision detection on the hand's collision geoms and the object
  (:func:`ftm_jax.grasp.scene.collisions`), the fingers at the IK solution and the others at the
  reference configuration: no link-link or link-object penetration beyond ``collision_tolerance``
  (1 mm), no fingertip deeper into the object than ``contact_tolerance`` (3 mm) beyond its tip
  point's own depth in its geoms;
* ``quality``: the directly computed quality is at least ``quality_ratio`` (0.5) times the map's:
  eq. 32 for ``result.quality == "ftm"``, the wrench quality at the IK poses against the wrench
  quality at the stored poses for ``"wrench"``;
* ``weight``: at the IK poses, the grasp resists the object's weight in each of six directions
  (:func:`ftm_jax.grasp.hold.assess_hold`: with the friction pyramid and each finger's tendon-limited
  force polytope);
* ``held`` (only with ``simulate=True``): the object stays put in MuJoCo under gravity in each of
  six directions (:func:`ftm_jax.grasp.simulate.simulate_grasp`).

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
from ftm_jax.grasp import collision as gc
from ftm_jax.grasp import hold as gh
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import scene as gsc
from ftm_jax.grasp import simulate as gsim
from ftm_jax.grasp import wrench as gw
from ftm_jax.grasp.result import GraspResult
from ftm_jax.hand import links
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mujoco_kinematics, solve_ik
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.metrics import composite

#: ``|direct - interpolated| <= BOUND_FACTOR * Delta`` (see the module docstring).
BOUND_FACTOR = 3.0 + math.sqrt(3.0)
#: Default tip tolerance (m): a contact counts as reached within it.
TIP_TOLERANCE = 5e-4
#: Default ratio: the direct quality must be at least this times the map's.
QUALITY_RATIO = 0.5
#: A joint within this of a limit (rad or m) is at the limit.
AT_LIMIT = 1e-4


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
    reached: ``tip_error <= tip_tolerance``.
    within_limits: every joint within its limits (1e-9 slack).
    at_limit: the joints within 1e-4 of a limit.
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
  reached: bool = True
  within_limits: bool = True
  at_limit: tuple = ()


class Verification(NamedTuple):
  """A grasp answer checked finger by finger, and as a whole.

  Attributes:
    fingers: finger name -> :class:`FingerCheck`.
    objective_direct: eq. 32 with the direct FtM values.
    objective_map: eq. 32 with the map's values.
    max_tip_error: the largest IK tip error (m).
    within_bound: every finger's FtM agrees within its bound.
    quality: the quality the result was searched for (``"ftm"`` or ``"wrench"``).
    hold: the wrench quality and weight resistance at the IK poses (:class:`~ftm_jax.grasp.hold.Hold`).
    wrench_map: the result's wrench quality at the stored poses (N), or None.
    contacts: MuJoCo's contacts at the IK solution (:class:`~ftm_jax.grasp.scene.Contact`), or
      empty without an object shape.
    checks: check name -> passed (``reached``, ``joint_limits``, ``collisions``, ``quality``,
      ``weight``, and ``held`` when simulated).
    ok: every check passed.
    status: ``"ok"`` or the reasons it failed, ``"; "``-separated.
    tolerances: the tolerances the checks used.
    simulation: the :class:`~ftm_jax.grasp.simulate.Simulation` with ``simulate=True``, else None.
  """
  fingers: dict
  objective_direct: float
  objective_map: float
  max_tip_error: float
  within_bound: bool
  quality: str = "ftm"
  hold: object = None
  wrench_map: float | None = None
  contacts: tuple = ()
  checks: dict | None = None
  ok: bool = True
  status: str = "ok"
  tolerances: dict | None = None
  simulation: object = None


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
                 iterations: int = 100, damping: float = 1e-2,
                 tip_tolerance: float = TIP_TOLERANCE,
                 collision_tolerance: float = gc.TOLERANCE,
                 contact_tolerance: float = gc.CONTACT_TOLERANCE,
                 quality_ratio: float = QUALITY_RATIO, friction: float | None = None,
                 edges: int = gw.PYRAMID_EDGES, torque_scale: float | None = None,
                 simulate: bool = False, simulation_options: dict | None = None) -> Verification:
  """Re-evaluate a grasp answer directly and check it (module docstring): IK per finger, FI, DMI,
  JLI, FtM at the solution, reach, joint limits, collisions, quality, weight, and optionally the
  simulation.

  Args:
    hand: the hand the maps were built for.
    maps: finger name -> :class:`FtmMap`.
    problem: the problem that was solved.
    result: a feasible :class:`~ftm_jax.grasp.result.GraspResult`.
    iterations: IK iterations.
    damping: IK damping.
    tip_tolerance: a contact is reached when the tip is within this (m).
    collision_tolerance: penetration allowed of link-link and link-object contacts (m).
    contact_tolerance: of a fingertip into the object beyond its tip point's own depth (m).
    quality_ratio: the direct quality must be at least this times the map's.
    friction: mu of the wrench quality (default ``problem.friction``).
    edges: friction-pyramid edges.
    torque_scale: L (default ``problem.size``).
    simulate: also hold the object in MuJoCo (:func:`ftm_jax.grasp.simulate.simulate_grasp`).
    simulation_options: keyword arguments of :func:`~ftm_jax.grasp.simulate.simulate_grasp`.

  Returns:
    A :class:`Verification`.

  Raises:
    FtmError: the result is not feasible (it has no pose to check), a finger has no map, or
      :func:`ftm_jax.grasp.hold.check_fingers` refuses one.
  """
  if not result.feasible or result.contacts is None:
    raise FtmError("the grasp result is not feasible: there is no pose to verify",
                   field="result")
  missing = [n for n in problem.fingers if n not in maps]
  if missing:
    raise FtmError(f"no map for finger(s) {missing}", field="fingers")
  gh.check_fingers(hand, problem.fingers)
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
    spec = hand.finger(n).spec
    a = jax.device_get(_assess(spec, jnp.asarray(jac, dt), jnp.asarray(mass, dt),
                               jnp.asarray(qs[n], dt)))
    dmi = float(a.radius) / m.r_max if m.r_max > 0 else 0.0  # eq. 20, in float64
    ftm = float(composite.fingertip_manipulability(float(a.fi), dmi, float(a.jli)))
    mv = {f: float(m.query(p, f)) for f in ("fi", "dmi", "jli", "ftm")}
    bound = interpolation_bound(m, p)
    lo, hi = np.asarray(spec.q_min, np.float64), np.asarray(spec.q_max, np.float64)
    err = float(np.linalg.norm(tips[n] - p))
    at = tuple(j for j, v, a_, b_ in zip(hand.finger(n).joint_names, qs[n], lo, hi)
               if v - a_ <= AT_LIMIT or b_ - v <= AT_LIMIT)
    checks[n] = FingerCheck(
        finger=n, contact=int(result.assignment[n]), point=p, q_start=q0[n], q=qs[n], tip=tips[n],
        tip_error=err, fi=float(a.fi), dmi=dmi, jli=float(a.jli),
        ftm=ftm, map_fi=mv["fi"], map_dmi=mv["dmi"], map_jli=mv["jli"], map_ftm=mv["ftm"],
        bound=bound, within_bound=bool(abs(ftm - mv["ftm"]) <= bound),
        reached=bool(err <= tip_tolerance),
        within_limits=bool(np.all(qs[n] >= lo - 1e-9) and np.all(qs[n] <= hi + 1e-9)),
        at_limit=at)
  direct = float(np.prod([c.ftm for c in checks.values()]))
  on_map = float(np.prod([c.map_ftm for c in checks.values()]))
  reasons, flags = [], {}
  far = [c for c in checks.values() if not c.reached]
  flags["reached"] = not far
  for c in far:
    why = f"{c.finger} tip {1000 * c.tip_error:.2f} mm from its contact (> {1000 * tip_tolerance:g} mm)"
    if c.at_limit:
      why += f", unreachable within the joint limits ({', '.join(c.at_limit)} at a limit)"
    reasons.append(why)
  bad_limits = [c.finger for c in checks.values() if not c.within_limits]
  flags["joint_limits"] = not bad_limits and not any(c.at_limit for c in far)
  if bad_limits:
    reasons.append(f"joints beyond their limits: {bad_limits}")
  contacts = ()
  if problem.shape is not None:
    scene = gsc.grasp_scene(hand, problem)
    allow = {n: links.tip_depth(hand, n) for n in problem.fingers}
    contacts = tuple(gsc.collisions(scene, hand, problem, result.pose, qs,
                                    tolerance=collision_tolerance,
                                    contact_tolerance=contact_tolerance, allowances=allow))
  bad = [c for c in contacts if c.excessive]
  flags["collisions"] = not bad
  for c in bad[:3]:
    reasons.append(f"collision {c.kind} {c.geoms[0]} / {c.geoms[1]}: {1000 * c.depth:.2f} mm deep "
                   f"(> {1000 * c.allowed:.2f} mm)")
  if len(bad) > 3:
    reasons.append(f"{len(bad) - 3} more collisions")
  hd = gh.assess_hold(hand, problem, result.pose, result.assignment, qs, friction=friction, edges=edges,
               torque_scale=torque_scale) if problem.normals is not None else None
  if result.quality == "wrench":
    want = result.wrench if result.wrench is not None else result.objective
    got = hd.quality if hd is not None else 0.0
    flags["quality"] = bool(got >= quality_ratio * want and got > 0)
    if not flags["quality"]:
      reasons.append(f"wrench quality at the IK poses {got:.4g} N < {quality_ratio:g} x "
                     f"{want:.4g} N at the stored poses")
  else:
    flags["quality"] = bool(direct >= quality_ratio * on_map and direct > 0)
    if not flags["quality"]:
      reasons.append(f"eq. 32 direct {direct:.4g} < {quality_ratio:g} x map {on_map:.4g}")
  if hd is not None:
    flags["weight"] = hd.holds_weight
    if not hd.holds_weight:
      worst = int(np.argmin(hd.resisted))
      reasons.append(f"cannot hold its weight {hd.weight:.3g} N along "
                     f"{['+x', '+y', '+z', '-x', '-y', '-z'][worst]} (resists "
                     f"{hd.resisted[worst]:.3g} N; wrench quality {hd.quality:.3g} N)")
  sim = None
  if simulate:
    if problem.shape is None:
      raise FtmError("simulation needs an object shape", field="problem")
    sim = gsim.simulate_grasp(hand, problem, result, qs, friction=friction, edges=edges,
                              torque_scale=torque_scale, **(simulation_options or {}))
    flags["held"] = sim.held
    if not sim.held:
      reasons.append(f"not held in simulation: {sim.status}")
  tolerances = {"tip_m": tip_tolerance, "collision_m": collision_tolerance,
                "contact_m": contact_tolerance, "quality_ratio": quality_ratio,
                "at_limit": AT_LIMIT}
  ok = all(flags.values())
  return Verification(
      fingers=checks, objective_direct=direct, objective_map=on_map,
      max_tip_error=max(c.tip_error for c in checks.values()),
      within_bound=all(c.within_bound for c in checks.values()), quality=result.quality,
      hold=hd, wrench_map=result.wrench, contacts=contacts, checks=flags, ok=ok,
      status="ok" if ok else "; ".join(reasons), tolerances=tolerances, simulation=sim)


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
  if v.hold is not None:
    h = v.hold
    rows.append(f"wrench quality at the IK poses: {h.quality:.4g} N"
                + ("" if v.wrench_map is None else f" (stored poses {v.wrench_map:.4g} N)")
                + f"; weight {h.weight:.3g} N resisted along +x +y +z -x -y -z: "
                + " ".join(f"{r:.3g}" for r in h.resisted) + " N")
  deep = [c for c in v.contacts if c.excessive]
  rows.append(f"collisions (MuJoCo): {len(v.contacts)} contacts, {len(deep)} beyond tolerance")
  rows.append("verification: " + ("ok" if v.ok else "FAILED: " + v.status))
  return "\n".join(rows)
