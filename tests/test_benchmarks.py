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
