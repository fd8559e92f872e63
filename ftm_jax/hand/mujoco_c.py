"""MuJoCo's C API on a hand: kinematics and inverse kinematics independent of MJX.

The maps are built with MJX; verification (of grasps, of pose lookups) re-derives what it needs
here, from MuJoCo's own C implementation, with no compilation. MJX and the C API agree to ~1e-8
(``tests/hand/test_hand_kinematics_vs_mujoco.py``).

References:
  Todorov, Erez, Tassa, "MuJoCo: a physics engine for model-based control", IROS 2012.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from ftm_jax.hand.ik import dls_step
from ftm_jax.hand.model import Hand


def mj_data_at(hand: Hand, q: dict) -> mujoco.MjData:
  """MuJoCo C-API data after ``mj_kinematics`` with the given fingers at ``q`` (finger name -> (m,)
  configuration) and every other joint at ``hand.qpos0``."""
  d = mujoco.MjData(hand.mj_model)
  d.qpos[:] = hand.qpos0
  for n, qn in q.items():
    d.qpos[hand.finger(n).qpos_adr] = np.asarray(qn, np.float64)
  mujoco.mj_kinematics(hand.mj_model, d)
  return d


def mujoco_kinematics(hand: Hand, q: dict, *, mass: bool = False) -> dict:
  """Tip, translational Jacobian (and mass block) of fingers from MuJoCo's C API, hand frame.

  Args:
    hand: the hand.
    q: finger name -> (m,) configuration; the other joints stay at ``hand.qpos0``.
    mass: also return the finger's block of the joint-space mass matrix.

  Returns:
    finger name -> ``(tip (3,), jac (3, m), mass (m, m) or None)``, float64.
  """
  m = hand.mj_model
  d = mj_data_at(hand, q)
  mujoco.mj_comPos(m, d)
  full = None
  if mass:
    mujoco.mj_crb(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  out = {}
  jacp = np.zeros((3, m.nv))
  for n in q:
    f = hand.finger(n)
    x = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset
    mujoco.mj_jac(m, d, jacp, None, x, f.tip_body)
    dof = np.asarray(f.dof_adr)
    out[n] = (rot.T @ (x - org), rot.T @ jacp[:, dof],
              None if full is None else full[np.ix_(dof, dof)].copy())
  return out


@functools.partial(jax.jit, static_argnames=("damping",))
def _dls_step(jac, err, q, q_min, q_max, damping):
  return dls_step(jac, err, q, q_min, q_max, damping=damping)


def solve_ik(hand: Hand, targets: dict, start: dict, *, iterations: int = 100,
             damping: float = 1e-2, tol: float = 1e-7) -> dict:
  """IK of fingers to exact points on MuJoCo C kinematics, by damped least squares
  (:func:`ftm_jax.hand.ik.dls_step`, joint limits respected), until each tip is within ``tol`` of its
  target or ``iterations`` run out.

  Args:
    hand: the hand.
    targets: finger name -> (3,) target, hand frame (m).
    start: finger name -> (m,) start configuration.
    iterations: the most DLS iterations per finger.
    damping: DLS damping.
    tol: tip tolerance (m).

  Returns:
    finger name -> (m,) solution (float64).
  """
  out = {}
  for n, target in targets.items():
    spec = hand.finger(n).spec
    qn = np.asarray(start[n], np.float64).copy()
    for _ in range(iterations):
      tip, jac, _ = mujoco_kinematics(hand, {n: qn})[n]
      err = np.asarray(target, np.float64) - tip
      if np.linalg.norm(err) <= tol:
        break
      qn = np.asarray(_dls_step(jnp.asarray(jac), jnp.asarray(err), jnp.asarray(qn),
                                jnp.asarray(spec.q_min), jnp.asarray(spec.q_max), damping=damping),
                      np.float64)
    out[n] = qn
  return out


def jacobians_at(hand: Hand, name: str, qs) -> tuple[np.ndarray, np.ndarray]:
  """Fingertips and translational Jacobians of one finger at many configurations, MuJoCo C API.

  Args:
    hand: the hand.
    name: the finger.
    qs: (B, m) configurations (the other joints at ``hand.qpos0``).

  Returns:
    ``(tips (B, 3), jacs (B, 3, m))`` in the hand frame, float64.
  """
  qs = np.asarray(qs, np.float64)
  m = hand.mj_model
  f = hand.finger(name)
  d = mujoco.MjData(m)
  d.qpos[:] = hand.qpos0
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  adr, dof = f.qpos_adr, np.asarray(f.dof_adr)
  tips = np.empty((qs.shape[0], 3))
  jacs = np.empty((qs.shape[0], 3, len(dof)))
  jacp = np.zeros((3, m.nv))
  for i, qi in enumerate(qs):
    d.qpos[adr] = qi
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    x = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset
    mujoco.mj_jac(m, d, jacp, None, x, f.tip_body)
    tips[i] = rot.T @ (x - org)
    jacs[i] = rot.T @ jacp[:, dof]
  return tips, jacs
