"""A grasp held in simulation: the object as a free body in MuJoCo, the fingers driven by tendon
forces within their limits, gravity in six directions and a growing disturbance.

For each of the six directions ``d`` (+x, +y, +z, -x, -y, -z of the hand frame):

1. the scene (:func:`ftm_jax.grasp.scene.grasp_scene`: the object with its mass, inertia and friction
   ``mu``) starts with the fingers at the verified configuration ``q*`` (the IK solution), the
   object at the grasp's pose, at rest, gravity ``9.81 d``;
2. the planned contact forces for a load ``L`` along d (force at the centre of mass, N) are

       f_i(L) = min(1, L / s_d) f*_i + g a_i n_i,

   where ``s_d`` and ``f*`` are the largest load the grasp resists along d and its contact forces,
   from the wrench LP at ``q*`` (:func:`ftm_jax.grasp.wrench.resistance`): scaled down they stay in
   every friction cone and force polytope (both contain 0) and balance L. The second term is a
   squeeze along the inward normals ``n_i``: ``a = argmin {|sum_i G_i n_i a_i| : a >= 0, max a = 1}``
   (non-negative least squares), the normal forces that come nearest to no net wrench (exactly none
   for a sphere's or an opposition grasp's contacts), ``g = grip`` newtons at the most loaded
   contact. Adding a normal force keeps a force in its friction cone;
3. every ``control_every`` steps each grasping finger commands
   ``tau = J(q)^T f_i(L) + Kp (q* - q) - Kd dq`` (feed-forward contact force plus a stiffness that
   holds the pose) and realises it with tendon forces within their limits,
   ``t = argmin {|C t - tau| : f_min <= t <= f_max}`` (bounded least squares), applying ``C t``: every
   finger torque comes from admissible tendon forces. The fingers' own weight is compensated
   (``gravcomp``, the paper's gravity-free fingers); the fingers that do not grasp are held at the
   reference configuration by joint stiffness;
4. for ``settle_time`` the object is pinned where the grasp puts it while the fingers press on it
   (the verified pose lets a fingertip penetrate the object by up to the contact tolerance, which
   MuJoCo's soft contacts would otherwise resolve as a kick); then it is released, and gravity acts
   alone for ``hold_time`` seconds: the grasp *holds* along d when the object's centre stays
   within ``position_tolerance`` of where it was released and its orientation within
   ``rotation_tolerance``;
5. then a force along d on the object grows at ``ramp_rate`` N/s (the planned forces follow the
   load ``m g + F``) until the object leaves the same tolerances or ``ramp_time`` ends: the largest
   disturbance held along d is ``F`` at that moment.

The grasp is held when it holds in all six directions; the largest disturbance it holds is the
smallest over the directions. Deterministic (MuJoCo's step is), bounded in time (at most
``6 (settle_time + hold_time + ramp_time) / timestep`` steps).

References:
  Todorov, Erez, Tassa, "MuJoCo: a physics engine for model-based control", IROS 2012.
  Stark, Parker, "Bounded-variable least-squares: an algorithm and applications", Computational
  Statistics 10, 1995 (the tendon forces, ``scipy.optimize.lsq_linear(method="bvls")``).
"""

from __future__ import annotations

import copy
import time
from typing import NamedTuple

import mujoco
import numpy as np
from scipy.optimize import lsq_linear, nnls

from ftm_jax.grasp import hold as gh
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import scene as gsc
from ftm_jax.grasp import wrench as gw
from ftm_jax.hand import links
from ftm_jax.hand.model import Hand

DIRECTION_NAMES = ("+x", "+y", "+z", "-x", "-y", "-z")


class DirectionResult(NamedTuple):
  """One direction of gravity and disturbance.

  Attributes:
    direction: ``"+x"`` ... ``"-z"`` (hand frame).
    held: the object stayed within the tolerances under gravity for ``hold_time``.
    displacement: the largest displacement of the object's centre during the hold (m).
    rotation: the largest rotation during the hold (rad).
    disturbance: the largest disturbance force held along the direction (N; 0 if not held).
    planned: the largest load the wrench LP says the grasp resists along it (N).
    slipped_at: simulated time (s) the object left the tolerances, or None.
  """
  direction: str
  held: bool
  displacement: float
  rotation: float
  disturbance: float
  planned: float
  slipped_at: float | None


class Simulation(NamedTuple):
  """The grasp in simulation.

  Attributes:
    held: held under gravity in all six directions.
    directions: the six :class:`DirectionResult`.
    largest_disturbance: the smallest over the directions of the largest disturbance held (N).
    status: ``"held"`` or which directions failed.
    settings: tolerances, times, gains, rates.
    seconds: wall time (CPU) of the simulation.
  """
  held: bool
  directions: tuple
  largest_disturbance: float
  status: str
  settings: dict
  seconds: float


def _rotation_angle(q0, q1) -> float:
  """Angle (rad) between two unit quaternions (w, x, y, z)."""
  return float(2.0 * np.arccos(np.clip(abs(np.dot(q0, q1)), 0.0, 1.0)))


def simulate_grasp(hand: Hand, problem: gp.GraspProblem, result, q: dict, *,
                   friction: float | None = None, edges: int = gw.PYRAMID_EDGES,
                   torque_scale: float | None = None, hold_time: float = 0.5,
                   ramp_time: float = 1.5, ramp_rate: float | None = None,
                   timestep: float = 1e-3, control_every: int = 4,
                   position_tolerance: float = 3e-3, rotation_tolerance: float = 0.0873,
                   stiffness: float = 2.0, damping: float = 0.02,
                   other_stiffness: float = 5.0, grip: float = 2.0,
                   settle_time: float = 0.2) -> Simulation:
  """Hold the grasp in MuJoCo under gravity in six directions, then under a growing disturbance
  (module docstring).

  Args:
    hand: the hand.
    problem: the problem (shape, mass, friction).
    result: the grasp (its pose and assignment).
    q: finger name -> the verified configuration of every grasping finger.
    friction: mu (default ``problem.friction``; the scene uses the problem's).
    edges: friction-pyramid edges of the planned forces.
    torque_scale: L of the planning LP (default ``problem.size``).
    hold_time: seconds of gravity alone per direction.
    ramp_time: the longest the disturbance grows per direction (s).
    ramp_rate: its growth (N/s); default ``1.5 s_max / ramp_time`` with ``s_max`` the largest
      planned load over the directions (at least 1 N/s).
    timestep: simulation step (s).
    control_every: steps between tendon-force updates.
    position_tolerance: allowed displacement of the object's centre (m).
    rotation_tolerance: allowed rotation (rad; default 5 degrees).
    stiffness: joint stiffness holding the fingers' pose (N m / rad).
    damping: joint damping (N m s / rad).
    other_stiffness: stiffness holding the non-grasping joints at the reference (N m / rad).
    grip: the squeeze's normal force at the most loaded contact (N).
    settle_time: seconds the object is pinned while the fingers press on it, before release.

  Returns:
    A :class:`Simulation`.
  """
  t_start = time.process_time()
  scene = gsc.grasp_scene(hand, problem)
  base = scene.model
  fingers = problem.fingers
  plan = gh.assess_hold(hand, problem, result.pose, result.assignment, q, friction=friction, edges=edges,
                 torque_scale=torque_scale)
  planned = np.asarray(plan.resisted, np.float64)                           # (6,) N
  weight = problem.mass * gw.GRAVITY
  rate = ramp_rate if ramp_rate is not None else max(1.5 * float(planned.max()) / ramp_time, 1.0)
  rot_hand = np.asarray(hand.frame_rotation)
  specs = {n: hand.finger(n).spec for n in fingers}
  dofs = {n: np.asarray(hand.finger(n).dof_adr) for n in fingers}
  adrs = {n: np.asarray(hand.finger(n).qpos_adr) for n in fingers}
  tips = {n: (int(hand.finger(n).tip_body), hand.finger(n).tip_offset) for n in fingers}
  moving = set()
  for n in fingers:
    moving.update(links.finger_bodies(hand, n))
  other_dofs = [int(base.jnt_dofadr[j]) for j in range(hand.mj_model.njnt)
                if int(base.jnt_bodyid[j]) not in moving]
  other_adr = [int(base.jnt_qposadr[j]) for j in range(hand.mj_model.njnt)
               if int(base.jnt_bodyid[j]) not in moving]
  m = _copy_model(base, hand, timestep)
  squeeze = grip * _squeeze(plan)
  steps_settle = int(round(settle_time / timestep))
  steps_hold = int(round(hold_time / timestep))
  steps_ramp = int(round(ramp_time / timestep))
  out = []
  jacp = np.zeros((3, m.nv))
  for k, name in enumerate(DIRECTION_NAMES):
    d_hand = np.zeros(3)
    d_hand[k % 3] = 1.0 if k < 3 else -1.0
    m.opt.gravity[:] = gw.GRAVITY * (rot_hand @ d_hand)
    data = gsc.place(scene._replace(model=m), hand, problem, result.pose, q)
    pinned = data.qpos[scene.qpos_adr:scene.qpos_adr + 7].copy()
    f_star = np.asarray(plan.forces[k], np.float64)                         # (c, 3) at planned[k]
    s_max = float(planned[k])
    worst_x = worst_r = 0.0
    held, slipped_at, disturbance = True, None, 0.0
    for step in range(-steps_settle, steps_hold + steps_ramp):
      t = step * timestep
      extra = rate * max(t - hold_time, 0.0)
      if step % control_every == 0:
        load = weight + extra
        plan_f = (min(1.0, load / s_max) * f_star if s_max > 0 else np.zeros_like(f_star)) + squeeze
        mujoco.mj_kinematics(m, data)
        mujoco.mj_comPos(m, data)
        data.qfrc_applied[:] = 0.0
        for i, n in enumerate(fingers):
          body, off = tips[n]
          x = data.xpos[body] + data.xmat[body].reshape(3, 3) @ off
          mujoco.mj_jac(m, data, jacp, None, x, body)
          jac_w = jacp[:, dofs[n]]
          f_world = rot_hand @ plan_f[i]
          tau = (jac_w.T @ f_world + stiffness * (q[n] - data.qpos[adrs[n]])
                 - damping * data.qvel[dofs[n]])
          s = specs[n]
          c = np.asarray(s.coupling, np.float64)
          lo = np.broadcast_to(np.asarray(s.f_min, np.float64), (c.shape[1],))
          hi = np.broadcast_to(np.asarray(s.f_max, np.float64), (c.shape[1],))
          tendon = lsq_linear(c, tau, bounds=(lo, hi), method="bvls").x
          data.qfrc_applied[dofs[n]] = c @ tendon
        if other_dofs:
          data.qfrc_applied[other_dofs] = (other_stiffness * (hand.qpos0[other_adr]
                                                              - data.qpos[other_adr])
                                           - damping * data.qvel[other_dofs])
      data.xfrc_applied[scene.body, :3] = extra * (rot_hand @ d_hand)
      mujoco.mj_step(m, data)
      if step < 0:  # settling: the object stays pinned
        data.qpos[scene.qpos_adr:scene.qpos_adr + 7] = pinned
        data.qvel[scene.dof_adr:scene.dof_adr + 6] = 0.0
        continue
      if step == 0:
        x0 = data.qpos[scene.qpos_adr:scene.qpos_adr + 3].copy()
        r0 = data.qpos[scene.qpos_adr + 3:scene.qpos_adr + 7].copy()
      dx = float(np.linalg.norm(data.qpos[scene.qpos_adr:scene.qpos_adr + 3] - x0))
      dr = _rotation_angle(r0, data.qpos[scene.qpos_adr + 3:scene.qpos_adr + 7])
      bad = dx > position_tolerance or dr > rotation_tolerance or not np.isfinite(dx)
      if step < steps_hold:
        worst_x, worst_r = max(worst_x, dx), max(worst_r, dr)
        if bad:
          held, slipped_at = False, t + timestep
          break
      elif bad:
        slipped_at = t + timestep
        break
      disturbance = extra
    out.append(DirectionResult(name, held, worst_x, worst_r, disturbance if held else 0.0, s_max,
                               slipped_at))
  all_held = all(r.held for r in out)
  failed = [r.direction for r in out if not r.held]
  status = "held" if all_held else f"slipped under gravity along {', '.join(failed)}"
  settings = {"hold_time_s": hold_time, "ramp_time_s": ramp_time, "ramp_rate_n_per_s": rate,
              "timestep_s": timestep, "control_every": control_every,
              "position_tolerance_m": position_tolerance,
              "rotation_tolerance_rad": rotation_tolerance, "stiffness": stiffness,
              "damping": damping, "other_stiffness": other_stiffness,
              "mass_kg": problem.mass, "friction": problem.friction, "edges": int(edges),
              "grip_n": grip, "settle_time_s": settle_time}
  return Simulation(all_held, tuple(out), float(min(r.disturbance for r in out)), status,
                    settings, time.process_time() - t_start)


def _squeeze(plan) -> np.ndarray:
  """(c, 3) unit-scaled squeeze forces ``a_i n_i`` (``max a = 1``), ``a >= 0`` minimising the net
  wrench ``|sum_i G_i n_i a_i|`` (non-negative least squares with the sum of a fixed to 1)."""
  pts, nrm, L = plan.points, plan.normals, plan.torque_scale
  centre = np.mean(pts, axis=0) if plan.centre is None else plan.centre
  cols = [np.concatenate([n, np.cross(p - centre, n) / L]) for p, n in zip(pts, nrm)]
  a_mat = np.stack(cols, axis=1)                                            # (6, c)
  big = 1e3 * max(float(np.abs(a_mat).max()), 1.0)
  a_aug = np.vstack([a_mat, big * np.ones((1, a_mat.shape[1]))])
  b_aug = np.concatenate([np.zeros(6), [big]])
  a = nnls(a_aug, b_aug)[0]
  a = a / max(float(a.max()), 1e-12)
  return a[:, None] * nrm


def _copy_model(base: mujoco.MjModel, hand: Hand, timestep: float) -> mujoco.MjModel:
  """A copy of the scene to simulate: the step, elliptic friction cones (impratio 10), and the
  hand's bodies gravity-compensated."""
  m = copy.deepcopy(base)
  m.opt.timestep = timestep
  m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
  m.opt.impratio = 10.0
  m.body_gravcomp[1:hand.mj_model.nbody] = 1.0
  return m

