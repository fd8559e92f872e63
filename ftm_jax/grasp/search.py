"""Gradient search for the object pose and finger assignment of the paper's Sec. V (eqs. 32-33),
on the paper's objective or on the grasp's wrench quality, with collision penalties and answers
that are verified.

The paper maximises eq. 32 with a particle swarm. The FtM maps are trilinear interpolants, so the
objective is differentiable almost everywhere in the object pose; :func:`optimize_grasp` runs Adam on
the penalised log objective of :func:`ftm_jax.grasp.score.evaluate` from many starts at once.
``quality="wrench"`` climbs instead the wrench quality of the contacts at the voxels' stored poses
(its support-function estimate, :mod:`ftm_jax.grasp.support`): each start carries ``tracked``
wrench directions that descend the support function one normalised subgradient step per step (by
an angle that decays with the step size), beside the 12 coordinate directions; the estimate is the
smallest support value over them, its gradient in the pose the envelope theorem's (directions held
fixed). Given the hand, the search also penalises link collisions at the stored poses
(:mod:`ftm_jax.grasp.collision`), ranks its best answers by the exact wrench quality (LPs,
``quality="wrench"``), and verifies them (:func:`ftm_jax.grasp.verify.verify_grasp`) best first,
returning the first that passes: a result that failed verification is never feasible. The search
proper:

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
from ftm_jax.grasp import hold as gh
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.grasp import score as gs
from ftm_jax.grasp import starts as gst
from ftm_jax.grasp import support as gsup
from ftm_jax.grasp import verify as gv
from ftm_jax.grasp import wrench as gw
from ftm_jax.grasp.result import GraspResult, empty, make_result

#: Wrench directions every evaluation of the wrench estimate includes: +-e_i of R^6.
FIXED_DIRECTIONS = np.concatenate([np.eye(6), -np.eye(6)])
#: Directions tracked per start (``quality="wrench"``).
TRACKED = 12
#: Initial angle (rad) of the tracked directions' descent steps.
DESCENT = 0.2
#: Default screening candidates with ``quality="wrench"`` (each costs 76 support evaluations).
WRENCH_CANDIDATES = 2048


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


def track_init(ev_dirs, z, c, n, screen, tracked: int):
  """The ``tracked`` directions (tracked, 6) of the screening set with the smallest support values at
  a pose (the wrench estimate's starting directions)."""
  e = ev_dirs(z, c, n, screen)
  vals = gsup.wrench_support(e.sets, gsup.normalise(screen))
  return screen[jnp.argsort(vals)[:tracked]]


@functools.partial(jax.jit, static_argnames=("per_block", "starts_per_block", "elite", "weights",
                                             "objective", "tracked"))
def _adam_program(key, fields, contacts, centre, size, schedule, stop, perturbation, hand, normals,
                  fixed, screen, descent, *, per_block, starts_per_block, elite, weights,
                  objective=gs.Objective(), tracked=0):
  """Screening, then the phase table's Adam steps (the first ``stop`` of them) from the starts.

  ``contacts`` (B, n_f, 3) holds one block per assignment (``normals`` alike): ``per_block``
  candidates are drawn per block and its ``starts_per_block`` best by score kept as starts. With
  ``objective.quality == "wrench"``, candidates are screened on the ``screen`` directions, and every
  evaluation uses ``fixed`` plus each start's ``tracked`` directions, which descend by ``descent``
  times the step's rate relative to the first (floored at 1 % of it) per step.

  Returns:
    ``(best_obj (S,), best_z (S, 7), objs (T + 1, S), sources (T, S), last Evaluation, block (S,))``:
    each start's best feasible objective and iterate, the objective of every start's iterate per
    step (row ``stop`` holds the final iterate; rows after it are 0), the slot each start's answer
    came from at each step (itself but at refinement starts), and each start's assignment block.
  """
  n_blocks = contacts.shape[0]
  k_cand, k_rounds = jax.random.split(key)
  wrench = objective.quality == "wrench"

  def ev_dirs(z, c, nrm, dirs):
    return gs.evaluate(fields, c, centre, size, z, weights, objective=objective, hand=hand,
                       normals=nrm, directions=dirs)

  cand_c = jnp.repeat(contacts, per_block, axis=0)                      # (B * per_block, n_f, 3)
  cand_n = jnp.repeat(normals, per_block, axis=0)
  z_c = gst.sample_starts(k_cand, fields, cand_c, n_blocks * per_block)
  score = jax.vmap(lambda z, c, nrm: ev_dirs(z, c, nrm, screen).score)(z_c, cand_c, cand_n)
  score = score.reshape(n_blocks, per_block)
  score = jnp.where(jnp.isfinite(score), score, -jnp.inf)
  _, top = jax.lax.top_k(score, starts_per_block)                       # (B, k)
  pick = (top + per_block * jnp.arange(n_blocks)[:, None]).reshape(-1)
  z0, c0, n0, block0 = z_c[pick], cand_c[pick], cand_n[pick], pick // per_block
  n = z0.shape[0]
  t_max = schedule.rate.shape[0]
  if wrench:
    track0 = jax.vmap(lambda z, c, nrm: track_init(ev_dirs, z, c, nrm, screen, tracked))(z0, c0, n0)
  else:
    track0 = jnp.zeros((n, 0, 6), z0.dtype)

  def all_dirs(track):
    return jnp.concatenate([fixed, track], axis=0) if wrench else fixed

  def neg_score(z, c, nrm, track):
    e = ev_dirs(z, c, nrm, all_dirs(jax.lax.stop_gradient(track)))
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
  rate0 = jnp.maximum(jnp.max(schedule.rate), jnp.finfo(z0.dtype).tiny)

  def keep(best_obj, best_z, e, z):
    better = e.feasible & (e.objective > best_obj)
    return jnp.where(better, e.objective, best_obj), jnp.where(better[:, None], z, best_z)

  def body(t, carry):
    z, state, best_obj, best_z, c, nrm, track, block, objs, srcs = carry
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
    best_obj, best_z, c, nrm, block = best_obj[src], best_z[src], c[src], nrm[src], block[src]
    track = track[src]
    state = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), adam.init(z), state)
    (_, e), g = value_grad(z, c, nrm, track)
    best_obj, best_z = keep(best_obj, best_z, e, z)
    g = jnp.where(jnp.isfinite(g), g, 0.0)
    upd, state = adam.update(g, state)
    if wrench:
      angle = descent * jnp.maximum(schedule.rate[t] / rate0, 0.01)
      track = jax.vmap(lambda sets, u: gsup.descend(sets, u, angle))(e.sets, track)
    z = z - schedule.rate[t] * upd
    return (z, state, best_obj, best_z, c, nrm, track, block, objs.at[t].set(e.objective),
            srcs.at[t].set(src))

  objs = jnp.zeros((t_max + 1, n), z0.dtype)
  srcs = jnp.zeros((t_max, n), jnp.int32)
  init = (z0, adam.init(z0), jnp.zeros(n, z0.dtype), z0, c0, n0, track0, block0, objs, srcs)
  z, _, best_obj, best_z, c, nrm, track, block, objs, srcs = jax.lax.fori_loop(0, stop, body, init)
  (_, e), _ = value_grad(z, c, nrm, track)
  best_obj, best_z = keep(best_obj, best_z, e, z)
  e = e._replace(sets=None)
  return best_obj, best_z, objs.at[stop].set(e.objective), srcs, e, block


class Settings(NamedTuple):
  """What :func:`optimize_grasp` and :func:`ftm_jax.grasp.pso.pso_grasp` share beyond the maps: the
  objective, the hand's fields and the arrays the programs take (see :func:`prepare`)."""
  objective: gs.Objective
  fields: gf.GraspFields
  hand_fields: gf.HandFields | None
  normals: np.ndarray
  fixed: np.ndarray
  screen: np.ndarray


def prepare(maps, problem: gp.GraspProblem, *, quality: str, hand, collisions, friction, edges,
            torque_scale, tolerance, contact_tolerance, clearance=None) -> Settings:
  """Check the quality settings and build the fields a search needs.

  Raises:
    FtmError: an unknown quality, ``"wrench"`` or collisions without a hand, ``"wrench"`` without
      surface normals, a bad friction coefficient or pyramid.
  """
  if quality not in gs.QUALITIES:
    raise FtmError(f"must be one of {list(gs.QUALITIES)}, got {quality!r}", field="quality")
  if hand is None and (quality == "wrench" or collisions):
    raise FtmError("the wrench quality and the collision penalties need the hand "
                   "(optimize_grasp(..., hand=hand))", field="hand")
  if quality == "wrench" and problem.normals is None:
    raise FtmError("the wrench quality needs the contacts' surface normals (make the problem from "
                   "an object)", field="normals")
  mu = problem.friction if friction is None else float(friction)
  if not mu > 0:
    raise FtmError(f"must be positive, got {mu}", field="friction")
  if int(edges) < 3:
    raise FtmError(f"a friction pyramid needs at least 3 edges, got {edges}", field="edges")
  scale = problem.size if torque_scale is None else float(torque_scale)
  if not scale > 0:
    raise FtmError(f"must be positive, got {scale}", field="torque_scale")
  fields = gf.fields_for(maps, problem)
  if clearance is None:
    clearance = 0.5 * float(np.min(np.asarray(fields.voxel_size)))
  objective = gs.Objective(quality=quality, shape=problem.shape, friction=float(mu),
                           edges=int(edges), torque_scale=float(scale),
                           collisions=bool(collisions), tolerance=float(tolerance),
                           contact_tolerance=float(contact_tolerance), clearance=float(clearance))
  hand_fields = (gf.hand_fields_for(hand, maps, problem)
                 if hand is not None and (quality == "wrench" or collisions) else None)
  normals = (np.zeros_like(np.asarray(problem.contacts)) if problem.normals is None
             else np.asarray(problem.normals))
  return Settings(objective, fields, hand_fields, normals, FIXED_DIRECTIONS, gw.DIRECTIONS)


def hand_options(problem, quality, tracked, hand, collisions, verify, caller: str):
  """The searches' shared checks of the hand options: ``(collisions, verify)`` resolved (default:
  on with a hand), and the fingers checked (:func:`ftm_jax.grasp.hold.check_fingers`).

  Raises:
    FtmError: ``tracked < 1`` with ``quality="wrench"``, verification without the hand, or a
      finger the grasp checks do not model.
  """
  if quality == "wrench" and tracked < 1:
    raise FtmError(f"must be >= 1, got {tracked}", field="tracked")
  collisions = hand is not None if collisions is None else bool(collisions)
  verify = hand is not None if verify is None else bool(verify)
  if verify and hand is None:
    raise FtmError(f"verification needs the hand ({caller}(..., hand=hand))", field="hand")
  if hand is not None:
    gh.check_fingers(hand, problem.fingers)
  return collisions, verify


def optimize_grasp(maps, problem: gp.GraspProblem, *, key, quality: str = "ftm", hand=None,
                   collisions: bool | None = None, verify: bool | None = None,
                   friction: float | None = None, edges: int = gw.PYRAMID_EDGES,
                   torque_scale: float | None = None, tolerance: float = gs.gc.TOLERANCE,
                   contact_tolerance: float = gs.gc.CONTACT_TOLERANCE,
                   clearance: float | None = None, alternatives: int = 4,
                   starts: int = 48, steps: int = 200,
                   learning_rate: float = 0.03, half_life: float = 30.0,
                   candidates: int | None = None, rounds: int = 4, refine_steps: int = 100,
                   refine_rate: float = 0.01, refine_half_life: float = 15.0, elite: int = 4,
                   perturbation: float = 1.0, polish_steps: int = 200, polish_rate: float = 0.001,
                   polish_half_life: float = 15.0, stop_after: int | None = None,
                   weights: gs.Weights = gs.Weights(), max_assignments: int = 120,
                   tracked: int = TRACKED, descent: float = DESCENT,
                   verify_options: dict | None = None) -> GraspResult:
  """Maximise eq. 32 (or the wrench quality) subject to eq. 33 by multi-start Adam over the object
  pose (and assignment); with the hand, penalise collisions and verify the answer.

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

  Then, with the hand: the best ``1 + alternatives`` distinct answers (of different starts) are
  re-evaluated with the exact wrench quality at the stored poses (:func:`ftm_jax.grasp.hold.assess_hold`)
  and, with ``quality="wrench"``, ranked by it; with ``verify``, verified best first
  (:func:`ftm_jax.grasp.verify.verify_grasp`) until one passes, which is returned. If none passes,
  the result is not feasible (no pose), with the best answer's verification and the answers in
  ``alternatives``.

  Args:
    maps: finger name -> :class:`~ftm_jax.maps.FtmMap` with at least ``problem.fingers``.
    problem: the :class:`~ftm_jax.grasp.problem.GraspProblem`.
    key: JAX PRNG key; the result is deterministic for a given key.
    quality: ``"ftm"`` (eq. 32, the paper's objective) or ``"wrench"`` (the wrench quality, needs
      the hand and surface normals).
    hand: the :class:`~ftm_jax.hand.model.Hand` the maps were built for; None: the paper's search
      (no collisions, no wrench quality, no verification).
    collisions: collision penalties and checks at the stored poses (default: on with a hand).
    verify: verify the answers and return the first that passes (default: on with a hand).
    friction: contact friction coefficient (default ``problem.friction``).
    edges: friction-pyramid edges of the wrench quality.
    torque_scale: the wrench quality's torque scale L (m; default ``problem.size``).
    tolerance: penetration allowed of any pair of links, or a link and the object (m).
    contact_tolerance: penetration of a contacting fingertip's geoms into the object allowed beyond
      the fingertip point's own depth in them (m).
    clearance: room the search keeps beyond those allowances at the stored poses (a quarter of it
      for the contacting fingertips; m; default half the voxel size).
    alternatives: further answers kept (and verified when the best fails).
    starts: number of Adam starts (rounded up to a multiple of the number of enumerated
      assignments).
    steps: Adam steps of the ascent.
    learning_rate: initial Adam step of the ascent, in search-vector units (``POSITION_SCALE``
      metres for position, quaternion units for rotation).
    half_life: the ascent's step size halves every ``half_life`` steps.
    candidates: poses screened for the starts (rounded up like ``starts``; at least ``starts``;
      default 12288, or :data:`WRENCH_CANDIDATES` with ``quality="wrench"``).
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
    tracked: wrench directions tracked per start (``quality="wrench"``).
    descent: initial angle (rad) of their descent steps.
    verify_options: keyword arguments of :func:`ftm_jax.grasp.verify.verify_grasp`.

  Returns:
    A :class:`~ftm_jax.grasp.result.GraspResult` (``method="adam"``); ``feasible=False`` and
    ``pose=None`` when no start reached a feasible pose, or when no answer passed verification.
    ``trace`` follows the best answer's lineage through the phases.

  Raises:
    FtmError: a finger without a map, bad sizes or settings, or a finger the grasp checks do not
      model (:func:`ftm_jax.grasp.hold.check_fingers`).
  """
  _validate(problem, starts, steps)
  if rounds < 1 or elite < 1 or refine_steps < 0 or polish_steps < 0:
    raise FtmError(f"need rounds >= 1, elite >= 1, refine_steps >= 0, polish_steps >= 0; got "
                   f"{rounds}, {elite}, {refine_steps}, {polish_steps}", field="rounds")
  collisions, verify = hand_options(problem, quality, tracked, hand, collisions, verify,
                                    "optimize_grasp")
  t0 = time.perf_counter()
  st = prepare(maps, problem, quality=quality, hand=hand, collisions=collisions,
               friction=friction, edges=edges, torque_scale=torque_scale, tolerance=tolerance,
               contact_tolerance=contact_tolerance, clearance=clearance)
  fields = st.fields
  if candidates is None:
    candidates = WRENCH_CANDIDATES if quality == "wrench" else 12288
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
      jnp.asarray(stop, jnp.int32), f(perturbation), st.hand_fields, f(st.normals[table]),
      f(st.fixed), f(st.screen), f(descent), per_block=per_block, starts_per_block=per_start,
      elite=int(elite), weights=weights, objective=st.objective,
      tracked=int(tracked) if quality == "wrench" else 0)
  best_obj, best_z, objs, srcs, last, block = jax.device_get(out)
  info = {"starts": int(n_starts), "candidates": int(n_blocks * per_block), "steps": int(steps),
          "rounds": int(rounds), "refine_steps": int(refine_steps), "elite": int(elite),
          "polish_steps": int(polish_steps), "total_steps": int(total), "stopped_after": stop,
          "learning_rate": learning_rate, "half_life": half_life, "refine_rate": refine_rate,
          "refine_half_life": refine_half_life, "polish_rate": polish_rate,
          "polish_half_life": polish_half_life, "perturbation_voxels": perturbation,
          "assignments": "enumerated" if enumerated else "random",
          "num_assignments": int(len(np.unique(table, axis=0))), "weights": weights._asdict(),
          "quality": quality, "collisions": collisions, "verify": verify,
          "objective": {k: (v._asdict() if hasattr(v, "_asdict") else v)
                        for k, v in st.objective._asdict().items()},
          "search_seconds": time.perf_counter() - t0}
  if quality == "wrench":
    info.update(tracked=int(tracked), descent=descent)
  i = int(np.argmax(best_obj))
  objs, srcs = objs[:stop + 1], srcs[:stop]
  lineage = _lineage(srcs, i, stop)
  trace = objs[np.arange(stop + 1), lineage]
  best_so_far = np.maximum.accumulate(objs.max(axis=1))
  if not best_obj[i] > 0:
    info["message"] = _infeasible_message(problem, last)
    info["seconds"] = time.perf_counter() - t0
    return empty(trace, best_so_far, "adam", info, quality)
  picks = _distinct(best_obj, best_z, block, table, 1 + max(int(alternatives), 0))
  results = [make_result(fields, problem, best_z[s], table[block[s]], trace=trace,
                         best_so_far=best_so_far, method="adam", info=info, quality=quality)
             for s in picks]
  results = [r for r in results if r.feasible]
  return finish(results, hand, maps, problem, st, verify=verify, t0=t0, trace=trace,
                best_so_far=best_so_far, method="adam", info=info, verify_options=verify_options)


def _distinct(best_obj, best_z, block, table, count: int) -> list[int]:
  """Slots of the ``count`` best feasible answers that differ (another assignment, or a pose more
  than 1e-4 search units away)."""
  order = [int(s) for s in np.argsort(-best_obj, kind="stable") if best_obj[s] > 0]
  out = []
  for s in order:
    same = any(np.array_equal(table[block[s]], table[block[t]])
               and np.linalg.norm(best_z[s] - best_z[t]) < 1e-4 for t in out)
    if not same:
      out.append(s)
    if len(out) == count:
      break
  return out


def finish(results: list, hand, maps, problem: gp.GraspProblem, st: Settings, *, verify: bool,
           t0: float, trace, best_so_far, method: str, info: dict,
           verify_options: dict | None) -> GraspResult:
  """The answer from a search's candidate results (best first by the in-search objective): their
  exact wrench quality at the stored poses (with the hand), the ranking by it (``"wrench"``), and
  the first that passes verification (with ``verify``)."""
  quality = st.objective.quality
  if not results:
    info = dict(info, message="the selected poses are not feasible on re-evaluation",
                seconds=time.perf_counter() - t0)
    return empty(trace, best_so_far, method, info, quality)
  if hand is not None:
    scored = []
    for r in results:
      q = {n: maps[n].stored_q(r.contacts[n]) for n in problem.fingers}
      h = gh.assess_hold(hand, problem, r.pose, r.assignment, q, friction=st.objective.friction,
                  edges=st.objective.edges, torque_scale=st.objective.torque_scale)
      r = r._replace(wrench=h.quality)
      if quality == "wrench":
        r = r._replace(objective=h.quality)
      scored.append(r)
    results = scored
    if quality == "wrench":
      results = sorted(results, key=lambda r: -r.objective)
      if not results[0].objective > 0:
        info = dict(info, message="no answer has a positive wrench quality by the exact LP (the "
                    "support-function estimate overrated them)", seconds=time.perf_counter() - t0)
        out = empty(trace, best_so_far, method, info, quality)
        return out._replace(alternatives=tuple(results))
  if not verify:
    info = dict(info, seconds=time.perf_counter() - t0)
    return results[0]._replace(info=info, alternatives=tuple(results[1:]))
  opts = dict(verify_options or {})
  opts.setdefault("collision_tolerance", st.objective.tolerance)
  opts.setdefault("contact_tolerance", st.objective.contact_tolerance)
  opts.setdefault("friction", st.objective.friction)
  opts.setdefault("edges", st.objective.edges)
  opts.setdefault("torque_scale", st.objective.torque_scale)
  checked = []
  for rank, r in enumerate(results):
    v = gv.verify_grasp(hand, maps, problem, r, **opts)
    r = r._replace(verification=v)
    checked.append(r)
    if v.ok:
      info = dict(info, verified_rank=rank, seconds=time.perf_counter() - t0)
      return r._replace(info=info, alternatives=tuple(checked[:rank]) + tuple(results[rank + 1:]))
  info = dict(info, seconds=time.perf_counter() - t0,
              message=f"no answer passed verification ({len(checked)} tried); the best: "
                      f"{checked[0].verification.status}")
  out = empty(trace, best_so_far, method, info, quality)
  return out._replace(verification=checked[0].verification, alternatives=tuple(checked))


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
