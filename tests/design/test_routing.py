"""Design of an MJCF tendon routing (the Tetheria Aero Hand's thumb): the gradient of the map score
in the tendons' site positions and wrapping radii against central differences of rebuilt maps, an
optimisation that improves the rebuilt map's score on fresh candidates, and the refusals of design
fields a finger does not have.

The thumb's two tendons wrap cylinders with side sites; MJX's wrapping has a reverse-mode derivative
that is not finite (see ftm_jax.design.objective), so these gradients are forward mode.
"""

import pathlib

import jax
import numpy as np
import pytest

from design_setup import central_difference_errors
from ftm_jax.design import objective as O
from ftm_jax.design import optimize_design
from ftm_jax.errors import FtmError
from ftm_jax.hand.model import load_hand
from ftm_jax.maps import build_map

ROOT = pathlib.Path(__file__).resolve().parents[2]
AERO = ROOT / "assets" / "examples" / "tetheria_aero_hand.toml"
FINGER = "thumb"
#: Each score evaluation is a forward-mode Jacobian in ~40 routing parameters, its cost
#: proportional to the candidates (1,024: ~3 s on a 2-core CPU, half of 2,048's).
SETTINGS = dict(voxel_size=0.006, candidates=1024, chunk_size=1024)
#: Central-difference steps (m). A wrapping radius's score is strongly curved (one-sided differences
#: of the thumb's tendon-1 cylinder differ by 4 % at 3e-5 m), so its steps are smaller.
STEPS = {"sites": (3e-5, 1e-5), "radii": (3e-6, 1e-6)}
RTOL = 1e-3


@pytest.fixture(scope="module")
def aero():
  if not (ROOT.parent / "shared" / "fixtures").is_dir():
    pytest.skip("../shared/fixtures (the Tetheria Aero Hand) is not beside the repository")
  return load_hand(AERO)


@pytest.fixture(scope="module")
def result(aero):
  """Two steps of routing design of the thumb (sites and radii), maps rebuilt (measured: the
  fresh-candidate score rises from 0.52 to 0.68)."""
  return optimize_design(aero, FINGER, params=("sites", "radii"), steps=2, learning_rate=0.2,
                         key=jax.random.key(0), **SETTINGS)


def _rebuilt(hand, res, design, key):
  return build_map(O.design_hand(hand, FINGER, design), FINGER, voxel_size=res.grid.voxel_size,
                   grids={FINGER: res.grid}, r_max={FINGER: res.r_ref}, key=key,
                   candidates=SETTINGS["candidates"], chunk_size=SETTINGS["chunk_size"])


def test_routing_elements_are_the_thumb_tendons_sites_and_wraps(aero):
  r = O.routing_elements(aero, FINGER)
  m = aero.mj_model
  names = [m.site(i).name for i in r.sites] + [m.geom(i).name for i in r.geoms]
  assert len(r.sites) == 11 and len(r.geoms) == 7
  assert all(n.startswith("th_") for n in names)
  assert O.design_kind(aero, FINGER) == "mjcf"
  assert O.default_params(aero, FINGER) == ("sites",)


def test_routing_gradient_matches_central_differences(aero, result):
  key = jax.random.key(0)
  d0 = O.initial_design(aero, FINGER)
  prog = O.score_program(aero, FINGER, result.grid, candidates=SETTINGS["candidates"],
                         chunk_size=SETTINGS["chunk_size"], free=("sites", "radii"))
  obj = result.objective
  (score, _), grad = prog.value_and_grad(d0, key, result.r_ref, obj)
  assert np.isfinite(np.asarray(grad.sites)).all() and np.isfinite(np.asarray(grad.radii)).all()
  base = _rebuilt(aero, result, d0, key)
  assert O.score_map(base, obj) == pytest.approx(float(score), rel=1e-5)
  assert float(score) == pytest.approx(result.history["score"][0], rel=1e-6)
  rng = np.random.default_rng(0)
  report = {}
  for field in ("sites", "radii"):
    x = np.asarray(getattr(d0, field))
    e = rng.normal(size=x.shape) * (1.0 if field == "sites" else x / np.mean(x))
    analytic = float(np.sum(np.asarray(getattr(grad, field), np.float64) * e))
    assert analytic != 0.0
    errors = central_difference_errors(lambda d: _rebuilt(aero, result, d, key),
                                       lambda m: O.score_map(m, obj), d0, field, e, analytic,
                                       STEPS[field], base)
    assert errors, f"{field}: every step switched some voxel's best candidate"
    report[field] = (analytic, errors)
    assert min(errors.values()) < RTOL, f"{field}: gradient vs central differences {errors}"
  print("routing gradient vs central differences of rebuilt maps:", report)


def test_routing_design_improves_the_map_on_fresh_candidates(aero, result):
  assert result.score_best > result.score_initial
  assert result.rebuilt_final > result.rebuilt_initial
  b = result.bounds
  for field in ("sites", "radii"):
    x = np.asarray(getattr(result.design, field))
    assert (x >= b[field][0] - 1e-12).all() and (x <= b[field][1] + 1e-12).all()
  assert np.abs(result.design.sites - result.initial.sites).max() > 0
  fresh = jax.random.key(7)  # a different candidate set than the optimised one
  before = O.score_map(_rebuilt(aero, result, result.initial, fresh), result.objective)
  after = O.score_map(_rebuilt(aero, result, result.design, fresh), result.objective)
  print(f"thumb routing: fresh-candidate score {before:.4f} -> {after:.4f}")
  assert after > before


def test_redesigned_hand_keeps_the_original_and_its_reference_coupling(aero, result):
  hand = O.design_hand(aero, FINGER, result.design)
  r = O.routing_elements(aero, FINGER)
  assert np.array_equal(np.asarray(aero.mj_model.site_pos)[list(r.sites)], result.initial.sites)
  np.testing.assert_array_equal(np.asarray(hand.mj_model.site_pos)[list(r.sites)],
                                result.design.sites)
  from ftm_jax.hand.model import finger_reference_coupling
  c = finger_reference_coupling(hand.mj_model, hand.finger(FINGER))
  np.testing.assert_allclose(hand.finger(FINGER).spec.coupling, c, rtol=0, atol=1e-15)
  assert not np.allclose(c, aero.finger(FINGER).spec.coupling)


def test_fields_a_finger_does_not_have_are_refused(aero, shadow):
  with pytest.raises(FtmError, match="sites"):
    O.check_params(aero, FINGER, ("moment_arms",))
  with pytest.raises(FtmError, match="moment_arms"):
    O.check_params(shadow, "index", ("sites",))
  torque = load_hand(ROOT / "assets" / "examples" / "menagerie_torque.toml")
  finger = next(iter(torque.fingers))
  with pytest.raises(FtmError, match="torque-driven"):
    O.check_params(torque, finger, ("moment_arms",))
  with pytest.raises(FtmError, match="torque"):
    O.check_params(torque, finger, ("radii",))
  assert O.default_params(torque, finger) == ("f_max",)
  assert O.default_params(shadow, "index") == ("moment_arms",)
