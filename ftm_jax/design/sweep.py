"""Many designs of one finger scored in one compiled call, over one device or every device of every
process: design sweeps.

Each design's score is that of :func:`ftm_jax.design.objective.score_program`'s ``value`` (the map
builder's candidate loop with the candidate set held fixed, then the objective), so design ``k``'s
score equals ``score_map(build_map(design_hand(hand, finger, designs[k]), ...), objective)`` up to
rounding. The K designs are evaluated ``batch`` at a time (``jax.lax.map`` with ``batch_size``:
a vmap over design parameters inside a loop, so memory grows with ``batch``, not with K). With
several devices (``devices=jax.devices()``, also across processes after
:func:`ftm_jax.distributed.initialize`), the designs are split into contiguous blocks over a 1-D
mesh with ``shard_map`` and the scores gathered back to every process.

References:
  Li et al. 2024, Sec. VI (designs compared by their FtM maps).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.design import objective as obj_lib
from ftm_jax.design.objective import FIELDS, Design
from ftm_jax.errors import FtmError
from ftm_jax.hand.model import Hand
from ftm_jax.maps.build import build_map, workspace_bounds
from ftm_jax.maps import selection
from ftm_jax.maps.grid import Grid, make_grid


class SweepResult(NamedTuple):
  """Scores of K designs.

  Attributes:
    scores: (K,) each design's map score (the objective's value; float64 numpy).
    reachable: (K,) reachable voxels of each design's map.
    r_max: (K,) each design's own largest R(P_acc) among the selected candidates.
    r_ref: the R_max every design's DMI is normalised by (the initial design's, unless given).
    grid: the voxel grid (the same for every design).
    seconds: wall time of the compiled sweep (s), after compilation.
    compile_seconds: compile time (s).
  """
  scores: np.ndarray
  reachable: np.ndarray
  r_max: np.ndarray
  r_ref: float
  grid: Grid
  seconds: float
  compile_seconds: float


def stack_designs(designs: Sequence[Design]) -> Design:
  """K designs as one :class:`Design` whose given fields have a leading K axis.

  Args:
    designs: designs of one finger; a field must be given (not None) in all or none of them. A
      field that is empty in every design (the routing of a finger without MJCF tendons, as
      :func:`~ftm_jax.design.objective.initial_design` gives it) is left None.

  Returns:
    The stacked design.
  """
  if not designs:
    raise FtmError("expected at least one design", field="designs")
  fields = {}
  for k in FIELDS:
    given = [getattr(d, k) is not None and np.size(getattr(d, k)) > 0 for d in designs]
    if any(given) and not all(given):
      raise FtmError(f"'{k}' is given in some designs and not in others", field="designs")
    fields[k] = np.stack([np.asarray(getattr(d, k)) for d in designs]) if all(given) else None
  return Design(**fields)


def _count(designs: Design) -> int:
  sizes = {np.shape(x)[0] for x in designs if x is not None}
  if len(sizes) != 1:
    raise FtmError(f"every given field needs the same leading design axis, got sizes "
                   f"{sorted(sizes)}", field="designs")
  return sizes.pop()


def sweep_designs(hand: Hand, finger: str, designs: Design, *, objective="workspace",
                  voxel_size: float = 0.004, candidates: int = 1 << 14,
                  chunk_size: int | None = None, key=None, model: str = "projection",
                  gravity: bool = False, grid: Grid | None = None, r_ref: float | None = None,
                  batch: int = 8, devices=None) -> SweepResult:
  """Score K designs of a finger: one map each, in one compiled call.

  Args:
    hand: the hand.
    finger: finger name.
    designs: a :class:`Design` whose given fields carry a leading K axis (:func:`stack_designs`);
      fields left None take the hand's values. Which fields are given decides what the program
      applies (moment arms and force limits always; link lengths and routing when given).
    objective: as :func:`~ftm_jax.design.optimize.optimize_design`'s (``"workspace"``, a Box,
      points, an Objective or a callable of the initial map).
    voxel_size: voxel edge (m).
    candidates: quasi-random candidates per design (the same set for every design).
    chunk_size: candidates per chunk (default ``min(candidates, 2^14)``).
    key: PRNG key of the candidate set (default ``jax.random.key(0)``).
    model: fingertip force model.
    gravity: gravity torque bias.
    grid: the voxel grid (default: sized as ``build_map``'s).
    r_ref: R_max for the DMI normalisation (default: the initial design's map's).
    batch: designs evaluated at once on a device (vmap width).
    devices: None (the default device) or devices to split the designs over (``jax.devices()``:
      every device of every process).

  Returns:
    A :class:`SweepResult`, the same on every process.

  References:
    Li et al. 2024, eq. (24) (FtM), Sec. VI.
  """
  k_designs = _count(designs)
  if batch < 1:
    raise FtmError(f"must be >= 1, got {batch}", field="batch")
  key = jax.random.key(0) if key is None else key
  chunk_size = int(chunk_size or min(int(candidates), 1 << 14))
  if grid is None:
    lo, hi = workspace_bounds(hand, [finger], key=jax.random.split(key)[0])[finger]
    grid = make_grid(lo, hi, voxel_size, margin_fraction=0.03)
  initial_map = None
  if r_ref is None or (callable(objective) and not isinstance(objective, obj_lib.Objective)):
    initial_map = build_map(hand, finger, voxel_size=grid.voxel_size, grids={finger: grid},
                            candidates=int(candidates), chunk_size=chunk_size, key=key,
                            model=model, gravity=gravity)
  r_ref = float(initial_map.r_max if r_ref is None else r_ref)
  obj = obj_lib.resolve_objective(objective, grid, initial_map)
  free = tuple(k for k in FIELDS if getattr(designs, k) is not None
               and k not in ("moment_arms", "f_max")) or obj_lib.default_params(hand, finger)
  obj_lib.check_params(hand, finger, tuple(k for k in FIELDS if getattr(designs, k) is not None))
  prog = obj_lib.score_program(hand, finger, grid, candidates=int(candidates),
                               chunk_size=chunk_size, model=model, gravity=gravity, free=free)
  d0 = obj_lib.initial_design(hand, finger)
  dtype = hand.mjx_model.body_pos.dtype
  # always-applied fields default to the hand's (tiled); the others stay None unless given
  full = Design(**{k: jnp.asarray(getattr(designs, k), dtype) if getattr(designs, k) is not None
                   else (jnp.broadcast_to(jnp.asarray(getattr(d0, k), dtype),
                                          (k_designs,) + np.shape(getattr(d0, k)))
                         if k in ("moment_arms", "f_max") else None) for k in FIELDS})
  for k in ("moment_arms", "f_max"):
    chex.assert_shape(getattr(full, k), (k_designs,) + np.shape(getattr(d0, k)))

  def one(design):
    score, aux = prog.value(design, key, r_ref, obj)
    return score, jnp.sum(aux.reach, dtype=jnp.int32), aux.r_max

  def scores(block):
    return jax.lax.map(one, block, batch_size=min(batch, _count(block)))

  nd = len(devices) if devices else 1
  per = math.ceil(k_designs / nd)
  if nd > 1:
    from jax.sharding import Mesh, PartitionSpec as P
    pad = nd * per - k_designs  # the last designs repeated; their scores are dropped
    full = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, axis=0)]), full)
    mesh = Mesh(np.asarray(devices), ("d",))
    full = selection.replicate(full, devices)

    def local(block):
      return jax.tree.map(lambda x: jax.lax.all_gather(x, "d", tiled=True), scores(block))
    fn = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(P("d"),), out_specs=P(),
                               check_vma=False))
  else:
    fn = jax.jit(scores)
  t0 = time.perf_counter()
  compiled = fn.lower(full).compile()
  t1 = time.perf_counter()
  out = compiled(full)
  jax.block_until_ready(out)
  t2 = time.perf_counter()
  s, reach, rm = (np.asarray(jax.device_get(x))[:k_designs] for x in out)
  return SweepResult(s.astype(np.float64), reach, rm.astype(np.float64), r_ref, grid, t2 - t1,
                     t1 - t0)
