"""Static, hashable descriptions of a hand's finger chains, and the assembly of a full ``qpos``.

A compiled program needs to know, of each finger, only where its joints sit in ``qpos`` and ``qvel``,
which body carries its fingertip and where on it; of the hand, the reference configuration and the
hand frame. These are plain tuples here, so they can key programs in :mod:`ftm_jax.cache` and be
closed over by them: two hands with the same chains share their compiled programs, whatever their
coupling, force limits or link lengths (those are program arguments).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np


@dataclass(frozen=True)
class FingerChain:
  """One finger's serial chain in a compiled MuJoCo model.

  Attributes:
    name: finger name.
    qpos_adr: indices of its joints in ``qpos``, proximal to distal.
    dof_adr: indices of its joints in ``qvel`` (the Jacobian's columns).
    tip_body: id of the body the fingertip is fixed to.
    tip_offset: fingertip position in that body's frame (m).
  """
  name: str
  qpos_adr: tuple[int, ...]
  dof_adr: tuple[int, ...]
  tip_body: int
  tip_offset: tuple[float, float, float]

  @property
  def num_joints(self) -> int:
    return len(self.qpos_adr)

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
