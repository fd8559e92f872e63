"""LP-path benchmark: peak forces + R(P_acc) by the fixed-iteration LP path vs the exact zonotope path
vs HiGHS, on box tendon limits and on a shared-actuator polytope, in one run.

The paper's index finger (C = 0.01 C4, tendons 0.5-100 N, the paper's 9 directions), random J and M
as in :mod:`benchmarks.bench_metrics` (fixed by ``--seed``). Per configuration: the 9 peak forces
(projection model, eq. 14) and R(P_acc) (eq. 20).

Cases (all in this process, one after the other; compile time reported apart, ``compile_s``):

* ``exact/box``: ``jit(vmap(peak_forces + acceleration_radius))``, the exact zonotope path;
* ``lp/box`` and ``lp/shared``: the LP path (:mod:`ftm_jax.metrics.lp_path`, trailing-batch
  functions, ``lpm.DEFAULT_ITERATIONS`` interior-point iterations; R from 24 rays x 3 rounds), on the
  box and on the box plus the shared-motor row ``f1 + f5 <= 100 N`` (assets/examples/
  shared_actuator_index.toml);
* ``highs/box`` and ``highs/shared``: ``scipy.optimize.linprog(method="highs")``, one LP per peak
  force (9) and the radius by the same 72 ray LPs as the LP path (24 directions x 3 rounds: the cost
  of the same method, not an exact-R oracle). HiGHS is timed on ``--highs-sample`` configurations
  and scaled to the batch (stated in the JSON as ``scaled_from``); the LPs are
  :func:`benchmarks.baselines.highs_ray_lengths`.

Run: ``python -m benchmarks lp --batch 4096`` (float64 by default; JSON to
``benchmarks/results/lp-cpu-<dtype>.json``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks import baselines, common

NAME = "lp"
SHARED = (np.array([[1.0, 0, 0, 0, 1.0, 0, 0, 0]]), np.array([100.0]))


def make_inputs(rng, batch):
  jac = 0.05 * rng.normal(size=(batch, 3, 4))
  a = rng.normal(size=(batch, 4, 4))
  mass = 1e-5 * (np.einsum("bij,bkj->bik", a, a) / 4 + 0.5 * np.eye(4))
  return jac, mass


def _highs_case(jac, mass, c, lo, hi, dirs, cons, rays):
  """One configuration by HiGHS: an LP per peak force along ``dirs`` and per radius ray in ``rays``,
  tendons in ``[lo, hi]`` and under the constraint rows ``cons`` (or None)."""
  f_min, f_max = np.full(c.shape[1], lo), np.full(c.shape[1], hi)
  baselines.highs_ray_lengths(np.linalg.pinv(jac).T @ c, dirs, f_min, f_max, cons)
  baselines.highs_ray_lengths(np.linalg.solve(mass, jac.T).T @ c, rays, f_min, f_max, cons)


def add_arguments(p) -> None:
  p.add_argument("--batch", type=int, default=None, help="configurations (4096; 256 with --quick)")
  p.add_argument("--highs-sample", type=int, default=16,
                 help="configurations timed with HiGHS, scaled to the batch")
  p.add_argument("--dtype", choices=("f32", "f64"), default="f64")


def main(args) -> list:
  args.batch = args.batch or (256 if getattr(args, "quick", False) else 4096)
  args.repeats = args.repeats or (1 if getattr(args, "quick", False) else 3)
  args.x64 = args.dtype == "f64"
  import jax
  jax.config.update("jax_enable_x64", bool(args.x64))
  import jax.numpy as jnp

  import ftm_jax
  from ftm_jax.geometry import lp as lpm
  from ftm_jax.geometry import rays as geometry_rays
  from ftm_jax.metrics import lp_path, presets

  started, load_start = common.utc_now(), common.load_average()
  spec = presets.paper_finger_spec("index", [-0.3] * 4, [1.5] * 4)  # joint limits unused
  dt = jnp.result_type(float)
  c = jnp.asarray(spec.coupling, dt)
  dirs = jnp.asarray(spec.directions, dt)
  rng = np.random.default_rng(args.seed)
  jac_np, mass_np = make_inputs(rng, args.batch)
  jac_t = jnp.asarray(np.moveaxis(jac_np, 0, -1), dt)  # (3, 4, B)
  mass_t = jnp.asarray(np.moveaxis(mass_np, 0, -1), dt)
  lo, hi = float(spec.f_min.min()), float(spec.f_max.max())

  @jax.jit
  def exact(jac, mass):
    z, _ = ftm_jax.metrics.force.peak_forces_batched(jac, c, lo, hi, dirs)
    return z, ftm_jax.metrics.dynamic.acceleration_radius_batched(jac, mass, c, lo, hi)

  def lp_fn(cons):
    lim = lp_path.tendon_polytope(8, lo, hi, cons)

    @jax.jit
    def run(jac, mass):
      pf = lp_path.peak_forces_batched(jac, c, lim, dirs)
      ra = lp_path.acceleration_radius_batched(jac, mass, c, lim)
      return pf.forces, ra.radius, pf.converged, ra.converged
    return run

  cases, results = {}, {}
  for name, fn in (("exact/box", exact), ("lp/box", lp_fn(None)), ("lp/shared", lp_fn(SHARED))):
    t = common.time_call(lambda: fn(jac_t, mass_t), repeats=args.repeats, min_repeats=2,
                         max_seconds=60)
    results[name] = jax.tree.map(np.asarray, t.pop("result"))
    cases[name] = {**common.summarize(t, args.batch), "load_average": common.load_average()}
    print(name, f"{cases[name]['throughput_items_per_s']:.4g} configs/s, compile "
          f"{cases[name]['compile_s']:.1f} s", flush=True)
  z_ex, r_ex = results["exact/box"]
  z_lp, r_lp, pc, rc = results["lp/box"]
  pos = r_ex > 0
  agree = {
      "peak_forces_max_rel": float(np.max(np.abs(z_lp - z_ex) / np.maximum(np.abs(z_ex), 1e-12))),
      "radius_max_rel": float(np.max(np.abs(r_lp - r_ex)[pos] / r_ex[pos])),
      "lp_converged_fraction": float(np.mean(pc)), "radius_converged_fraction": float(np.mean(rc)),
      "shared_converged_fraction": float(np.mean(results["lp/shared"][2])),
      "shared_radius_converged_fraction": float(np.mean(results["lp/shared"][3])),
  }
  print("LP vs exact on box:", agree, flush=True)
  rays = geometry_rays.sphere_directions(geometry_rays.RADIUS_DIRECTIONS)
  rays = np.concatenate([rays] * (1 + geometry_rays.RADIUS_REFINE))
  k = min(args.highs_sample, args.batch)
  for name, cons in (("highs/box", None), ("highs/shared", SHARED)):
    t0 = time.perf_counter()
    for i in range(k):
      _highs_case(jac_np[i], mass_np[i], np.asarray(spec.coupling), lo, hi,
                  np.asarray(spec.directions), cons, rays)
    per = (time.perf_counter() - t0) / k
    cases[name] = {"items": args.batch, "scaled_from": k, "time_per_item_s": per,
                   "throughput_items_per_s": 1.0 / per,
                   "lps_per_item": len(spec.directions) + len(rays),
                   "load_average": common.load_average()}
    print(name, f"{1 / per:.4g} configs/s (sample of {k}, scaled)", flush=True)
  payload = {**common.header(NAME, args, [], started, load_start),
             "settings": {"batch": args.batch, "iterations": lpm.DEFAULT_ITERATIONS,
                          "radius_directions": geometry_rays.RADIUS_DIRECTIONS,
                          "radius_refine": geometry_rays.RADIUS_REFINE, "shared": SHARED},
             "cases": cases, "agreement": agree}
  path = common.write_result(NAME, "cpu", common.dtype_tag(args.x64), payload)
  print("wrote", path)
  return [path]


if __name__ == "__main__":
  _parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  _parser.add_argument("--repeats", type=int, default=None)
  _parser.add_argument("--seed", type=int, default=0)
  _parser.add_argument("--quick", action="store_true")
  add_arguments(_parser)
  main(_parser.parse_args())
