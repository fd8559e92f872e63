"""Scaling benchmark: map-build time and peak memory against the number of candidates.

One case per candidate count (each in a fresh subprocess): ``build_map(hand, "index", voxel_size=2 mm,
candidates=N, chunk_size=min(N, chunk))`` on the bundled Shadow Hand, timed on a second call (from
:data:`NO_WARMUP_FROM` candidates on, on the first and only one; ``run_seconds`` excludes the
compile either way). Throughput is candidates per second of the compiled program; peak memory is the case
process's host RSS high-water mark (CPU) or the device's ``peak_bytes_in_use`` (GPU). Because the
computation is chunked, memory should stay flat once N exceeds one chunk, and throughput should
saturate once a chunk fills the machine. Writes JSON and a PNG plot to ``benchmarks/results/``.
"""

from __future__ import annotations


import numpy as np

from benchmarks import common

NAME = "scaling"
MODULE = "benchmarks.bench_scaling"

FULL = dict(sizes=[1_000, 10_000, 100_000, 1_000_000, 10_000_000, 100_000_000], chunk=1 << 14,
            repeats=2, fingers=["index"])
#: From this many candidates on, the first call is the timed one (no untimed warm-up call), and
#: only one: its compile (~20 s) is under 1 % of it, and a 1e8-candidate call takes ~20 min on
#: a 2-core CPU.
NO_WARMUP_FROM = 50_000_000
QUICK = dict(sizes=[1_000, 4_000], chunk=1 << 11, repeats=1, fingers=["index"])


def run_case(case: dict) -> dict:
  import jax
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  hand = load_hand("shadow")
  n = case["n"]
  kw = dict(voxel_size=0.002, candidates=n, chunk_size=min(n, case["chunk"]),
            key=jax.random.key(case["seed"]))
  if n < NO_WARMUP_FROM:  # the compile is < 1 % of a call past this size: time the first call
    build_map(hand, case["fingers"], **kw)
  runs = []
  for _ in range(case["repeats"] if n < NO_WARMUP_FROM else 1):
    maps = build_map(hand, case["fingers"], **kw)
    runs.append(next(iter(maps.values())).metadata["run_seconds"])
  meta = next(iter(maps.values())).metadata
  med = float(np.median(runs))
  return {"n": n, "chunk": kw["chunk_size"], "run_s": {"min": min(runs), "median": med,
                                                        "max": max(runs), "all": runs},
          "compile_s": meta["compile_seconds"], "candidates_per_s": n / med,
          "reachable_voxels": sum(m.num_reachable for m in maps.values()),
          "_memory": common.memory_snapshot()}


def add_arguments(p) -> None:
  p.add_argument("--sizes", type=int, nargs="*")
  p.add_argument("--chunk", type=int)
  p.add_argument("--fingers", nargs="*")


def plot(entries, path, title):
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt
  ok = [e for e in entries if "error" not in e]
  n = np.array([e["n"] for e in ok], float)
  thr = np.array([e["candidates_per_s"] for e in ok])
  mem = np.array([(e.get("peak_memory_bytes") or 0) / 2**20 for e in ok])
  fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
  a1.loglog(n, thr, "o-")
  a1.set_xlabel("candidates")
  a1.set_ylabel("candidates / s (compiled program)")
  a1.grid(True, which="both", alpha=0.3)
  a2.semilogx(n, mem, "s-", color="C1")
  a2.set_xlabel("candidates")
  a2.set_ylabel("peak memory (MiB)")
  a2.grid(True, which="both", alpha=0.3)
  fig.suptitle(title)
  fig.savefig(path, dpi=110)
  plt.close(fig)


def main(args) -> list:
  p = common.plan(args, FULL, QUICK, ("sizes", "chunk", "fingers", "repeats"))
  started, load0 = common.utc_now(), common.load_average()
  cases = [dict(n=n, chunk=p["chunk"], repeats=p["repeats"], fingers=p["fingers"], seed=args.seed,
                label=f"n={n}") for n in p["sizes"]]
  results = common.run_cases(MODULE, cases, x64=False, isolate=not args.quick, timeout_s=3000)
  device = common.device_tag(args, results)
  entries = []
  for r in results:
    entries.append({**r, "peak_memory_bytes": common.peak_memory_bytes(r)})
  ok = [e for e in entries if "error" not in e]
  sat = max(ok, key=lambda e: e["candidates_per_s"]) if ok else None
  payload = common.header(NAME, args, results, started, load0)
  payload.update({"sizes": p, "cases": entries,
                  "saturation": None if sat is None else {
                      "best_n": sat["n"], "best_candidates_per_s": sat["candidates_per_s"],
                      "note": "largest throughput seen; sizes past it gain < 10% per 10x"}})
  path = common.write_result(NAME, device, "f32", payload)
  png = path.with_suffix(".png")
  gpu = payload["machine"].get("gpu")
  plot(entries, png, f"index-finger map, 2 mm: {device}" + (f" ({gpu})" if gpu else
                                                              f" ({payload['machine']['cpu_model']})"))
  for e in entries:
    if "error" in e:
      print(f"  n={e['case']['n']}: ERROR {e['error'][:300]}")
    else:
      print(f"  n={e['n']}: run {e['run_s']['median']:.4f} s, {e['candidates_per_s']:.4g} cand/s, "
            f"peak {(e['peak_memory_bytes'] or 0) / 2**20:.0f} MiB, compile {e['compile_s']:.1f} s")
  return [path, png]
