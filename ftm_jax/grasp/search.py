"""Gradient search for the object pose and finger assignment of the paper's Sec. V (eqs. 32-33).

The paper maximises eq. 32 with a particle swarm. The FtM maps are trilinear interpolants, so the
objective is differentiable almost everywhere in the object pose; :func:`optimize_grasp` runs Adam on
the penalised log objective of :func:`ftm_jax.grasp.score.evaluate` from many starts at once:

* screening: ``candidates`` poses drawn by :func:`~ftm_jax.grasp.starts.sample_starts` (random
  rotation; contacts' centroid at the centroid of FtM-weighted random reachable voxels of the
  fingers) are scored in one cheap pass without gradients, and the best ``starts`` are kept;
* assignments: when the number of injective assignments ``n_c! / (n_c - n_f)!`` is at most
  ``max_assignments`` (and at most ``starts``), candidates and starts are split evenly over all of
  them and all are optimised in one batch (3 fingers on 3 contacts: 6 assignments); otherwise one
  random assignment per start (a random-restart search over assignments);
* phases: an ascent of ``steps`` Adam steps, ``rounds - 1`` refinement rounds (the best answers so
  far, copied and moved by about a voxel, ascend again) and a polish (all answers, small steps).
  Each phase's step size halves every half-life; Adam's moments restart with each phase;
* one ``jit``-compiled program for all of it, the starts ``vmap``-ed, the phases one loop over a
  per-step table (step size, phase starts), so that a run stopped after k steps (``stop_after``)
  is exactly the first k steps of the full run: time-to-target is measurable. Every iterate is
  evaluated and each start keeps its best feasible one.

Deterministic for a given key (the same key gives the same starts and the same float operations).

References:
  Li et al. 2024, Sec. V, eqs. 32-33.
  Kingma, Ba, "Adam: a method for stochastic optimization", ICLR 2015.
  Baxter, "Local optima avoidance in depot location", J. Oper. Res. Soc. 1981, and Lourenco, Martin,
  Stuetzle, "Iterated local search", 2003 (perturb the best, descend again).
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ftm_jax.errors import FtmError
from ftm_jax.grasp import fields as gf
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.grasp import score as gs
from ftm_jax.grasp import starts as gst


class GraspResult(NamedTuple):
  """The answer of a grasp search.

  Attributes:
    feasible: whether a feasible pose was found (see :mod:`ftm_jax.grasp.problem`).
    pose: the best :class:`~ftm_jax.grasp.problem.ObjectPose`, or None when not feasible (no pose is
      returned for a problem that was not satisfied).
    assignment: finger -> contact index (into ``problem.contacts``), or None when not feasible.
    objective: eq. 32, the product of the fingers' interpolated FtM (N^n_f); 0.0 when not feasible.
    ftm: finger -> interpolated FtM at its contact (N); empty when not feasible.
    contacts: finger -> (3,) contact point in the hand frame (m), or None.
    margins: finger -> eq. 33 value ``d0 . (x_o - x_f(i))`` (m); empty when not feasible.
    params: (7,) search vector of the pose, or None.
    trace: eq. 32 objective of the best answer's iterates, step by step (0 where infeasible),
      through every round of the gradient search; for PSO the best so far per iteration.
    best_so_far: best feasible eq. 32 objective over all starts up to each step (per iteration for
      PSO), same length as ``trace``.
    method: ``"adam"`` or ``"pso"``.
    info: starts, steps, assignments searched, seconds, and a ``message`` when not feasible.
  """
  feasible: bool
  pose: gr.ObjectPose | None
  assignment: dict | None
  objective: float
  ftm: dict
  contacts: dict | None
  margins: dict
  params: np.ndarray | None
  trace: np.ndarray
  best_so_far: np.ndarray
  method: str
  info: dict


def assignment_batch(key, problem: gp.GraspProblem, count: int, max_assignments: int):
  """Assignments (A, n_f) to search and whether they are every assignment.

  Enumerated when ``n_c! / (n_c - n_f)!`` is at most ``max_assignments`` and at most ``count``;
  otherwise ``count`` random injective assignments (duplicates possible).
  """
  n_f, n_c = problem.num_fingers, problem.num_contacts
  total = gp.num_assignments(n_f, n_c)
  if total <= max_assignments and total <= count:
    return gp.assignments(n_f, n_c), True
  keys = jax.random.split(key, count)
  perm = jax.vmap(lambda k: jax.random.permutation(k, n_c))(keys)
  return np.asarray(perm[:, :n_f], np.int32), False


def _validate(problem: gp.GraspProblem, starts: int, steps: int):
  if not isinstance(problem, gp.GraspProblem):
    raise FtmError(f"expected a GraspProblem, got {type(problem).__name__}", field="problem")
  if starts < 1:
    raise FtmError(f"must be >= 1, got {starts}", field="starts")
  if steps < 0:
    raise FtmError(f"must be >= 0, got {steps}", field="steps")


class Schedule(NamedTuple):
  """The per-step table of the gradient search (numpy; a jit argument).

  Attributes:
    rate: (T,) Adam step size of each step.
    restart: (T,) int32: 0 = continue, 1 = refinement start (perturbed copies of the elite),
      2 = polish start (every answer from its best iterate, unperturbed).
    round: (T,) int32 phase index (keys the perturbation noise).
  """
  rate: np.ndarray
  restart: np.ndarray
  round: np.ndarray


def make_schedule(steps: int, learning_rate: float, half_life: float, rounds: int,
                  refine_steps: int, refine_rate: float, refine_half_life: float,
                  polish_steps: int, polish_rate: float, polish_half_life: float) -> Schedule:
  """The phase table: ``steps`` of ascent, ``rounds - 1`` refinements, then the polish.

  Within a phase of initial rate ``r0`` and half-life ``h`` step k has rate ``r0 * 2^(-k / h)``,
  which does not depend on the phase's length.
  """
  rate, restart, rnd = [], [], []
  phases = [(steps, learning_rate, half_life, 0)]
  phases += [(refine_steps, refine_rate, refine_half_life, 1)] * (rounds - 1)
  phases += [(polish_steps, polish_rate, polish_half_life, 2)] if polish_steps else []
  for i, (n, r0, h, kind) in enumerate(phases):
    k = np.arange(n, dtype=np.float64)
    rate.append(r0 * np.exp2(-k / h))
    flag = np.zeros(n, np.int32)
    if n and i > 0:
      flag[0] = kind
    restart.append(flag)
    rnd.append(np.full(n, i, np.int32))
  cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)
  return Schedule(cat(rate, np.float64), cat(restart, np.int32), cat(rnd, np.int32))


@functools.partial(jax.jit, static_argnames=("per_block", "starts_per_block", "elite", "weights"))
def _adam_program(key, fields, contacts, centre, size, schedule, stop, perturbation, *, per_block,
                  starts_per_block, elite, weights):
  """Screening, then the phase table's Adam steps (the first ``stop`` of them) from the starts.

  ``contacts`` (B, n_f, 3) holds one block per assignment: ``per_block`` candidates are drawn per
  block and its ``starts_per_block`` best by score kept as starts.

  Returns:
    ``(best_obj (S,), best_z (S, 7), objs (T + 1, S), sources (T, S), last Evaluation, block (S,))``:
    each start's best feasible objective and iterate, the objective of every start's iterate per
    step (row ``stop`` holds the final iterate; rows after it are 0), the slot each start's answer
    came from at each step (itself but at refinement starts), and each start's assignment block.
  """
  n_blocks = contacts.shape[0]
  k_cand, k_rounds = jax.random.split(key)

  def ev(z, c):
    return gs.evaluate(fields, c, centre, size, z, weights)

  cand_c = jnp.repeat(contacts, per_block, axis=0)                      # (B * per_block, n_f, 3)
  z_c = gst.sample_starts(k_cand, fields, cand_c, n_blocks * per_block)
  score = jax.vmap(ev)(z_c, cand_c).score.reshape(n_blocks, per_block)
  score = jnp.where(jnp.isfinite(score), score, -jnp.inf)
  _, top = jax.lax.top_k(score, starts_per_block)                       # (B, k)
  pick = (top + per_block * jnp.arange(n_blocks)[:, None]).reshape(-1)
  z0, c0, block0 = z_c[pick], cand_c[pick], pick // per_block
  n = z0.shape[0]
  t_max = schedule.rate.shape[0]

  def neg_score(z, c):
    e = ev(z, c)
    return -e.score, e
  value_grad = jax.vmap(jax.value_and_grad(neg_score, has_aux=True))
  adam = optax.scale_by_adam()
  # a hop: ~``perturbation`` voxels of translation, and the rotation that moves the contacts about
  # as far (a quaternion step of eps turns by ~2 eps)
  h = jnp.min(fields.voxel_size)
  sigma = jnp.concatenate([jnp.full(3, perturbation * h / gr.POSITION_SCALE),
                           jnp.full(4, 0.5 * perturbation * h / size)]).astype(z0.dtype)
  ident = jnp.arange(n)
  copies = jnp.concatenate([jnp.arange(elite), ident[elite:] % elite])    # slot -> elite rank

  def keep(best_obj, best_z, e, z):
    better = e.feasible & (e.objective > best_obj)
    return jnp.where(better, e.objective, best_obj), jnp.where(better[:, None], z, best_z)

  def body(t, carry):
    z, state, best_obj, best_z, c, block, objs, srcs = carry
    kind = schedule.restart[t]
    # refinement start: slot i continues from the (i mod elite)-th best answer, moved (but the
    # first ``elite`` slots, which keep the elite as they are); polish start: every slot from its
    # own best iterate
    _, top = jax.lax.top_k(best_obj, elite)
    src = jnp.where(kind == 1, top[copies], ident)
    noise = sigma * jax.random.normal(jax.random.fold_in(k_rounds, schedule.round[t]),
                                      z.shape, z.dtype)
    noise = jnp.where((kind == 1) & (ident >= elite)[:, None], noise, 0.0)
    fresh = kind > 0
    z = jnp.where(fresh, best_z[src] + noise, z)
    best_obj, best_z, c, block = best_obj[src], best_z[src], c[src], block[src]
    state = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), adam.init(z), state)
    (_, e), g = value_grad(z, c)
    best_obj, best_z = keep(best_obj, best_z, e, z)
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    upd, state = adam.update(g, state)
    z = z - schedule.rate[t] * upd
    return (z, state, best_obj, best_z, c, block, objs.at[t].set(e.objective),
            srcs.at[t].set(src))

  objs = jnp.zeros((t_max + 1, n), z0.dtype)
  srcs = jnp.zeros((t_max, n), jnp.int32)
  init = (z0, adam.init(z0), jnp.zeros(n, z0.dtype), z0, c0, block0, objs, srcs)
  z, _, best_obj, best_z, c, block, objs, srcs = jax.lax.fori_loop(0, stop, body, init)
  (_, e), _ = value_grad(z, c)
  best_obj, best_z = keep(best_obj, best_z, e, z)
  return best_obj, best_z, objs.at[stop].set(e.objective), srcs, e, block


def optimize_grasp(maps, problem: gp.GraspProblem, *, key, starts: int = 48, steps: int = 200,
                   learning_rate: float = 0.03, half_life: float = 30.0, candidates: int = 12288,
                   rounds: int = 4, refine_steps: int = 100, refine_rate: float = 0.01,
                   refine_half_life: float = 15.0, elite: int = 4, perturbation: float = 1.0,
                   polish_steps: int = 200, polish_rate: float = 0.001,
                   polish_half_life: float = 15.0, stop_after: int | None = None,
                   weights: gs.Weights = gs.Weights(), max_assignments: int = 120) -> GraspResult:
  """Maximise eq. 32 subject to eq. 33 by multi-start Adam over the object pose (and assignment).

  One compiled program:

  1. screening: ``candidates`` poses drawn by :func:`~ftm_jax.grasp.starts.sample_starts` are
     scored without gradients, and the best ``starts`` by score become the starts (with enumerated
     assignments, candidates and starts are split evenly over them and each keeps its own best, so
     every assignment is searched);
  2. ascent: ``steps`` Adam steps from all starts at once (step size ``learning_rate``, halving
     every ``half_life`` steps); every iterate is evaluated and each start keeps its best feasible
     one;
  3. refinement (``rounds - 1`` times): the ``elite`` best answers so far, each copied
     ``starts / elite`` times and all copies but one moved by Gaussian noise of ``perturbation``
     voxels (and the rotation that moves the contacts as far), ascend again for ``refine_steps``
     steps from ``refine_rate`` (half-life ``refine_half_life``). The maps' FtM is a per-voxel
     maximum over random candidates, so the objective has a local maximum at almost every lattice
     position of the contacts; these hops reach the better ones next to a good answer that plain
     ascent stops short of;
  4. polish: ``polish_steps`` small steps (from ``polish_rate``) from every start's best iterate,
     for the last digits at the active eq. 33 constraints.

  Args:
    maps: finger name -> :class:`~ftm_jax.maps.FtmMap` with at least ``problem.fingers``.
    problem: the :class:`~ftm_jax.grasp.problem.GraspProblem`.
    key: JAX PRNG key; the result is deterministic for a given key.
    starts: number of Adam starts (rounded up to a multiple of the number of enumerated
      assignments).
    steps: Adam steps of the ascent.
    learning_rate: initial Adam step of the ascent, in search-vector units (``POSITION_SCALE``
      metres for position, quaternion units for rotation).
    half_life: the ascent's step size halves every ``half_life`` steps.
    candidates: poses screened for the starts (rounded up like ``starts``; at least ``starts``).
    rounds: 1 + the number of refinement rounds.
    refine_steps: Adam steps per refinement round.
    refine_rate: initial Adam step of the refinement rounds.
    refine_half_life: their step size's half-life.
    elite: answers refined per round.
    perturbation: refinement hop size, in voxels.
    polish_steps: steps of the final polish (0: none).
    polish_rate: its initial step.
    polish_half_life: its half-life.
    stop_after: run only the first ``stop_after`` steps of the phase table (for anytime
      measurements: the result is exactly that of the full run's first steps).
    weights: penalty weights of the score.
    max_assignments: enumerate assignments up to this many; beyond, one random assignment per
      start (a random-restart search over assignments).

  Returns:
    A :class:`GraspResult` (``method="adam"``); ``feasible=False`` and ``pose=None`` when no start
    reached a feasible pose. ``trace`` follows the best answer's lineage through the phases.

  Raises:
    FtmError: a finger without a map, bad sizes.
  """
  _validate(problem, starts, steps)
  if rounds < 1 or elite < 1 or refine_steps < 0 or polish_steps < 0:
    raise FtmError(f"need rounds >= 1, elite >= 1, refine_steps >= 0, polish_steps >= 0; got "
                   f"{rounds}, {elite}, {refine_steps}, {polish_steps}", field="rounds")
  t0 = time.perf_counter()
  fields = gf.fields_for(maps, problem)
  k_assign, k_init = jax.random.split(key)
  table, enumerated = assignment_batch(k_assign, problem, starts, max_assignments)
  n_blocks = table.shape[0]
  per_start = math.ceil(starts / n_blocks)
  per_block = max(per_start, math.ceil(candidates / n_blocks))
  n_starts = n_blocks * per_start
  elite = min(elite, n_starts)
  sched = make_schedule(steps, learning_rate, half_life, rounds, refine_steps, refine_rate,
                        refine_half_life, polish_steps, polish_rate, polish_half_life)
  total = len(sched.rate)
  stop = total if stop_after is None else int(min(max(stop_after, 0), total))
  dtype = fields.grid.dtype
  f = lambda x: jnp.asarray(x, dtype)
  out = _adam_program(
      k_init, fields, f(np.asarray(problem.contacts)[table]), f(problem.centre), f(problem.size),
      Schedule(f(sched.rate), jnp.asarray(sched.restart), jnp.asarray(sched.round)),
      jnp.asarray(stop, jnp.int32), f(perturbation), per_block=per_block,
      starts_per_block=per_start, elite=int(elite), weights=weights)
  best_obj, best_z, objs, srcs, last, block = jax.device_get(out)
  info = {"starts": int(n_starts), "candidates": int(n_blocks * per_block), "steps": int(steps),
          "rounds": int(rounds), "refine_steps": int(refine_steps), "elite": int(elite),
          "polish_steps": int(polish_steps), "total_steps": int(total), "stopped_after": stop,
          "learning_rate": learning_rate, "half_life": half_life, "refine_rate": refine_rate,
          "refine_half_life": refine_half_life, "polish_rate": polish_rate,
          "polish_half_life": polish_half_life, "perturbation_voxels": perturbation,
          "assignments": "enumerated" if enumerated else "random",
          "num_assignments": int(len(np.unique(table, axis=0))), "weights": weights._asdict(),
          "seconds": time.perf_counter() - t0}
  i = int(np.argmax(best_obj))
  objs, srcs = objs[:stop + 1], srcs[:stop]
  lineage = _lineage(srcs, i, stop)
  trace = objs[np.arange(stop + 1), lineage]
  best_so_far = np.maximum.accumulate(objs.max(axis=1))
  if not best_obj[i] > 0:
    info["message"] = _infeasible_message(problem, last)
    return _empty(trace, best_so_far, "adam", info)
  return make_result(fields, problem, best_z[i], table[block[i]], trace=trace,
                     best_so_far=best_so_far, method="adam", info=info)


def _lineage(srcs: np.ndarray, final: int, stop: int) -> np.ndarray:
  """Slot of the final answer's ancestor at each of the ``stop + 1`` recorded steps.

  At step t slot s continued from slot ``srcs[t, s]`` (itself except at refinement starts), so the
  ancestor at step t is found by following ``srcs`` back from the end.
  """
  out = np.empty(stop + 1, np.int64)
  out[stop] = final
  s = final
  for t in range(stop - 1, -1, -1):
    out[t] = s          # the iterate evaluated at step t lives in slot s after the hand-over
    s = int(srcs[t, s])
  return out


def make_result(fields, problem: gp.GraspProblem, z, assign, *, trace, best_so_far, method,
                info) -> GraspResult:
  """A feasible :class:`GraspResult` from a search vector and an assignment (re-evaluated)."""
  dtype = fields.grid.dtype
  c = jnp.asarray(np.asarray(problem.contacts)[np.asarray(assign)], dtype)
  e, pts = jax.device_get(_evaluate_one(fields, c, jnp.asarray(problem.centre, dtype),
                                        jnp.asarray(problem.size, dtype), jnp.asarray(z, dtype)))
  if not bool(e.feasible):  # cannot happen for a kept iterate; guards the contract
    info = dict(info, message="the selected pose is not feasible on re-evaluation")
    return _empty(trace, best_so_far, method, info)
  pose = gr.params_to_pose(z)
  names = problem.fingers
  return GraspResult(
      feasible=True, pose=pose, assignment={n: int(a) for n, a in zip(names, assign)},
      objective=float(e.objective), ftm={n: float(v) for n, v in zip(names, e.ftm)},
      contacts={n: np.asarray(p, np.float64) for n, p in zip(names, np.asarray(pts))},
      margins={n: float(v) for n, v in zip(names, e.margins)}, params=np.asarray(z, np.float64),
      trace=np.asarray(trace), best_so_far=np.asarray(best_so_far), method=method, info=info)


@jax.jit
def _evaluate_one(fields, contacts, centre, size, z):
  """Re-evaluation of a kept answer: eq. 33 > 0 exactly (the search kept it with a margin of
  ``FEASIBLE_TOL`` times the size, far above float32 rounding)."""
  return (gs.evaluate(fields, contacts, centre, size, z, tol=0.0),
          gr.contact_points(z, contacts))


def _empty(trace, best_so_far, method, info) -> GraspResult:
  return GraspResult(False, None, None, 0.0, {}, None, {}, None, np.asarray(trace),
                     np.asarray(best_so_far), method, info)


def _infeasible_message(problem: gp.GraspProblem, last: gs.Evaluation) -> str:
  """Why no start was feasible, from the start with the best final score."""
  i = int(np.argmax(last.score))
  dist = np.asarray(last.distance[i])
  marg = np.asarray(last.margins[i])
  parts = [f"{n} {1000 * d:.1f} mm" for n, d in zip(problem.fingers, dist) if d > 0]
  msg = "no start reached a feasible pose (every contact in its finger's reachable set, eq. 33 > 0)"
  if parts:
    msg += "; the best start left contacts outside the reachable sets by " + ", ".join(parts)
  bad = [n for n, m in zip(problem.fingers, marg) if m <= 0]
  if bad:
    msg += f"; eq. 33 violated for {bad}"
  return msg
