"""Online pose lookup: a finger's best stored configuration for a fingertip target, refined by IK.

The map stores, per voxel, the configuration with the greatest FtM among the candidates whose tip fell
in the voxel (paper Sec. III-E): "by storing the pose associated with the most favourable assessment
for each voxel, we reduce the computational burden of online nullspace IK calculation and grasp
planning". For a target x in the hand frame, :func:`best_pose` takes that configuration (its tip lies
within the voxel, at most ``sqrt(3) * voxel_size`` from x), moves it onto x by at most ``iterations``
damped-least-squares steps (:func:`ftm_jax.hand.ik.dls_step`, the minimum-norm correction, so the
pose stays next to the stored optimum in the nullspace; joints a step would push past a limit are
held there and the step re-solved without them; a step that does not reduce the tip error is rejected
and the damping raised, as in Levenberg-Marquardt), and evaluates FI (eq. 17), DMI
(``R / map.r_max``, eq. 20), JLI (eq. 23) and FtM (eq. 24) at the refined configuration, with the
map's force model and gravity setting.

Everything runs in one jit-compiled program per (finger chain, number of targets, grid shape,
settings), kept in :mod:`ftm_jax.cache`; the number of iterations and the map's arrays are
arguments, so maps of the same finger and grid share it. :func:`pose_table` puts a map's tables on
the device once for repeated lookups. Targets whose voxel is off the grid or unreachable are flagged
(``reachable`` False): their q is the map's stored zeros, their metrics 0, never NaN.

References:
  Li et al. 2024, Sec. III-E (stored optimal nullspace pose per voxel) and Sec. V (online use).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.hand.ik import clamped_step
from ftm_jax.hand.kinematics import chain_kinematics
from ftm_jax.maps.candidates import coordinate_limits
from ftm_jax.maps.grid import voxel_ijk
from ftm_jax.metrics import composite, dynamic

#: Most DLS iterations (the loop stops once every target has converged or stalled): the stored tip is
#: at most sqrt(3) voxels away; 22 steps brought every one of 3,000 reachable targets of the index
#: finger (FK of random configurations, 4 mm map) within 0.2 um, 4 steps 99.8 % of them.
ITERATIONS = 32
#: Tip error below which a refined pose counts as converged (m).
TOLERANCE = 1e-4
#: The refinement stops early once every reachable target is within this fraction of the tolerance.
STOP_FRACTION = 1e-2
#: Largest DLS damping factor; a target whose damping reaches it has stalled.
LAMBDA_MAX = 1e3


class PoseResult(NamedTuple):
  """The refined best pose for each target (leading axis T, or none for a single (3,) target).

  Attributes:
    q: (T, m) refined joint configuration (the map's stored zeros where not reachable).
    tip: (T, 3) fingertip position at q, hand frame (m).
    tip_error: (T,) ``||tip - target||`` (m).
    reachable: (T,) bool, the target's voxel is on the grid and reachable in the map.
    converged: (T,) bool, reachable and ``tip_error <= tolerance``.
    fi: (T,) Force Index at q (N), eq. 17.
    dmi: (T,) ``R / map.r_max``, eq. 20.
    jli: (T,) Joint Limits Index, eq. 23.
    ftm: (T,) FtM ``JLI * DMI * FI`` (N), eq. 24.
    radius: (T,) ``R(P_acc)`` (m/s^2).
    peak_forces: (T, r) peak force along each of the finger's directions (N).
    voxel: (T, 3) integer voxel index of the target (clipped to the grid).
    stored_q: (T, m) the map's stored configuration the refinement started from.
    steps: () DLS steps taken (the loop stops early once every target has converged or stalled).
  """
  q: jnp.ndarray
  tip: jnp.ndarray
  tip_error: jnp.ndarray
  reachable: jnp.ndarray
  converged: jnp.ndarray
  fi: jnp.ndarray
  dmi: jnp.ndarray
  jli: jnp.ndarray
  ftm: jnp.ndarray
  radius: jnp.ndarray
  peak_forces: jnp.ndarray
  voxel: jnp.ndarray
  stored_q: jnp.ndarray
  steps: jnp.ndarray


class PoseTable(NamedTuple):
  """A map's lookup tables on the device (:func:`pose_table`), for repeated :func:`best_pose` calls.

  Attributes:
    finger: the map's finger.
    joint_names: its joints.
    shape: the grid shape (static).
    q: (nx, ny, nz, m) stored configurations.
    reachable: (nx, ny, nz) bool.
    origin: (3,) grid origin.
    voxel_size: () voxel edge.
    r_max: () the map's R_max.
    model: the map's force model.
    gravity: the map's gravity setting.
  """
  finger: str
  joint_names: tuple
  shape: tuple
  q: jnp.ndarray
  reachable: jnp.ndarray
  origin: jnp.ndarray
  voxel_size: jnp.ndarray
  r_max: jnp.ndarray
  model: str
  gravity: bool


def pose_table(ftm_map, dtype=None) -> PoseTable:
  """The map's tables put on the device once (pass ``table=`` to :func:`best_pose`)."""
  dt = dtype or jnp.result_type(float)
  meta = ftm_map.metadata or {}
  return PoseTable(ftm_map.finger, tuple(ftm_map.joint_names), tuple(ftm_map.shape),
                   jnp.asarray(ftm_map.q, dt), jnp.asarray(ftm_map.reachable, bool),
                   jnp.asarray(ftm_map.origin, dt), jnp.asarray(ftm_map.voxel_size, dt),
                   jnp.asarray(ftm_map.r_max, dt), meta.get("model", "projection"),
                   bool(meta.get("gravity", False)))


def _program(frame, chain, num_targets: int, shape, *, damping: float, max_step: float,
             model: str, gravity: bool, tolerance: float):
  """The jit-compiled lookup + refinement + assessment (kept in :mod:`ftm_jax.cache`)."""
  shape_np = np.asarray(shape, np.int32)

  def kin(mx, q, mass):
    return chain_kinematics(mx, frame, (chain,), (q,), mass=mass, gravity=gravity and mass)[0]

  def run(mx, spec, q_table, reach_table, origin, voxel_size, r_max, targets, iterations):
    dt = mx.body_pos.dtype
    targets = targets.astype(dt)
    idx = voxel_ijk(targets, origin.astype(dt), voxel_size.astype(dt))
    inside = jnp.all((idx >= 0) & (idx < jnp.asarray(shape_np)), axis=-1)
    safe = jnp.clip(idx, 0, jnp.asarray(shape_np) - 1)
    reach = inside & reach_table[safe[:, 0], safe[:, 1], safe[:, 2]]
    stored = jnp.where(reach[:, None], q_table[safe[:, 0], safe[:, 1], safe[:, 2]], 0.0).astype(dt)
    u_min, u_max = (x.astype(dt) for x in coordinate_limits(chain, spec))

    def evaluate(q):  # tip error and Jacobian only: the mass matrix would triple the cost
      k = jax.vmap(lambda qq: kin(mx, qq, False))(q)
      return targets - k.tip, k.jac

    def step(state):
      # Evaluate the candidate; keep it if it reduces the tip error (then lower the damping 3x), else
      # keep the best pose so far and raise the damping 4x (a Levenberg-Marquardt safeguard around
      # dls_step: the error never grows); then propose the next candidate from the best pose.
      i, best, e_best, jac_best, cand, lam, gain = state
      e_c, jac_c = evaluate(cand)
      n_c, n_best = jnp.linalg.norm(e_c, axis=-1), jnp.linalg.norm(e_best, axis=-1)
      ok = n_c < n_best
      gain = jnp.where(ok, n_best - n_c, gain)  # error reduction of the last accepted step
      pick = lambda new, old: jnp.where(ok.reshape(ok.shape + (1,) * (new.ndim - 1)), new, old)
      best, e_best, jac_best = pick(cand, best), pick(e_c, e_best), pick(jac_c, jac_best)
      lam = jnp.clip(jnp.where(ok, lam / 3.0, lam * 4.0), damping * 1e-2, LAMBDA_MAX)
      # a step of the independent coordinates (the joints, unless the MJCF couples some)
      cand = jax.vmap(lambda j, ee, qq, la: chain.expand(clamped_step(
          j, ee, chain.reduce(qq), u_min, u_max, la, max_step)))(jac_best, e_best, best, lam)
      cand = jnp.where(reach[:, None], cand, stored)  # unreachable targets keep the stored zeros
      return i + 1, best, e_best, jac_best, cand, lam, gain

    def active(state):
      # stop early once every reachable target is well within the tolerance or has stalled (damping
      # at its cap, or the last accepted step gained less than STOP_FRACTION of the tolerance)
      i, _, e_best, _, _, lam, gain = state
      stop = STOP_FRACTION * tolerance
      err2 = jnp.sum(e_best * e_best, axis=-1)
      busy = reach & (err2 > stop ** 2) & (lam < LAMBDA_MAX) & (gain > stop)
      return (i == 0) | ((i <= iterations) & jnp.any(busy))

    # Trip 0 evaluates the stored pose (always accepted against an infinite error), trips
    # 1..iterations the DLS candidates; then the full kinematics (mass, gravity) at the best pose.
    e_inf = jnp.full_like(targets, jnp.inf)
    jac0 = jnp.zeros(stored.shape[:1] + (3, chain.num_coordinates), dt)
    lam0 = jnp.full(stored.shape[:1], damping, dt)
    init = (jnp.zeros((), jnp.int32), stored, e_inf, jac0, stored, lam0,
            jnp.full(stored.shape[:1], jnp.inf, dt))
    steps, q = jax.lax.while_loop(active, step, init)[:2]
    k = jax.vmap(lambda qq: kin(mx, qq, True))(q)
    a = composite.assess_batch(spec, k.jac, k.mass, q, bias=k.bias(gravity), model=model,
                               coupling=k.coupling)
    err = jnp.sqrt(jnp.sum((k.tip - targets) ** 2, axis=-1))
    dmi = dynamic.dynamic_manipulability_index(a.radius, r_max.astype(dt))
    zero = lambda x: jnp.where(reach.reshape(reach.shape + (1,) * (x.ndim - 1)), x, 0.0)
    fi, radius, jli, dmi = zero(a.fi), zero(a.radius), zero(a.jli), zero(dmi)
    return PoseResult(
        q=q, tip=k.tip, tip_error=err, reachable=reach, converged=reach & (err <= tolerance),
        fi=fi, dmi=dmi, jli=jli, ftm=composite.fingertip_manipulability(fi, dmi, jli),
        radius=radius, peak_forces=zero(a.peak_forces), voxel=safe, stored_q=stored,
        steps=jnp.maximum(steps - 1, 0))

  return jax.jit(run)


def check_map_hand(ftm_map, hand) -> None:
  """Raise FtmError unless ``hand`` has the map's finger with the same joints."""
  if ftm_map.finger not in hand.fingers:
    raise FtmError(f"the map is of finger {ftm_map.finger!r}, which this hand does not have "
                   f"(fingers {list(hand.fingers)})", source=hand.source, field="finger")
  joints = tuple(hand.finger(ftm_map.finger).joint_names)
  if tuple(ftm_map.joint_names) != joints:
    raise FtmError(f"the map's joints {list(ftm_map.joint_names)} differ from the hand's "
                   f"{list(joints)} for finger {ftm_map.finger!r}: the map was made from another "
                   "hand",
                   source=hand.source, field="joints")


def best_pose(ftm_map, hand, targets, *, iterations: int = ITERATIONS, damping: float = 1e-2,
              max_step: float = 0.01, tolerance: float = TOLERANCE,
              table: PoseTable | None = None) -> PoseResult:
  """The map's best configuration for each fingertip target, refined so the tip reaches the target.
  For target x: voxel ``rint((x - origin) / voxel_size)``; its stored best q (greatest FtM); then
  ``iterations`` DLS steps ``dq = J^T (J J^T + λ^2 I)^{-1} (x - tip(q))`` within the joint limits
  (:func:`ftm_jax.hand.ik.dls_step`), each accepted only if it reduces the tip error (otherwise
  the damping is raised 4x and the step retried from the same q; an accepted step lowers it 3x), so
  the error never exceeds that of the stored pose; then FI, DMI = R / ``map.r_max``, JLI and FtM at
  the refined q (eqs. 17, 20, 23, 24) with the map's ``model`` and ``gravity`` settings.

  Args:
    ftm_map: the finger's :class:`~ftm_jax.maps.ftm_map.FtmMap`.
    hand: the :class:`~ftm_jax.hand.model.Hand` the map was built from.
    targets: (T, 3) or (3,) fingertip targets in the hand frame (m).
    iterations: DLS steps (a runtime argument: changing it does not recompile).
    damping: initial DLS damping factor (``λ^2 = damping^2 tr(J J^T) / 3``), adapted per target.
    max_step: largest task-space correction per step (m).
    tolerance: tip error below which ``converged`` is True (m).
    table: the map's :func:`pose_table` (default: made now; pass one to skip the transfer of the
      map's tables to the device on repeated calls).

  Returns:
    A :class:`PoseResult` (fields with a leading T axis; none for a single (3,) target). Targets off
    the grid or in unreachable voxels: ``reachable`` False, q the stored zeros, metrics 0.

  Raises:
    FtmError: if the hand does not have the map's finger with the same joints.

  References:
    Li et al. 2024, Sec. III-E.
  """
  check_map_hand(ftm_map, hand)
  pts = np.asarray(targets, dtype=np.float64)
  single = pts.ndim == 1
  pts = np.atleast_2d(pts)
  if pts.ndim != 2 or pts.shape[1] != 3:
    raise ValueError(f"targets must have shape (T, 3) or (3,), got {np.shape(targets)}")
  if iterations < 0:
    raise ValueError(f"iterations must be >= 0, got {iterations}")
  mx = hand.mjx_model
  dt = mx.body_pos.dtype
  table = pose_table(ftm_map, dt) if table is None else table
  frame, chain = hand.frame, hand.finger(table.finger).chain
  settings = dict(damping=float(damping), max_step=float(max_step), model=table.model,
                  gravity=table.gravity, tolerance=float(tolerance))
  fn = cache.program(("maps.best_pose", frame, chain, len(pts), table.shape,
                      tuple(sorted(settings.items()))),
                     lambda: _program(frame, chain, len(pts), table.shape, **settings))
  out = fn(mx, hand.finger(table.finger).spec, table.q, table.reachable, table.origin,
           table.voxel_size, table.r_max, jnp.asarray(pts, dt), jnp.asarray(iterations, jnp.int32))
  if single:
    out = out._replace(**{f: getattr(out, f)[0] for f in PoseResult._fields if f != "steps"})
  return out
