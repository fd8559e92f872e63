"""Fingertip positions, translational Jacobians and finger mass matrices from MuJoCo MJX.

Only the MJX steps the metrics need run: ``kinematics`` (body poses), ``com_pos`` (composite inertias
and motion axes), ``crb`` and ``full_m`` (mass matrix), ``jac`` (point Jacobian), and, when gravity is
asked for, ``com_vel`` and ``rne`` (the bias force at zero velocity is ``G(q)``). No collision
detection, no constraint solve. Results are in the hand frame.

Everything is a pure function of the MJX model and q, batched with ``jax.vmap`` and differentiable in
q (and in the model's arrays, which the design optimisation uses).

References:
  Todorov, Erez, Tassa, "MuJoCo: a physics engine for model-based control", IROS 2012; MJX docs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.hand import mjx_import
from ftm_jax.hand.chain import FingerChain, HandFrame, assemble_qpos
from ftm_jax.hand.model import Hand


class FingerKinematics(NamedTuple):
  """Kinematics of one finger at one configuration, in the hand frame.

  Attributes:
    tip: (3,) fingertip position (m).
    jac: (3, m) translational Jacobian of the fingertip w.r.t. the finger's joints.
    mass: (m, m) the finger's block of the joint-space mass matrix (kg m^2).
    gravity: (m,) gravity torque ``G(q)`` (N m), or zeros when not asked for.
  """
  tip: jnp.ndarray
  jac: jnp.ndarray
  mass: jnp.ndarray
  gravity: jnp.ndarray


def kinematics_from_qpos(mx, qpos, chains: tuple[FingerChain, ...], frame_rotation, frame_origin,
                         *, mass: bool = True, gravity: bool = False):
  """All listed fingers' kinematics from one full configuration ``qpos`` (nq,) in one MJX pass.

  Args:
    mx: MJX model.
    qpos: (nq,) configuration.
    chains: the fingers' static :class:`~ftm_jax.hand.chain.FingerChain` s.
    frame_rotation: (3, 3) hand frame in world.
    frame_origin: (3,) hand frame origin in world.
    mass: compute the mass matrices (else zeros).
    gravity: compute gravity torques (else zeros).

  Returns:
    A tuple of :class:`FingerKinematics`, one per finger.
  """
  mjx = mjx_import.mjx()
  d = mjx.make_data(mx).replace(qpos=qpos)
  d = mjx.kinematics(mx, d)
  d = mjx.com_pos(mx, d)
  full = None
  if mass:
    d = mjx.crb(mx, d)
    full = mjx.full_m(mx, d)
  bias = None
  if gravity:
    d = mjx.com_vel(mx, d)
    d = mjx.rne(mx, d)
    bias = d.qfrc_bias
  rot = jnp.asarray(frame_rotation, d.xpos.dtype)
  org = jnp.asarray(frame_origin, d.xpos.dtype)
  out = []
  for f in chains:
    point = d.xpos[f.tip_body] + d.xmat[f.tip_body] @ jnp.asarray(f.tip_offset, d.xpos.dtype)
    jacp, _ = mjx.jac(mx, d, point, f.tip_body)  # (nv, 3)
    dof = np.asarray(f.dof_adr)
    m = len(dof)
    jw = jacp[dof, :].T
    mm = full[np.ix_(dof, dof)] if mass else jnp.zeros((m, m), d.xpos.dtype)
    g = bias[dof] if gravity else jnp.zeros((m,), d.xpos.dtype)
    out.append(FingerKinematics(rot.T @ (point - org), rot.T @ jw, mm, g))
  return tuple(out)


def chain_kinematics(mx, frame: HandFrame, chains: tuple[FingerChain, ...], qs, *, mass: bool = True,
                     gravity: bool = False):
  """:func:`kinematics_from_qpos` of per-finger configurations ``qs`` (one (m_f,) each), the other
  joints at ``frame.qpos0``, results in the hand frame."""
  qpos = assemble_qpos(frame, chains, qs, mx.body_pos.dtype)
  return kinematics_from_qpos(mx, qpos, chains, frame.rotation, frame.origin, mass=mass,
                              gravity=gravity)


def compiled_kinematics(hand: Hand, names: tuple[str, ...], *, mass: bool = True,
                        gravity: bool = False):
  """A jit-compiled ``fn(mx, qs) -> tuple[FingerKinematics]`` for the named fingers.

  ``qs`` is a tuple of per-finger configurations in ``names`` order; ``mx`` the MJX model (pass
  ``hand.mjx_model``, or a modified copy for design studies). Cached in :mod:`ftm_jax.cache` by the
  hand's static chains and frame, so hands that share them share the program.
  """
  frame, chains = hand.frame, hand.chains(tuple(names))

  def fn(mx, qs):
    return chain_kinematics(mx, frame, chains, qs, mass=mass, gravity=gravity)
  return cache.program(("hand.kinematics", frame, chains, mass, gravity), lambda: jax.jit(fn))


def finger_kinematics(hand: Hand, finger: str, q, *, gravity: bool = False,
                      mx=None) -> FingerKinematics:
  """Tip position, translational Jacobian and mass matrix of one finger at one configuration.

  The other joints stay at the model's reference configuration. Compose with ``jax.vmap`` for many
  configurations; differentiable in q.

  Args:
    hand: the :class:`Hand`.
    finger: finger name.
    q: (m,) joint configuration of the finger, in ``hand.fingers[finger].joint_names`` order.
    gravity: also compute the gravity torque ``G(q)``.
    mx: the MJX model (default ``hand.mjx_model``). Inside your own ``jax.jit``, a model read from
      ``hand`` is a constant of that program; pass it as an argument of the jitted function to
      keep it an input (e.g. to evaluate modified models with one compiled program).

  Returns:
    :class:`FingerKinematics` in the hand frame.
  """
  f = hand.finger(finger)
  q = jnp.asarray(q)
  if q.shape != (f.num_joints,):
    raise ValueError(f"q for finger {finger!r} must have shape ({f.num_joints},), got {q.shape}")
  fn = compiled_kinematics(hand, (finger,), gravity=gravity)
  return fn(hand.mjx_model if mx is None else mx, (q,))[0]


def hand_kinematics(hand: Hand, q: dict, *, gravity: bool = False,
                    mx=None) -> dict[str, FingerKinematics]:
  """Kinematics of every finger in ``q`` from one hand configuration, in one MJX pass.

  Args:
    hand: the :class:`Hand`.
    q: finger name -> (m,) configuration; fingers not given are not evaluated (their joints stay at
      the reference configuration).
    gravity: also compute gravity torques.
    mx: the MJX model (default ``hand.mjx_model``); see :func:`finger_kinematics`.

  Returns:
    finger name -> :class:`FingerKinematics`.
  """
  names = tuple(q)
  for n in names:
    f = hand.finger(n)
    if jnp.shape(q[n]) != (f.num_joints,):
      raise ValueError(f"q[{n!r}] must have shape ({f.num_joints},), got {jnp.shape(q[n])}")
  fn = compiled_kinematics(hand, names, gravity=gravity)
  res = fn(hand.mjx_model if mx is None else mx, tuple(jnp.asarray(q[n]) for n in names))
  return dict(zip(names, res))
