"""Markdown table of the benchmark results: ``python -m benchmarks.make_table [--readme README.md]``.

Reads every ``benchmarks/results/*.json`` and prints one row per measured case: benchmark, case, batch
size, device and machine, dtype, median time, throughput, peak memory, the baseline(s) compared
within the same run and the ratio, and the date. With ``--readme FILE`` the table replaces the text
between ``<!-- bench-table:start -->`` and ``<!-- bench-table:end -->`` in FILE (the markers stay).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from benchmarks.common import RESULTS_DIR

START = "<!-- bench-table:start -->"
END = "<!-- bench-table:end -->"

COLUMNS = ("benchmark", "case", "n", "device / machine", "dtype", "median time", "throughput",
           "peak memory", "baseline: ratio", "date")


def _si(x: float | None, unit: str = "") -> str:
  if x is None:
    return "-"
  for factor, prefix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
    if abs(x) >= factor:
      return f"{x / factor:.3g}{prefix} {unit}".rstrip()
  return f"{x:.3g} {unit}".rstrip()


def _ratio(r: float) -> str:
  return f"{r:,.0f}x" if r >= 100 else f"{r:.3g}x"


def _time(s: float | None) -> str:
  if s is None:
    return "-"
  for factor, unit in ((1.0, "s"), (1e-3, "ms"), (1e-6, "us")):
    if s >= factor:
      return f"{s / factor:.3g} {unit}"
  return f"{s / 1e-9:.3g} ns"


def _bytes(b: int | None) -> str:
  if not b:
    return "-"
  for factor, unit in ((2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB")):
    if b >= factor:
      return f"{b / factor:.3g} {unit}"
  return f"{b} B"


def _machine(doc: dict, baseline: bool = False) -> str:
  """The machine of a row; a CPU baseline in a GPU run ran on that GPU host's CPU."""
  m = doc.get("machine", {})
  dev = doc.get("device", "?")
  cores = m.get("cpu_affinity") or m.get("cpu_count")
  cpu = f"{m.get('cpu_model', '?')}, {cores} cores"
  if m.get("gpu"):
    return f"host CPU of the {m['gpu']} ({cpu})" if baseline else f"{dev}: {m['gpu']}"
  return f"{dev}: {cpu}"


def _unit(doc: dict, case: dict) -> str:
  u = case.get("items_unit", "items")
  return {"configurations": "configs/s", "configs": "configs/s", "maps (designs)": "maps/s",
          "hand configurations (5 fingers each)": "hand-configs/s"}.get(u, "items/s")


def load_results(results_dir: Path) -> list[tuple[Path, dict]]:
  docs = []
  for path in sorted(Path(results_dir).glob("*.json")):
    try:
      docs.append((path, json.loads(path.read_text())))
    except (OSError, json.JSONDecodeError) as e:
      print(f"skipping {path}: {e}", file=sys.stderr)
  return docs


def _n(case: dict) -> str:
  n = case.get("n") or case.get("items") or (case.get("case") or {}).get("candidates")
  return f"{n:,}" if isinstance(n, int) else (str(n) if n else "-")


def _median(case: dict) -> float | None:
  for key in ("time_s", "run_s"):
    t = case.get(key)
    if isinstance(t, dict) and t.get("median") is not None:
      return t["median"]
  return None


def _ratios(case: dict, comps: list[dict]) -> str:
  mine = [c for c in comps if c.get("case") == case.get("name") and c.get("n") == case.get("n")]
  if mine:
    return "; ".join(f"{c['baseline']} {_ratio(c['ratio'])}" for c in mine)
  own = [(k[len("speedup_vs_"):], v) for k, v in case.items()
         if k.startswith("speedup_vs_") and isinstance(v, (int, float))]
  return "; ".join(f"{k} {_ratio(v)}" for k, v in own)


def _throughput(doc: dict, case: dict) -> str:
  """Throughput with its unit, from whichever field the sub-benchmark records."""
  if case.get("throughput_items_per_s") is not None:
    return _si(case["throughput_items_per_s"], _unit(doc, case))
  if case.get("throughput_finger_candidates_per_s") is not None:
    return _si(case["throughput_finger_candidates_per_s"], "finger-candidates/s")
  if case.get("candidates_per_s") is not None:
    return _si(case["candidates_per_s"], "candidates/s")
  if case.get("seconds_per_finger_candidate"):
    return _si(1.0 / case["seconds_per_finger_candidate"], "finger-candidates/s")
  return "-"


def _cases(doc: dict) -> list[dict]:
  """The rows of one result file, for the layouts the sub-benchmarks write."""
  raw = doc.get("cases", [])
  bench = doc.get("benchmark")
  if isinstance(raw, dict):  # lp: {"exact/box": {...}, "lp/box": {...}, "highs/box": {...}}
    out = []
    for key, c in raw.items():
      kind, limits = key.split("/", 1)
      name = f"highs-{limits}" if kind == "highs" else f"ftm_jax/{kind}-{limits}"
      row = dict(c, name=name, n=c.get("items"), items_unit="configurations")
      ref = raw.get(f"highs/{limits}", {}).get("throughput_items_per_s")
      if kind != "highs" and ref:
        row["speedup_vs_highs"] = c["throughput_items_per_s"] / ref
      out.append(row)
    return out
  cases = [c for c in raw if isinstance(c, dict)]
  if bench == "scaling":
    fingers = "+".join((cases[0].get("case") or {}).get("fingers", []) or ["?"]) if cases else "?"
    cases = [dict(c, name=f"ftm_jax/map {fingers}") for c in cases]
  if bench == "map":
    def label(c):
      k = c.get("case") or {}
      fl = k.get("fingers")
      who = "whole hand" if fl == "all" else "+".join(fl or ["?"])
      full = ", no pruning" if k.get("prune") is False else ""
      return f"ftm_jax/{k.get('method', '?')} {who}, chunk {k.get('chunk', '?')}{full}"
    cases = [dict(c, name=label(c)) if str(c.get("name", "")).startswith("ftm_jax") else c
             for c in cases]
  if bench == "grasp" and isinstance(doc.get("headline"), dict):
    h = doc["headline"]
    cases = [dict(name="ftm_jax/adam to PSO's best", n=h.get("seeds"),
                  time_s={"median": h.get("median_time_to_pso_best_s")},
                  speedup_vs_pso=(h["median_pso_time_s"] / h["median_time_to_pso_best_s"])
                  if h.get("median_time_to_pso_best_s") else None),
             dict(name="pso", n=h.get("seeds"), time_s={"median": h.get("median_pso_time_s")},
                  row_dtype=doc.get("dtype"))]
  return cases


def rows(docs: list[tuple[Path, dict]]) -> list[list[str]]:
  out = []
  seen_baselines = set()
  for _, doc in docs:
    comps = doc.get("comparisons", [])
    date = (doc.get("date") or "")[:10]
    cases = _cases(doc)
    if isinstance(doc.get("baseline"), dict) and doc["baseline"].get("name"):
      cases.append(doc["baseline"])
    for case in cases:
      name = str(case.get("name", "?"))
      is_baseline = not name.startswith("ftm_jax")
      # a baseline measured once per run appears in every dtype's file: show it once per run
      if is_baseline:
        key = (doc.get("benchmark"), doc.get("started"), name, doc.get("device"))
        if key in seen_baselines:
          continue
        seen_baselines.add(key)
      dtype = case.get("row_dtype") or (doc.get("baselines_dtype", "f64").split()[0] if is_baseline
                                        else doc.get("dtype", "-"))
      if "error" in case:
        out.append([doc.get("benchmark", "?"), name, _n(case), _machine(doc, is_baseline), dtype,
                    "error", "-",
                     "-", "-", date])
        continue
      ratio = _ratios(case, comps) or ("(baseline)" if is_baseline else "-")
      out.append([
          str(doc.get("benchmark", "?")), name, _n(case), _machine(doc, is_baseline), str(dtype),
          _time(_median(case)), _throughput(doc, case),
          _bytes(case.get("peak_memory_bytes")), ratio, date,
      ])
  return out


def markdown(table_rows: list[list[str]]) -> str:
  lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "|".join(" --- " for _ in COLUMNS) + "|"]
  lines += ["| " + " | ".join(r) + " |" for r in table_rows]
  return "\n".join(lines)


def table(results_dir: Path | None = None) -> str:
  docs = load_results(Path(results_dir or RESULTS_DIR))
  if not docs:
    return "_No benchmark results yet: run `python -m benchmarks all`._"
  text = markdown(rows(docs))
  notes = ["", "Ratios compare throughputs measured in the same run. Peak memory: host peak RSS of "
           "the case's own process (CPU) or JAX peak_bytes_in_use (GPU). "
           "Regenerate: `python -m benchmarks.make_table --readme README.md`."]
  return text + "\n" + "\n".join(notes)


def replace_between_markers(text: str, new: str) -> str:
  i, j = text.find(START), text.find(END)
  if i < 0 or j < 0 or j < i:
    raise ValueError(f"markers {START} ... {END} not found (in that order)")
  return text[:i + len(START)] + "\n" + new.strip("\n") + "\n" + text[j:]


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(prog="python -m benchmarks.make_table", description=__doc__)
  p.add_argument("--results", default=None, help="results folder (default benchmarks/results)")
  p.add_argument("--readme", default=None,
                 help="replace the text between the bench-table markers of this file")
  args = p.parse_args(argv)
  text = table(Path(args.results) if args.results else None)
  print(text)
  if args.readme:
    path = Path(args.readme)
    try:
      path.write_text(replace_between_markers(path.read_text(), text))
    except ValueError as e:
      print(f"{path}: {e}", file=sys.stderr)
      return 1
    print(f"updated {path}", file=sys.stderr)
  return 0


if __name__ == "__main__":
  sys.exit(main())
