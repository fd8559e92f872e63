"""The baselines the benchmarks compare ftm_jax against, in one place.

* MuJoCo's C API for fingertip kinematics, one configuration at a time from a Python loop
  (:func:`mujoco_fingertips`): the ``mujoco`` case of ``kinematics``, the kinematics of the
  ``mujoco+pycapacity`` case of ``map``, and the C-API Jacobians and tips that ``surface``, ``pose``
  and the map tests' oracle (``tests/maps/conftest.py``) evaluate;
* pycapacity per configuration (:func:`pycapacity_force_index`, :func:`pycapacity_radius`,
  :func:`pycapacity_metrics`), with the joint-limit index in NumPy (:func:`joint_limit_index`): the
  ``pycapacity`` cases of ``metrics`` and the ``mujoco+pycapacity`` case of ``map``;
* SciPy's HiGHS, one LP per ray (:func:`highs_ray_lengths`): the ``highs`` case of ``metrics`` and
  the ``highs/*`` cases of ``lp``.

Every baseline works in float64 NumPy on one configuration at a time, as a user of these libraries
would. This module imports MuJoCo, pycapacity and SciPy only inside the functions that use them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


# ------------------------------------------------------------------------------------ MuJoCo C API

def mujoco_fingertips(hand, qs: dict[str, np.ndarray], fingers=None) -> dict:
  """Tips, Jacobians and mass blocks of fingers from MuJoCo's C API, one configuration at a time.

  Per configuration: every other joint at ``hand.qpos0`` and the fingers' joints at ``qs``;
  ``mj_kinematics``, ``mj_comPos``, ``mj_crb``, ``mj_fullM`` once, then per finger its tip point and
  ``mj_jac`` there; tips and Jacobians rotated into the hand frame, the mass matrix cut to the
  finger's dofs, as ftm_jax returns them. One ``MjData`` serves the whole loop and the fingers'
  addresses are read once. :func:`ftm_jax.hand.mujoco_c.mujoco_kinematics` gives the same values
  but allocates an ``MjData`` per call, which is most of its time: called once per hand
  configuration (all five fingers) it ran 11x slower than this loop on the 2-core CPU, so a baseline
  built on it would time the allocation rather than MuJoCo's kinematics.

  Args:
    hand: the hand (:class:`ftm_jax.hand.model.Hand`).
    qs: finger name -> (n, m) float64 configurations, the same n for every finger.
    fingers: the fingers to evaluate, in this order (default: every finger in ``qs``).

  Returns:
    finger name -> ``{"tip": (n, 3), "jac": (n, 3, m), "mass": (n, m, m)}``, float64.
  """
  import mujoco

  m = hand.mj_model
  d = mujoco.MjData(m)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  names = list(qs) if fingers is None else list(fingers)
  n = len(qs[names[0]])
  info = [(name, np.asarray(f.qpos_adr), np.asarray(f.dof_adr), int(f.tip_body),
           np.asarray(f.tip_offset, np.float64)) for name, f in
          ((name, hand.finger(name)) for name in names)]
  out = {name: {"tip": np.empty((n, 3)), "jac": np.empty((n, 3, len(dof))),
                "mass": np.empty((n, len(dof), len(dof)))} for name, _, dof, _, _ in info}
  full = np.zeros((m.nv, m.nv))
  jacp = np.zeros((3, m.nv))
  qpos0 = np.asarray(hand.qpos0, np.float64)
  ix = {name: np.ix_(dof, dof) for name, _, dof, _, _ in info}
  for k in range(n):
    d.qpos[:] = qpos0
    for name, qadr, _, _, _ in info:
      d.qpos[qadr] = qs[name][k]
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    mujoco.mj_crb(m, d)
    mujoco.mj_fullM(m, d, full)
    for name, _, dof, body, offset in info:
      x = d.xpos[body] + d.xmat[body].reshape(3, 3) @ offset
      mujoco.mj_jac(m, d, jacp, None, x, body)
      o = out[name]
      o["tip"][k] = rot.T @ (x - org)
      o["jac"][k] = rot.T @ jacp[:, dof]
      o["mass"][k] = full[ix[name]]
  return out


# -------------------------------------------------------------------------------------- pycapacity

class NumpySpec(NamedTuple):
  """A finger specification as float64 NumPy arrays, tendon limits one per tendon."""
  coupling: np.ndarray
  f_min: np.ndarray
  f_max: np.ndarray
  directions: np.ndarray
  weights: np.ndarray
  q_min: np.ndarray
  q_max: np.ndarray


def numpy_spec(spec) -> NumpySpec:
  """The fields of a finger specification that the baselines read, as float64 NumPy arrays.

  Args:
    spec: a :class:`ftm_jax.metrics.FingerSpec` (or anything with its fields).

  Returns:
    :class:`NumpySpec`, with scalar tendon limits broadcast to one per tendon.
  """
  c = np.asarray(spec.coupling, np.float64)
  nt = c.shape[1]
  f_min = np.broadcast_to(np.asarray(spec.f_min, np.float64), (nt,)).copy()
  f_max = np.broadcast_to(np.asarray(spec.f_max, np.float64), (nt,)).copy()
  return NumpySpec(c, f_min, f_max, np.asarray(spec.directions, np.float64),
                   np.asarray(spec.weights, np.float64), np.asarray(spec.q_min, np.float64),
                   np.asarray(spec.q_max, np.float64))


def peak_forces_from_h(h: np.ndarray, d: np.ndarray, directions: np.ndarray) -> np.ndarray:
  """Ray shooting from the origin in ``{x : H x <= d}`` along each direction.

  Args:
    h: (K, 3) facet normals.
    d: (K,) facet offsets.
    directions: (r, 3) unit directions.

  Returns:
    (r,) distances to the boundary (inf along a direction no facet bounds).
  """
  hu = h @ directions.T  # (K, r)
  with np.errstate(divide="ignore", invalid="ignore"):
    ratio = np.where(hu > 1e-12, d[:, None] / hu, np.inf)
  return ratio.min(axis=0)


def pycapacity_force_index(spec: NumpySpec, jac: np.ndarray) -> tuple[float, np.ndarray]:
  """FI of one configuration with pycapacity: ``algorithms.hyper_plane_shift_method`` on the force
  zonotope ``J^{+T} C [f_min, f_max]``, then the peak forces from its H-representation.

  Args:
    spec: the finger (:func:`numpy_spec`).
    jac: (3, m) translational Jacobian.

  Returns:
    ``(fi, peaks)``: the weighted mean peak force and the (r,) peak forces.
  """
  from pycapacity import algorithms as pa

  h, d = pa.hyper_plane_shift_method(np.linalg.pinv(jac).T @ spec.coupling, spec.f_min,
                                     spec.f_max)
  z = peak_forces_from_h(np.asarray(h), np.asarray(d).ravel(), spec.directions)
  return float(spec.weights @ z / spec.weights.sum()), z


def pycapacity_radius(spec: NumpySpec, jac: np.ndarray, mass: np.ndarray,
                      variant: str = "library") -> float:
  """Inscribed radius of the acceleration polytope of one configuration with pycapacity.

  Args:
    spec: the finger (:func:`numpy_spec`).
    jac: (3, m) translational Jacobian.
    mass: (m, m) joint-space mass matrix.
    variant: ``"library"``: ``human.acceleration_polytope`` (hyperplane shifting and the vertex
      enumeration the library does with it); ``"hps"``: ``algorithms.hyper_plane_shift_method`` on
      ``J M^{-1} C`` alone.

  Returns:
    ``max(0, min d)`` over the facet offsets of the H-representation.
  """
  if variant == "library":
    from pycapacity import human as ph
    poly = ph.acceleration_polytope(jac, spec.coupling, mass, spec.f_min, spec.f_max)
    return max(0.0, float(np.min(poly.d)))
  if variant == "hps":
    from pycapacity import algorithms as pa
    _, d = pa.hyper_plane_shift_method(jac @ np.linalg.inv(mass) @ spec.coupling, spec.f_min,
                                       spec.f_max)
    return max(0.0, float(np.min(d)))
  raise ValueError(f"unknown pycapacity variant {variant!r}")


def joint_limit_index(q: np.ndarray, q_min: np.ndarray, q_max: np.ndarray) -> float:
  """JLI of one configuration in NumPy: the product over joints of the penalties of eqs. 21-23,
  written ``sqrt(den / (den + num))`` as :func:`ftm_jax.metrics.joint_limits.joint_penalty` does.

  Args:
    q: (m,) configuration.
    q_min: (m,) lower joint limits.
    q_max: (m,) upper joint limits.

  Returns:
    the joint-limit index in [0, 1].
  """
  num = (q_max - q_min) ** 2 * np.abs(2 * q - q_max - q_min)
  den = 4 * (q_max - q) ** 2 * (q_min - q) ** 2
  return float(np.prod(np.sqrt(den / (den + num))))


def pycapacity_metrics(spec: NumpySpec, jac: np.ndarray, mass: np.ndarray, q: np.ndarray,
                       variant: str = "library") -> tuple[float, float, float]:
  """FI, DMI radius and JLI of one configuration: :func:`pycapacity_force_index`,
  :func:`pycapacity_radius` and :func:`joint_limit_index`.

  Args:
    spec: the finger (:func:`numpy_spec`).
    jac: (3, m) translational Jacobian.
    mass: (m, m) joint-space mass matrix.
    q: (m,) configuration.
    variant: the radius variant (:func:`pycapacity_radius`).

  Returns:
    ``(fi, radius, jli)``.
  """
  return (pycapacity_force_index(spec, jac)[0], pycapacity_radius(spec, jac, mass, variant),
          joint_limit_index(q, spec.q_min, spec.q_max))


# ------------------------------------------------------------------------------------------- HiGHS

def highs_ray_lengths(a: np.ndarray, directions: np.ndarray, f_min: np.ndarray, f_max: np.ndarray,
                      constraints: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, int]:
  """How far each ray from the origin stays in ``{a f : f_min <= f <= f_max, G f <= h}``, by one
  ``scipy.optimize.linprog(method="highs")`` per ray: max z subject to ``a f - z d = 0``.

  Args:
    a: (3, n) map of tendon forces (e.g. ``J^{+T} C`` for the peak forces, ``J M^{-1} C`` for the
      acceleration rays).
    directions: (r, 3) ray directions.
    f_min: (n,) lower tendon limits.
    f_max: (n,) upper tendon limits.
    constraints: ``(G (k, n), h (k,))``, rows of tendon constraints beyond the box, or None.

  Returns:
    ``(z (r,), failed)``: the ray lengths (0 where an LP failed) and how many LPs failed.
  """
  from scipy.optimize import linprog

  nt = a.shape[1]
  cost = np.zeros(1 + nt)
  cost[0] = -1.0
  bounds = [(0.0, None)] + [(float(lo), float(hi)) for lo, hi in zip(f_min, f_max)]
  b_eq = np.zeros(3)
  a_ub = b_ub = None
  if constraints is not None:
    a_ub = np.concatenate([np.zeros((len(constraints[1]), 1)), constraints[0]], 1)
    b_ub = constraints[1]
  z = np.empty(len(directions))
  failed = 0
  for i, d in enumerate(directions):
    r = linprog(cost, A_eq=np.hstack([-d[:, None], a]), b_eq=b_eq, A_ub=a_ub, b_ub=b_ub,
                bounds=bounds, method="highs")
    if r.status != 0:
      failed += 1
      z[i] = 0.0
    else:
      z[i] = r.x[0]
  return z, failed
