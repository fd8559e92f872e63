"""Shared machinery of the benchmark harness.

* what machine and which versions a result came from (:func:`machine_info`, :func:`versions`);
* a timing loop that waits for JAX's asynchronous dispatch (:func:`time_call`);
* a runner that executes cases in fresh Python subprocesses and reads back their results and peak
  memory (:func:`run_cases`, with :mod:`benchmarks._worker` on the other side);
* the JSON writer (:func:`write_result`);
* the pieces every sub-benchmark repeats: its sizes from FULL/QUICK and the command line
  (:func:`plan`), the x64 check of a worker (:func:`require_dtype`), the dispatch of a case by kind
  (:func:`dispatch`), and the fields of a result entry (:func:`copy_fields`,
  :func:`peak_memory_bytes`, :func:`peak_memory_fields`, :func:`comparisons`).

This module imports neither JAX nor any library under test at import time: the orchestrating
process stays light, and on a GPU it does not grab device memory that the workers need.
"""

from __future__ import annotations

import datetime as _dt
import importlib
import importlib.metadata as _md
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterable

ROOT = Path(__file__).resolve().parent.parent
#: Where result files go: benchmarks/results, or $FTM_BENCH_RESULTS (e.g. for smoke runs).
RESULTS_DIR = Path(os.environ.get("FTM_BENCH_RESULTS")
                   or Path(__file__).resolve().parent / "results")
SCHEMA = "ftm_jax-bench/1"

#: Distributions whose versions every result records.
PACKAGES = ("jax", "jaxlib", "numpy", "mujoco", "mujoco-mjx", "pycapacity", "scipy", "ftm_jax")

#: Environment variables that change what is measured; recorded when set.
ENV_KEYS = ("JAX_PLATFORMS", "JAX_ENABLE_X64", "XLA_FLAGS", "XLA_PYTHON_CLIENT_PREALLOCATE",
            "XLA_PYTHON_CLIENT_MEM_FRACTION", "CUDA_VISIBLE_DEVICES", "OMP_NUM_THREADS")

DTYPES = ("f32", "f64")


# ----------------------------------------------------------------------------------------- machine

def _cpu_model() -> str:
  try:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
      if line.lower().startswith("model name"):
        return line.split(":", 1)[1].strip()
  except OSError:
    pass
  return platform.processor() or platform.machine()


def _ram_bytes() -> int | None:
  try:
    for line in Path("/proc/meminfo").read_text().splitlines():
      if line.startswith("MemTotal:"):
        return int(line.split()[1]) * 1024
  except OSError:
    pass
  return None


def machine_info(jax_devices: list[dict] | None = None) -> dict:
  """CPU model, core counts, RAM, OS, and (given the workers' report) the JAX devices and GPU names."""
  try:
    affinity = len(os.sched_getaffinity(0))
  except (AttributeError, OSError):
    affinity = None
  info = {
      "cpu_model": _cpu_model(),
      "cpu_count": os.cpu_count(),
      "cpu_affinity": affinity,
      "ram_bytes": _ram_bytes(),
      "os": platform.platform(),
  }
  if jax_devices is not None:
    info["jax_devices"] = jax_devices
    gpus = [d["device_kind"] for d in jax_devices if d.get("platform") not in ("cpu", None)]
    info["gpu"] = gpus[0] if gpus else None
    info["gpu_count"] = len(gpus)
  return info


def versions() -> dict:
  """Python and package versions (importlib.metadata; None where a package is not installed)."""
  out = {"python": platform.python_version(), "implementation": platform.python_implementation()}
  for p in PACKAGES:
    try:
      out[p] = _md.version(p)
    except _md.PackageNotFoundError:
      out[p] = None
  return out


def source_info() -> dict:
  """Which ftm_jax code was measured: git HEAD, uncommitted changes under ftm_jax/, and a SHA-256
  of every ``ftm_jax/**/*.py`` (path and content), which names the measured tree even when dirty."""
  import hashlib
  h = hashlib.sha256()
  pkg = ROOT / "ftm_jax"
  for path in sorted(pkg.rglob("*.py")):
    h.update(str(path.relative_to(ROOT)).encode())
    h.update(path.read_bytes())
  out: dict[str, Any] = {"ftm_jax_sources_sha256": h.hexdigest()}

  def git(*args):
    try:
      return subprocess.run(["git", *args], cwd=str(ROOT), capture_output=True, text=True,
                            timeout=10).stdout.rstrip()
    except (OSError, subprocess.SubprocessError):
      return None
  out["git_commit"] = (git("rev-parse", "HEAD") or "").strip() or None
  dirty = git("status", "--porcelain", "--", "ftm_jax")
  out["ftm_jax_uncommitted"] = [line[3:] for line in dirty.splitlines()] if dirty else []
  return out


#: ``source_info()`` taken when the sub-benchmark started (set by ``python -m benchmarks``)
RUN_SOURCE: dict | None = None


def _source_for_header() -> dict:
  """Source info at the start of the run (if recorded), flagged when the tree changed since."""
  now = source_info()
  if RUN_SOURCE is None:
    return now
  out = dict(RUN_SOURCE)
  out["changed_during_run"] = now["ftm_jax_sources_sha256"] != RUN_SOURCE["ftm_jax_sources_sha256"]
  if out["changed_during_run"]:
    out["ftm_jax_sources_sha256_at_end"] = now["ftm_jax_sources_sha256"]
  return out


def environment() -> dict:
  return {k: os.environ[k] for k in ENV_KEYS if k in os.environ}


def utc_now() -> str:
  return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def load_average() -> list[float] | None:
  try:
    return [round(x, 2) for x in os.getloadavg()]
  except (AttributeError, OSError):
    return None


def dtype_tag(x64: bool) -> str:
  return "f64" if x64 else "f32"


# ------------------------------------------------------------------------------------------- plans

def plan(args, full: dict, quick: dict, keys: Iterable[str]) -> dict:
  """The sizes of a run: a copy of ``quick`` under ``--quick``, else of ``full``, with each of
  ``keys`` replaced by the command-line argument of that name where one was given (not None).

  Args:
    args: the parsed command line (``argparse.Namespace``).
    full: the sub-benchmark's full-size settings.
    quick: its smoke-test settings.
    keys: the settings that command-line arguments of the same name override.

  Returns:
    a new dict of settings.
  """
  out = dict(quick if getattr(args, "quick", False) else full)
  for key in keys:
    val = getattr(args, key, None)
    if val is not None:
      out[key] = val
  return out


def require_dtype(dtype: str) -> None:
  """Fail unless this (worker) process runs JAX in the case's precision.

  Args:
    dtype: ``"f32"`` or ``"f64"``.

  Raises:
    RuntimeError: ``jax_enable_x64`` does not match ``dtype`` (the runner sets ``JAX_ENABLE_X64``).
  """
  import jax
  if (dtype == "f64") != bool(jax.config.jax_enable_x64):
    raise RuntimeError(f"dtype {dtype} needs JAX_ENABLE_X64={'1' if dtype == 'f64' else '0'}")


def dispatch(case: dict, handlers: dict[str, Callable[[dict], dict]]) -> dict:
  """``run_case`` of a sub-benchmark: the handler of ``case["kind"]`` called on the case.

  Args:
    case: the case (its ``kind`` picks the handler).
    handlers: kind -> function of the case.

  Returns:
    what the handler returns.

  Raises:
    ValueError: no handler for the case's kind.
  """
  if case["kind"] not in handlers:
    raise ValueError(f"unknown case kind {case['kind']!r}")
  return handlers[case["kind"]](case)


# ------------------------------------------------------------------------------------------ timing

def _block(x):
  """Wait for asynchronous JAX results (no-op for plain Python / NumPy values)."""
  if "jax" in sys.modules:
    import jax
    try:
      return jax.block_until_ready(x)
    except Exception:  # a leaf JAX does not know: nothing to wait for
      return x
  return x


def time_call(fn: Callable[[], Any], *, repeats: int = 5, min_repeats: int = 3,
              max_seconds: float = 30.0, warmup: int = 1) -> dict:
  """Wall time of ``fn()`` (which must do the whole measured work), waiting for JAX results.

  The first call is timed on its own (compile + run for a jitted function); ``warmup - 1`` more calls
  are not timed; then up to ``repeats`` timed calls, stopping early once ``max_seconds`` have passed
  but never before ``min_repeats``. ``compile_s`` is ``first_call_s - median``, clamped at 0.

  Returns:
    dict with ``first_call_s, compile_s, times_s, repeats, min_s, median_s, max_s`` and the last result
    under ``"result"`` (for checks; the caller drops it before writing JSON).
  """
  t = time.perf_counter()
  out = _block(fn())
  first = time.perf_counter() - t
  for _ in range(max(0, warmup - 1)):
    out = _block(fn())
  min_repeats = max(1, min(min_repeats, repeats))
  times: list[float] = []
  start = time.perf_counter()
  while len(times) < repeats:
    t = time.perf_counter()
    out = _block(fn())
    times.append(time.perf_counter() - t)
    if len(times) >= min_repeats and time.perf_counter() - start > max_seconds:
      break
  med = statistics.median(times)
  return {
      "first_call_s": first,
      "compile_s": max(0.0, first - med),
      "times_s": times,
      "repeats": len(times),
      "min_s": min(times),
      "median_s": med,
      "max_s": max(times),
      "result": out,
  }


def summarize(timing: dict, items: int) -> dict:
  """The JSON fields of one case's timing: time stats, throughput (items/s) and time per item."""
  med = timing["median_s"]
  return {
      "items": int(items),
      "repeats": timing["repeats"],
      "time_s": {"min": timing["min_s"], "median": med, "max": timing["max_s"],
                 "all": timing["times_s"]},
      "first_call_s": timing["first_call_s"],
      "compile_s": timing["compile_s"],
      "throughput_items_per_s": items / med if med > 0 else None,
      "throughput_best_items_per_s": items / timing["min_s"] if timing["min_s"] > 0 else None,
      "time_per_item_s": med / items if items else None,
  }


def measure(fn: Callable[[], Any], case: dict, items: int) -> tuple[dict, Any, dict]:
  """Time a case's work with :func:`time_call` under the case's ``repeats``, ``min_repeats``
  (default ``min(3, repeats)``) and ``max_seconds``, then take the memory snapshot.

  Args:
    fn: the measured work.
    case: the case (its repeat settings).
    items: items one call of ``fn`` does, for :func:`summarize`.

  Returns:
    ``(summary, result, memory)``: :func:`summarize` of the timing, the last call's result, and
    :func:`memory_snapshot` taken right after the timing.
  """
  timing = time_call(fn, repeats=case["repeats"],
                     min_repeats=case.get("min_repeats", min(3, case["repeats"])),
                     max_seconds=case["max_seconds"])
  memory = memory_snapshot()
  out = timing.pop("result")
  return summarize(timing, items), out, memory


# ------------------------------------------------------------------------------------------ memory

def _status_kib(key: str) -> int | None:
  try:
    for line in Path("/proc/self/status").read_text().splitlines():
      if line.startswith(key + ":"):
        return int(line.split()[1])
  except OSError:
    pass
  return None


def memory_snapshot() -> dict:
  """Peak memory of this process so far: host RSS high-water mark, and JAX device peaks if a GPU.

  CPU: ``VmHWM`` from /proc/self/status (falls back to ``getrusage(RUSAGE_SELF).ru_maxrss``).
  Accelerators: ``memory_stats()['peak_bytes_in_use']`` of each non-CPU JAX device, when the backend
  reports it.
  """
  snap: dict[str, Any] = {}
  hwm = _status_kib("VmHWM")
  if hwm is not None:
    snap["host_peak_rss_bytes"] = hwm * 1024
    snap["host_peak_rss_source"] = "/proc/self/status VmHWM"
  else:
    import resource
    snap["host_peak_rss_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    snap["host_peak_rss_source"] = "getrusage(RUSAGE_SELF).ru_maxrss"
  if "jax" in sys.modules:
    import jax
    devs = []
    for d in jax.devices():
      if d.platform == "cpu":
        continue
      try:
        stats = d.memory_stats() or {}
      except Exception:
        stats = {}
      devs.append({"device": str(d), "peak_bytes_in_use": stats.get("peak_bytes_in_use"),
                   "bytes_limit": stats.get("bytes_limit")})
    if devs:
      snap["device"] = devs
      peaks = [d["peak_bytes_in_use"] for d in devs if d["peak_bytes_in_use"] is not None]
      snap["device_peak_bytes"] = max(peaks) if peaks else None
  return snap


def current_rss_bytes() -> int | None:
  kib = _status_kib("VmRSS")
  return None if kib is None else kib * 1024


def jax_report() -> dict:
  """Backend, devices and x64 state of this (worker) process."""
  import jax
  return {
      "backend": jax.default_backend(),
      "x64": bool(jax.config.jax_enable_x64),
      "devices": [{"platform": d.platform, "device_kind": d.device_kind, "id": d.id}
                  for d in jax.devices()],
  }


# ------------------------------------------------------------------------------------- subprocess

def worker_env(x64: bool, extra: dict | None = None) -> dict:
  env = dict(os.environ)
  env["JAX_ENABLE_X64"] = "1" if x64 else "0"
  env.setdefault("PYTHONUNBUFFERED", "1")
  py_path = env.get("PYTHONPATH")
  env["PYTHONPATH"] = str(ROOT) + (os.pathsep + py_path if py_path else "")
  if extra:
    env.update(extra)
  return env


def wait_for_idle(max_wait_s: float, log=print) -> dict | None:
  """Wait (at most ``max_wait_s``) until the host's 1-minute load average is below its core count.

  For shared machines: other processes' load slows every case. Returns what was waited, or None when
  no wait was asked for.
  """
  if not max_wait_s or max_wait_s <= 0:
    return None
  cores = os.cpu_count() or 1
  t0 = time.perf_counter()
  load = load_average()
  while load and load[0] >= cores and time.perf_counter() - t0 < max_wait_s:
    time.sleep(5.0)
    load = load_average()
  waited = time.perf_counter() - t0
  idle = bool(load) and load[0] < cores
  if waited > 1:
    log(f"    waited {waited:.0f} s for an idle host: 1-min load {load[0] if load else '?'}"
        f"{'' if idle else ' (still busy, going on)'}", flush=True)
  return {"waited_s": waited, "idle": idle, "load_after": load}


#: seconds each case may wait for an idle host before it starts (set from ``--wait-idle``)
WAIT_IDLE_S = 0.0


def run_cases(module: str, cases: list[dict], *, x64: bool, isolate: bool = True,
              timeout_s: float = 600.0, env: dict | None = None, log=print) -> list[dict]:
  """Run ``module.run_case(case)`` for every case in fresh Python subprocesses.

  With ``isolate`` each case gets its own process, so its peak RSS is that of this case alone (plus
  the interpreter and imports, recorded as ``rss_before_case_bytes``); otherwise all cases share one
  process (quicker; peaks then accumulate and are flagged ``"isolated": false``).

  A case that fails, or whose process dies or runs past ``timeout_s``, comes back as
  ``{"case": ..., "error": "..."}`` instead of stopping the whole benchmark.
  """
  groups = [[c] for c in cases] if isolate else [list(cases)]
  results: list[dict] = []
  for group in groups:
    with tempfile.TemporaryDirectory(prefix="ftmbench-") as tmp:
      spec_path, out_path = Path(tmp) / "spec.json", Path(tmp) / "out.json"
      spec_path.write_text(json.dumps({"module": module, "cases": group, "isolated": isolate}))
      cmd = [sys.executable, "-m", "benchmarks._worker", str(spec_path), str(out_path)]
      label = ", ".join(c.get("label", c.get("kind", "?")) for c in group)
      log(f"  [{'f64' if x64 else 'f32'}] {label} ...", flush=True)
      waited = wait_for_idle(WAIT_IDLE_S, log)
      t0 = time.perf_counter()
      try:
        proc = subprocess.run(cmd, env=worker_env(x64, env), cwd=str(ROOT), capture_output=True,
                              text=True, timeout=timeout_s)
        err = None if proc.returncode == 0 else (
            f"worker exited with {proc.returncode}: {proc.stderr.strip()[-2000:]}")
      except subprocess.TimeoutExpired:
        err = f"worker ran past {timeout_s:.0f} s and was stopped"
      got = []
      if out_path.exists():
        try:
          got = json.loads(out_path.read_text())
        except json.JSONDecodeError as e:
          err = (err or "") + f" (unreadable worker output: {e})"
      done = {json.dumps(r["case"], sort_keys=True) for r in got}
      for c in group:
        if json.dumps(c, sort_keys=True) not in done:
          got.append({"case": c, "error": err or "worker returned no result for this case"})
      for r in got:
        r.setdefault("worker_wall_s", time.perf_counter() - t0)
        if waited is not None:
          r["wait_for_idle"] = waited
        if "error" in r:
          log(f"    ERROR: {r['error'][:500]}", flush=True)
      results.extend(got)
  return results


# -------------------------------------------------------------------------------------------- JSON

def _jsonable(x):
  try:
    import numpy as np
  except ImportError:  # pragma: no cover
    np = None
  if isinstance(x, dict):
    return {str(k): _jsonable(v) for k, v in x.items()}
  if isinstance(x, (list, tuple)):
    return [_jsonable(v) for v in x]
  if np is not None:
    if isinstance(x, np.generic):
      return x.item()
    if isinstance(x, np.ndarray):
      return x.tolist()
  if isinstance(x, float) and (x != x or x in (float("inf"), float("-inf"))):
    return None
  return x


def result_path(name: str, device: str, dtype: str, results_dir: Path | None = None) -> Path:
  return Path(results_dir or RESULTS_DIR) / f"{name}-{device}-{dtype}.json"


def write_result(name: str, device: str, dtype: str, payload: dict,
                 results_dir: Path | None = None) -> Path:
  """Write ``benchmarks/results/<name>-<device>-<dtype>.json`` (atomic replace)."""
  path = result_path(name, device, dtype, results_dir)
  path.parent.mkdir(parents=True, exist_ok=True)
  doc = {"schema": SCHEMA, "benchmark": name, "device": device, "dtype": dtype, **payload}
  tmp = path.with_suffix(".json.tmp")
  tmp.write_text(json.dumps(_jsonable(doc), indent=1) + "\n")
  os.replace(tmp, path)
  return path


def header(name: str, args, worker_results: Iterable[dict], started: str, load_start) -> dict:
  """The common top of every result file: date, command, machine, versions, environment, load."""
  worker_results = list(worker_results)
  jax_info = next((r["jax"] for r in worker_results if "jax" in r), None)
  loads = [x[0] for r in worker_results for x in (r.get("load_average") or {}).values() if x]
  loads += [x[0] for x in (load_start, load_average()) if x]
  cores = os.cpu_count() or 1
  return {
      "date": utc_now(),
      "started": started,
      "command": "python -m benchmarks " + " ".join(sys.argv[1:]) if sys.argv else None,
      "quick": bool(getattr(args, "quick", False)),
      "machine": machine_info(jax_info["devices"] if jax_info else None),
      "jax_backend": jax_info["backend"] if jax_info else None,
      "versions": versions(),
      "source": _source_for_header(),
      "environment": environment(),
      "load_average": {"start": load_start, "end": load_average(),
                       "max_1min_seen": max(loads) if loads else None,
                       "host_busy": bool(loads) and max(loads) > cores + 0.5,
                       "note": "1/5/15-min load averages of the host (also per case); well above "
                               "the core count means other processes competed for the CPU"},
  }


#: Timing fields of :func:`summarize` that result entries copy from a case's result.
TIMING_FIELDS = ("items", "repeats", "time_s", "first_call_s", "compile_s",
                 "throughput_items_per_s", "throughput_best_items_per_s", "time_per_item_s")
#: Fields :func:`run_cases` and the worker add to every case's result.
WORKER_FIELDS = ("rss_before_case_bytes", "memory", "load_average", "wait_for_idle",
                 "worker_wall_s")


def copy_fields(entry: dict, result: dict, keys: Iterable[str]) -> dict:
  """Copy ``keys`` that ``result`` has into ``entry``, in the order of ``keys``.

  Args:
    entry: the result entry being built (changed in place).
    result: a case's result from :func:`run_cases`.
    keys: the fields to copy.

  Returns:
    ``entry``.
  """
  for k in keys:
    if k in result:
      entry[k] = result[k]
  return entry


def peak_memory_bytes(result: dict) -> int | None:
  """A case's peak memory: the device peak where the worker saw one, else the host peak RSS.

  Args:
    result: a case's result from :func:`run_cases` (its ``memory`` snapshot).

  Returns:
    bytes, or None without a snapshot.
  """
  mem = result.get("memory", {})
  return mem.get("device_peak_bytes") or mem.get("host_peak_rss_bytes")


def peak_memory_fields(result: dict,
                       host_kind: str = "host peak RSS of the case's process") -> dict:
  """The ``peak_memory_bytes`` and ``peak_memory_kind`` fields of a result entry.

  Args:
    result: a case's result from :func:`run_cases`.
    host_kind: what the host figure is, where there is no device peak.

  Returns:
    ``{"peak_memory_bytes": ..., "peak_memory_kind": ...}``.
  """
  device = result.get("memory", {}).get("device_peak_bytes")
  return {"peak_memory_bytes": peak_memory_bytes(result),
          "peak_memory_kind": "device peak_bytes_in_use" if device else host_kind}


def comparisons(entries: Iterable[dict], baselines: Iterable[dict]) -> list[dict]:
  """:func:`compare` of every entry with every baseline, where both have a throughput.

  Args:
    entries: the measured cases' entries.
    baselines: the baselines' entries.

  Returns:
    the comparisons, entry by entry, baseline by baseline.
  """
  baselines = [b for b in baselines if b.get("throughput_items_per_s")]
  return [compare(e, b) for e in entries if e.get("throughput_items_per_s") for b in baselines]


def comparison_fields(entries: list[dict], baselines: list[dict], baselines_dtype: str,
                      note: str, headline: dict) -> dict:
  """The fields of a result file that compares cases with baselines measured in the same run.

  Args:
    entries: the measured cases' entries.
    baselines: the baselines' entries.
    baselines_dtype: the baselines' precision, in words.
    note: what a comparison's ratio is.
    headline: the file's headline.

  Returns:
    ``baselines_dtype``, ``cases`` (entries, then baselines), ``comparisons``
    (:func:`comparisons`), ``comparison_note`` and ``headline``, in this order.
  """
  return {"baselines_dtype": baselines_dtype, "cases": entries + baselines,
          "comparisons": comparisons(entries, baselines), "comparison_note": note,
          "headline": headline}


def write_and_report(name: str, device: str, dtype: str, payload: dict, unit: str,
                     width: int) -> Path:
  """:func:`write_result`, then the file's cases (:func:`print_entries`) and headline on the
  console.

  Args:
    name: the sub-benchmark.
    device: the device tag of the file name.
    dtype: ``"f32"`` or ``"f64"``.
    payload: the file's contents (with ``cases`` and ``headline``).
    unit: the throughput's unit (e.g. ``"configs/s"``).
    width: the width of the name column.

  Returns:
    the path written.
  """
  path = write_result(name, device, dtype, payload)
  print(f"[{name}] {dtype}: wrote {path}")
  print_entries(payload["cases"], unit, width)
  print_headline(payload.get("headline") or {})
  return path


def speedups(best: dict, baselines: Iterable[dict], unit: str) -> dict:
  """Headline fields of the best case against each baseline that has a throughput.

  Args:
    best: the entry of the fastest case.
    baselines: the baselines' entries.
    unit: what one item is, for the baseline's throughput key (e.g. ``"configs"``).

  Returns:
    per baseline ``<name>_<unit>_per_s``, ``speedup_vs_<name>`` and
    ``speedup_vs_<name>_best_times`` (the ratios of :func:`compare`).
  """
  out = {}
  for b in baselines:
    if b.get("throughput_items_per_s"):
      c = compare(best, b)
      out[f"{b['name']}_{unit}_per_s"] = b["throughput_items_per_s"]
      out[f"speedup_vs_{b['name']}"] = c["ratio"]
      out[f"speedup_vs_{b['name']}_best_times"] = c.get("ratio_best")
  return out


def print_entries(entries: Iterable[dict], unit: str, width: int) -> None:
  """One console line per timed entry: median time, throughput, compile time and peak memory.

  Args:
    entries: result entries (``name``, ``n``, :func:`summarize` fields, ``peak_memory_bytes``); an
      entry with ``error`` or ``skipped`` prints as such.
    unit: the throughput's unit (e.g. ``"configs/s"``).
    width: the width of the name column.
  """
  for e in entries:
    head = f"    {e['name']:<{width}} n={e.get('n')!s:<8}"
    if "error" in e or "skipped" in e:
      print(f"{head} {'ERROR' if 'error' in e else 'skipped'}")
      continue
    mib = (e.get("peak_memory_bytes") or 0) / 2**20
    print(f"{head} median {e['time_s']['median']:.4g} s  {e['throughput_items_per_s']:.4g} {unit}  "
          f"compile {e['compile_s']:.3g} s  peak {mib:.0f} MiB")


def print_headline(headline: dict) -> None:
  """The headline on one console line (floats to 4 significant digits); nothing when empty.

  Args:
    headline: the result file's ``headline``.
  """
  if headline:
    print("    headline: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                      for k, v in headline.items()), flush=True)


def compare(case: dict, baseline: dict) -> dict:
  """Throughput ratio of a case over a baseline, both from this run: from median times (``ratio``)
  and from the best (minimum) times (``ratio_best``, less sensitive to other load on the host)."""
  out = {"case": case["name"], "n": case.get("n"), "baseline": baseline["name"],
         "baseline_n": baseline.get("n"),
         "ratio": case["throughput_items_per_s"] / baseline["throughput_items_per_s"]}
  if case.get("throughput_best_items_per_s") and baseline.get("throughput_best_items_per_s"):
    out["ratio_best"] = (case["throughput_best_items_per_s"]
                         / baseline["throughput_best_items_per_s"])
  return out


def device_tag(args, worker_results: Iterable[dict]) -> str:
  """``--device`` if given, else the workers' ``jax.default_backend()``."""
  if getattr(args, "device", None):
    return args.device
  for r in worker_results:
    if "jax" in r:
      return r["jax"]["backend"]
  return "cpu"


def import_module(name: str):
  return importlib.import_module(name)
