"""The benchmark harness parses: every registered sub-benchmark has the interface ``python -m
benchmarks`` calls (``add_arguments(parser)``, ``main(args)``), and its options parse. Nothing is
timed here (speed is measured by ``python -m benchmarks``, not by tests)."""

from __future__ import annotations

import importlib

import pytest

from benchmarks import SUBBENCHMARKS
from benchmarks.__main__ import build_parser


@pytest.mark.parametrize("name", sorted(SUBBENCHMARKS))
def test_sub_benchmark_has_the_harness_interface(name):
  mod = importlib.import_module(SUBBENCHMARKS[name])
  assert callable(mod.add_arguments) and callable(mod.main)
  assert (mod.__doc__ or "").strip(), f"{name}: the module docstring is its help line"


@pytest.mark.parametrize("name", sorted(SUBBENCHMARKS))
def test_sub_benchmark_options_parse(name):
  args = build_parser().parse_args([name, "--quick", "--seed", "3"])
  assert args.name == name and args.quick and args.seed == 3


def test_readme_table_is_the_one_made_from_the_results():
  """The README's performance table is exactly what make_table builds from benchmarks/results."""
  from pathlib import Path

  from benchmarks import make_table

  root = Path(__file__).resolve().parent.parent
  readme = (root / "README.md").read_text()
  i, j = readme.index(make_table.START), readme.index(make_table.END)
  in_readme = readme[i + len(make_table.START):j].strip("\n")
  assert in_readme == make_table.table(root / "benchmarks" / "results").strip("\n")


def test_gpu_run_baseline_row_names_the_host_cpu():
  from benchmarks import make_table

  doc = {"benchmark": "map", "device": "gpu", "dtype": "f32",
         "machine": {"gpu": "H100", "cpu_model": "Xeon", "cpu_count": 16},
         "cases": [{"name": "ftm_jax/sample", "case": {"fingers": "all", "method": "sample",
                                                       "chunk": 65536},
                    "run_s": {"median": 0.5}, "finger_candidates_evaluated": 10,
                    "throughput_finger_candidates_per_s": 20.0,
                    "speedup_vs_mujoco_pycapacity": 3.0}],
         "baseline": {"name": "mujoco+pycapacity", "seconds_per_finger_candidate": 0.5}}
  rows = make_table.rows([(None, doc)])
  assert rows[0][1] == "ftm_jax/sample whole hand, chunk 65536" and rows[0][3] == "gpu: H100"
  assert rows[0][5:9] == ["500 ms", "20 finger-candidates/s", "-", "mujoco_pycapacity 3x"]
  assert rows[1][1] == "mujoco+pycapacity"
  assert rows[1][3] == "host CPU of the H100 (Xeon, 16 cores)"
  assert rows[1][6] == "2 finger-candidates/s" and rows[1][8] == "(baseline)"  # 1 / 0.5 s
