"""``ftm-jax grasp``: the paper's Sec. V example from the command line.

    ftm-jax grasp --object sphere --radius 0.025 --fingers thumb,index,middle [--maps DIR]
                  [--voxel-size M] [--candidates N] [--out DIR] [--pso]

Builds the fingers' maps (or loads them from ``--maps``, a directory of saved maps), runs
:func:`ftm_jax.grasp.optimize_grasp`, checks the answer with :func:`ftm_jax.grasp.verify_grasp`,
prints pose, assignment, objective and the per-finger map-vs-direct table, and writes
``grasp.json``, ``grasp.png`` and (when it built them) the maps under ``--out``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ftm_jax.cli.common import finger_list
from ftm_jax.errors import FtmError

OBJECTS = ("sphere",)


def add_parser(sub) -> None:
  """Register the ``grasp`` subcommand."""
  p = sub.add_parser("grasp", help="object pose and finger assignment maximising the product of "
                     "FtM (paper Sec. V, eqs. 32-33) by gradient search")
  p.set_defaults(func=run)
  p.add_argument("--hand", default="shadow", help="bundled hand name or hand spec TOML "
                 "(default: the bundled Shadow Hand)")
  p.add_argument("--object", choices=OBJECTS, default="sphere",
                 help="object (sphere: the paper's example, three contacts)")
  p.add_argument("--radius", type=float, default=0.025, help="sphere radius in metres (0.025)")
  p.add_argument("--fingers", default="thumb,index,middle",
                 help="comma-separated fingers, the opposing one first (thumb,index,middle)")
  p.add_argument("--maps", default=None,
                 help="directory of saved maps (ftm-jax map --out DIR); default: build them")
  p.add_argument("--voxel-size", type=float, default=0.002,
                 help="voxel edge in metres when building maps (0.002)")
  p.add_argument("--candidates", type=int, default=None,
                 help="configurations per finger when building maps (default 2^20)")
  p.add_argument("--seed", type=int, default=0, help="seed of map building and search")
  p.add_argument("--starts", type=int, default=48, help="gradient search starts (48)")
  p.add_argument("--steps", type=int, default=200, help="gradient search steps (200)")
  p.add_argument("--pso", action="store_true",
                 help="also run the particle swarm baseline (the paper's method) and compare")
  p.add_argument("--out", default="out/grasp", help="output directory (default out/grasp)")
  p.add_argument("--no-plot", action="store_true")
  p.add_argument("--force", action="store_true", help="overwrite existing outputs")
  p.add_argument("--quiet", action="store_true", help="no progress bar")


def _fingers(arg) -> list[str]:
  names = finger_list(str(arg))
  if not names:
    raise FtmError("no finger given", field="--fingers")
  return names


def _load_or_build(hand, names, args):
  from ftm_jax.maps import build_map, load_maps
  if args.maps is not None:
    src = Path(args.maps)
    if not src.is_dir():
      raise FtmError("not a directory of maps", source=src, field="--maps")
    maps = load_maps(src)
    missing = [n for n in names if n not in maps]
    if missing:
      raise FtmError(f"no map for finger(s) {missing} (found {sorted(maps)})", source=src,
                     field="--maps")
    for n in names:
      h = maps[n].metadata.get("hand")
      if h is not None and h != hand.name:
        raise FtmError(f"the map of {n!r} was built for hand {h!r}, not {hand.name!r}",
                       source=src / f"{n}.npz", field="hand")
    return {n: maps[n] for n in names}, False
  if args.voxel_size <= 0:
    raise FtmError(f"must be positive, got {args.voxel_size}", field="--voxel-size")
  import jax
  from ftm_jax.io.report import ProgressBar
  bar = None if args.quiet else ProgressBar("  building maps")
  maps = build_map(hand, list(names), voxel_size=args.voxel_size, candidates=args.candidates,
                   key=jax.random.key(args.seed), progress=bar)
  if bar is not None:
    print()
  return maps, True


def _vec(x, scale=1.0, fmt="{:+.2f}"):
  return "(" + ", ".join(fmt.format(scale * float(v)) for v in x) + ")"


def run(args) -> int:
  """Run the subcommand; returns the exit status."""
  import jax
  from ftm_jax.grasp import problem as gp
  from ftm_jax.grasp.pso import pso_grasp
  from ftm_jax.grasp.search import optimize_grasp
  from ftm_jax.grasp.verify import format_table, verify_grasp
  from ftm_jax.hand.model import load_hand

  hand = load_hand(args.hand)
  names = _fingers(args.fingers)
  for n in names:
    hand.finger(n)
  if not args.radius > 0:
    raise FtmError(f"must be positive, got {args.radius}", field="--radius")
  problem = gp.sphere_problem(args.radius, tuple(names))
  out = Path(args.out)
  if out.exists() and not out.is_dir():
    raise FtmError("exists and is not a directory", source=out, field="--out")
  targets = [out / "grasp.json"] + ([] if args.no_plot else [out / "grasp.png"])
  if args.maps is None:
    targets += [out / "maps" / f"{n}.npz" for n in names]
  existing = [str(t) for t in targets if t.exists()]
  if existing and not args.force:
    raise FtmError(f"would overwrite {existing}; pass --force to replace them, or choose another "
                   "--out", source=out)
  print(f"ftm-jax grasp: hand '{hand.name}', {args.object} r = {1000 * args.radius:g} mm, fingers "
        f"{names}, device {jax.default_backend()}", flush=True)
  t0 = time.perf_counter()
  maps, built = _load_or_build(hand, names, args)
  voxel = maps[names[0]].voxel_size
  print(f"maps: {'built' if built else 'loaded from ' + str(args.maps)}, voxel "
        f"{1000 * voxel:g} mm ({time.perf_counter() - t0:.1f} s)", flush=True)
  key = jax.random.key(args.seed)
  res = optimize_grasp(maps, problem, key=key, starts=args.starts, steps=args.steps)
  print(f"gradient search: {res.info['starts']} starts, {res.info['steps']} + "
        f"{res.info['refine_steps']} steps, {res.info['num_assignments']} assignments, "
        f"{res.info['seconds']:.2f} s (first call includes compilation)")
  pso = None
  if args.pso:
    pso = pso_grasp(maps, problem, key=key)
    print(f"particle swarm: {pso.info['swarms']} x {pso.info['particles']} particles, "
          f"{pso.info['iterations']} iterations, {pso.info['seconds']:.2f} s, eq. 32 = "
          f"{pso.objective:.4g}" + ("" if pso.feasible else " (no feasible pose)"))
  out.mkdir(parents=True, exist_ok=True)
  if built:
    for n, m in maps.items():
      m.save(out / "maps" / f"{n}.npz", overwrite=args.force)
  summary = {"hand": hand.name, "object": args.object, "radius_m": args.radius,
             "fingers": names, "voxel_size_m": voxel, "seed": args.seed,
             "maps": str(args.maps) if args.maps else str(out / "maps"),
             "contacts_object_frame_m": np.asarray(problem.contacts).tolist(),
             "feasible": res.feasible, "search": res.info}
  if not res.feasible:
    (out / "grasp.json").write_text(json.dumps(summary, indent=2, default=float))
    raise FtmError(f"no feasible grasp: {res.info.get('message', '')}", field="--radius")
  pose = res.pose
  x_o = pose.centre(problem)
  phi = pose.rotation_vector()
  print(f"pose: x_o = {_vec(x_o, 1000)} mm, phi_o = {_vec(phi, 1, '{:+.3f}')} rad "
        f"({np.degrees(np.linalg.norm(phi)):.1f} deg), quaternion {_vec(pose.quaternion, 1, '{:+.4f}')}")
  print("assignment: " + ", ".join(f"{n} -> contact {c}" for n, c in res.assignment.items()))
  print(f"objective (eq. 32, product of map FtM): {res.objective:.5g}")
  print("eq. 33 margins d0 . (x_o - x_c): " + ", ".join(
      f"{n} {1000 * m:.3f} mm" for n, m in res.margins.items()))
  ver = verify_grasp(hand, maps, problem, res)
  print(format_table(ver))
  summary.update({
      "pose": {"x_o_m": x_o.tolist(), "phi_o_rad": phi.tolist(),
               "position_m": pose.position.tolist(), "quaternion_wxyz": pose.quaternion.tolist()},
      "assignment": res.assignment, "objective": res.objective, "ftm_map": res.ftm,
      "margins_m": res.margins,
      "contacts_hand_frame_m": {n: c.tolist() for n, c in res.contacts.items()},
      "verify": {n: {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                     for k, v in c._asdict().items()} for n, c in ver.fingers.items()},
      "objective_direct": ver.objective_direct})
  if pso is not None:
    summary["pso"] = {"objective": pso.objective, "feasible": pso.feasible, "info": pso.info}
  (out / "grasp.json").write_text(json.dumps(summary, indent=2, default=float))
  if not args.no_plot:
    from ftm_jax.io.grasp_figure import grasp_figure
    grasp_figure(hand, maps, problem, res, out / "grasp.png", q={n: c.q for n, c in
                                                                  ver.fingers.items()})
  print("wrote grasp.json" + ("" if args.no_plot else ", grasp.png")
        + (", maps/" if built else "") + f" to {out}/")
  return 0
