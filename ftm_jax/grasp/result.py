"""The answer of a grasp search, built from a search vector and an assignment.

References:
  Li et al. 2024, Sec. V.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.grasp import score as gs


class GraspResult(NamedTuple):
  """The answer of a grasp search.

  Attributes:
    feasible: whether a feasible pose was found (see :mod:`ftm_jax.grasp.score`) and, when the
      search verified its answers (``verify=True``), whether it passed verification: a result that
      failed verification is never feasible.
    pose: the best :class:`~ftm_jax.grasp.rotations.ObjectPose`, or None when not feasible (no pose
      is returned for a problem that was not satisfied).
    assignment: finger -> contact index (into ``problem.contacts``), or None when not feasible.
    objective: the searched quality: eq. 32 (``quality="ftm"``, the product of the fingers'
      interpolated FtM, N^n_f) or the wrench quality at the stored poses (``"wrench"``, N, exact
      LP); 0.0 when not feasible.
    ftm: finger -> interpolated FtM at its contact (N); empty when not feasible.
    contacts: finger -> (3,) contact point in the hand frame (m), or None.
    margins: finger -> eq. 33 value ``d0 . (x_o - x_f(i))`` (m); empty when not feasible.
    params: (7,) search vector of the pose, or None.
    trace: the in-search objective of the best answer's iterates, step by step (0 where
      infeasible), through every round of the gradient search; for PSO the best so far per
      iteration. With ``"wrench"`` it is the support-function estimate the search climbs.
    best_so_far: best feasible in-search objective over all starts up to each step (per iteration
      for PSO), same length as ``trace``.
    method: ``"adam"``, ``"pso"`` or ``"swarm"`` (the standard swarm).
    info: starts, steps, assignments searched, seconds, and a ``message`` when not feasible.
    quality: ``"ftm"`` or ``"wrench"``.
    eq32: eq. 32 of the answer (whatever the quality searched).
    wrench: the exact wrench quality of the answer at the maps' stored poses (N), when the search
      had the hand; else None.
    verification: the answer's :class:`~ftm_jax.grasp.verify.Verification` when the search verified
      it (the one that passed, or the best one's failure when none did); else None.
    alternatives: further answers of other starts, best first (feasible in the search; those the
      search verified carry their ``verification``).
  """
  feasible: bool
  pose: gr.ObjectPose | None
  assignment: dict | None
  objective: float
  ftm: dict
  contacts: dict | None
  margins: dict
  params: np.ndarray | None
  trace: np.ndarray
  best_so_far: np.ndarray
  method: str
  info: dict
  quality: str = "ftm"
  eq32: float = 0.0
  wrench: float | None = None
  verification: object = None
  alternatives: tuple = ()


def make_result(fields, problem: gp.GraspProblem, z, assign, *, trace, best_so_far, method,
                info, quality: str = "ftm") -> GraspResult:
  """A feasible :class:`GraspResult` from a search vector and an assignment (re-evaluated on the
  maps; the objective is eq. 32 until a wrench quality is filled in)."""
  dtype = fields.grid.dtype
  c = jnp.asarray(np.asarray(problem.contacts)[np.asarray(assign)], dtype)
  e, pts = jax.device_get(_evaluate_one(fields, c, jnp.asarray(problem.centre, dtype),
                                        jnp.asarray(problem.size, dtype), jnp.asarray(z, dtype)))
  ok = bool(e.feasible) if quality == "ftm" else bool(np.all(e.reachable) and np.all(e.margins > 0))
  if not ok:  # cannot happen for a kept iterate; guards the contract
    info = dict(info, message="the selected pose is not feasible on re-evaluation")
    return empty(trace, best_so_far, method, info, quality)
  pose = gr.params_to_pose(z)
  names = problem.fingers
  return GraspResult(
      feasible=True, pose=pose, assignment={n: int(a) for n, a in zip(names, assign)},
      objective=float(e.objective), ftm={n: float(v) for n, v in zip(names, e.ftm)},
      contacts={n: np.asarray(p, np.float64) for n, p in zip(names, np.asarray(pts))},
      margins={n: float(v) for n, v in zip(names, e.margins)}, params=np.asarray(z, np.float64),
      trace=np.asarray(trace), best_so_far=np.asarray(best_so_far), method=method, info=info,
      quality=quality, eq32=float(e.eq32))


@jax.jit
def _evaluate_one(fields, contacts, centre, size, z):
  """Re-evaluation of a kept answer: eq. 33 > 0 exactly (the search kept it with a margin of
  ``FEASIBLE_TOL`` times the size, far above float32 rounding). The pose's reachability and eq. 33
  are what this checks; the quality and the collisions are the search's."""
  return (gs.evaluate(fields, contacts, centre, size, z, tol=0.0),
          gr.contact_points(z, contacts))


def empty(trace, best_so_far, method, info, quality: str = "ftm") -> GraspResult:
  """The infeasible :class:`GraspResult` (no pose)."""
  return GraspResult(False, None, None, 0.0, {}, None, {}, None, np.asarray(trace),
                     np.asarray(best_so_far), method, info, quality)
