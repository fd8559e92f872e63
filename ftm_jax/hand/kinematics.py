"""Fingertip positions, translational Jacobians, finger mass matrices, tendon moment arms and passive
torques of a MuJoCo model, in each finger's independent coordinates.

Tips, Jacobians, mass matrices and gravity torques come from :mod:`ftm_jax.hand.rigid` (only the
chains' bodies and dofs; MuJoCo's definitions) where every body involved
moves by hinge and slide joints, else from MJX's ``kinematics``, ``com_pos``, ``crb``, ``full_m``,
``jac`` and (for gravity) ``com_vel`` and ``rne``. When a finger is driven by MJCF tendons or has
springs, the tendon lengths, their Jacobian ``ten_J`` and the passive torque at zero velocity come
from :mod:`ftm_jax.hand.tendons` for just the tendons and dofs the fingers need (where it applies;
on the same rigid-body poses, extended to the tendons' bodies, else after ``mjx.kinematics`` and
``com_pos``), else from MJX's ``tendon`` and ``passive`` over the whole model. No
collision detection, no constraint solve. Results are in the hand frame.

A finger whose joints are coupled (:class:`~ftm_jax.hand.chain.JointCoupling`, ``q = q(u)``) is
described in its k independent coordinates u with ``S = dq/du``: Jacobian ``J S``, mass matrix
``S^T M S``, coupling ``S^T C(q)``, torques ``S^T tau``. The MJCF's inputs give
``C(q)``: a tendon pulled with f >= 0 contributes the column ``-gear ten_J^T`` (joint torque
``-ten_J^T f``), a joint actuator ``gear e_j``.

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
from ftm_jax.hand import mjx_import, rigid, tendons
from ftm_jax.hand.chain import FingerChain, HandFrame, assemble_qpos
from ftm_jax.hand.model import Hand


class FingerKinematics(NamedTuple):
  """Kinematics of one finger at one configuration, in the hand frame and in the finger's k
  independent coordinates (its m joints when none is coupled).

  Attributes:
    tip: (3,) fingertip position (m).
    jac: (3, k) translational Jacobian of the fingertip w.r.t. the independent coordinates.
    mass: (k, k) the finger's mass matrix in those coordinates (kg m^2).
    gravity: (k,) gravity torque ``G(q)`` (N m), or zeros when not asked for.
    coupling: (k, n) ``C(q)`` of the MJCF inputs (m), or None when the spec's constant C applies.
    passive: (k,) passive torque ``qfrc_passive`` at zero velocity (N m: springs), or zeros.
  """
  tip: jnp.ndarray
  jac: jnp.ndarray
  mass: jnp.ndarray
  gravity: jnp.ndarray
  coupling: jnp.ndarray | None = None
  passive: jnp.ndarray | None = None

  def bias(self, gravity: bool):
    """The joint-torque bias the torque polytope is shifted by: ``G(q)`` (when ``gravity``) minus the
    passive torque, or None when it is zero (paper footnote 3)."""
    out = self.gravity if gravity else None
    if self.passive is not None:
      out = -self.passive if out is None else out - self.passive
    return out


def kinematics_from_qpos(mx, qpos, chains: tuple[FingerChain, ...], frame_rotation, frame_origin,
                         *, mass: bool = True, gravity: bool = False):
  """All listed fingers' kinematics from one full configuration ``qpos`` (nq,) in one pass.

  Tips, Jacobians, mass matrices and gravity torques come from :mod:`ftm_jax.hand.rigid` where it
  applies (only the chains' bodies and dofs), else from MJX (``kinematics``, ``com_pos``, ``crb``,
  ``full_m``, ``jac``, ``rne``); the tendon terms from :mod:`ftm_jax.hand.tendons` on the same
  poses where both apply (else on MJX's ``kinematics`` and ``com_pos``), or from ``mjx.tendon`` and
  ``mjx.passive``.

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
  dtype = qpos.dtype
  tendon_work = _needs_tendons(chains)
  need, dofs = tendon_selection(chains)
  own_tendons = tendon_work and tendons.supported(mx, dofs) is None
  extra = tendons.bodies(mx, need) if own_tendons else ()
  own = rigid.supported(mx, chains) is None
  # the tendons' frames from the chains' own poses too, when they reach every body involved
  posed = own and (not tendon_work or own_tendons) and rigid.supported(mx, chains, extra) is None
  d = None
  if not posed:
    mjx = mjx_import.mjx()
    d = mjx.com_pos(mx, mjx.kinematics(mx, mjx.make_data(mx).replace(qpos=qpos)))
  if own:
    poses = rigid.body_poses(mx, rigid.bodies(mx, chains, extra if posed else ()),
                             lambda j: qpos[int(mx.jnt_qposadr[j])])
    terms = rigid.chain_terms(mx, chains, poses, mass=mass, gravity=gravity)
  else:
    terms = mjx_chain_terms(mx, d, chains, mass, gravity)
  moments = passive = None
  if tendon_work:
    springs = any(f.passive for f in chains)
    if own_tendons:
      frames = _frames(mx, poses) if posed else tendons.frames_from_data(mx, d)
      moments, passive = _tendon_terms(mx, frames, qpos, need, dofs, springs)
    else:
      moments, passive = _mjx_tendon_terms(mx, d, springs)
  out = []
  for f, t in zip(chains, terms):
    m = len(f.dof_adr)
    mm = t.mass if mass else jnp.zeros((m, m), dtype)
    g = t.gravity if gravity else jnp.zeros((m,), dtype)
    c = None if f.inputs is None else input_moments(f, moments(np.asarray(f.dof_adr)), dtype)
    p = passive(np.asarray(f.dof_adr)) if f.passive else None
    out.append(in_hand_frame(f, qpos[np.asarray(f.qpos_adr)], t.tip, t.jac, mm, g, c, p,
                             frame_rotation, frame_origin))
  return tuple(out)


def _needs_tendons(chains) -> bool:
  return any(f.passive or f.inputs is not None for f in chains)


def mjx_chain_terms(mx, d, chains, mass: bool, gravity: bool):
  """The chains' tips, Jacobians, mass matrices and gravity torques from MJX (any joint types),
  in the world frame and the chains' full joint coordinates: the path :func:`kinematics_from_qpos`
  takes where :mod:`ftm_jax.hand.rigid` does not apply, and the reference it is tested against.

  Args:
    mx: MJX model.
    d: MJX data after ``kinematics`` and ``com_pos``.
    chains: the fingers' static :class:`~ftm_jax.hand.chain.FingerChain` s.
    mass: compute the mass matrices (``mjx.crb``, ``full_m``), else None.
    gravity: compute gravity torques (``qfrc_bias`` of ``mjx.rne`` at zero velocity), else None.

  Returns:
    A tuple of :class:`~ftm_jax.hand.rigid.ChainTerms`, one per chain.
  """
  mjx = mjx_import.mjx()
  full = bias = None
  if mass:
    full = mjx.full_m(mx, mjx.crb(mx, d))
  if gravity:
    bias = mjx.rne(mx, mjx.com_vel(mx, d)).qfrc_bias
  out = []
  for f in chains:
    point = d.xpos[f.tip_body] + d.xmat[f.tip_body] @ jnp.asarray(f.tip_offset, d.xpos.dtype)
    jacp, _ = mjx.jac(mx, d, point, f.tip_body)  # (nv, 3)
    dof = np.asarray(f.dof_adr)
    out.append(rigid.ChainTerms(point, jacp[dof, :].T, full[np.ix_(dof, dof)] if mass else None,
                                bias[dof] if gravity else None))
  return tuple(out)


def in_hand_frame(f: FingerChain, qf, tip, jac, mm, g, c, p, frame_rotation, frame_origin):
  """One configuration's :class:`FingerKinematics` in the hand frame and the chain's independent
  coordinates u: with ``S = dq/du`` of its coupling at ``qf``, ``J S``, ``S^T M S``, ``S^T G``,
  ``S^T C`` and ``S^T tau_passive`` (issue 17); the tip and J rotated into the frame.

  Args:
    f: the chain.
    qf: (m,) its joint values.
    tip, jac, mm, g: world tip (3,), Jacobian (3, m), mass matrix (m, m), gravity torque (m,).
    c: (m, n) coupling C(q) in the full joints, or None.
    p: (m,) passive torque, or None.
    frame_rotation: (3, 3) hand frame in world.
    frame_origin: (3,) hand frame origin in world.

  Returns:
    The :class:`FingerKinematics`.
  """
  dtype = tip.dtype
  rot = jnp.asarray(frame_rotation, dtype)
  org = jnp.asarray(frame_origin, dtype)
  if f.coupling is not None:
    s_mat = jax.jacfwd(f.coupling.expand)(f.coupling.reduce(qf))  # (m, k): dq/du
    jac, mm, g = jac @ s_mat, s_mat.T @ mm @ s_mat, s_mat.T @ g
    c = None if c is None else s_mat.T @ c
    p = None if p is None else s_mat.T @ p
  return FingerKinematics(rot.T @ (tip - org), rot.T @ jac, mm, g, c, p)


def tendon_selection(chains) -> tuple[tuple[int, ...], np.ndarray]:
  """The tendons and dofs the chains' C(q) and springs need: their inputs' tendons and the
  :attr:`~ftm_jax.hand.chain.FingerChain.springs` of chains with passive torques; the dofs of all
  the chains, sorted."""
  dofs = np.asarray(sorted({i for f in chains for i in f.dof_adr}), int)
  need = {i.index for f in chains if f.inputs is not None for i in f.inputs if i.kind == "tendon"}
  need |= {t for f in chains if f.passive for t in f.springs}
  return tuple(sorted(need)), dofs


def _frames(mx, poses: rigid.Poses) -> tendons.Frames:
  """:class:`~ftm_jax.hand.tendons.Frames` from the chains' own poses. A tree's reference point c is
  the mean position of its posed bodies (any point gives the same moments; one among the bodies
  keeps float32 cancellation small, as MJX's subtree centre of mass does), and a dof's motion is
  ``[a, a x (c - anchor)]`` for a hinge of axis a (the velocity at c of the rotation about its
  anchor), ``[0, a]`` for a slide."""
  root = np.asarray(mx.body_rootid)
  trees = {}
  for b in poses.xpos:
    trees.setdefault(int(root[b]), []).append(b)
  centre = {t: jax.lax.stop_gradient(sum(poses.xpos[b] for b in bs) / len(bs))
            for t, bs in trees.items()}
  cdof = {}
  for i, a in poses.axis.items():
    if int(mx.jnt_type[int(mx.dof_jntid[i])]) == rigid.HINGE:
      c = centre[int(root[int(mx.dof_bodyid[i])])]
      cdof[i] = jnp.concatenate([a, jnp.cross(a, c - poses.anchor[i])])
    else:
      cdof[i] = jnp.concatenate([jnp.zeros_like(a), a])
  return tendons.Frames(poses.xpos, poses.xmat, {b: centre[int(root[b])] for b in poses.xpos},
                        cdof)


def _tendon_terms(mx, frames, qpos, need, dofs, springs: bool):
  """``moments(dofs)`` -> the rows ``ten_J[t, dofs]`` of the tendons t in ``need`` (a mapping
  from tendon id) and ``passive(dofs)`` -> ``qfrc_passive[dofs]`` at zero velocity, from
  :func:`ftm_jax.hand.tendons.tendon_state` of the :func:`tendon_selection` ``need`` on ``dofs``
  (the tendon springs: the chains' ``springs``; ``passive`` None without ``springs``)."""
  state = tendons.tendon_state(mx, frames, qpos, need, dofs)
  torque = tendons.spring_torque(mx, qpos, state, need, dofs) if springs else None
  col = {int(i): c for c, i in enumerate(dofs)}

  def pick(x, dof):  # columns of x's last axis: a slice where they are consecutive
    c = [col[int(i)] for i in dof]
    if c == list(range(c[0], c[0] + len(c))):
      return x[..., c[0]:c[0] + len(c)]
    return x[..., np.asarray(c)]
  return ((lambda dof: {t: pick(state.moment[k], dof) for k, t in enumerate(need)}),
          (lambda dof: pick(torque, dof)))


def _mjx_tendon_terms(mx, d, springs: bool):
  """As :func:`_tendon_terms`, from ``mjx.tendon`` and ``mjx.passive`` over the whole model (MJX
  data ``d`` after ``kinematics`` and ``com_pos``)."""
  mjx = mjx_import.mjx()
  d = mjx.tendon(mx, d)
  passive = mjx.passive(mx, d).qfrc_passive if springs else None
  ten_j = ten_jacobian(d)
  return (lambda dof: ten_j[:, dof]), (lambda dof: passive[dof])


def ten_jacobian(d):
  """The dense tendon Jacobian ``ten_J`` (ntendon, nv) of MJX data (after ``mjx.tendon``)."""
  impl = getattr(d, "_impl", None)
  return impl.ten_J if impl is not None and hasattr(impl, "ten_J") else d.ten_J


def input_moments(chain: FingerChain, ten_j, dtype):
  """The coupling matrix ``C(q)`` (m, n) of a chain's inputs from the tendon Jacobian restricted to
  its dofs, ten_j (ntendon, m), or a mapping from the inputs' tendon ids to those rows:
  ``-gear ten_J^T`` per tendon, ``gear e_j`` per joint actuator."""
  m = len(chain.dof_adr)
  cols = []
  for inp in chain.inputs:
    if inp.kind == "tendon":
      cols.append(-inp.gear * ten_j[inp.index])
    else:
      cols.append(jnp.zeros((m,), dtype).at[inp.index].set(inp.gear))
  return jnp.stack(cols, axis=1).astype(dtype)


def finite_tangents(fn):
  """``fn`` with its forward-mode tangents set to 0 wherever they are not finite.

  Spatial-tendon wrapping (:mod:`ftm_jax.hand.wrapping`, and MJX's ``wrap_circle`` where
  :mod:`ftm_jax.hand.tendons` does not apply) has isolated configurations where the derivative of a
  tendon's length in the routing (sites, wrapping radii) is not finite: a tangent point at a wrap
  transition (on the Tetheria Aero thumb, one of a few thousand sampled configurations). There the
  tangent of every output of that configuration is taken as 0 (the derivative of that
  configuration's contribution is dropped; the others are exact); the primal values are unchanged.
  Batch ``fn`` (e.g. ``jax.vmap``) before wrapping it, so the replacement is per configuration and
  per entry.

  Args:
    fn: a function of arrays (pytrees) to arrays (pytrees).

  Returns:
    The same function with a ``jax.custom_jvp`` rule that computes ``jax.jvp(fn)`` and replaces
    non-finite tangent entries by 0. Forward mode only (``jax.jvp``, ``jax.jacfwd``): the rule's
    ``jnp.where`` on the tangent cannot be transposed, so ``jax.grad`` of the wrapped function
    fails.
  """
  wrapped = jax.custom_jvp(fn)

  def rule(primals, tangents):
    out, tan = jax.jvp(fn, primals, tangents)
    return out, jax.tree.map(lambda t: jnp.where(jnp.isfinite(t), t, jnp.zeros_like(t)), tan)
  wrapped.defjvp(rule)
  return wrapped


def chain_kinematics(mx, frame: HandFrame, chains: tuple[FingerChain, ...], qs, *, mass: bool = True,
                     gravity: bool = False):
  """:func:`kinematics_from_qpos` of per-finger joint configurations ``qs`` (one (m_f,) each, every
  joint of the finger, coupled ones included), the other joints at ``frame.qpos0``, results in the
  hand frame and the fingers' independent coordinates."""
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
