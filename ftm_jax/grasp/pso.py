"""Particle swarm baseline for the grasp problem: the paper's method (Sec. V), on the same footing.

The paper optimises eq. 32 with MATLAB's particle swarm. :func:`pso_grasp` is a standard
inertia-weight PSO (Shi and Eberhart 1998) on exactly what :func:`ftm_jax.grasp.optimize_grasp`
maximises: the same search vector (position and unnormalised quaternion, R^7), the same score
(:func:`ftm_jax.grasp.score.evaluate`, same reach and eq. 33 penalties), the same start
distribution (:func:`~ftm_jax.grasp.starts.sample_starts`) and the same assignments (one swarm per
enumerated assignment, or one per random assignment). The only difference in the score: the
quaternion-norm term, which conditions gradient steps and does not change which rotation is best, is
off by default (``weights.norm = 0``) since PSO takes no gradient steps.

:func:`standard_swarm` is the textbook swarm with a constant inertia (w = 0.7, c1 = c2 = 1.5, 64
particles per assignment), the baseline of the time-to-best measurement; its iterations do not depend
on the iteration count, so a run of k iterations is exactly the first k of a longer one. Both run on
whatever :func:`ftm_jax.grasp.optimize_grasp` climbs (``quality``, collision penalties with the
hand; with ``quality="wrench"`` each particle tracks its own wrench directions, as each Adam start
does, descending by an angle ``descent * max(2^(-t/50), 0.01)``), and, with the hand, their best
answers are re-evaluated, ranked and verified the same way.

Per iteration t of T, for every particle (all swarms in one ``vmap``-ed, ``jit``-compiled
``lax.scan``):

    w_t = w_0 + (w_1 - w_0) t / (T - 1)                       inertia, linearly 0.9 -> 0.4
    v <- w_t v + c1 r1 (p_best - x) + c2 r2 (g_best - x),     r1, r2 ~ U(0, 1) per coordinate
    v <- clip(v, -v_max, v_max),  v_max = velocity_clamp * (hi - lo)
    x <- clip(x + v, lo, hi)   (velocity zeroed on the coordinates that hit a bound)

with ``c1 = c2 = 2`` (Shi and Eberhart's setting with a decreasing inertia), ``[lo, hi]`` the
:func:`~ftm_jax.grasp.starts.search_box`, initial velocities ``(U(lo, hi) - x) / 2`` (SPSO 2007).
``p_best``/``g_best`` are by score; besides them each swarm keeps the best *feasible* eq. 32 value
seen, which is what is reported. Deterministic for a given key.

References:
  Kennedy, Eberhart, "Particle swarm optimization", ICNN 1995.
  Shi, Eberhart, "A modified particle swarm optimizer", IEEE ICEC 1998.
  Li et al. 2024, Sec. V.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.grasp import score as gs
from ftm_jax.grasp import starts as gst
from ftm_jax.grasp import search
from ftm_jax.grasp import support as gsup
from ftm_jax.grasp import wrench as gw
from ftm_jax.grasp.result import GraspResult, empty, make_result

#: The standard swarm of :func:`standard_swarm`: constant inertia, acceleration coefficients.
STANDARD = dict(inertia=(0.7, 0.7), cognitive=1.5, social=1.5)


@functools.partial(jax.jit, static_argnames=("iterations", "weights", "objective", "tracked"))
def _pso_program(key, fields, contacts, centre, size, x0, lo, hi, inertia, cognitive, social,
                 velocity_clamp, hand, normals, fixed, screen, descent, *, iterations, weights,
                 objective=gs.Objective(), tracked=0):
  """PSO over W swarms of P particles: x0 (W, P, 7), contacts and normals (W, n_f, 3)."""
  wrench = objective.quality == "wrench"

  def ev1(z, c, nrm, dirs):
    return gs.evaluate(fields, c, centre, size, z, weights, objective=objective, hand=hand,
                       normals=nrm, directions=dirs)

  def all_dirs(track):
    return jnp.concatenate([fixed, track], axis=0) if wrench else fixed

  ev = jax.vmap(jax.vmap(lambda z, c, nrm, tr: ev1(z, c, nrm, all_dirs(tr)),
                         in_axes=(0, None, None, 0)), in_axes=(0, 0, 0, 0))
  if wrench:
    track0 = jax.vmap(jax.vmap(lambda z, c, nrm: search.track_init(ev1, z, c, nrm, screen, tracked),
                               in_axes=(0, None, None)))(x0, contacts, normals)
  else:
    track0 = jnp.zeros(x0.shape[:2] + (0, 6), x0.dtype)
  descend = jax.vmap(jax.vmap(gsup.descend, in_axes=(0, 0, None)), in_axes=(0, 0, None))
  vmax = velocity_clamp * (hi - lo)
  k0, key = jax.random.split(key)
  v0 = 0.5 * (jax.random.uniform(k0, x0.shape, x0.dtype, lo, hi) - x0)
  e0 = ev(x0, contacts, normals, track0)
  if wrench:
    track0 = descend(e0.sets, track0, descent)

  def swarm_best(score, x):
    i = jnp.argmax(score, axis=1)
    return jnp.take_along_axis(x, i[:, None, None], axis=1)[:, 0], jnp.max(score, axis=1)

  def feasible_best(best, e, x):
    obj = jnp.where(e.feasible, e.objective, 0.0)
    i = jnp.argmax(obj, axis=1)
    o = jnp.max(obj, axis=1)
    xi = jnp.take_along_axis(x, i[:, None, None], axis=1)[:, 0]
    better = o > best[0]
    return jnp.where(better, o, best[0]), jnp.where(better[:, None], xi, best[1])

  g_x, g_s = swarm_best(e0.score, x0)
  fbest = feasible_best((jnp.zeros(x0.shape[0], x0.dtype), x0[:, 0]), e0, x0)
  denom = max(iterations - 1, 1)

  def step(carry, t):
    x, v, p_x, p_s, g_x, g_s, fbest, track = carry
    w = inertia[0] + (inertia[1] - inertia[0]) * t / denom
    k1, k2 = jax.random.split(jax.random.fold_in(key, t))
    r1 = jax.random.uniform(k1, x.shape, x.dtype)
    r2 = jax.random.uniform(k2, x.shape, x.dtype)
    v = w * v + cognitive * r1 * (p_x - x) + social * r2 * (g_x[:, None, :] - x)
    v = jnp.clip(v, -vmax, vmax)
    x_new = jnp.clip(x + v, lo, hi)
    v = jnp.where(x_new == x + v, v, 0.0)
    x = x_new
    e = ev(x, contacts, normals, track)
    if wrench:
      track = descend(e.sets, track, descent * jnp.maximum(jnp.exp2(-(t + 1.0) / 50.0), 0.01))
    s = jnp.where(jnp.isfinite(e.score), e.score, -jnp.inf)
    better = s > p_s
    p_x = jnp.where(better[..., None], x, p_x)
    p_s = jnp.where(better, s, p_s)
    gx, gs_ = swarm_best(p_s, p_x)
    fbest = feasible_best(fbest, e, x)
    return (x, v, p_x, p_s, gx, gs_, fbest, track), jnp.max(fbest[0])

  carry = (x0, v0, x0, jnp.where(jnp.isfinite(e0.score), e0.score, -jnp.inf), g_x, g_s, fbest,
           track0)
  carry, trace = jax.lax.scan(step, carry, jnp.arange(iterations, dtype=x0.dtype))
  fbest = carry[6]
  trace = jnp.concatenate([jnp.max(feasible_best((jnp.zeros(x0.shape[0], x0.dtype), x0[:, 0]),
                                                  e0, x0)[0])[None], trace])
  return fbest[0], fbest[1], trace, carry[5]


def pso_grasp(maps, problem: gp.GraspProblem, *, key, particles: int = 64, iterations: int = 1000,
              swarms: int | None = None, inertia=(0.9, 0.4), cognitive: float = 2.0,
              social: float = 2.0, velocity_clamp: float = 0.2,
              weights: gs.Weights = gs.Weights(norm=0.0), max_assignments: int = 120,
              quality: str = "ftm", hand=None, collisions: bool | None = None,
              verify: bool | None = None, friction: float | None = None,
              edges: int = gw.PYRAMID_EDGES, torque_scale: float | None = None,
              tolerance: float = gs.gc.TOLERANCE,
              contact_tolerance: float = gs.gc.CONTACT_TOLERANCE,
              clearance: float | None = None, tracked: int = search.TRACKED,
              descent: float = search.DESCENT, alternatives: int = 4, method: str = "pso",
              verify_options: dict | None = None) -> GraspResult:
  """Maximise eq. 32 (or the wrench quality) subject to eq. 33 with an inertia-weight particle swarm
  (the paper's method), on what :func:`ftm_jax.grasp.optimize_grasp` climbs.

  Args:
    maps: finger name -> :class:`~ftm_jax.maps.FtmMap` with at least ``problem.fingers``.
    problem: the :class:`~ftm_jax.grasp.problem.GraspProblem`.
    key: JAX PRNG key; the result is deterministic for a given key.
    particles: particles per swarm.
    iterations: iterations (each evaluates every particle once).
    swarms: number of swarms when the assignments are not enumerated (default 6); with enumerated
      assignments, one swarm per assignment.
    inertia: (start, end) inertia weight, linear in between.
    cognitive: c1.
    social: c2.
    velocity_clamp: v_max as a fraction of the search box.
    weights: penalty weights of the score (default: the gradient search's, without the norm term).
    max_assignments: enumerate assignments up to this many.
    quality, hand, collisions, verify, friction, edges, torque_scale, tolerance,
      contact_tolerance, clearance, tracked, descent, alternatives, verify_options: as for
      :func:`ftm_jax.grasp.optimize_grasp`.
    method: the label of the result (``"pso"``; :func:`standard_swarm` passes ``"swarm"``).

  Returns:
    A :class:`~ftm_jax.grasp.result.GraspResult`; ``trace`` and ``best_so_far`` are the best
    feasible in-search objective over all swarms after each iteration.
  """
  search._validate(problem, particles, iterations)
  collisions, verify = search.hand_options(problem, quality, tracked, hand, collisions, verify,
                                           "pso_grasp")
  t0 = time.perf_counter()
  st = search.prepare(maps, problem, quality=quality, hand=hand, collisions=collisions,
                      friction=friction, edges=edges, torque_scale=torque_scale,
                      tolerance=tolerance, contact_tolerance=contact_tolerance,
                      clearance=clearance)
  fields = st.fields
  k_assign, k_init, k_run = jax.random.split(key, 3)
  n_assign = gp.num_assignments(problem.num_fingers, problem.num_contacts)
  if n_assign <= max_assignments:
    assign, enumerated = gp.assignments(problem.num_fingers, problem.num_contacts), True
  else:
    assign, enumerated = search.assignment_batch(k_assign, problem, swarms or 6, 0)
  w = assign.shape[0]
  dtype = fields.grid.dtype
  contacts = jnp.asarray(np.asarray(problem.contacts)[assign], dtype)       # (W, n_f, 3)
  per = jnp.repeat(contacts, particles, axis=0)
  x0 = gst.sample_starts(k_init, fields, per, w * particles)
  lo, hi = (jnp.asarray(b, dtype) for b in gst.search_box(fields, problem))
  x0 = jnp.clip(x0, lo, hi).reshape(w, particles, gr.DIM)
  f = lambda x: jnp.asarray(x, dtype)
  best_obj, best_z, trace, _ = _pso_program(
      k_run, fields, contacts, f(problem.centre), f(problem.size), x0, lo, hi, f(inertia),
      f(cognitive), f(social), f(velocity_clamp), st.hand_fields, f(st.normals[assign]),
      f(st.fixed), f(st.screen), f(descent), iterations=int(iterations), weights=weights,
      objective=st.objective, tracked=int(tracked) if quality == "wrench" else 0)
  best_obj, best_z, trace = jax.device_get((best_obj, best_z, trace))
  info = {"particles": int(particles), "swarms": int(w), "iterations": int(iterations),
          "evaluations": int(w * particles * (iterations + 1)),
          "assignments": "enumerated" if enumerated else "random",
          "inertia": list(inertia), "cognitive": cognitive, "social": social,
          "velocity_clamp": velocity_clamp, "weights": weights._asdict(), "quality": quality,
          "collisions": collisions, "verify": verify, "search_seconds": time.perf_counter() - t0}
  trace = np.asarray(trace)
  order = [int(s) for s in np.argsort(-best_obj, kind="stable") if best_obj[s] > 0]
  if not order:
    info["message"] = "no particle reached a feasible pose"
    info["seconds"] = time.perf_counter() - t0
    return empty(trace, trace, method, info, quality)
  results = [make_result(fields, problem, best_z[s], assign[s], trace=trace, best_so_far=trace,
                         method=method, info=info, quality=quality)
             for s in order[:1 + max(int(alternatives), 0)]]
  results = [r for r in results if r.feasible]
  return search.finish(results, hand, maps, problem, st, verify=verify, t0=t0, trace=trace,
                       best_so_far=trace, method=method, info=info, verify_options=verify_options)


def standard_swarm(maps, problem: gp.GraspProblem, *, key, particles: int = 64,
                   iterations: int = 1000, **kwargs) -> GraspResult:
  """The standard particle swarm: constant inertia 0.7, c1 = c2 = 1.5, ``particles`` per assignment
  (:data:`STANDARD`; velocity clamp and start distribution as :func:`pso_grasp`'s). Its iterations
  do not depend on ``iterations``: a run of k iterations is the first k of a longer one, so its
  time to its best is measurable.

  Args:
    maps, problem, key: as for :func:`pso_grasp`.
    particles: particles per swarm (one swarm per assignment).
    iterations: iterations.
    **kwargs: further :func:`pso_grasp` arguments (not ``inertia``, ``cognitive``, ``social``).

  Returns:
    A :class:`~ftm_jax.grasp.result.GraspResult` with ``method="swarm"``.
  """
  clash = sorted(set(kwargs) & {"inertia", "cognitive", "social", "method"})
  if clash:
    raise FtmError(f"the standard swarm fixes {clash}", field=clash[0])
  return pso_grasp(maps, problem, key=key, particles=particles, iterations=iterations,
                   method="swarm", **STANDARD, **kwargs)
