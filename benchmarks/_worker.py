"""Worker process of the benchmark harness: ``python -m benchmarks._worker SPEC.json OUT.json``.

Runs ``run_case(case)`` of the module named in SPEC for each of its cases, in this fresh process, and
writes a list of results to OUT: each the case's own dict plus ``case``, ``jax`` (backend, devices,
x64), ``rss_before_case_bytes``, ``memory`` (peak host RSS and device peak after the case, or the
snapshot the case took itself under ``_memory``) and ``load_average``. Results are written after every
case, so a crash loses only the case that crashed.
"""

from __future__ import annotations

import json
import sys
import traceback
from pathlib import Path

from benchmarks import common


def main(argv: list[str]) -> int:
  spec = json.loads(Path(argv[0]).read_text())
  out_path = Path(argv[1])
  module = common.import_module(spec["module"])
  results = []
  status = 0
  for case in spec["cases"]:
    before = common.current_rss_bytes()
    load0 = common.load_average()
    try:
      res = module.run_case(dict(case))
    except Exception:  # report and go on with the next case
      res = {"error": traceback.format_exc(limit=8)}
      status = 1
    mem = res.pop("_memory", None) or common.memory_snapshot()
    mem["isolated"] = bool(spec.get("isolated", True))
    res.update(case=case, rss_before_case_bytes=before, memory=mem,
               load_average={"start": load0, "end": common.load_average()})
    if "jax" in sys.modules:
      res["jax"] = common.jax_report()
    results.append(common._jsonable(res))
    out_path.write_text(json.dumps(results))
  return status


if __name__ == "__main__":
  sys.exit(main(sys.argv[1:]))
