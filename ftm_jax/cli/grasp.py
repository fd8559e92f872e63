"""``ftm-jax grasp``: the paper's Sec. V example from the command line, with answers that are
verified.

    ftm-jax grasp --object sphere|box|cylinder [--radius R] --fingers thumb,index,middle
                  [--quality ftm|wrench] [--simulate] [--report-anyway] [--maps DIR]
                  [--voxel-size M] [--candidates N] [--out DIR] [--pso]

Builds the fingers' maps (or loads them from ``--maps``, a directory of saved maps), runs
:func:`ftm_jax.grasp.optimize_grasp` with the hand (collision penalties at the stored poses; the
best answers verified by :func:`ftm_jax.grasp.verify_grasp`, best first, until one passes), with
``--simulate`` holds the answer in MuJoCo too, prints pose, assignment, objective and the
per-finger map-vs-direct table, and writes ``grasp.json``, ``grasp.png`` and (when it built them)
the maps under ``--out``.

Exit status: 0 for a verified grasp; 1 when the search found grasps but the best failed verification
(one ``error:`` line on stderr says why; ``grasp.json`` records it with ``"feasible": false``), unless
``--report-anyway`` is given, which prints and draws that grasp marked as failed, still
``"feasible": false``, and exits 0; 2 for bad input or no admissible grasp at all.
"""

from __future__ import annotations

import inspect
import json
import sys
import time
from pathlib import Path

import numpy as np

from ftm_jax import files
from ftm_jax.cli import common
from ftm_jax.errors import FtmError

OBJECTS = ("sphere", "box", "cylinder")
#: Default radius (m) of the objects that have one.
RADIUS = {"sphere": 0.025, "cylinder": 0.02}
#: Radii beyond this (m) are refused before the problem is made (the float32 surface check gives inf
#: near 1e30).
MAX_RADIUS = 10.0
#: Exit status when the best grasp fails verification (and --report-anyway is not given).
EXIT_REJECTED = 1
#: Voxel edge (m) of the maps built when neither ``--maps`` nor ``--voxel-size`` is given.
VOXEL_SIZE = 0.002


def add_parser(sub) -> None:
  """Register the ``grasp`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  p = sub.add_parser("grasp", help="object pose and finger assignment maximising the product of "
                     "FtM (paper Sec. V, eqs. 32-33) or the wrench quality by gradient search, "
                     "verified (exit 1 when the best grasp fails verification)")
  p.set_defaults(func=run)
  p.add_argument("--hand", default="shadow", type=common.HandArg(),
                 help="bundled hand name or hand spec TOML (default: the bundled Shadow Hand)")
  p.add_argument("--object", choices=OBJECTS, default="sphere",
                 help="object (sphere: the paper's example; box 40 x 50 x 40 mm grasped across x; "
                 "cylinder of half-height 30 mm grasped around its side)")
  p.add_argument("--radius", type=common.LENGTH, default=None,
                 help="sphere or cylinder radius in metres (0.025 sphere, 0.02 cylinder)")
  p.add_argument("--quality", choices=("ftm", "wrench"), default="ftm",
                 help="what the search maximises: ftm, the paper's eq. 32 (product of FtM), or "
                 "wrench, the grasp's wrench quality with friction pyramids and the fingers' "
                 "tendon-limited force polytopes (default ftm)")
  p.add_argument("--simulate", action="store_true",
                 help="also hold the verified grasp in MuJoCo under gravity in six directions "
                 "(verification fails when the object slips)")
  p.add_argument("--report-anyway", action="store_true",
                 help="when the best grasp fails verification, still print and draw it (marked "
                 "failed, 'feasible': false) and exit 0 instead of 1")
  p.add_argument("--fingers", default="thumb,index,middle",
                 help="comma-separated fingers, the opposing one first (thumb,index,middle)")
  p.add_argument("--maps", default=None,
                 type=common.PathArg("dir", "a directory of maps (ftm-jax map --out DIR)"),
                 help="directory of saved maps (ftm-jax map --out DIR); default: build them")
  p.add_argument("--voxel-size", type=common.LENGTH, default=None,
                 help=f"voxel edge in metres when building maps ({VOXEL_SIZE})")
  p.add_argument("--candidates", type=common.CANDIDATES, default=None,
                 help="configurations per finger when building maps, below 2^32 (default 2^20)")
  p.add_argument("--seed", type=common.SEED, default=0,
                 help="seed of map building and search (any integer; 0)")
  p.add_argument("--starts", type=common.POSITIVE_STEPS, default=48,
                 help="gradient search starts (48)")
  p.add_argument("--steps", type=common.STEPS, default=200, help="gradient search steps (200)")
  p.add_argument("--pso", action="store_true",
                 help="also run the particle swarm baseline (the paper's method) and compare")
  p.add_argument("--out", default="out/grasp",
                 type=common.PathArg("out_dir", "an output directory"),
                 help="output directory (default out/grasp)")
  p.add_argument("--no-plot", action="store_true")
  p.add_argument("--force", action="store_true", help="overwrite existing outputs")
  p.add_argument("--quiet", action="store_true",
                 help="no progress (else the seconds elapsed; chunks done when the compile cache "
                      "is off: FTM_JAX_COMPILE_CACHE=off)")


def _check_search(optimize_grasp, starts: int, steps: int) -> None:
  """The search records every start's objective at every step (two float32 / int32 tables of
  (total steps + 1) x starts); those must fit in memory, and the step count in int32."""
  defaults = {k: v.default for k, v in inspect.signature(optimize_grasp).parameters.items()}
  total = steps + (defaults["rounds"] - 1) * defaults["refine_steps"] + defaults["polish_steps"]
  if total > common.INT32_MAX:
    raise FtmError(f"{steps} steps make {total} in all with the refinement and polish, more than "
                   "int32 step counters hold", field="--steps")
  need = 2 * 4 * (total + 1) * starts
  memory = common.physical_memory()
  if memory is not None and need > memory:
    raise FtmError(f"{starts} starts x {total} steps: the search's per-step record of every start "
                   f"needs {need / 2**30:.3g} GiB, more than this machine's {memory / 2**30:.3g} "
                   "GiB; use fewer --starts or --steps", field="--starts")


def _check_reach(hand, problem, names, radius) -> None:
  """Whatever the assignment, two contacts are held by two fingertips, which can be at most
  ``|c_a - c_b| + r_a + r_b`` apart (:func:`ftm_jax.cli.common.reach`): an object whose contacts
  are farther apart than any two fingertips can be cannot be grasped."""
  if len(names) < 2:
    return
  balls = [common.reach(hand, n) for n in names]
  span = max(float(np.linalg.norm(ca - cb)) + ra + rb
             for i, (ca, ra) in enumerate(balls) for (cb, rb) in balls[i + 1:])
  c = np.asarray(problem.contacts, np.float64)
  apart = float(np.max(np.linalg.norm(c[:, None] - c[None], axis=-1)))
  if apart > span:
    raise FtmError(f"a {_describe(problem)} cannot be grasped by {names}: two of its "
                   f"contacts are {apart:.3g} m apart, but no two of these fingertips can be more "
                   f"than {span:.3g} m apart", field="--radius")


def _load(hand, names, src: Path) -> dict:
  """The saved maps of the named fingers, checked against the hand (no JAX)."""
  from ftm_jax.maps.ftm_map import load_maps
  from ftm_jax.maps.pose import check_map_hand
  maps = load_maps(src)
  missing = [n for n in names if n not in maps]
  if missing:
    raise FtmError(f"no map for finger(s) {missing} (found {sorted(maps)})", source=src,
                   field="--maps")
  for n in names:
    h = maps[n].metadata.get("hand")
    if h is not None and h != hand.name:
      raise FtmError(f"the map of {n!r} was built for hand {h!r}, not {hand.name!r}",
                     source=src, finger=n, field="hand")
    check_map_hand(maps[n], hand)
  return {n: maps[n] for n in names}


def _build(hand, names, args) -> dict:
  from ftm_jax import compile_cache
  from ftm_jax.io.report import progress_for
  from ftm_jax.maps.build import build_map
  bar, shown = progress_for("  building maps", quiet=args.quiet, cached=compile_cache.active())
  with shown:
    maps = build_map(hand, list(names), voxel_size=args.voxel_size or VOXEL_SIZE,
                     candidates=args.candidates, key=common.seed_key(args.seed), progress=bar)
  if not args.quiet:
    print()
  return maps


def _vec(x, scale=1.0, fmt="{:+.2f}"):
  return "(" + ", ".join(fmt.format(scale * float(v)) for v in x) + ")"


def run(args) -> int:
  """Run the subcommand.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status.
  """
  from ftm_jax.grasp.search import optimize_grasp
  from ftm_jax.hand.model import load_hand

  hand = load_hand(args.hand)
  names = common.finger_list(str(args.fingers))
  if not names:
    raise FtmError("no finger given", field="--fingers")
  names = common.check_fingers(hand, names, "--fingers")
  from ftm_jax.grasp.hold import check_fingers
  check_fingers(hand, names)
  problem = _problem(args, names)
  _check_reach(hand, problem, names, args.radius or problem.size)
  _check_search(optimize_grasp, args.starts, args.steps)
  loaded = None
  if args.maps is None:
    common.check_voxel_size(hand, names, args.voxel_size or VOXEL_SIZE)
  else:
    for flag, value in (("--voxel-size", args.voxel_size), ("--candidates", args.candidates)):
      if value is not None:
        raise FtmError(f"applies only when building maps, and --maps {args.maps} loads them; leave "
                       f"out one of {flag} and --maps", field=flag)
    loaded = _load(hand, names, Path(args.maps))
  out = Path(args.out)
  outputs = ["grasp.json"] + ([] if args.no_plot else ["grasp.png"])
  if args.maps is None:
    outputs += [f"maps/{n}.npz" for n in names]
  transaction = common.prepare_outputs(out, outputs, args.force)

  import jax
  from ftm_jax.grasp.pso import pso_grasp
  from ftm_jax.grasp.verify import format_table, verify_grasp
  print(f"ftm-jax grasp: hand '{hand.name}', {_describe(problem)}, fingers {names}, quality "
        f"{args.quality}, device {jax.default_backend()}", flush=True)
  infeasible = rejected = None
  with common.transaction(transaction) as staged:
    t0 = time.perf_counter()
    built = loaded is None
    maps = _build(hand, names, args) if built else loaded
    voxel = maps[names[0]].voxel_size
    print(f"maps: {'built' if built else 'loaded from ' + str(args.maps)}, voxel "
          f"{1000 * voxel:g} mm ({time.perf_counter() - t0:.1f} s)", flush=True)
    key = common.seed_key(args.seed)
    res = optimize_grasp(maps, problem, key=key, starts=args.starts, steps=args.steps, hand=hand,
                         quality=args.quality)
    print(f"gradient search: {res.info['starts']} starts, {res.info['steps']} + "
          f"{res.info['refine_steps']} steps, {res.info['num_assignments']} assignments, "
          f"{res.info['seconds']:.2f} s with verification (first call includes compilation)")
    best = res if res.feasible else (res.alternatives[0] if res.verification is not None else None)
    ver = None if best is None else best.verification
    if best is not None and args.simulate:
      t1 = time.perf_counter()
      ver = verify_grasp(hand, maps, problem, best, simulate=True,
                         **_verify_options(res.info["objective"]))
      best = best._replace(verification=ver)
      print(f"simulation: {ver.simulation.status} ({time.perf_counter() - t1:.1f} s)")
    pso = None
    if args.pso:
      pso = pso_grasp(maps, problem, key=key)
      print(f"particle swarm: {pso.info['swarms']} x {pso.info['particles']} particles, "
            f"{pso.info['iterations']} iterations, {pso.info['seconds']:.2f} s, eq. 32 = "
            f"{pso.objective:.4g}" + ("" if pso.feasible else " (no feasible pose)"))
    if built:
      for n, m in maps.items():
        m.save(staged.stage(f"maps/{n}.npz"), overwrite=True)
    summary = {"hand": hand.name, "object": args.object,
               "radius_m": args.radius if args.radius is not None else RADIUS.get(args.object),
               "fingers": names, "voxel_size_m": voxel, "seed": args.seed,
               "maps": str(args.maps) if args.maps else str(out / "maps"),
               "contacts_object_frame_m": np.asarray(problem.contacts).tolist(),
               "quality": args.quality, "feasible": bool(ver is not None and ver.ok),
               "verified": None if ver is None else bool(ver.ok),
               "verification": None if ver is None else _verification_json(ver),
               "search": res.info}
    if best is None:
      files.write_text(staged.stage("grasp.json"), json.dumps(summary, indent=2, default=float))
      if not args.no_plot:
        staged.discard("grasp.png")
      infeasible = f"no feasible grasp: {res.info.get('message', '')}"
    elif not ver.ok and not args.report_anyway:
      print(format_table(ver))
      files.write_text(staged.stage("grasp.json"), json.dumps(summary, indent=2, default=float))
      if not args.no_plot:
        staged.discard("grasp.png")
      rejected = (f"the best grasp failed verification: {ver.status} (grasp.json records it; "
                  "--report-anyway draws it)")
    else:
      _report(hand, maps, problem, best, ver, pso, summary, staged, args, format_table)
  if infeasible is not None:
    raise FtmError(infeasible, field="--radius" if args.object != "box" else "--object")
  if rejected is not None:
    print(f"error: {' '.join(rejected.split())}", file=sys.stderr)
    return EXIT_REJECTED
  print("wrote grasp.json" + ("" if args.no_plot else ", grasp.png")
        + (", maps/" if built else "") + f" to {out}/")
  return 0


def _problem(args, names):
  """The problem of ``--object`` (and ``--radius``)."""
  from ftm_jax.grasp import problem as gp
  if args.object == "box":
    if args.radius is not None:
      raise FtmError("a box has no radius; leave out --radius or pick --object sphere or cylinder",
                     field="--radius")
    return gp.box_problem(fingers=tuple(names))
  radius = RADIUS[args.object] if args.radius is None else args.radius
  if radius > MAX_RADIUS:  # the reach check below would say no; here the surface check overflows
    raise FtmError(f"a {args.object} of radius {radius:g} m is far wider than any fingertips can "
                   f"span (radii up to {MAX_RADIUS:g} m are checked against the hand's reach)",
                   field="--radius")
  if args.object == "sphere":
    return gp.sphere_problem(radius, tuple(names))
  return gp.cylinder_problem(radius, fingers=tuple(names))


def _describe(problem) -> str:
  s = problem.shape
  if s.kind == "sphere":
    return f"sphere r = {1000 * s.size[0]:g} mm"
  if s.kind == "cylinder":
    return f"cylinder r = {1000 * s.size[0]:g} mm, half-height {1000 * s.size[1]:g} mm"
  return "box half-extents " + " x ".join(f"{1000 * v:g}" for v in s.size) + " mm"


def _verify_options(objective: dict) -> dict:
  """The tolerances and wrench settings the search verified with (its ``info["objective"]``)."""
  return {"collision_tolerance": objective["tolerance"],
          "contact_tolerance": objective["contact_tolerance"], "friction": objective["friction"],
          "edges": objective["edges"], "torque_scale": objective["torque_scale"]}


def _verification_json(ver) -> dict:
  """The verification's checks, status and whole-grasp numbers (per-finger rows are separate)."""
  out = {"ok": bool(ver.ok), "status": ver.status, "checks": ver.checks,
         "tolerances": ver.tolerances, "objective_direct": ver.objective_direct,
         "objective_map": ver.objective_map, "max_tip_error_m": ver.max_tip_error,
         "collisions_beyond_tolerance": sum(bool(c.excessive) for c in ver.contacts)}
  if ver.hold is not None:
    out.update(wrench_quality_n=ver.hold.quality, wrench_quality_stored_poses_n=ver.wrench_map,
               weight_n=ver.hold.weight, weight_resisted_n=ver.hold.resisted.tolist())
  if ver.simulation is not None:
    sim = ver.simulation
    out["simulation"] = {"held": bool(sim.held), "status": sim.status,
                         "largest_disturbance_n": sim.largest_disturbance,
                         "directions": [d._asdict() for d in sim.directions], "settings": sim.settings}
  return out


def _report(hand, maps, problem, res, ver, pso, summary, staged, args, format_table):
  """Print the answer and stage grasp.json (and grasp.png)."""
  pose = res.pose
  x_o = pose.centre(problem)
  phi = pose.rotation_vector()
  print(f"pose: x_o = {_vec(x_o, 1000)} mm, phi_o = {_vec(phi, 1, '{:+.3f}')} rad "
        f"({np.degrees(np.linalg.norm(phi)):.1f} deg), quaternion {_vec(pose.quaternion, 1, '{:+.4f}')}")
  print("assignment: " + ", ".join(f"{n} -> contact {c}" for n, c in res.assignment.items()))
  what = ("eq. 32, product of map FtM" if res.quality == "ftm"
          else "wrench quality at the stored poses, N")
  print(f"objective ({what}): {res.objective:.5g}")
  print("eq. 33 margins d0 . (x_o - x_c): " + ", ".join(
      f"{n} {1000 * m:.3f} mm" for n, m in res.margins.items()))
  print(format_table(ver))
  if not ver.ok:
    common.warn(f"reporting a grasp that failed verification (--report-anyway): {ver.status}")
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
  files.write_text(staged.stage("grasp.json"), json.dumps(summary, indent=2, default=float))
  if not args.no_plot:
    from ftm_jax.io.grasp_figure import grasp_figure
    grasp_figure(hand, maps, problem, res, staged.stage("grasp.png"),
                 q={n: c.q for n, c in ver.fingers.items()})
