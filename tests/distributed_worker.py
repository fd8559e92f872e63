"""One process of the multi-process tests (tests/test_distributed.py): the same maps and design
sweep whether it runs alone or as one of N processes (FTM_JAX_COORDINATOR, FTM_JAX_NUM_PROCESSES,
FTM_JAX_PROCESS_ID in the environment). Process 0 saves every result to the .npz named by argv[1].

Usage: python distributed_worker.py OUT.npz [--no-hand]

``--no-hand``: without the several fingers' map (the index finger's map and the sweep only).
"""

import sys
import warnings

import numpy as np

from ftm_jax import distributed

SETTINGS = dict(voxel_size=0.004, candidates=3 * 4096 + 123, chunk_size=2048)
SWEEP = dict(candidates=4096, chunk_size=2048, batch=1)  # batching: tests/design/test_sweep.py
#: The fingers of the several-finger map: two, which make one program of two fingers (grids,
#: selections) as the whole hand's does, at less compile time than five (the 1-process reference
#: compiles it twice, once per device layout).
HAND = ("index", "middle")
FIELDS = ("reachable", "counts", "q", "jli", "fi", "peak_forces", "radius", "dmi", "ftm")


def main(out: str, several: bool = True) -> None:
  c = distributed.cluster()
  if c is not None:
    distributed.initialize(c)
  import jax
  from ftm_jax.design import objective as O
  from ftm_jax.design.sweep import stack_designs, sweep_designs
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map

  warnings.simplefilter("ignore")  # thin coverage at these sizes is expected
  devices = jax.devices() if jax.process_count() > 1 else None
  hand = load_hand("shadow")
  key = jax.random.key(7)
  res = {"processes": jax.process_count(), "devices": len(jax.devices())}
  one = build_map(hand, "index", key=key, devices=devices, **SETTINGS)
  built = [("finger", {"index": one})]
  if several:
    built.append(("hand", build_map(hand, list(HAND), key=key, devices=devices, **SETTINGS)))
  for tag, maps in built:
    for n, m in maps.items():
      for f in FIELDS:
        res[f"{tag}.{n}.{f}"] = np.asarray(getattr(m, f))
      res[f"{tag}.{n}.r_max"] = m.r_max
      res[f"{tag}.{n}.outside"] = m.metadata["outside_grid"]
  d0 = O.initial_design(hand, "index")
  rng = np.random.default_rng(3)
  designs = [d0._replace(moment_arms=d0.moment_arms * rng.uniform(0.7, 1.3, d0.moment_arms.shape),
                         f_max=d0.f_max * rng.uniform(0.7, 1.3, d0.f_max.shape))
             for _ in range(5)]
  sweep = sweep_designs(hand, "index", stack_designs(designs), key=key, devices=devices,
                        grid=one.grid, r_ref=one.r_max, objective=O.workspace_objective(one.grid),
                        **SWEEP)
  res.update({"sweep.scores": sweep.scores, "sweep.reachable": sweep.reachable,
              "sweep.r_max": sweep.r_max})
  if devices is None and len(jax.devices()) > 1:  # one process, several local devices
    local = build_map(hand, list(HAND), key=key, devices=jax.devices(), **SETTINGS)
    for n, m in local.items():
      for f in FIELDS:
        res[f"devices.{n}.{f}"] = np.asarray(getattr(m, f))
      res[f"devices.{n}.r_max"] = m.r_max
      res[f"devices.{n}.outside"] = m.metadata["outside_grid"]
  if jax.process_index() == 0:
    np.savez(out, **res)
  print(f"process {jax.process_index()} of {jax.process_count()}: OK", flush=True)


if __name__ == "__main__":
  main(sys.argv[1], "--no-hand" not in sys.argv[2:])
