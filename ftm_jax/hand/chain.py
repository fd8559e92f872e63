"""Static, hashable descriptions of a hand's finger chains, and the assembly of a full ``qpos``.

A compiled program needs to know, of each finger, where its joints sit in ``qpos`` and ``qvel``,
which body carries its fingertip and where on it, how its joints depend on its independent
coordinates (:class:`JointCoupling`, from the MJCF's equality constraints) and which MJCF actuators
and tendons drive it (:class:`Input`); of the hand, the reference configuration and the hand frame.
These are plain tuples here, so they can key programs in :mod:`ftm_jax.cache` and be closed over by
them: two hands with the same chains share their compiled programs, whatever their force limits or
link lengths (those are program arguments).

Coordinates. A finger has m joints ``q`` and ``k <= m`` independent coordinates ``u``: the joints that
no equality constraint makes dependent, in chain order. ``q = q(u)`` (:meth:`JointCoupling.expand`)
puts every dependent joint at its polynomial of another joint (``<equality><joint>``) or at its
linear relation with the others (``<equality><tendon>`` between fixed tendons), and
``S = dq/du`` maps velocities: the finger is assessed in u, with ``J S``, ``S^T M S`` and
``S^T C`` (:mod:`ftm_jax.hand.kinematics`).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class Dependent:
  """A joint that an equality constraint makes a function of the others.

  ``q[joint] = offset + sum_i poly[i] * (q[source] - source_ref)**i + sum_(j, a) in linear: a q[j]``
  (positions within the finger's joints; ``source`` -1 when there is no polynomial term): MuJoCo's
  ``<equality><joint>`` (a quartic of the other joint about the reference configuration) and a
  linear ``<equality><tendon>`` between fixed tendons, solved for one of its joints.

  Attributes:
    joint: position of the dependent joint.
    source: position of the joint of the polynomial (-1: none).
    poly: polynomial coefficients, constant term first.
    offset: constant added (the dependent joint's reference position, for a joint equality).
    source_ref: the source joint's reference position.
    linear: ``(position, coefficient)`` pairs of a linear term.
    origin: the MJCF equality it comes from (for messages).
  """
  joint: int
  source: int
  poly: tuple[float, ...]
  offset: float = 0.0
  source_ref: float = 0.0
  linear: tuple[tuple[int, float], ...] = ()
  origin: str = ""


@dataclass(frozen=True)
class JointCoupling:
  """How a finger's m joints depend on its k independent coordinates.

  Attributes:
    free: positions (within the finger's joints) of the independent coordinates, in chain order.
    dependent: the dependent joints, in an order where every term a joint depends on comes first.
  """
  free: tuple[int, ...]
  dependent: tuple[Dependent, ...]

  @property
  def num_joints(self) -> int:
    return len(self.free) + len(self.dependent)

  def expand(self, u):
    """The full joint configuration ``q(u)`` (m, *batch) of the independent coordinates u
    (k, *batch) (traceable)."""
    u = jnp.asarray(u)
    q = [None] * self.num_joints
    for i, pos in enumerate(self.free):
      q[pos] = u[i]
    for d in self.dependent:
      val = jnp.zeros_like(u[0]) + d.offset
      if d.source >= 0:
        x = q[d.source] - d.source_ref
        power = jnp.ones_like(u[0])
        for c in d.poly:
          val = val + c * power
          power = power * x
      for j, a in d.linear:
        val = val + a * q[j]
      q[d.joint] = val
    return jnp.stack(q)

  def reduce(self, q):
    """The independent coordinates ``u`` (k, *batch) of a full configuration q (m, *batch)."""
    return jnp.asarray(q)[np.asarray(self.free)]


@dataclass(frozen=True)
class Input:
  """One actuated input of a finger, a column of its coupling matrix C (joint torque per unit input).

  Attributes:
    kind: ``"tendon"`` (an MJCF tendon pulled with force f >= 0 gives joint torque ``-gear ten_J^T f``:
      flexion shortens a flexor, so its moment arms ``dL/dq`` are negative) or ``"joint"`` (a joint
      actuator: torque ``gear f`` on that joint).
    index: the MJCF tendon id (``"tendon"``) or the joint's position in the finger (``"joint"``).
    gear: the actuator's gear (1 for a tendon named without an actuator).
    name: the MJCF actuator's or tendon's name (for messages and reports).
  """
  kind: str
  index: int
  gear: float
  name: str


@dataclass(frozen=True)
class FingerChain:
  """One finger's serial chain in a compiled MuJoCo model.

  Attributes:
    name: finger name.
    qpos_adr: indices of its joints in ``qpos``, proximal to distal.
    dof_adr: indices of its joints in ``qvel`` (the Jacobian's columns).
    tip_body: id of the body the fingertip is fixed to.
    tip_offset: fingertip position in that body's frame (m).
    coupling: how the joints depend on the independent coordinates; None: every joint independent.
    inputs: the MJCF actuators and tendons whose moment arms make the coupling matrix C(q), one per
      column; None: C is the spec's constant matrix.
    passive: add the MJCF's passive joint torques (tendon and joint springs at zero velocity) to the
      bias.
    springs: the MJCF tendons with a spring (nonzero stiffness in the loaded model) whose path can
      move with the finger's joints: the tendon springs of its passive torque. A design study may
      change their stiffness and rest lengths; a spring given to another tendon of a modified
      model is not seen.
  """
  name: str
  qpos_adr: tuple[int, ...]
  dof_adr: tuple[int, ...]
  tip_body: int
  tip_offset: tuple[float, float, float]
  coupling: JointCoupling | None = None
  inputs: tuple[Input, ...] | None = None
  passive: bool = False
  springs: tuple[int, ...] = ()

  @property
  def num_joints(self) -> int:
    return len(self.qpos_adr)

  @property
  def num_coordinates(self) -> int:
    """k: the independent coordinates (the joints, when no equality couples them)."""
    return self.num_joints if self.coupling is None else len(self.coupling.free)

  def expand(self, u):
    """``q(u)``: the full joint configuration of the independent coordinates (identity if the
    joints are independent)."""
    return u if self.coupling is None else self.coupling.expand(u)

  def reduce(self, q):
    """The independent coordinates of a full joint configuration."""
    return q if self.coupling is None else self.coupling.reduce(q)

  @property
  def stream(self) -> int:
    """A stable 32-bit number of the finger's name: its candidates' own random stream
    (``jax.random.fold_in(key, chain.stream)``), the same whichever fingers are built with it."""
    return zlib.crc32(self.name.encode("utf-8"))


@dataclass(frozen=True)
class HandFrame:
  """What a program needs of a hand besides its chains.

  ``world = rotation @ x_hand + origin``.

  Attributes:
    qpos0: (nq,) reference configuration; joints of no finger stay there.
    rotation: (3, 3) hand-frame axes in world coordinates, row-major.
    origin: (3,) hand-frame origin in world coordinates.
  """
  qpos0: tuple[float, ...]
  rotation: tuple[tuple[float, float, float], ...]
  origin: tuple[float, float, float]

  @staticmethod
  def of(qpos0, rotation, origin) -> "HandFrame":
    return HandFrame(tuple(float(x) for x in np.asarray(qpos0, np.float64).reshape(-1)),
                     tuple(tuple(float(x) for x in row) for row in np.asarray(rotation, np.float64)),
                     tuple(float(x) for x in np.asarray(origin, np.float64).reshape(3)))


def finger_key(key, chain: FingerChain):
  """The PRNG key of one finger's candidates: ``key`` folded with the finger's :attr:`stream`."""
  return jax.random.fold_in(key, chain.stream)


def assemble_qpos(frame: HandFrame, chains, qs, dtype):
  """The full ``qpos`` (nq,) with each chain's joints at its configuration, the rest at ``qpos0``.

  Args:
    frame: the hand's :class:`HandFrame`.
    chains: the fingers' :class:`FingerChain` s.
    qs: one (m_f,) configuration per chain.
    dtype: float dtype of the result.

  Returns:
    (nq,) configuration.
  """
  qpos = jnp.asarray(frame.qpos0, dtype)
  for chain, q in zip(chains, qs):
    qpos = qpos.at[np.asarray(chain.qpos_adr)].set(q)
  return qpos
