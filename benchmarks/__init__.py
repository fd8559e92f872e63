"""Benchmark harness of ftm_jax: ``python -m benchmarks <name> [options]`` or ``python -m benchmarks all``.

Sub-benchmarks (one module each, see :data:`SUBBENCHMARKS`):

* ``metrics``: FI + DMI radius + JLI per configuration from given J, M, q, against pycapacity and
  SciPy's HiGHS (``benchmarks/bench_metrics.py``);
* ``kinematics``: whole-hand tips, Jacobians and mass matrices of the bundled Shadow Hand from MJX,
  against MuJoCo's C API in a Python loop (``benchmarks/bench_kinematics.py``);
* ``map``: end-to-end FtM maps, per finger and whole hand, both candidate methods, against MuJoCo C +
  pycapacity on a timed sample (``benchmarks/bench_map.py``);
* ``scaling``: time and memory against the number of candidates, with a plot
  (``benchmarks/bench_scaling.py``);
* ``pose``: ``FtmMap.best_pose`` latency for 1 and 1,000 targets (``benchmarks/bench_pose.py``);
* ``surface``: eq. 17 against the exact eq. 16 over the index workspace, as the direction set grows
  (``benchmarks/bench_surface.py``);
* ``grasp``: gradient grasp search against the particle swarm on the paper's sphere example
  (``benchmarks/bench_grasp.py``);
* ``design``: nullspace refinement gain, design gradients against finite differences, moment-arm
  optimisation (``benchmarks/bench_design.py``);
* ``lp``: the fixed-iteration LP path for general tendon limits against the exact zonotope path and
  HiGHS (``benchmarks/bench_lp.py``);
* ``tendon``: maps with C(q) from MJCF tendons against the same model with a constant typed C
  (``benchmarks/bench_tendon.py``);
* ``processes``: strong and weak scaling of a whole-hand map over 1 and 2 local processes, one core
  each (``benchmarks/bench_processes.py``);
* ``sweep``: maps per second of design sweeps, K = 1, 8, 64 designs in one compiled call, against a
  loop of ``build_map`` calls (``benchmarks/bench_sweep.py``);
* ``profile``: where a whole-hand map's time goes, per stage and per finger's FI, R(P_acc) and JLI,
  with XLA's FLOP and byte counts (``benchmarks/bench_profile.py``).

Each writes ``benchmarks/results/<name>-<device>-<dtype>.json``; ``python -m benchmarks.make_table``
turns those files into a Markdown table. Shared machinery lives in :mod:`benchmarks.common`, every
baseline the sub-benchmarks compare against (MuJoCo's C API, pycapacity, HiGHS) in
:mod:`benchmarks.baselines`. This package imports no JAX at import time.
"""

#: name -> module implementing ``add_arguments(parser)``, ``main(args)`` and ``run_case(case)``.
SUBBENCHMARKS = {
    "metrics": "benchmarks.bench_metrics",
    "kinematics": "benchmarks.bench_kinematics",
    "map": "benchmarks.bench_map",
    "scaling": "benchmarks.bench_scaling",
    "pose": "benchmarks.bench_pose",
    "surface": "benchmarks.bench_surface",
    "grasp": "benchmarks.bench_grasp",
    "design": "benchmarks.bench_design",
    "lp": "benchmarks.bench_lp",
    "tendon": "benchmarks.bench_tendon",
    "processes": "benchmarks.bench_processes",
    "sweep": "benchmarks.bench_sweep",
    "profile": "benchmarks.bench_profile",
}
