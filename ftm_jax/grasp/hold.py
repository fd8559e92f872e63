"""How well a grasp holds, from the hand's own fingers at given poses: the exact wrench quality and
the object's weight resisted in six directions (:mod:`ftm_jax.grasp.wrench`).

For a grasp (object pose, assignment) and a configuration per grasping finger (the maps' stored
poses during the search, the IK solution in verification), each finger's fingertip force polytope
comes from its Jacobian at that configuration (MuJoCo's C API,
:func:`ftm_jax.hand.mujoco_c.mujoco_kinematics`), the contacts are the object's contact points with
inward normals from its surface, and one compiled program computes

* the wrench quality Q (N, ray shooting with restarts, :func:`ftm_jax.grasp.wrench.quality`);
* the largest force resisted along +x, +y, +z, -x, -y, -z of the hand frame at the object's centre
  of mass (N, one ray LP each, :func:`ftm_jax.grasp.wrench.resistance`): the object's weight ``m g``
  is held in every direction when each is at least ``m g``; with the contact forces that do it.

The LPs run in float64 whatever JAX's default (``jax.enable_x64`` around the call): float32's 1e-4
tolerance leaves some ray LPs of these 15-row programs unconverged, which would read as Q = 0.

References:
  Ferrari, Canny, "Planning optimal grasps", ICRA 1992.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.grasp import wrench as gw
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mujoco_kinematics


def check_fingers(hand: Hand, fingers) -> None:
  """Refuse fingers whose force polytope the grasp checks do not build: the wrench quality, the
  weight checks and the simulation take a finger's constant C and box limits with every joint
  independent (the paper's model, as the search's stored poses do).

  Args:
    hand: the hand.
    fingers: the grasping fingers' names.

  Raises:
    FtmError: naming the finger, for one whose joints are coupled by MJCF equalities (k < m
      independent coordinates), whose moment arms come from MJCF tendons (C(q)), or whose tendon
      forces share actuators (``constraints``, A f <= b).
  """
  for name in fingers:
    f = hand.finger(name)
    why = None
    if f.chain.coupling is not None:
      why = "its joints are coupled by the MJCF's equalities"
    elif f.chain.inputs is not None:
      why = "its moment arms C(q) come from the MJCF's tendons"
    elif f.spec.constraints is not None:
      why = "its tendon forces share actuators (constraints A f <= b)"
    if why is not None:
      raise FtmError(f"grasp checks (wrench quality, weight, simulation) model a finger with "
                     f"independent joints, a constant C and box tendon limits; {why}. Maps and "
                     "FtM of this finger are supported; its grasps are not yet",
                     source=hand.source, finger=name, field="fingers")


class Hold(NamedTuple):
  """A grasp's wrench quality and weight resistance.

  Attributes:
    quality: the wrench quality Q (N); 0 when some wrench cannot be resisted.
    converged: every ray LP of Q finished.
    resisted: (6,) largest force resisted along +x, +y, +z, -x, -y, -z (N).
    weight: the object's weight ``m g`` (N).
    holds_weight: every entry of ``resisted`` is at least ``weight``.
    forces: (6, c, 3) contact forces (N) at each largest resisted force.
    points: (c, 3) contact points (hand frame, m), in ``problem.fingers`` order.
    normals: (c, 3) inward unit normals (hand frame).
    centre: (3,) the object's centre (of mass) the wrenches are taken about (hand frame, m).
    torque_scale: L (m).
    friction: mu.
    edges: pyramid edges k.
  """
  quality: float
  converged: bool
  resisted: np.ndarray
  weight: float
  holds_weight: bool
  forces: np.ndarray
  points: np.ndarray
  normals: np.ndarray
  centre: np.ndarray
  torque_scale: float
  friction: float
  edges: int


def contacts_of(problem: gp.GraspProblem, pose: gr.ObjectPose, assignment: dict):
  """Hand-frame contact points and inward unit normals (c, 3) of the assigned contacts, in
  ``problem.fingers`` order.

  Raises:
    FtmError: the problem has no surface normals.
  """
  if problem.normals is None:
    raise FtmError("the wrench quality needs the contacts' surface normals (make the problem from "
                   "an object, or give normals)", field="normals")
  idx = [assignment[n] for n in problem.fingers]
  rot = pose.rotation_matrix()
  pts = pose.transform(np.asarray(problem.contacts)[idx])
  nrm = -(np.asarray(problem.normals)[idx] @ rot.T)
  return pts, nrm


def polytopes(hand: Hand, fingers, q: dict, dtype) -> gw.FingertipPolytope:
  """The fingertip force polytopes (stacked, generators padded) of fingers at configurations."""
  kin = mujoco_kinematics(hand, {n: q[n] for n in fingers})
  out = []
  for n in fingers:
    spec = hand.finger(n).spec
    tc, tg = gw.torque_zonotope(spec.coupling, spec.f_min, spec.f_max)
    out.append(gw.fingertip_polytope(jnp.asarray(kin[n][1], dtype), jnp.asarray(tc, dtype),
                                     jnp.asarray(tg, dtype)))
  n_max = max(p.generators.shape[-1] for p in out)
  out = [gw.pad_generators(p, n_max) for p in out]
  return gw.FingertipPolytope(*(jnp.stack(v) for v in zip(*out)))


@functools.partial(jax.jit, static_argnames=("edges", "refine", "iterations"))
def _program(points, normals, centre, scale, polys, mu, disturbances, directions, *, edges, refine,
             iterations):
  ws = gw.wrench_set(gw.Contacts(points, normals, centre, scale), polys, mu, edges)
  q = gw.quality(ws, directions=directions, refine=refine, iterations=iterations)
  r = gw.resistance(ws, disturbances, iterations=iterations)
  return q, r


def assess_hold(hand: Hand, problem: gp.GraspProblem, pose: gr.ObjectPose, assignment: dict, q: dict, *,
         friction: float | None = None, edges: int = gw.PYRAMID_EDGES,
         torque_scale: float | None = None, refine: int = gw.REFINE,
         iterations: int = gw.ITERATIONS) -> Hold:
  """The wrench quality and weight resistance of a grasp with the fingers at ``q``.

  Args:
    hand: the hand.
    problem: the problem (normals, mass, friction).
    pose: the object pose.
    assignment: finger -> contact index.
    q: finger name -> configuration of every grasping finger.
    friction: mu (default ``problem.friction``).
    edges: friction-pyramid edges.
    torque_scale: L (default ``problem.size``).
    refine: refinement rounds of the quality's ray shooting.
    iterations: interior-point iterations per LP.

  Returns:
    A :class:`Hold`.
  """
  mu = problem.friction if friction is None else float(friction)
  scale = problem.size if torque_scale is None else float(torque_scale)
  pts, nrm = contacts_of(problem, pose, assignment)
  with jax.enable_x64(True):
    dtype = jnp.float64
    polys = polytopes(hand, problem.fingers, q, dtype)
    f = lambda x: jnp.asarray(x, dtype)
    qual, res = jax.device_get(_program(
        f(pts), f(nrm), f(pose.centre(problem)), f(scale), polys, f(mu), f(gw.force_directions()),
        f(gw.DIRECTIONS), edges=int(edges), refine=int(refine), iterations=int(iterations)))
  weight = problem.mass * gw.GRAVITY
  resisted = np.asarray(res.value, np.float64)
  return Hold(quality=float(qual.radius), converged=bool(qual.converged), resisted=resisted,
              weight=weight, holds_weight=bool(np.all(res.resisted) and np.all(resisted >= weight)),
              forces=np.asarray(res.forces, np.float64), points=pts, normals=nrm,
              centre=pose.centre(problem), torque_scale=scale, friction=mu, edges=int(edges))
