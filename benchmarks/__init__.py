"""Benchmark harness of ftm_jax: ``python -m benchmarks <name> [options]`` or ``python -m benchmarks all``.

Sub-benchmarks (one module each, see :data:`SUBBENCHMARKS`):

* ``metrics``: FI + DMI radius + JLI per configuration from given J, M, q, against pycapacity and
  SciPy's HiGHS (``benchmarks/bench_metrics.py``);
* ``kinematics``: whole-hand tips, Jacobians and mass matrices of the bundled Shadow Hand from MJX,
  against MuJoCo's C API in a Python loop (``benchmarks/bench_kinematics.py``).

Each writes ``benchmarks/results/<name>-<device>-<dtype>.json``; ``python -m benchmarks.make_table``
turns those files into a Markdown table. Shared machinery lives in :mod:`benchmarks.common`.
This package imports no JAX at import time.
"""

#: name -> module implementing ``add_arguments(parser)``, ``main(args)`` and ``run_case(case)``.
SUBBENCHMARKS = {
    "metrics": "benchmarks.bench_metrics",
    "kinematics": "benchmarks.bench_kinematics",
    "map": "benchmarks.bench_map",
    "scaling": "benchmarks.bench_scaling",
}
