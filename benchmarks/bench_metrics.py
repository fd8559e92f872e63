"""Per-configuration metrics benchmark: FI + DMI radius + JLI from given J, M, q.

The paper's index finger (``presets.paper_finger_spec('index', ...)``: C = 0.01 C4, tendons 0.5-100 N,
the paper's 9 directions and weights). Inputs are random but fixed by ``--seed``: J (3, 4) ~ 0.05 N(0, 1)
(the scale of a fingertip Jacobian in metres), M = 1e-5 (A A^T / 4 + I / 2) with A (4, 4) ~ N(0, 1)
(SPD, the scale of a finger's inertia in kg m^2), q uniform in the inner 98 % of the joint range.

Cases (each timed in a fresh subprocess, which also gives its peak memory):

* ``ftm_jax/vmap``: ``jit(vmap(ftm_jax.metrics.assess))`` on the whole batch;
* ``ftm_jax/chunked``: the same under ``jax.lax.map(..., batch_size=--chunk)`` (vmapped chunks in a
  loop), which keeps memory bounded at 1e6 configurations;
* ``ftm_jax-fi/chunked``: ``force_index`` alone (what the HiGHS baseline computes);
* ``pycapacity``: per configuration, ``algorithms.hyper_plane_shift_method`` on the force zonotope
  ``J^{+T} C [f_min, f_max]^8`` then the 9 peak forces from its H-representation, plus
  ``human.acceleration_polytope`` (hyperplane shifting and its vertex enumeration, as the library does)
  and its inscribed radius, plus JLI in NumPy;
* ``pycapacity-hps``: the same but hyperplane shifting alone for the acceleration polytope (no vertex
  enumeration): the stricter baseline;
* ``highs``: FI by 9 LPs per configuration (``scipy.optimize.linprog(method='highs')``: max z subject to
  ``z d = J^{+T} C f``, ``f_min <= f <= f_max``).

Float32 cases run with ``JAX_ENABLE_X64=0``, float64 ones in subprocesses with ``JAX_ENABLE_X64=1``;
the baselines are NumPy/SciPy float64 and are measured once per run and compared with both. Their
code is in :mod:`benchmarks.baselines`.

FLOPs per configuration are counted from the code (:func:`flop_model`); XLA's own ``cost_analysis``
of the vmapped program is recorded beside it as a cross-check (for the chunked cases: of one chunk's
program). On an accelerator listed in :data:`DEVICE_PEAKS` each case also records the fraction of the
device's peak FLOP rate and memory bandwidth it reaches (``achieved_fraction``).

``--max-generated N`` (off by default) generates only the first N configurations with
:func:`make_inputs` and tiles them on the device up to the batch size, so that batches of 1e8 need no
host-side generation of 1e8 random configurations; the kernel has no data-dependent control flow.
"""

from __future__ import annotations

import functools
import math
import time

import numpy as np

from benchmarks import baselines, common

NAME = "metrics"
MODULE = "benchmarks.bench_metrics"

Q_MIN = np.array([-0.349, -0.262, 0.0, 0.0])
Q_MAX = np.array([0.349, 1.571, 1.571, 1.571])

FULL = dict(sizes=[1_000, 10_000, 100_000], batch_sizes=[1_000, 10_000, 100_000],
            vmap_chunked_sizes=[], batch_chunked_sizes=[100_000, 1_000_000],
            fi_sizes=[100_000], pycapacity_sample=200, highs_sample=100, repeats=5,
            max_seconds=8.0)
#: agreement checks evaluate ftm_jax on the baseline's sample padded to a multiple of this
AGREEMENT_PAD = 256

QUICK = dict(sizes=[256], batch_sizes=[256], vmap_chunked_sizes=[], batch_chunked_sizes=[2000],
             fi_sizes=[], pycapacity_sample=5, highs_sample=3, repeats=2, max_seconds=2.0)


# ------------------------------------------------------------------------------------------ inputs

@functools.lru_cache(maxsize=None)
def finger_spec():
  from ftm_jax.metrics import presets
  return presets.paper_finger_spec("index", Q_MIN, Q_MAX)


@functools.lru_cache(maxsize=None)
def batched_assess():
  """``jit(vmap(assess))`` for the index finger, one per process (shared by cases and checks)."""
  import jax
  from ftm_jax import metrics
  spec = finger_spec()
  return jax.jit(jax.vmap(lambda j, mm, qq: metrics.assess(spec, j, mm, qq)))


def make_inputs(n: int, seed: int):
  """(J, M, q) float64 NumPy batches of n configurations, deterministic in ``seed``."""
  rng = np.random.default_rng(seed)
  jac = 0.05 * rng.standard_normal((n, 3, 4))
  a = rng.standard_normal((n, 4, 4))
  mass = 1e-5 * (a @ np.swapaxes(a, 1, 2) / 4.0 + 0.5 * np.eye(4))
  q = Q_MIN + (Q_MAX - Q_MIN) * rng.uniform(0.01, 0.99, (n, 4))
  return jac, mass, q


# -------------------------------------------------------------------------------------- FLOP model

def flop_model(m: int = 4, n: int = 8, r: int = 9, itemsize: int = 4) -> dict:
  """FLOPs and compulsory bytes of ``assess`` for one configuration, counted from the code.

  Counted from ``ftm_jax/metrics/{force,dynamic,joint_limits,composite}.py`` and
  ``ftm_jax/geometry/{zonotope,linalg}.py`` as they stand (the source hash is in every result file):
  recount when the kernel changes. Arithmetic FLOPs are add, sub, mul, div and sqrt (1 each).
  Comparisons, selects, negations, abs and min/max reductions are counted apart as ``other_ops``.
  Spec-only terms (``C (f_min+f_max)/2``, the generators of P_tau, the sum of weights, ``(q_max -
  q_min)^2``) are constants folded by XLA and count 0. ``S = C(n, 2)`` generator pairs, ``K = 2 S``
  facet candidates per zonotope in R^3.
  """
  s = math.comb(n, 2)
  k = 2 * s
  terms = {
      "pinv_transpose": (33 * m + 51,
                         "J J^T 9(2m-1) + det3 14 + (tr/3)^3 5 + eps test 1 + adjugate 27 + 9 div "
                         "+ adj(JJ^T) J 15m = 33m+51"),
      "force_zonotope_image": (3 * (2 * m - 1) * (n + 1),
                               "A c and A G with A (3,m): 3(2m-1)(n+1)"),
      "force_facets": (27 * s + 7 * n * s + 6 * n,
                       "per pair: cross 9 + |a|^2 5 + |g_i|^2|g_j|^2 1 + mask 1 + 1/sqrt 2 + "
                       "scale 3 + a.g_k 5n + (a.g_k)^2 for the vanishing-term test n + sum n-1 "
                       "+ a.c 5 + both offsets 2 = (27+7n) S; |g_k|^2 5n and rtol^2 |g_k|^2 n once"),
      "ray_shooting": (7 * k * r,
                       "per direction and facet (both signs): a.d 5 + two h/(a.d) 2 = 7 K r"),
      "force_index": (2 * r, "weighted mean: r mul + (r-1) add + 1 div = 2r"),
      "acceleration_map": (round(m ** 3 / 3 + m ** 2 / 2 + m / 6) + 2 * 3 * m * m,
                           "unrolled Cholesky m^3/3+m^2/2+m/6 + forward and back substitution "
                           "with 3 right-hand sides 2*3*m^2"),
      "acceleration_zonotope_image": (3 * (2 * m - 1) * (n + 1), "3(2m-1)(n+1)"),
      "acceleration_facets": (27 * s + 7 * n * s + 6 * n, "(27+7n) S + 6n, as force_facets"),
      "joint_limit_index": (14 * m - 1,
                            "per joint: 2q-q_max-q_min 3, x const 1, den 6, den+num 1, div 1, "
                            "sqrt 1 = 13; product m-1: 14m-1"),
  }
  flops = sum(v for v, _ in terms.values())
  other = {
      "abs_in_support": 2 * n * s,
      "vanishing_term_masks": 2 * 3 * n * s,
      "facet_negation": 2 * 3 * s,
      "ray_compares_selects_minmax": 8 * k * r,
      "inscribed_radius_min": k,
      "masks_and_selects_misc": 4 * s + 2 * r + 4 * m,
  }
  n_in = 3 * m + m * m + m
  n_out = r + 3
  bytes_io = (n_in + n_out) * itemsize + r  # hit flags are 1-byte bools
  return {
      "m_joints": m, "n_tendons": n, "r_directions": r, "pairs_S": s, "facets_K": k,
      "flops_per_config": flops,
      "flops_terms": {key: {"flops": v, "formula": f} for key, (v, f) in terms.items()},
      "flops_formula": "(33m+51) + 2*3(2m-1)(n+1) + 2((27+7n)S + 6n) + 14 S r + 2r "
                       "+ (m^3/3+m^2/2+m/6 + 6m^2) + (14m-1),  S = n(n-1)/2",
      "other_ops_per_config": sum(other.values()),
      "other_ops_terms": other,
      "bytes_per_config": bytes_io,
      "bytes_formula": f"compulsory I/O: inputs J (3m) + M (m^2) + q (m) = {n_in} floats, outputs "
                       f"peak forces (r) + FI + R + JLI = {n_out} floats, hit flags r bytes; "
                       f"({n_in}+{n_out})*{itemsize} + {r}",
      "arithmetic_intensity_flops_per_byte": flops / bytes_io,
      "note": "achieved FLOP/s = flops_per_config x configurations/s; intermediates (facets, "
              "ray ratios) stay on chip in a fused kernel, so bytes_per_config is the floor of "
              "memory traffic, not what XLA moves",
  }


#: Peak rates of accelerators, matched on a substring of JAX's ``device_kind`` (first match wins), for
#: ``achieved_fraction``. H100 SXM5 (``device_kind`` 'NVIDIA H100 80GB HBM3'): 67 TFLOP/s fp32
#: (non-tensor) and 3.35 TB/s HBM3 from NVIDIA's data sheet; about 3.0 TB/s measured device-to-device
#: copy on the lent machines. H200: same fp32 rate, 4.8 TB/s HBM3e.
DEVICE_PEAKS = (
    ("H100 80GB HBM3", {"fp32_flop_per_s": 67e12, "hbm_bytes_per_s": 3.35e12,
                        "copy_bytes_per_s": 3.0e12,
                        "source": "NVIDIA H100 SXM5 data sheet (fp32 non-tensor, HBM3); copy: "
                                  "measured device-to-device copy on the lent H100s"}),
    ("H200", {"fp32_flop_per_s": 67e12, "hbm_bytes_per_s": 4.8e12,
              "source": "NVIDIA H200 SXM data sheet (fp32 non-tensor, HBM3e)"}),
)


def device_peaks(worker_result: dict) -> dict | None:
  """Peak rates (:data:`DEVICE_PEAKS`) of the first non-CPU device of a worker's result, or None."""
  devs = (worker_result.get("jax") or {}).get("devices") or []
  kinds = [d.get("device_kind", "") for d in devs if d.get("platform") not in ("cpu", None)]
  for kind in kinds[:1]:
    for pattern, peaks in DEVICE_PEAKS:
      if pattern.lower() in kind.lower():
        return {"device_kind": kind, **peaks}
  return None


def achieved_fraction(entry: dict, flops: dict | None, peaks: dict | None) -> dict | None:
  """FLOP rate and memory traffic a case reaches, as fractions of the device's peaks.

  Counts per configuration: ``xla_*`` from XLA's HloCostAnalysis of the compiled program
  (``jax.jit(f).lower(*args).compile().cost_analysis()``: 'flops' and 'bytes accessed' divided by
  the batch, see :func:`_cost_analysis`), ``model_*`` from :func:`flop_model` (arithmetic FLOPs and
  compulsory I/O bytes, counted from the code). Each is multiplied by the measured configurations/s.
  """
  thr = entry.get("throughput_items_per_s")
  if not peaks or not thr:
    return None
  out: dict = {"peaks": peaks, "configs_per_s": thr}
  ca = entry.get("xla_cost_analysis") or {}
  pf, pb, pc = peaks["fp32_flop_per_s"], peaks["hbm_bytes_per_s"], peaks.get("copy_bytes_per_s")
  if "flops_per_config" in ca:
    out["xla_flop_per_s"] = ca["flops_per_config"] * thr
    out["xla_flops_fraction_of_fp32_peak"] = out["xla_flop_per_s"] / pf
    out["configs_per_s_bound_fp32_xla_flops"] = pf / ca["flops_per_config"]
  if "bytes_accessed_per_config" in ca:
    out["xla_bytes_per_s"] = ca["bytes_accessed_per_config"] * thr
    out["xla_bytes_fraction_of_hbm_peak"] = out["xla_bytes_per_s"] / pb
    out["configs_per_s_bound_hbm_xla_bytes"] = pb / ca["bytes_accessed_per_config"]
    if pc:
      out["xla_bytes_fraction_of_measured_copy"] = out["xla_bytes_per_s"] / pc
  if flops and entry.get("name", "").startswith("ftm_jax/"):
    out["model_flop_per_s"] = flops["flops_per_config"] * thr
    out["model_flops_fraction_of_fp32_peak"] = out["model_flop_per_s"] / pf
    out["model_bytes_per_s"] = flops["bytes_per_config"] * thr
    out["model_bytes_fraction_of_hbm_peak"] = out["model_bytes_per_s"] / pb
    out["configs_per_s_bound_fp32_model_flops"] = pf / flops["flops_per_config"]
    out["configs_per_s_bound_hbm_model_bytes"] = pb / flops["bytes_per_config"]
  out["note"] = ("fractions = per-configuration counts x measured configurations/s / device peak; "
                 "xla_*: XLA cost analysis of the compiled program (every elementwise op a flop, "
                 "every fusion operand/result bytes), model_*: flop_model (arithmetic only, "
                 "compulsory I/O only)")
  return out


# ------------------------------------------------------------------------------------------- cases

def _cost_analysis(compiled, n, scope: str | None = None):
  try:
    ca = compiled.cost_analysis()
  except Exception as e:  # not every backend gives one
    return {"error": repr(e)}
  if isinstance(ca, (list, tuple)):
    ca = ca[0] if ca else {}
  ca = dict(ca or {})
  out = {}
  for key in ("flops", "bytes accessed", "transcendentals"):
    if key in ca:
      out[key.replace(" ", "_") + "_per_config"] = float(ca[key]) / n
  out["note"] = ("XLA HloCostAnalysis of the whole-batch program divided by the batch size; it "
                 "counts every elementwise op (selects, compares, converts) as a flop and every "
                 "operand read as bytes, so it exceeds the arithmetic count of flop_model")
  if scope:
    out["scope"] = scope
  return out


def _chunked(batch_fn, chunk: int):
  """``batch_fn`` (leading batch in, leading batch out) applied chunk by chunk under ``lax.map``;
  the batch is padded (with copies of its first row) to a multiple of ``chunk``."""
  import jax
  import jax.numpy as jnp

  def fn(*args):
    n = args[0].shape[0]
    nb = -(-n // chunk)
    pad = nb * chunk - n

    def prep(x):
      if pad:
        x = jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
      return x.reshape((nb, chunk) + x.shape[1:])
    out = jax.lax.map(lambda a: batch_fn(*a), tuple(prep(x) for x in args))
    return jax.tree.map(lambda x: x.reshape((nb * chunk,) + x.shape[2:])[:n], out)
  return fn


SPOT_CHECKS = 32


@functools.lru_cache(maxsize=None)
def _single(fn: str):
  """``jit`` of the unbatched ``assess`` (or ``force_index``), one per process."""
  import jax
  from ftm_jax import metrics
  spec = finger_spec()
  if fn == "assess":
    return jax.jit(lambda j, mm, qq: metrics.assess(spec, j, mm, qq))
  return jax.jit(lambda j: metrics.force_index(j, spec.coupling, spec.f_min, spec.f_max,
                                               spec.directions, spec.weights))


def _spot_check(case, args, out) -> dict:
  """Compare a case's outputs at ``SPOT_CHECKS`` indices spread over the batch (first, last and
  between) with ``jit(assess)`` (or ``force_index``) called on each configuration alone."""
  n = args[0].shape[0]
  idx = np.unique(np.linspace(0, n - 1, min(SPOT_CHECKS, n)).astype(int))
  single = _single(case["fn"])
  if case["fn"] == "assess":
    ref = [single(*(x[k] for x in args)) for k in idx]
    pairs = {"fi": (np.asarray(out.fi)[idx], np.array([float(r.fi) for r in ref])),
             "radius": (np.asarray(out.radius)[idx], np.array([float(r.radius) for r in ref])),
             "jli": (np.asarray(out.jli)[idx], np.array([float(r.jli) for r in ref]))}
  else:
    pairs = {"fi": (np.asarray(out)[idx], np.array([float(single(args[0][k])) for k in idx]))}
  res = {"configs": int(len(idx)), "reference": "jit(assess) on each configuration alone"}
  for key, (a, b) in pairs.items():
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    res[f"{key}_max_rel_diff"] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-30)))
  return res


def _ftm_case(case: dict) -> dict:
  import jax
  import jax.numpy as jnp
  from ftm_jax import metrics

  dtype = case["dtype"]
  common.require_dtype(dtype)
  if case["api"] == "batch" and not hasattr(metrics, "assess_batch"):
    return {"skipped": "ftm_jax.metrics has no assess_batch"}
  fdt = jnp.float64 if dtype == "f64" else jnp.float32
  spec = finger_spec()
  n = case["n"]
  gen = min(n, case.get("max_generated") or n)
  jac, mass, q = make_inputs(gen, case["seed"])
  args = tuple(jax.device_put(jnp.asarray(x, fdt)) for x in (jac, mass, q))
  if gen < n:  # tile the generated block on the device up to n (--max-generated)
    reps = -(-n // gen)
    args = tuple(jnp.tile(x, (reps,) + (1,) * (x.ndim - 1))[:n] for x in args)
  jax.block_until_ready(args)
  del jac, mass, q

  if case["fn"] == "force_index":  # FI alone: what the HiGHS baseline computes
    def one(j, mm, qq):
      del mm, qq
      return metrics.force_index(j, spec.coupling, spec.f_min, spec.f_max, spec.directions,
                                 spec.weights)
    batch_fn = jax.vmap(one)
  elif case["api"] == "vmap":
    batch_fn = jax.vmap(lambda j, mm, qq: metrics.assess(spec, j, mm, qq))
  else:
    batch_fn = lambda j, mm, qq: metrics.assess_batch(spec, j, mm, qq)
  fn = jax.jit(_chunked(batch_fn, case["chunk"]) if case.get("chunk") else batch_fn)

  res, out, memory = common.measure(lambda: fn(*args), case, n)
  if case["fn"] == "assess":
    fi, radius, jli, hit = (np.asarray(x) for x in (out.fi, out.radius, out.jli, out.hit))
    res["checks"] = {"fi_mean_N": float(fi.mean()), "radius_mean": float(radius.mean()),
                     "jli_mean": float(jli.mean()), "hit_fraction": float(hit.mean()),
                     "nonfinite": int((~np.isfinite(fi)).sum() + (~np.isfinite(radius)).sum())}
  else:
    fi = np.asarray(out)
    res["checks"] = {"fi_mean_N": float(fi.mean()), "nonfinite": int((~np.isfinite(fi)).sum())}
  res["checks"]["spot"] = _spot_check(case, args, out)
  if not case.get("chunk") and case["fn"] == "assess" and case.get("cost_analysis", True):
    res["xla_cost_analysis"] = _cost_analysis(fn.lower(*args).compile(), n)
  elif case.get("chunk") and case["fn"] == "assess" and case.get("cost_analysis", True):
    c = min(n, case["chunk"])  # the lax.map body: one chunk's program, divided by the chunk
    res["xla_cost_analysis"] = _cost_analysis(
        jax.jit(batch_fn).lower(*(x[:c] for x in args)).compile(), c,
        scope=f"one chunk of {c} configurations compiled alone (the lax.map body)")
  if gen < n:
    res["inputs_generated"] = {"generated": gen, "tiled_to": n,
                               "note": "make_inputs(generated, seed) tiled on the device"}
  res["_memory"] = memory
  return res


def _baseline_inputs(case: dict):
  """A baseline case's finger as float64 NumPy (:func:`benchmarks.baselines.numpy_spec`) and its
  inputs (J, M, q) of ``case["n"]`` configurations (:func:`make_inputs`)."""
  return (baselines.numpy_spec(finger_spec()),) + make_inputs(case["n"], case["seed"])


def _pycapacity_case(case: dict) -> dict:
  from pycapacity import algorithms, human  # noqa: F401  (imported before timing)

  n = case["n"]
  spec, jac, mass, q = _baseline_inputs(case)
  variant = case["variant"]
  fi_one = lambda j: baselines.pycapacity_force_index(spec, j)
  radius_fn = lambda j, mm: baselines.pycapacity_radius(spec, j, mm, variant)
  jli_fn = lambda qq: baselines.joint_limit_index(qq, spec.q_min, spec.q_max)

  def run_all():
    out = np.empty((n, 3))
    for k in range(n):
      out[k, 0] = fi_one(jac[k])[0]
      out[k, 1] = radius_fn(jac[k], mass[k])
      out[k, 2] = jli_fn(q[k])
    return out

  res, vals, memory = common.measure(run_all, case, n)
  # time of each part alone (one pass each), to say where the time goes
  parts = {}
  for label, f in (("force_polytope_and_peaks", lambda k: fi_one(jac[k])),
                   ("acceleration_polytope_and_radius", lambda k: radius_fn(jac[k], mass[k])),
                   ("jli", lambda k: jli_fn(q[k]))):
    t = time.perf_counter()
    for k in range(n):
      f(k)
    parts[label] = (time.perf_counter() - t) / n
  res["time_per_item_parts_s"] = parts
  peaks = np.stack([fi_one(jac[k])[1] for k in range(n)])
  res["agreement"] = _agreement(jac, mass, q, fi=vals[:, 0], radius=vals[:, 1], jli=vals[:, 2],
                                peaks=peaks)
  res["_memory"] = memory
  return res


def _highs_case(case: dict) -> dict:
  import scipy.optimize  # noqa: F401  (imported before timing)

  n = case["n"]
  spec, jac, mass, q = _baseline_inputs(case)
  status = {"failed_lps": 0}

  def fi_one(j):
    # P_fft = {J^{+T} C f}
    z, failed = baselines.highs_ray_lengths(np.linalg.pinv(j).T @ spec.coupling, spec.directions,
                                            spec.f_min, spec.f_max)
    status["failed_lps"] += failed
    return z

  def run_all():
    status["failed_lps"] = 0
    return np.stack([fi_one(jac[k]) for k in range(n)])

  res, peaks, memory = common.measure(run_all, case, n)
  res["lps_per_item"] = len(spec.directions)
  res["failed_lps"] = status["failed_lps"]
  res["agreement"] = _agreement(jac, mass, q, fi=peaks @ spec.weights / spec.weights.sum(),
                                peaks=peaks)
  res["_memory"] = memory
  return res


def _agreement(jac, mass, q, **ref) -> dict:
  """Largest differences between a baseline's values and ftm_jax (float64, same inputs)."""
  import jax
  import jax.numpy as jnp

  fdt = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
  n = len(jac)
  size = -(-n // AGREEMENT_PAD) * AGREEMENT_PAD  # pad to a fixed shape: one compile per process
  padded = (np.concatenate([x, np.repeat(x[:1], size - n, axis=0)]) for x in (jac, mass, q))
  out = batched_assess()(*(jnp.asarray(x, fdt) for x in padded))
  mine = {"fi": out.fi[:n], "radius": out.radius[:n], "jli": out.jli[:n],
          "peaks": out.peak_forces[:n]}
  res = {"ftm_jax_dtype": "f64" if fdt == jnp.float64 else "f32"}
  for key, val in ref.items():
    a, b = np.asarray(mine[key], np.float64), np.asarray(val, np.float64)
    res[f"{key}_max_rel_diff"] = float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))
  return res


def run_case(case: dict) -> dict:
  return common.dispatch(case, {"ftm_jax": _ftm_case, "pycapacity": _pycapacity_case,
                                "highs": _highs_case})


# ----------------------------------------------------------------------------------- orchestration

def add_arguments(p) -> None:
  p.add_argument("--sizes", type=int, nargs="*",
                 help="batch sizes of the jit(vmap(assess)) cases (whole batch at once)")
  p.add_argument("--batch-sizes", type=int, nargs="*",
                 help="batch sizes of the jit(assess_batch) cases (trailing-batch layout)")
  p.add_argument("--vmap-chunked-sizes", type=int, nargs="*",
                 help="batch sizes of the chunked vmap(assess) cases")
  p.add_argument("--batch-chunked-sizes", type=int, nargs="*",
                 help="batch sizes of the chunked assess_batch cases")
  p.add_argument("--fi-sizes", type=int, nargs="*",
                 help="batch sizes of the FI-only jit(vmap(force_index)) cases")
  p.add_argument("--chunk", type=int, default=1000,
                 help="configurations per chunk in the chunked cases (lax.map over chunks)")
  p.add_argument("--dtype", choices=("f32", "f64", "both"), default="both")
  p.add_argument("--pycapacity-sample", type=int, help="configurations timed with pycapacity")
  p.add_argument("--highs-sample", type=int, help="configurations timed with HiGHS")
  p.add_argument("--no-baselines", action="store_true", help="skip pycapacity and HiGHS")
  p.add_argument("--max-generated", type=int, default=None,
                 help="generate at most this many configurations on the host and tile them on the "
                      "device up to each batch size (default: generate every configuration)")


PLAN_KEYS = ("sizes", "batch_sizes", "vmap_chunked_sizes", "batch_chunked_sizes", "fi_sizes",
             "pycapacity_sample", "highs_sample", "repeats", "max_seconds")


def plan(args) -> dict:
  base = common.plan(args, FULL, QUICK, PLAN_KEYS)
  base["chunk"] = args.chunk
  base["quick"] = bool(args.quick)
  base["seed"] = args.seed
  base["dtypes"] = ["f32", "f64"] if args.dtype == "both" else [args.dtype]
  base["max_generated"] = getattr(args, "max_generated", None)
  return base


def _cases(p: dict, dtype: str) -> list[dict]:
  rep = dict(repeats=p["repeats"], min_repeats=min(3, p["repeats"]), max_seconds=p["max_seconds"],
             seed=p["seed"], cost_analysis=not p["quick"], dtype=dtype)
  if p.get("max_generated"):
    rep["max_generated"] = p["max_generated"]
  out = []
  for key, api, fn, chunk in (("sizes", "vmap", "assess", None),
                              ("batch_sizes", "batch", "assess", None),
                              ("vmap_chunked_sizes", "vmap", "assess", p["chunk"]),
                              ("batch_chunked_sizes", "batch", "assess", p["chunk"]),
                              ("fi_sizes", "vmap", "force_index", None)):
    for n in p[key]:
      c = dict(kind="ftm_jax", api=api, fn=fn, n=n, **rep)
      if chunk:
        c["chunk"] = chunk
      c["label"] = f"{case_name(c)} n={n}"
      out.append(c)
  return out


def _baseline_cases(p: dict) -> list[dict]:
  rep = dict(repeats=min(3, p["repeats"]), min_repeats=1, max_seconds=p["max_seconds"],
             seed=p["seed"] + 1)
  return [
      dict(kind="pycapacity", variant="library", n=p["pycapacity_sample"], label="pycapacity",
           **rep),
      dict(kind="pycapacity", variant="hps", n=p["pycapacity_sample"], label="pycapacity-hps", **rep),
      dict(kind="highs", n=p["highs_sample"], label="highs", **rep),
  ]


def case_name(c: dict) -> str:
  if c["kind"] == "ftm_jax":
    head = "ftm_jax" if c["fn"] == "assess" else "ftm_jax-fi"
    return f"{head}/{c['api']}{'-chunked' if c.get('chunk') else ''}"
  if c["kind"] == "pycapacity":
    return "pycapacity" if c["variant"] == "library" else "pycapacity-hps"
  return c["kind"]


DESCRIPTIONS = {
    "ftm_jax/vmap": "jit(vmap(ftm_jax.metrics.assess)) over the whole batch: FI (9 peak forces), "
                    "DMI radius R(P_acc), JLI",
    "ftm_jax/batch": "jit(ftm_jax.metrics.assess_batch) over the whole batch (trailing-batch "
                     "layout): same values as ftm_jax/vmap",
    "ftm_jax/vmap-chunked": "jit(vmap(assess)) on chunks of --chunk configurations under lax.map",
    "ftm_jax/batch-chunked": "jit(assess_batch) on chunks of --chunk configurations under lax.map",
    "ftm_jax-fi/vmap": "jit(vmap(ftm_jax.metrics.force_index)): 9 peak forces + FI only (the work "
                       "of the HiGHS baseline)",
    "pycapacity": "pycapacity 2.x per configuration: algorithms.hyper_plane_shift_method on "
                  "J^{+T} C box + 9 peak forces from its H-rep; human.acceleration_polytope "
                  "(hyperplane shifting + vertex enumeration) + inscribed radius min(d); JLI in NumPy",
    "pycapacity-hps": "as pycapacity, but hyperplane shifting alone for the acceleration polytope "
                      "(no vertex enumeration)",
    "highs": "FI by 9 LPs per configuration, scipy.optimize.linprog(method='highs'); no DMI, no JLI",
}


def _entry(r: dict, flops: dict | None) -> dict:
  c = r["case"]
  e = {"name": case_name(c), "label": c.get("label"), "description": DESCRIPTIONS.get(case_name(c))}
  e.update({k: c[k] for k in ("n", "api", "variant", "chunk") if k in c})
  if "error" in r or "skipped" in r:
    e.update({k: r[k] for k in ("error", "skipped") if k in r})
    return e
  common.copy_fields(e, r, common.TIMING_FIELDS + (
      "checks", "xla_cost_analysis", "time_per_item_parts_s", "agreement", "lps_per_item",
      "failed_lps") + common.WORKER_FIELDS)
  e.update(common.peak_memory_fields(r))
  e["items_unit"] = "configurations"
  if flops and c["kind"] == "ftm_jax" and c["fn"] == "assess" and e.get("throughput_items_per_s"):
    e["achieved_flop_per_s"] = flops["flops_per_config"] * e["throughput_items_per_s"]
    e["achieved_bytes_per_s"] = flops["bytes_per_config"] * e["throughput_items_per_s"]
  frac = achieved_fraction(e, flops, device_peaks(r)) if c["kind"] == "ftm_jax" else None
  if frac:
    e["achieved_fraction"] = frac
  return e


def main(args) -> list:
  p = plan(args)
  started, load0 = common.utc_now(), common.load_average()
  isolate = not (args.quick or args.no_isolate)
  print(f"[metrics] plan: {p}", flush=True)
  base_cases = [] if args.no_baselines else _baseline_cases(p)
  per_dtype, base_results = {}, []
  if isolate:
    # float64 (the baselines' own precision): their agreement with ftm_jax is checked in float64
    base_results = common.run_cases(MODULE, base_cases, x64=True, isolate=True)
    for dt in p["dtypes"]:
      per_dtype[dt] = common.run_cases(MODULE, _cases(p, dt), x64=(dt == "f64"), isolate=True)
  else:  # one process per dtype; the baselines share the float64 one
    for dt in p["dtypes"]:
      extra = base_cases if dt == "f64" else []
      rs = common.run_cases(MODULE, _cases(p, dt) + extra, x64=(dt == "f64"), isolate=False)
      base_results += [r for r in rs if r["case"]["kind"] != "ftm_jax"]
      per_dtype[dt] = [r for r in rs if r["case"]["kind"] == "ftm_jax"]
    if base_cases and "f64" not in p["dtypes"]:
      base_results = common.run_cases(MODULE, base_cases, x64=True, isolate=False)
  everything = base_results + [r for rs in per_dtype.values() for r in rs]
  device = common.device_tag(args, everything)
  base_entries = [_entry(r, None) for r in base_results]
  written = []
  for dt, rs in per_dtype.items():
    flops = flop_model(itemsize=8 if dt == "f64" else 4)
    entries = [_entry(r, flops) for r in rs]
    headline = {}
    full = [e for e in entries
            if e["name"].startswith("ftm_jax/") and e.get("throughput_items_per_s")]
    if full:
      best = max(full, key=lambda e: e["throughput_items_per_s"])
      headline = {"ftm_jax_case": f"{best['name']} n={best.get('n')}",
                  "ftm_jax_configs_per_s": best["throughput_items_per_s"],
                  "achieved_flop_per_s": best.get("achieved_flop_per_s"),
                  **common.speedups(best, base_entries, "configs")}
      by_case = {}
      for e in full:
        if e["throughput_items_per_s"] > by_case.get(e["name"], {}).get("configs_per_s", 0):
          by_case[e["name"]] = {"n": e.get("n"), "configs_per_s": e["throughput_items_per_s"]}
      headline["best_by_case"] = by_case
      headline["goal"] = "ftm_jax >= 1000x pycapacity on the 2-core CPU"
      if "speedup_vs_pycapacity" in headline:
        headline["goal_met"] = headline["speedup_vs_pycapacity"] >= 1000
      if best.get("achieved_fraction"):  # an accelerator with known peaks
        headline["accelerator_goal"] = ">= 1e8 configurations/s (f32) on the accelerator"
        headline["accelerator_goal_met"] = best["throughput_items_per_s"] >= 1e8
        headline["accelerator_goal_ratio"] = best["throughput_items_per_s"] / 1e8
        headline["achieved_fraction"] = {
            k: v for k, v in best["achieved_fraction"].items() if k not in ("peaks", "note")}
    payload = common.header(NAME, args, everything, started, load0)
    payload.update({
        "sizes": {**{k: p[k] for k in ("quick", "chunk", "seed") + PLAN_KEYS},
                  **({"max_generated": p["max_generated"]} if p.get("max_generated") else {})},
        "workload": {
            "finger": "paper index finger: presets.paper_finger_spec('index', q_min, q_max)",
            "q_min": Q_MIN, "q_max": Q_MAX,
            "inputs": "J ~ 0.05 N(0,1) (3,4); M = 1e-5 (A A^T/4 + I/2), A ~ N(0,1) (4,4); "
                      "q ~ U(inner 98% of limits)",
            "items": "one configuration = FI (9 peak forces) + DMI radius + JLI from (J, M, q)",
        },
        "flop_model": flops,
        **common.comparison_fields(
            entries, base_entries, "f64 (NumPy/SciPy)",
            "ratio = ftm_jax configurations/s over the baseline's, both measured in this run (each "
            "case in its own fresh subprocess)", headline),
    })
    written.append(common.write_and_report(NAME, device, dt, payload, "configs/s", 22))
  return written
