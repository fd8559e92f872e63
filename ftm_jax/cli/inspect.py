"""``ftm-jax inspect HAND [--json]``: how each finger of a hand is actuated, said plainly.

Per finger: its joints, its independent coordinates (joints an MJCF equality makes follow others
are not), its inputs (tendons, actuators or the columns of a typed coupling) with their limits, the
rank of C and whether it positively spans the joint torques, whether the finger is underactuated,
its fingertip, FMV and moment arms at the reference configuration, and what that means for the
metrics (:mod:`ftm_jax.hand.actuation`). Loading the hand warns of underactuated fingers; here the
report says it, so the warnings are not repeated.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from ftm_jax.cli import common


def add_parser(sub) -> None:
  """Register the ``inspect`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  p = sub.add_parser("inspect", help="each finger's joints, independent coordinates, inputs, rank "
                     "of C, underactuation, fingertip, frame and FMV",
                     description="Print how each finger of a hand is actuated: joints, "
                     "independent coordinates, inputs with limits, rank of C, positive spanning, "
                     "underactuation and what it means for the metrics, fingertip, hand frame and "
                     "FMV.")
  p.add_argument("hand", metavar="HAND", type=common.HandArg(),
                 help="hand spec TOML or bundled name (e.g. shadow)")
  p.add_argument("--json", action="store_true", help="print the report as JSON")
  p.set_defaults(func=run)


def report_doc(hand) -> dict:
  """The report as plain data (what ``--json`` prints)."""
  from ftm_jax.hand.actuation import actuation_report
  fingers = {}
  for name, f in hand.fingers.items():
    r = actuation_report(f)
    fingers[name] = {
        "joints": list(r.joints), "coordinates": list(r.coordinates),
        "inputs": [{"name": n, "f_min": lo, "f_max": hi} for n, (lo, hi) in zip(r.inputs, r.limits)],
        "rank": r.rank, "positively_spanning": r.spans, "underactuated": r.underactuated,
        "actuation": f.spec.actuation,
        "tip_body": hand.mj_model.body(f.tip_body).name,
        "tip_offset_m": np.asarray(f.tip_offset, np.float64).tolist(),
        "fmv": np.asarray(f.spec.fmv, np.float64).tolist(),
        "moment_arms_m": np.asarray(f.spec.coupling, np.float64).tolist(),
        "passive": bool(f.chain.passive), "notes": list(r.notes)}
  return {"hand": hand.name, "source": str(hand.source), "mjcf": str(hand.mjcf),
          "frame_rotation": np.asarray(hand.frame_rotation, np.float64).tolist(),
          "frame_origin_m": np.asarray(hand.frame_origin, np.float64).tolist(),
          "fingers": fingers}


def run(args) -> int:
  """Print the actuation report of every finger.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status (0).
  """
  from ftm_jax.hand.actuation import UnderactuatedWarning, format_report
  from ftm_jax.hand.model import load_hand
  with warnings.catch_warnings():
    warnings.simplefilter("ignore", UnderactuatedWarning)  # the report says it
    hand = load_hand(args.hand)
  if args.json:
    print(json.dumps(report_doc(hand), indent=2))
  else:
    print(format_report(hand))
  return 0
