"""Scores of FtM maps as differentiable functions of a finger's design.

A *design* is what the paper's Sec. VI proposes to optimise with FtM as the guide: the tendon routing,
the tendon force limits ``f_max`` and, optionally, link lengths (``mx.body_pos`` of the finger's link
bodies). The routing of a finger whose spec types its coupling is its moment arms (the entries of C,
with C's sign pattern kept); the routing of a finger driven by MJCF tendons (``coupling = "mjcf"``),
whose C(q) = -ten_J^T comes from the tendons' paths, is the positions of its tendons' sites
(``mx.site_pos``, in their bodies' frames) and the radii of the spheres and cylinders they wrap
(``mx.geom_size[:, 0]``); MJX recomputes the tendon Jacobian from them inside the program. A
torque-driven finger has no routing (its C is the identity). A *score* is a weighted mean
of FtM over voxels of a map: the whole reachable workspace, or a task region (a box or points).

Differentiability. With the candidate set held fixed (same key, grid and count), a voxel's FtM is
the largest of its candidates' ``JLI * (R / R_ref) * FI``: a maximum of piecewise-smooth functions of
C and ``f_max`` (JLI and the tips do not depend on them). The score is therefore continuous in C and
f_max and differentiable wherever no voxel's best candidate ties and no active facet switches;
``jax.grad`` through the compiled map program gives that derivative (the winner's gradient in every
voxel, Danskin's theorem). Link lengths also move the fingertips, so a candidate may change voxel: the
score is piecewise continuous in the lengths, and the gradient is that of the fixed voxel assignment.
The paper's C4 itself sits on a kink: its columns are linearly dependent in triples
(``c1 + c5 = c3 + c7 = -2 c4``), so facets of the torque zonotope coincide there and split under a
change of the moment arms; one-sided derivatives differ (by ~1 % for the index finger's workspace
score) and ``jax.grad`` returns one element of the generalised gradient. Away from such designs it
matches central differences of rebuilt maps (``tests/design``).

Normalisation. The DMI is ``R / R_ref`` with a fixed reference ``R_ref`` (the initial design's own
``R_max``, eq. 20) for every design compared, so that a score measures absolute improvement: with each
design's own ``R_max`` a design that raised every radius by the same factor would score the same.

References:
  Li et al. 2024, Sec. III-E (voxelized map), eqs. 20, 24, Sec. VI (tendon routing via FtM).
  Danskin, "The theory of max-min, with applications", SIAM J. Appl. Math. 14(4), 1966.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from typing import Callable, NamedTuple, Sequence

import chex
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from ftm_jax import cache
from ftm_jax.errors import FtmError
from ftm_jax.hand import mjcf
from ftm_jax.hand.model import Hand, finger_reference_coupling
from ftm_jax.maps import candidates as cand
from ftm_jax.maps import selection
from ftm_jax.maps.ftm_map import FtmMap
from ftm_jax.maps.grid import Grid

#: Design fields, in :class:`Design` order.
FIELDS = ("moment_arms", "f_max", "lengths", "sites", "radii")
#: The fields that are an MJCF tendon routing.
ROUTING = ("sites", "radii")


class Design(NamedTuple):
  """A finger's design parameters, in SI units (a pytree).

  Attributes:
    moment_arms: (m, n) moment-arm magnitudes ``|C|`` (m); C = ``sign(C0) * moment_arms``, so entries
      where the initial coupling ``C0`` is 0 stay 0 (the routing's sign pattern is kept).
    f_max: (n,) maximal tendon forces (N).
    lengths: (k,) link lengths (m): the norms of ``body_pos`` of the bodies listed by
      :func:`link_bodies` (each body keeps its offset's direction).
    sites: (S, 3) positions (m, in their bodies' frames) of the sites on the paths of the finger's
      MJCF tendon inputs (:func:`routing_elements`); (0, 3) for a finger without them.
    radii: (G,) radii (m) of the spheres and cylinders those tendons wrap; (0,) without them.
  """
  moment_arms: jnp.ndarray
  f_max: jnp.ndarray
  lengths: jnp.ndarray
  sites: jnp.ndarray | None = None
  radii: jnp.ndarray | None = None


class Objective(NamedTuple):
  """A map score ``sum_v w_v FtM_v / sum_v w_v [reach_v or count_unreachable]`` (a pytree).

  Attributes:
    weights: (V,) voxel weights over the flattened grid (C order).
    count_unreachable: () 1.0 to count unreachable voxels of the region as FtM 0 (task regions), 0.0
      to average over reachable voxels only (the whole workspace).
  """
  weights: jnp.ndarray
  count_unreachable: jnp.ndarray


class Box(NamedTuple):
  """An axis-aligned box in the hand frame (m): a task region."""
  lo: np.ndarray
  hi: np.ndarray


# ------------------------------------------------------------------------------------ the design

def link_bodies(hand: Hand, finger: str) -> tuple[int, ...]:
  """Bodies whose ``body_pos`` are the finger's link lengths.

  The bodies on the chain from the first joint's body to the fingertip body, after the first, whose
  offset from their parent is not zero (Shadow Hand index: ``ffmiddle`` 45 mm and ``ffdistal`` 25 mm,
  the proximal and middle phalanges). The distal phalanx's length is the tip site's offset, a constant
  of the compiled programs, and is not a design parameter here.

  Args:
    hand: the hand.
    finger: finger name.

  Returns:
    Body ids, proximal to distal.
  """
  m = hand.mj_model
  f = hand.finger(finger)
  chain, b = [], int(f.tip_body)
  first = int(m.jnt_bodyid[m.joint(f.joint_names[0]).id])
  while b != first:
    chain.append(b)
    b = int(m.body_parentid[b])
    if b == 0:
      raise FtmError("the tip body is not below the first joint's body", finger=finger)
  return tuple(b for b in chain[::-1] if np.linalg.norm(m.body_pos[b]) > 0)


def routing_elements(hand: Hand, finger: str) -> mjcf.Routing:
  """The sites and wrapping geoms of a finger's MJCF tendon inputs (empty for a finger whose C is
  typed in its spec or that is torque-driven), :func:`ftm_jax.hand.mjcf.routing`."""
  chain = hand.finger(finger).chain
  return mjcf.routing(hand.mj_model, chain.inputs) if chain.inputs else mjcf.Routing((), ())


def design_kind(hand: Hand, finger: str) -> str:
  """``"typed"`` (a coupling typed in the spec: moment arms are the routing), ``"mjcf"`` (C(q) from
  MJCF tendons: sites and radii are) or ``"torque"`` (torque-driven: no routing)."""
  spec = hand.finger(finger).spec
  return {"torque": "torque", "mjcf": "mjcf"}.get(spec.actuation, "typed")


def check_params(hand: Hand, finger: str, params) -> None:
  """Refuse design fields a finger does not have, saying which it has.

  Raises:
    FtmError: ``moment_arms`` of a torque-driven finger (its C is the identity) or of one driven by
      MJCF tendons (its C(q) comes from their paths: ``sites``/``radii`` are its routing); ``sites``
      or ``radii`` of a finger without MJCF tendons, or whose tendons have none.
  """
  kind = design_kind(hand, finger)
  src = hand.source
  if "moment_arms" in params and kind == "torque":
    raise FtmError("is torque-driven: its coupling is the identity (joint torques), not moment "
                   "arms; optimise 'f_max' (its torque limits) or 'lengths'", source=src,
                   finger=finger, field="params")
  if "moment_arms" in params and kind == "mjcf":
    raise FtmError("takes its moment arms C(q) = -ten_J^T from its MJCF tendons; optimise their "
                   "routing: params 'sites' (site positions) and 'radii' (wrapping radii)",
                   source=src, finger=finger, field="params")
  asked = [k for k in ROUTING if k in params]
  if asked and kind != "mjcf":
    what, instead = (("typed in its spec", "'moment_arms'") if kind == "typed"
                     else ("the identity (torque-driven)", "'f_max'"))
    raise FtmError(f"{asked} are the routing of MJCF tendons, and this finger's coupling is "
                   f"{what}; optimise {instead} instead", source=src, finger=finger,
                   field="params")
  r = routing_elements(hand, finger)
  for k, have in (("sites", r.sites), ("radii", r.geoms)):
    if k in params and not have:
      raise FtmError(f"its MJCF tendon inputs have no {'sites' if k == 'sites' else 'wrapping geoms'}"
                     f" to move (fixed tendons or joint actuators only)", source=src, finger=finger,
                     field="params")


def default_params(hand: Hand, finger: str) -> tuple[str, ...]:
  """What :func:`~ftm_jax.design.optimize_design` optimises by default: the routing (moment arms
  of a typed coupling, the sites of MJCF tendons) or, for a torque-driven finger, ``f_max``."""
  kind = design_kind(hand, finger)
  if kind == "typed":
    return ("moment_arms",)
  if kind == "mjcf" and routing_elements(hand, finger).sites:
    return ("sites",)
  return ("f_max",)


def sign_pattern(hand: Hand, finger: str) -> np.ndarray:
  """(m, n) ``sign(C0)`` of the finger's coupling: +1 flexor, -1 extensor, 0 no moment arm."""
  return np.sign(np.asarray(hand.finger(finger).spec.coupling))


def initial_design(hand: Hand, finger: str) -> Design:
  """The hand's current design of a finger (float64 numpy arrays)."""
  spec = hand.finger(finger).spec
  mj = hand.mj_model
  pos = np.asarray(mj.body_pos)[list(link_bodies(hand, finger))]
  r = routing_elements(hand, finger)
  return Design(np.abs(np.asarray(spec.coupling, np.float64)),
                np.asarray(spec.f_max, np.float64).copy(), np.linalg.norm(pos, axis=-1),
                np.asarray(mj.site_pos, np.float64)[list(r.sites)].reshape(-1, 3),
                np.asarray(mj.geom_size, np.float64)[list(r.geoms), 0].reshape(-1))


def _unit_offsets(hand: Hand, finger: str) -> np.ndarray:
  pos = np.asarray(hand.mj_model.body_pos, np.float64)[list(link_bodies(hand, finger))]
  return pos / np.linalg.norm(pos, axis=-1, keepdims=True)


def apply_design(hand: Hand, finger: str, design: Design, spec, mx):
  """The finger spec and MJX model of a design (traceable: design may hold traced values).

  Args:
    hand: the hand (for the sign pattern and the link bodies).
    finger: finger name.
    design: the :class:`Design`; a field that is None keeps the hand's value.
    spec: the finger's base :class:`~ftm_jax.metrics.spec.FingerSpec`.
    mx: the base MJX model.

  Returns:
    ``(spec, mx)`` with ``coupling = sign(C0) * moment_arms`` (typed couplings only), ``f_max``, the
    link bodies' ``body_pos``, the routing sites' ``site_pos`` and the wrapping geoms' radii
    replaced (unvalidated: validate concrete designs with :func:`design_spec`).
  """
  r = routing_elements(hand, finger)
  return _apply(sign_pattern(hand, finger), link_bodies(hand, finger),
                _unit_offsets(hand, finger) if link_bodies(hand, finger) else np.zeros((0, 3)),
                r.sites, r.geoms, design_kind(hand, finger) == "typed", design, spec, mx)


def design_spec(hand: Hand, finger: str, design: Design):
  """The validated :class:`~ftm_jax.metrics.spec.FingerSpec` of a concrete design.

  Raises:
    FtmError: when the design's torque set does not contain zero torque or does not span every
      torque direction (see :class:`~ftm_jax.metrics.spec.FingerSpec`).
  """
  base = hand.finger(finger).spec
  sign = sign_pattern(hand, finger)
  d0 = initial_design(hand, finger)
  design = Design(*(d if d is not None else i for d, i in zip(design, d0)))
  if design_kind(hand, finger) != "typed":  # C comes from the identity or the MJCF's tendons
    return base.replace(f_max=np.asarray(design.f_max, np.float64))
  return base.replace(coupling=sign * np.asarray(design.moment_arms, np.float64),
                      f_max=np.asarray(design.f_max, np.float64))


def design_hand(hand: Hand, finger: str, design: Design) -> Hand:
  """A copy of the hand with one finger redesigned, for rebuilding its map with ``build_map``.

  The copy gets the validated spec, a model with the new link lengths, and the design appended to
  ``spec_text`` as comments (maps record it). It shares the hand's compiled programs: they are keyed
  by the hand's chains and frame (:mod:`ftm_jax.cache`) and take the specs and the MJX model as
  arguments, and a design changes neither.

  Args:
    hand: the hand.
    finger: finger name.
    design: a concrete :class:`Design` (a field that is None keeps the hand's value).

  Returns:
    The redesigned :class:`Hand`.
  """
  f = hand.finger(finger)
  d0 = initial_design(hand, finger)
  design = Design(*(d if d is not None else i for d, i in zip(design, d0)))
  fingers = dict(hand.fingers)
  spec = design_spec(hand, finger, design)
  mj = hand.mj_model
  ids = list(link_bodies(hand, finger))
  pos = _unit_offsets(hand, finger) * np.asarray(design.lengths, np.float64)[:, None]
  r = routing_elements(hand, finger)
  sites = np.asarray(design.sites, np.float64).reshape(-1, 3)
  radii = np.asarray(design.radii, np.float64).reshape(-1)
  changed = (not np.allclose(pos, np.asarray(mj.body_pos)[ids], rtol=0, atol=1e-12)
             or not np.array_equal(sites, np.asarray(mj.site_pos)[list(r.sites)].reshape(-1, 3))
             or not np.array_equal(radii, np.asarray(mj.geom_size)[list(r.geoms), 0]))
  if changed:
    mj = copy.deepcopy(mj)
    mj.body_pos[ids] = pos
    mj.site_pos[list(r.sites)] = sites
    mj.geom_size[list(r.geoms), 0] = radii
  if design_kind(hand, finger) == "mjcf" and changed:  # the reference C of the new routing
    spec = spec.replace(coupling=finger_reference_coupling(mj, f))
  fingers[finger] = dataclasses.replace(f, spec=spec)
  note = (f"\n# ftm_jax.design: finger {finger!r} redesigned (maps of this hand record it):\n"
          f"#   coupling (m) = {np.round(fingers[finger].spec.coupling, 6).tolist()}\n"
          f"#   f_max (N) = {np.round(fingers[finger].spec.f_max, 4).tolist()}\n"
          f"#   link lengths (m) = {np.round(np.asarray(design.lengths), 6).tolist()}\n")
  if r.sites or r.geoms:
    note += (f"#   routing site positions (m) = {np.round(sites, 6).tolist()}\n"
             f"#   wrapping radii (m) = {np.round(radii, 6).tolist()}\n")
  return dataclasses.replace(hand, fingers=fingers, mj_model=mj, spec_text=hand.spec_text + note,
                             fingerprint="" if mj is not hand.mj_model else hand.fingerprint)


# ------------------------------------------------------------------------------------ objectives

def workspace_objective(grid: Grid) -> Objective:
  """Mean FtM over the reachable voxels (the task-independent score)."""
  return Objective(np.ones(grid.size), np.asarray(0.0))


def box_objective(grid: Grid, lo, hi) -> Objective:
  """Mean FtM over the voxels whose centres lie in the box ``[lo, hi]``; unreachable ones count 0.

  Raises:
    FtmError: if no voxel centre of the grid lies in the box.
  """
  lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
  c = grid.flat_centers()
  w = np.all((c >= lo) & (c <= hi), axis=-1).astype(np.float64)
  if not w.any():
    raise FtmError(f"no voxel centre lies in the box {lo.tolist()} - {hi.tolist()}", field="box")
  return Objective(w, np.asarray(1.0))


def points_objective(grid: Grid, points) -> Objective:
  """Mean FtM at task points (each weighs its voxel once per point); unreachable ones count 0.

  Raises:
    FtmError: if no point lies in the grid.
  """
  flat, inside = grid.flat_index_of(np.asarray(points, np.float64).reshape(-1, 3))
  if not inside.any():
    raise FtmError("no task point lies in the map's grid", field="points")
  flat = flat[inside]
  return Objective(np.bincount(flat, minlength=grid.size).astype(np.float64), np.asarray(1.0))


def resolve_objective(objective, grid: Grid, initial_map: FtmMap | None = None) -> Objective:
  """An :class:`Objective` from ``"workspace"``, a :class:`Box`, (P, 3) points, an Objective, or a
  callable ``f(initial_map)`` returning one of those."""
  if callable(objective) and not isinstance(objective, (Objective, Box)):
    if initial_map is None:
      raise FtmError("a callable objective needs the initial map", field="objective")
    objective = objective(initial_map)
  if isinstance(objective, Objective):
    chex.assert_shape(objective.weights, (grid.size,))
    return objective
  if isinstance(objective, str):
    if objective != "workspace":
      raise FtmError(f"expected 'workspace', a Box or points, got {objective!r}", field="objective")
    return workspace_objective(grid)
  if isinstance(objective, Box):
    return box_objective(grid, objective.lo, objective.hi)
  return points_objective(grid, objective)


def objective_value(objective: Objective, ftm, reach):
  """The score of flat per-voxel FtM (V,) and reachability (V,) under an objective (jnp).

  Returns:
    ``sum_v w_v FtM_v / sum_v w_v d_v`` with ``d_v = 1`` where reachable, else ``count_unreachable``;
    0 when the denominator is 0.
  """
  w = jnp.asarray(objective.weights, ftm.dtype)
  chex.assert_equal_shape([w, ftm, reach])
  den = jnp.sum(jnp.where(reach, w, w * jnp.asarray(objective.count_unreachable, ftm.dtype)))
  num = jnp.sum(jnp.where(reach, w * ftm, 0.0))
  return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


def score_map(m: FtmMap, objective) -> float:
  """The score of a built map (NumPy, float64) under an objective (anything
  :func:`resolve_objective` takes)."""
  obj = resolve_objective(objective, m.grid, m)
  w = np.asarray(obj.weights, np.float64)
  reach = m.reachable.reshape(-1)
  den = np.sum(np.where(reach, w, w * float(obj.count_unreachable)))
  num = np.sum(np.where(reach, w * m.ftm.reshape(-1).astype(np.float64), 0.0))
  return float(num / den) if den > 0 else 0.0


# ---------------------------------------------------------------------------- the score program

class ScoreAux(NamedTuple):
  """What the score program returns besides the score (flat over the grid).

  Attributes:
    ftm: (V,) FtM per voxel (normalised by the reference R).
    reach: (V,) bool.
    q: (V, m) each voxel's best candidate (to check that no selection switched between two designs).
    r_max: () the design's own largest R over all candidates.
  """
  ftm: jnp.ndarray
  reach: jnp.ndarray
  q: jnp.ndarray
  r_max: jnp.ndarray


class ScoreProgram(NamedTuple):
  """Compiled score of one finger's map on a fixed grid and candidate set.

  Attributes:
    value: ``value(design, key, r_ref, objective) -> (score, ScoreAux)``.
    value_and_grad: ``value_and_grad(design, key, r_ref, objective) -> ((score, aux), grads)`` with
      ``grads`` a :class:`Design` holding the gradient of every free field and None elsewhere.
    free: the fields differentiated (always ``moment_arms`` and ``f_max``, and ``lengths`` if asked).
    evaluated: number of candidates evaluated (chunks * chunk size).
  """
  value: Callable
  value_and_grad: Callable
  free: tuple[str, ...]
  evaluated: int


def score_program(hand: Hand, finger: str, grid: Grid, *, candidates: int, chunk_size: int,
                  model: str = "projection", gravity: bool = False,
                  free: Sequence[str] = ("moment_arms",)) -> ScoreProgram:
  """The compiled score of a finger's map as a function of its design (cached on the hand).

  The program is ``build_map(hand, finger, grids={finger: grid}, candidates=candidates,
  chunk_size=chunk_size, key=key, r_max={finger: r_ref})`` followed by the objective, with the design
  applied first: for the same key it selects the same candidates as that call, so its score equals the
  rebuilt map's :func:`score_map` (up to rounding).

  The gradients of ``moment_arms`` and ``f_max`` are always computed (they enter only the metrics,
  and one program then serves both); ``lengths`` only when in ``free`` (a derivative through MJX,
  which compiles and runs slower). A design field given as None takes the hand's value. Link lengths
  are applied only by a program with ``"lengths"`` in ``free``; otherwise the MJX model is used as
  it is.

  Args:
    hand: the hand.
    finger: finger name.
    grid: the voxel grid (fixed: voxels do not move with the design).
    candidates: quasi-random candidates (held fixed by the key).
    chunk_size: candidates per chunk.
    model: fingertip force model.
    gravity: gravity torque bias.
    free: design fields to differentiate (any of :data:`FIELDS`).

  Returns:
    A :class:`ScoreProgram`.
  """
  free = tuple(free)
  bad = [k for k in free if k not in FIELDS]
  if bad or not free:
    raise FtmError(f"free must name some of {FIELDS}, got {free}", field="params")
  kind = design_kind(hand, finger)
  check_params(hand, finger, free)
  free = (("moment_arms",) if kind == "typed" else ()) + ("f_max",) + tuple(
      k for k in ("lengths",) + ROUTING if k in free)
  source = cand.SampleCandidates(int(candidates), int(chunk_size))
  frame, chain = hand.frame, hand.finger(finger).chain
  signs = tuple(map(tuple, sign_pattern(hand, finger).tolist()))
  links = link_bodies(hand, finger)
  units = tuple(map(tuple, _unit_offsets(hand, finger).tolist())) if links else ()
  r = routing_elements(hand, finger)
  typed = kind == "typed"
  jv, jvg = cache.program(
      ("design.score_program", frame, chain, tuple(grid.shape), source, model, bool(gravity), free,
       signs, links, units, r.sites, r.geoms, typed),
      lambda: _compile_score(frame, chain, tuple(grid.shape), source, signs, links, units,
                             r.sites, r.geoms, typed, model=model, gravity=gravity, free=free))
  total = source.evaluated
  grid_args = cand.GridArgs(np.asarray(grid.origin, np.float64), np.asarray(grid.voxel_size))
  spec0, mx0 = hand.finger(finger).spec, hand.mjx_model
  dtype = mx0.body_pos.dtype
  d0 = initial_design(hand, finger)

  def call(fn):
    def wrapped(design, key, r_ref, objective):
      # the always-applied fields default to the hand's; the others are applied only when free
      fields = {}
      for k in FIELDS:
        given = getattr(design, k)
        if k in ("moment_arms", "f_max"):
          fields[k] = given if given is not None else getattr(d0, k)
        else:
          fields[k] = (given if given is not None else getattr(d0, k)) if k in free else None
      design = Design(**fields)
      return fn(_as_design(design, dtype), spec0, mx0, key,
                cand.GridArgs(*(jnp.asarray(x, dtype) for x in grid_args)),
                jnp.asarray(r_ref, dtype), _as_objective(objective))
    return wrapped

  return ScoreProgram(call(jv), call(jvg), free, total)


def _apply(signs, links, units, sites, geoms, typed, design: Design, spec, mx):
  """:func:`apply_design` from static data only (so the compiled program closes over no hand)."""
  changes = {}
  if design.moment_arms is not None and typed:
    changes["coupling"] = jnp.asarray(signs, design.moment_arms.dtype) * design.moment_arms
  if design.f_max is not None:
    changes["f_max"] = design.f_max
  spec = spec.replace(validate=False, **changes) if changes else spec
  if design.lengths is not None:
    chex.assert_shape(design.lengths, (len(links),))
    pos = jnp.asarray(units, mx.body_pos.dtype) * jnp.asarray(design.lengths,
                                                              mx.body_pos.dtype)[:, None]
    mx = mx.replace(body_pos=mx.body_pos.at[np.asarray(links)].set(pos))
  if design.sites is not None and sites:
    chex.assert_shape(design.sites, (len(sites), 3))
    mx = mx.replace(site_pos=mx.site_pos.at[np.asarray(sites)].set(
        jnp.asarray(design.sites, mx.site_pos.dtype)))
  if design.radii is not None and geoms:
    chex.assert_shape(design.radii, (len(geoms),))
    mx = mx.replace(geom_size=mx.geom_size.at[np.asarray(geoms), 0].set(
        jnp.asarray(design.radii, mx.geom_size.dtype)))
  return spec, mx


def _compile_score(frame, chain, shape, source, signs, links, units, sites, geoms, typed, *, model,
                   gravity, free):
  """jit-compiled ``value`` and ``value_and_grad`` of (design, spec0, mx0, key, grid, r_ref,
  objective): the map builder's candidate loop (:func:`ftm_jax.maps.candidates.states_program`,
  each chunk rematerialised in the backward pass when there are several) after the design is
  applied, then the objective."""
  forward = any(k in free for k in ROUTING)
  states = cand.states_program(frame, (chain,), (shape,), source, model=model, gravity=gravity,
                               remat=source.n_chunks > 1 and not forward,
                               finite_tangents=forward)

  def value(design, spec0, mx0, key, grid, r_ref, objective):
    spec, mx = _apply(signs, links, units, sites, geoms, typed, design, spec0, mx0)
    _, k_run = jax.random.split(key)  # as build_map: the first half sizes the grid
    (st,) = states(mx, (spec,), k_run, (grid,), None)
    reach, _, ftm = selection.finish(st, r_ref)
    return objective_value(objective, ftm, reach), ScoreAux(ftm, reach, st.q, st.r_max)

  def value_and_grad(design, spec0, mx0, key, grid, r_ref, objective):
    parts = {k: getattr(design, k) for k in free}

    def f(parts):
      return value(design._replace(**parts), spec0, mx0, key, grid, r_ref, objective)
    if forward:
      # MJX's spatial-tendon wrapping (support.wrap_circle) computes both the sidesite and the
      # plain arc length and selects one with jnp.where; the untaken one's derivative is not
      # finite (arccos at 1), which poisons reverse mode (0 * inf). Forward mode selects the
      # taken tangent; the isolated configurations where that one is not finite either are
      # handled by finite_tangents. One tangent per routing coordinate: cost grows with them.
      flat, unravel = jax.flatten_util.ravel_pytree(parts)

      def with_value(x):
        score, aux = f(unravel(x))
        return score, (score, aux)
      jac, out = jax.jacfwd(with_value, has_aux=True)(flat)
      g = unravel(jac)
      return out, Design(*(g.get(k) for k in FIELDS))
    out, g = jax.value_and_grad(f, has_aux=True)(parts)
    return out, Design(*(g.get(k) for k in FIELDS))

  return jax.jit(value), jax.jit(value_and_grad)


def _as_design(design: Design, dtype) -> Design:
  return Design(*(None if x is None else jnp.asarray(x, dtype) for x in design))


def _as_objective(obj: Objective) -> Objective:
  return Objective(jnp.asarray(obj.weights), jnp.asarray(obj.count_unreachable))


def box_points(m: FtmMap, lo, hi) -> np.ndarray:
  """(P, 3) centres of a map's reachable voxels inside the box ``[lo, hi]``: a task region that the
  finger is known to reach (for :func:`points_objective`).

  Raises:
    FtmError: if no reachable voxel lies in the box.
  """
  c = m.centers()[m.reachable]
  sel = np.all((c >= np.asarray(lo)) & (c <= np.asarray(hi)), axis=-1)
  if not sel.any():
    raise FtmError(f"no reachable voxel of the {m.finger} map lies in the box", finger=m.finger,
                   field="box")
  return c[sel]
