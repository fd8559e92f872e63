"""``ftm-jax pose MAP X Y Z [--hand SPEC] [--iterations N] [--json]``: the refined best pose of a saved
finger map for a fingertip target (:func:`ftm_jax.maps.pose.best_pose`).

The hand is ``--hand``, else the map's recorded spec file if it still exists, else the bundled hand
the map names. A map records the text of the spec it was built from; when the hand's spec text now
differs, one warning line on stderr names both files, and the results use the current spec.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ftm_jax.cli import common
from ftm_jax.errors import FtmError


def add_parser(sub) -> None:
  """Register the ``pose`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  po = sub.add_parser("pose", help="best stored pose of a saved finger map for a fingertip target, "
                      "refined by IK, with its metrics")
  po.add_argument("map", metavar="MAP", type=common.PathArg("file", "a map file (.npz)"),
                  help="a saved finger map (.npz)")
  for axis in "xyz":
    po.add_argument(axis, metavar=axis.upper(), type=common.COORDINATE,
                    help=f"fingertip target's {axis.upper()} in the hand frame (m)")
  po.add_argument("--hand", default=None, type=common.HandArg(),
                  help="hand spec TOML or bundled name (default: from the map's metadata, "
                  "'hand_source' if that file exists, else the bundled 'hand')")
  po.add_argument("--iterations", type=common.STEPS, default=32,
                  help="most DLS refinement steps (32)")
  po.add_argument("--json", action="store_true", help="print the result as JSON")
  po.set_defaults(func=run)


def run(args) -> int:
  """``ftm-jax pose MAP X Y Z``: print the refined best pose and its metrics.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status.
  """
  from ftm_jax.maps.ftm_map import load_map
  from ftm_jax.maps.pose import TOLERANCE, PoseResult, best_pose, check_map_hand
  src = Path(args.map)
  ftm_map = load_map(src)
  hand = common.hand_for(ftm_map, src, args.hand)
  check_map_hand(ftm_map, hand)
  built_from = (ftm_map.metadata or {}).get("hand_spec")
  if built_from is not None and built_from != hand.spec_text:
    common.warn(f"{src} was built from another version of the hand spec than {hand.source} holds "
                "now; the results use the current spec")
  target = [float(args.x), float(args.y), float(args.z)]
  res = best_pose(ftm_map, hand, np.asarray(target), iterations=args.iterations)
  res = PoseResult(*(np.asarray(x) for x in res))
  doc = {"finger": ftm_map.finger, "target_m": target, "reachable": bool(res.reachable),
         "converged": bool(res.converged), "voxel": [int(v) for v in res.voxel],
         "joints": list(ftm_map.joint_names), "q_rad": [float(v) for v in res.q],
         "stored_q_rad": [float(v) for v in res.stored_q], "tip_m": [float(v) for v in res.tip],
         "tip_error_m": float(res.tip_error), "fi_N": float(res.fi), "dmi": float(res.dmi),
         "jli": float(res.jli), "ftm_N": float(res.ftm), "radius_m_s2": float(res.radius),
         "steps": int(res.steps), "hand": hand.name}
  if args.json:
    print(json.dumps(doc, indent=2))
    return 0
  print(f"finger {ftm_map.finger} of hand '{hand.name}', target "
        f"({target[0]:.4f}, {target[1]:.4f}, {target[2]:.4f}) m")
  if not doc["reachable"]:
    print("  unreachable: the target's voxel is off the map's grid or holds no configuration")
    return 0
  print(f"  voxel {doc['voxel']}")
  for name, q0, q in zip(ftm_map.joint_names, res.stored_q, res.q):
    print(f"  {name:<10} q = {q:+.5f} rad   (stored {q0:+.5f})")
  print(f"  tip ({res.tip[0]:.5f}, {res.tip[1]:.5f}, {res.tip[2]:.5f}) m, error "
        f"{doc['tip_error_m'] * 1e6:.3g} um after {doc['steps']} DLS steps"
        + ("" if doc["converged"] else f" (NOT within {TOLERANCE * 1000:g} mm)"))
  print(f"  FI {doc['fi_N']:.3f} N   DMI {doc['dmi']:.4f}   JLI {doc['jli']:.4f}   "
        f"FtM {doc['ftm_N']:.3f} N")
  return 0
