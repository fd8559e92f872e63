"""How a finger is actuated, said plainly: its joints, independent coordinates, inputs, the rank of
its coupling matrix and whether that positively spans its joint torques.

The paper's fingers are fully actuated: n >= m + 1 pulling tendons whose moment arms positively span
R^m, so every joint torque direction can be produced and the force and acceleration sets are
full-dimensional. A finger read from an MJCF may be underactuated (fewer independent inputs than
coordinates: one tendon closing a two-coordinate finger against its springs). Its metrics are those
of the force set it does have: a lower-dimensional set, whose peak forces along directions it cannot
push are 0 (``hit`` False), and whose acceleration set is flat (R = 0, so DMI and FtM are 0) when
fewer than 3 independent inputs move the tip. :func:`actuation_report` says which; ``load_hand``
warns of every underactuated finger, and ``ftm-jax inspect`` prints the reports.

References:
  Li et al. 2024, Sec. III (n >= m >= 3, footnote 2) and Sec. VI (underactuated systems as future
  work).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.metrics.spec import spans_all_torques


class UnderactuatedWarning(UserWarning):
  """A finger of a loaded hand has fewer independent inputs than coordinates, or its inputs do not
  positively span its joint torques (:func:`actuation_report`)."""


class ActuationReport(NamedTuple):
  """One finger's actuation.

  Attributes:
    finger: finger name.
    joints: its joints (m).
    coordinates: its independent coordinates (k joints; the others follow by equality).
    inputs: its inputs' names (n): tendons, actuators, or the columns of a typed coupling.
    limits: per input ``(f_min, f_max)`` (N; N m for a joint actuator or a torque-driven joint).
    rank: rank of C in the independent coordinates (at the reference configuration).
    spans: whether C's columns positively span R^k (every torque direction producible; a bilateral
      input counts both ways).
    underactuated: ``rank < k``: fewer independent input directions than coordinates.
    notes: what that means for the metrics, one sentence each.
  """
  finger: str
  joints: tuple[str, ...]
  coordinates: tuple[str, ...]
  inputs: tuple[str, ...]
  limits: tuple[tuple[float, float], ...]
  rank: int
  spans: bool
  underactuated: bool
  notes: tuple[str, ...]


def _input_names(f) -> tuple[str, ...]:
  if f.chain.inputs is not None:
    return tuple(i.name for i in f.chain.inputs)
  kind = "joint torque" if f.spec.actuation == "torque" else "tendon"
  return tuple(f"{kind} {j + 1}" for j in range(f.spec.num_tendons))


def actuation_report(f) -> ActuationReport:
  """The :class:`ActuationReport` of a :class:`~ftm_jax.hand.model.Finger` (its spec's C, at the
  reference configuration for moment arms read from an MJCF)."""
  finger = f.name
  c = np.asarray(f.spec.coupling, np.float64)
  k, n = c.shape
  lo, hi = np.asarray(f.spec.f_min, np.float64), np.asarray(f.spec.f_max, np.float64)
  scale = max(float(np.abs(c).max()), 1e-300)
  rank = int(np.linalg.matrix_rank(c, tol=1e-9 * scale))
  ways = []  # the torque directions each input can produce: both signs when bilateral
  for j in range(n):
    if lo[j] < 0 < hi[j]:
      ways += [c[:, j], -c[:, j]]
    else:
      ways.append(c[:, j] if hi[j] > 0 else -c[:, j])
  spans = spans_all_torques(np.stack(ways, axis=1))
  coords = (f.joint_names if f.chain.coupling is None
            else tuple(f.joint_names[i] for i in f.chain.coupling.free))
  notes = []
  if rank < k:
    notes.append(f"{rank} independent input direction(s) for {k} coordinates: the force set is "
                 f"{min(rank, 3)}-dimensional at most; peak forces along directions the finger "
                 "cannot push are 0 (hit False)")
  if k < 3:
    notes.append(f"only {k} independent coordinates move the fingertip: J J^T is singular at "
                 "every configuration, so under the projection model (eq. 14) every peak force, "
                 "FI, R(P_acc), DMI and FtM are 0 everywhere (JLI and the reach are still mapped)")
  elif rank < 3:
    notes.append("fewer than 3 independent inputs move the fingertip: the acceleration set is "
                 "flat, so R(P_acc), DMI and FtM are 0 everywhere (FI is still computed: the "
                 "peak forces along directions in the force set's span)")
  if rank >= k and not spans:
    notes.append("the inputs cannot produce every joint torque direction (pulling tendons need "
                 "n >= k + 1): the torque set does not surround zero torque, so peak forces "
                 "along some directions are 0 and R(P_acc) is 0 where the springs or gravity do "
                 "not put zero inside it")
  if f.chain.coupling is not None:
    notes.append("joints " + ", ".join(f"{f.joint_names[d.joint]!r}" for d in
                                       f.chain.coupling.dependent)
                 + " follow the others by the MJCF's equalities: the finger is assessed in its "
                 f"{k} independent coordinates")
  return ActuationReport(finger, tuple(f.joint_names), tuple(coords), _input_names(f),
                         tuple((float(a), float(b)) for a, b in zip(lo, hi)), rank, bool(spans),
                         bool(rank < k), tuple(notes))


def check_model_supported(hand, names, model: str) -> None:
  """Refuse ``model="equilibrium"`` for a finger whose equilibrium force set is not computed in
  closed form: moment arms from an MJCF, more than 3 coordinates and a rank-deficient C (the set
  is then a section of a lower-dimensional zonotope in R^k, k > 3).

  Raises:
    FtmError: naming the finger.
  """
  if model != "equilibrium":
    return
  for n in names:
    f = hand.finger(n)
    if f.spec.actuation != "mjcf" or f.spec.num_coordinates <= 3:
      continue
    r = actuation_report(f)
    if r.rank < f.spec.num_coordinates:
      raise FtmError(f"model='equilibrium' is not computed for an underactuated finger with "
                     f"{f.spec.num_coordinates} coordinates (its inputs have rank {r.rank}): use "
                     "model='projection' (the paper's eq. 14)", source=hand.source, finger=n,
                     field="model")


def warning_text(r: ActuationReport) -> str | None:
  """The one-line load warning of an underactuated or not positively spanning finger, or None."""
  if not (r.underactuated or not r.spans):
    return None
  what = "is underactuated" if r.underactuated else "is not fully actuated"
  said = [n for n in r.notes if "equalities" not in n]
  return f"finger {r.finger!r} {what}: " + "; ".join(said)


def format_report(hand) -> str:
  """A text report of every finger: joints, coordinates, inputs with limits, rank, spanning,
  fingertip, FMV, and the notes (what ``ftm-jax inspect`` prints)."""
  lines = [f"hand {hand.name!r} ({hand.source}), MJCF {hand.mjcf}",
           "hand frame (world = R x_hand + o): R = "
           + np.array2string(np.asarray(hand.frame_rotation), precision=4, separator=", ")
           .replace("\n", "") + ", o = "
           + np.array2string(np.asarray(hand.frame_origin), precision=4, separator=", ")]
  for name, f in hand.fingers.items():
    r = actuation_report(f)
    lines.append("")
    lines.append(f"finger {name}: {len(r.joints)} joints, {len(r.coordinates)} independent "
                 f"coordinates, {len(r.inputs)} inputs, rank {r.rank}, "
                 + ("positively spanning" if r.spans else "NOT positively spanning")
                 + (" -- UNDERACTUATED" if r.underactuated else ""))
    lines.append(f"  joints:      {', '.join(r.joints)}")
    lines.append(f"  coordinates: {', '.join(r.coordinates)}")
    for inp, (lo, hi) in zip(r.inputs, r.limits):
      lines.append(f"  input {inp}: {lo:g} .. {hi:g}")
    lines.append(f"  fingertip: body {hand.mj_model.body(f.tip_body).name!r} + "
                 f"{np.round(f.tip_offset, 5).tolist()} m; FMV {np.round(f.spec.fmv, 4).tolist()}")
    lines.append(f"  moment arms C (m, reference configuration): "
                 + np.array2string(np.asarray(f.spec.coupling), precision=4, separator=", ")
                 .replace("\n", ""))
    if f.chain.passive:
      lines.append("  passive: the MJCF's springs act on this finger (a configuration-dependent "
                   "bias)")
    for note in r.notes:
      lines.append(f"  note: {note}")
  return "\n".join(lines)
