"""Design optimisation: projected gradient ascent (optax) of a map score over a finger's design.

The score (:mod:`ftm_jax.design.objective`) is differentiated through the compiled map program with
the candidate set held fixed (same key, grid and count). Each step takes an optax update in relative
units (every parameter divided by its initial value, so one learning rate suits moment arms in metres
and forces in newtons), then projects the physical design back onto the bounds: box limits per
parameter and, when asked, a fixed total (``sum |C|`` for the moment arms, ``sum f_max`` for the
force limits) by Euclidean projection onto the capped simplex. The optimiser is Adam with a
cosine-decaying learning rate by default. The best iterate (by the program's score) is returned, and
the map is rebuilt with :func:`~ftm_jax.maps.build_map` (new build, same settings, the initial
design's ``R_max`` as the DMI reference) to confirm the gain.

References:
  Li et al. 2024, Sec. VI (optimising the tendon routing with FtM as the guiding metric).
  Kingma, Ba, "Adam: a method for stochastic optimization", ICLR 2015.
  Wang, Lu, "Projection onto the capped simplex", arXiv:1503.01002, 2015.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple, Sequence

import jax
import numpy as np
import optax

from ftm_jax.errors import FtmError
from ftm_jax.hand.model import Hand
from ftm_jax.maps.build import build_map, workspace_bounds
from ftm_jax.maps.grid import make_grid
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.design import objective as obj_lib
from ftm_jax.design.objective import FIELDS, Design, Objective


class Bounds(NamedTuple):
  """Bounds of a design (SI units); None: the default of :func:`default_bounds`.

  Attributes:
    moment_arms: (lo, hi) moment-arm magnitudes (m), scalars or (m, n) arrays.
    f_max: (lo, hi) maximal tendon forces (N), scalars or (n,) arrays; lo must exceed f_min.
    lengths: (lo, hi) link lengths (m), scalars or (k,) arrays.
    sites: (lo, hi) routing site positions (m, in their bodies' frames), (S, 3) arrays (or
      broadcastable).
    radii: (lo, hi) wrapping radii (m), scalars or (G,) arrays.
    arm_budget: fixed ``sum |C|`` over the routing's nonzero entries (m), ``"initial"`` for the
      initial design's, or None for none.
    force_budget: fixed ``sum f_max`` (N), ``"initial"``, or None.
  """
  moment_arms: tuple | None = None
  f_max: tuple | None = None
  lengths: tuple | None = None
  sites: tuple | None = None
  radii: tuple | None = None
  arm_budget: float | str | None = None
  force_budget: float | str | None = None


class DesignResult(NamedTuple):
  """Outcome of :func:`optimize_design`.

  Attributes:
    finger: finger name.
    initial: the initial :class:`~ftm_jax.design.objective.Design`.
    design: the best design found (by the fixed-candidate score).
    params: the fields optimised.
    bounds: the resolved bounds (arrays; budgets as numbers or None).
    objective: the :class:`~ftm_jax.design.objective.Objective`.
    grid: the voxel grid.
    r_ref: the DMI reference R (the initial design's R_max).
    history: per evaluation, ``{"score": [...], "step": [...], "seconds": [...]}`` (the program's
      score with the candidates fixed, and the wall time of its value and gradient; the first one
      includes the compile).
    score_initial: program score of the initial design.
    score_best: program score of the best design.
    map_initial: the initial design's map.
    map_final: the rebuilt map of the best design (None if ``rebuild=False``).
    rebuilt_initial: :func:`~ftm_jax.design.objective.score_map` of ``map_initial``.
    rebuilt_final: score of ``map_final`` (nan if not rebuilt).
  """
  finger: str
  initial: Design
  design: Design
  params: tuple[str, ...]
  bounds: dict
  objective: Objective
  grid: object
  r_ref: float
  history: dict
  score_initial: float
  score_best: float
  map_initial: FtmMap
  map_final: FtmMap | None
  rebuilt_initial: float
  rebuilt_final: float

  @property
  def gain(self) -> float:
    """Relative gain of the rebuilt map's score over the initial design's."""
    return self.rebuilt_final / self.rebuilt_initial - 1.0 if self.rebuilt_initial > 0 else np.nan


# ------------------------------------------------------------------------------------ projection

def capped_simplex(y, lo, hi, total, *, iterations: int = 200) -> np.ndarray:
  """Euclidean projection of y onto ``{x : lo <= x <= hi, sum x = total}``.

  ``x = clip(y - t, lo, hi)`` with the shift t found by bisection (the sum is monotone in t).

  Args:
    y: (k,) point.
    lo: (k,) lower bounds.
    hi: (k,) upper bounds.
    total: the fixed sum, ``sum lo <= total <= sum hi``.
    iterations: bisection steps.

  Returns:
    (k,) the projection.

  Raises:
    FtmError: if the set is empty.
  """
  y, lo, hi = (np.asarray(v, np.float64) for v in (y, lo, hi))
  if not lo.sum() - 1e-12 * abs(total) <= total <= hi.sum() + 1e-12 * abs(total):
    raise FtmError(f"budget {total:.6g} is outside [sum lo, sum hi] = [{lo.sum():.6g}, "
                   f"{hi.sum():.6g}]", field="bounds")
  a, b = float((y - hi).min()), float((y - lo).max())
  for _ in range(iterations):
    t = 0.5 * (a + b)
    if np.clip(y - t, lo, hi).sum() > total:
      a = t
    else:
      b = t
  return np.clip(y - 0.5 * (a + b), lo, hi)


#: Default reach of a routing site from where the MJCF puts it, per coordinate (m).
SITE_TRAVEL = 0.003


def default_bounds(hand: Hand, finger: str, initial: Design) -> Bounds:
  """Defaults: moment arms 2-20 mm, ``f_max`` from ``f_min + 1 N`` to twice its initial value,
  link lengths within +-20 % of their initial values, routing sites within
  :data:`SITE_TRAVEL` (3 mm) of their MJCF positions per coordinate, wrapping radii from half to
  1.5 times theirs; no budgets. A finger whose C is not typed keeps its moment arms (they are not
  its design)."""
  f_min = np.asarray(hand.finger(finger).spec.f_min, np.float64)
  typed = obj_lib.design_kind(hand, finger) == "typed"
  arms = (0.002, 0.02) if typed else (initial.moment_arms, initial.moment_arms)
  return Bounds(moment_arms=arms, f_max=(f_min + 1.0, 2.0 * initial.f_max),
                lengths=(0.8 * initial.lengths, 1.2 * initial.lengths),
                sites=(initial.sites - SITE_TRAVEL, initial.sites + SITE_TRAVEL),
                radii=(0.5 * initial.radii, 1.5 * initial.radii))


def resolve_bounds(hand: Hand, finger: str, initial: Design, bounds: Bounds | None) -> dict:
  """Bounds as arrays shaped like the design's fields, budgets as numbers (or None).

  Raises:
    FtmError: if a lower bound exceeds an upper one, the initial design's sign pattern has an entry
      out of range, or a ``f_max`` lower bound does not exceed ``f_min``.
  """
  bounds = Bounds() if bounds is None else bounds
  default = default_bounds(hand, finger, initial)
  out = {}
  for k in FIELDS:
    lo, hi = getattr(bounds, k) or getattr(default, k)
    shape = np.shape(getattr(initial, k))
    lo = np.broadcast_to(np.asarray(lo, np.float64), shape).copy()
    hi = np.broadcast_to(np.asarray(hi, np.float64), shape).copy()
    if (lo > hi).any():
      raise FtmError(f"lower bound above upper bound for {k}", field="bounds")
    out[k] = (lo, hi)
  f_min = np.asarray(hand.finger(finger).spec.f_min, np.float64)
  if (out["f_max"][0] <= f_min).any():
    raise FtmError("f_max's lower bound must exceed f_min", field="bounds")
  if (out["radii"][0] <= 0).any():
    raise FtmError("wrapping radii need a positive lower bound", field="bounds")
  typed = obj_lib.design_kind(hand, finger) == "typed"
  if not typed:  # not this finger's design: held where they are
    out["moment_arms"] = (np.asarray(initial.moment_arms, np.float64).copy(),) * 2
  mask = obj_lib.sign_pattern(hand, finger) != 0
  if typed and (out["moment_arms"][0][mask] <= 0).any():
    raise FtmError("moment arms of the routing's nonzero entries need a positive lower bound "
                   "(the sign pattern is kept)", field="bounds")
  for k, field, sel in (("arm_budget", "moment_arms", mask), ("force_budget", "f_max", None)):
    b = getattr(bounds, k)
    if isinstance(b, str):
      if b != "initial":
        raise FtmError(f"{k} must be a number, 'initial' or None, got {b!r}", field="bounds")
      x = np.asarray(getattr(initial, field))
      b = float(x[sel].sum() if sel is not None else x.sum())
    out[k] = None if b is None else float(b)
  out["mask"] = mask
  return out


def project(design: Design, bounds: dict) -> Design:
  """The design moved onto the bounds (box limits, then any fixed budget) by Euclidean projection.

  Args:
    design: a design (NumPy).
    bounds: from :func:`resolve_bounds`.

  Returns:
    The projected design; entries outside the routing's sign pattern are 0.
  """
  mask = bounds["mask"]
  lo, hi = bounds["moment_arms"]
  arms = np.zeros_like(np.asarray(design.moment_arms, np.float64))
  a = np.asarray(design.moment_arms, np.float64)[mask]
  if bounds["arm_budget"] is None:
    arms[mask] = np.clip(a, lo[mask], hi[mask])
  else:
    arms[mask] = capped_simplex(a, lo[mask], hi[mask], bounds["arm_budget"])
  lo, hi = bounds["f_max"]
  f = np.asarray(design.f_max, np.float64)
  f = np.clip(f, lo, hi) if bounds["force_budget"] is None else capped_simplex(
      f, lo, hi, bounds["force_budget"])
  lo, hi = bounds["lengths"]
  lengths = np.clip(np.asarray(design.lengths, np.float64), lo, hi)
  lo, hi = bounds["sites"]
  sites = np.clip(np.asarray(design.sites, np.float64), lo, hi)
  lo, hi = bounds["radii"]
  radii = np.clip(np.asarray(design.radii, np.float64), lo, hi)
  return Design(arms, f, lengths, sites, radii)


def within_bounds(design: Design, bounds: dict, *, rtol: float = 1e-9) -> bool:
  """True if the design satisfies every box bound and budget (to ``rtol``)."""
  ok = True
  for k in FIELDS:
    x, (lo, hi) = np.asarray(getattr(design, k)), bounds[k]
    if k == "moment_arms":
      x, lo, hi = x[bounds["mask"]], lo[bounds["mask"]], hi[bounds["mask"]]
      ok &= bool(np.all(np.asarray(design.moment_arms)[~bounds["mask"]] == 0))
    tol = rtol * np.maximum(np.abs(hi), 1e-300)
    ok &= bool(np.all(x >= lo - tol) and np.all(x <= hi + tol))
  for k, field in (("arm_budget", "moment_arms"), ("force_budget", "f_max")):
    if bounds[k] is not None:
      ok &= bool(abs(np.asarray(getattr(design, field)).sum() - bounds[k]) <= 1e-6 * bounds[k])
  return ok


# ---------------------------------------------------------------------------------- optimisation

def optimize_design(hand: Hand, finger: str, *, objective="workspace",
                    params: Sequence[str] | None = None, bounds: Bounds | None = None,
                    steps: int = 40, learning_rate: float = 0.03, key=None,
                    voxel_size: float = 0.004, candidates: int = 1 << 14,
                    chunk_size: int | None = None, model: str = "projection",
                    gravity: bool = False,
                    grid=None, optimizer: optax.GradientTransformation | None = None,
                    rebuild: bool = True,
                    log: Callable[[int, float], None] | None = None) -> DesignResult:
  """Optimise a finger's design for a map score by projected gradient ascent through the map.

  Args:
    hand: the hand.
    finger: finger name.
    objective: ``"workspace"`` (mean FtM over the reachable workspace), a
      :class:`~ftm_jax.design.objective.Box` or (P, 3) points (a task region: mean FtM over its
      voxels, unreachable ones counting 0), an :class:`~ftm_jax.design.objective.Objective`, or a
      callable ``f(initial_map)`` returning one of those.
    params: design fields to optimise: any of ``moment_arms`` (a coupling typed in the spec),
      ``f_max``, ``lengths``, ``sites`` and ``radii`` (the routing of MJCF tendons: their sites'
      positions and their wrapping geoms' radii). Default: the finger's routing
      (:func:`~ftm_jax.design.objective.default_params`). A field the finger does not have is an
      FtmError saying which it has (moment arms of a torque-driven finger, for one).
    bounds: :class:`Bounds` (defaults: :func:`default_bounds`).
    steps: optimiser steps (each one forward and backward pass of the map program).
    learning_rate: optax Adam's initial learning rate, in units of each parameter's initial value,
      decaying (cosine) to a tenth of it over the steps: with a constant rate the projected iterates
      keep moving about the optimum of this non-smooth score.
    key: PRNG key of the candidate set (default ``jax.random.key(0)``), held fixed throughout.
    voxel_size: voxel edge (m).
    candidates: quasi-random candidate configurations.
    chunk_size: candidates per chunk (default ``min(candidates, 2^14)``; with several chunks the
      gradient recomputes each chunk in its backward pass, bounding memory but compiling slower).
    model: fingertip force model.
    gravity: gravity torque bias.
    grid: optional :class:`~ftm_jax.maps.Grid` (default: sized like ``build_map``'s, with extra
      margin when link lengths may grow).
    optimizer: an optax transformation instead of the default Adam (it minimises: the negated
      gradient is fed, in the relative units).
    rebuild: rebuild the best design's map with ``build_map`` to confirm the gain.
    log: optional ``log(step, score)`` called after each evaluation.

  Returns:
    A :class:`DesignResult`; ``result.gain`` is the rebuilt map's relative improvement.

  References:
    Li et al. 2024, Sec. VI.
  """
  params = obj_lib.default_params(hand, finger) if params is None else tuple(params)
  if not params or any(p not in FIELDS for p in params):
    raise FtmError(f"params must name some of {FIELDS}, got {params}", field="params")
  obj_lib.check_params(hand, finger, params)
  key = jax.random.key(0) if key is None else key
  chunk_size = int(chunk_size or min(int(candidates), 1 << 14))
  initial = obj_lib.initial_design(hand, finger)
  bnd = resolve_bounds(hand, finger, initial, bounds)
  if grid is None:
    extra = 0.0
    if "lengths" in params:
      extra = float(np.max(bnd["lengths"][1] / initial.lengths)) - 1.0 if initial.lengths.size else 0
    lo, hi = workspace_bounds(hand, [finger], key=jax.random.split(key)[0])[finger]
    grid = make_grid(lo, hi, voxel_size, margin_fraction=0.03 + max(extra, 0.0))
  settings = dict(voxel_size=grid.voxel_size, candidates=int(candidates),
                  chunk_size=int(chunk_size), key=key, model=model, gravity=gravity,
                  grids={finger: grid})
  map_initial = build_map(hand, finger, **settings)
  r_ref = float(map_initial.r_max)
  obj = obj_lib.resolve_objective(objective, grid, map_initial)
  prog = obj_lib.score_program(hand, finger, grid, candidates=candidates, chunk_size=chunk_size,
                               model=model, gravity=gravity, free=params)
  # relative units: each parameter over its initial value; a site coordinate (often 0) over the
  # half-width of its box
  scale = {k: np.where(getattr(initial, k) != 0, np.abs(getattr(initial, k)), 1.0) for k in params}
  if "sites" in params:
    half = 0.5 * (bnd["sites"][1] - bnd["sites"][0])
    scale["sites"] = np.where(half > 0, half, 1e-3)
  physical = lambda u: Design(*(u[k] * scale[k] if k in params else getattr(initial, k)
                                for k in FIELDS))
  to_program = lambda d: d._replace(**{k: getattr(d, k) if k in params else None
                                       for k in ("lengths",) + obj_lib.ROUTING})
  start = project(initial, bnd)
  u = {k: np.asarray(getattr(start, k)) / scale[k] for k in params}
  opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, max(int(steps), 1),
                                                            alpha=0.1))
  state = opt.init(u)
  history = {"score": [], "step": [], "seconds": []}
  best, best_score = None, -np.inf
  for step in range(steps + 1):
    design = physical(u)
    t0 = time.perf_counter()
    (score, _), grads = prog.value_and_grad(to_program(design), key, r_ref, obj)
    score = float(score)
    history["seconds"].append(time.perf_counter() - t0)
    history["score"].append(score)
    history["step"].append(step)
    if log is not None:
      log(step, score)
    if score > best_score:
      best, best_score = design, score
    if step == steps:
      break
    g = {k: -np.asarray(getattr(grads, k), np.float64) * scale[k] for k in params}
    updates, state = opt.update(g, state, u)
    u = optax.apply_updates(u, updates)
    proj = project(physical(u), bnd)
    u = {k: np.asarray(getattr(proj, k)) / scale[k] for k in params}
  map_final, rebuilt_final = None, float("nan")
  if rebuild:
    map_final = build_map(obj_lib.design_hand(hand, finger, best), finger, r_max={finger: r_ref},
                          **settings)
    rebuilt_final = obj_lib.score_map(map_final, obj)
  return DesignResult(
      finger=finger, initial=initial, design=best, params=params, bounds=bnd, objective=obj,
      grid=grid, r_ref=r_ref, history=history, score_initial=history["score"][0],
      score_best=best_score, map_initial=map_initial, map_final=map_final,
      rebuilt_initial=obj_lib.score_map(map_initial, obj), rebuilt_final=rebuilt_final)
