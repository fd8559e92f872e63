"""Invariances of FI and the shape of JLI, as hypothesis properties (float64).

FI (eq. 17) is a weighted mean of ray lengths in ``P = J^{+T} C [f_min, f_max]^n`` (or the
equilibrium set ``{f : J^T f in C [f_min, f_max]^n}``), so it is positively homogeneous in the force
limits and in C, invariant under relabelling tendons, and invariant under a rotation of the frame
applied to J, D and the FMV together ((R J)^{+T} = R J^{+T}, and (R J)^T R d = J^T d).
"""

from __future__ import annotations


import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ftm_jax
from ftm_jax import FingerSpec
from ftm_jax.metrics import presets
from ftm_jax.metrics.directions import PAPER_DIRECTIONS, PAPER_WEIGHTS
import ftm_programs as programs
from ftm_lp_oracle import orthogonal, random_coupling, random_jacobian, random_limits

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True)
MODELS = ("projection", "equilibrium")

_jli = jax.jit(ftm_jax.joint_limit_index)
_MASS = np.eye(4)


def _fi(jac, c, lo, hi, dirs, w, *, model):
  """FI through the shared compiled program (index-finger shapes, float64 under x64)."""
  name = "FI " + model
  return programs.everything(jac, _MASS, c, lo, hi, dirs, w, np.zeros(4))[name]

seeds = st.integers(0, 2**31 - 1)
scales = st.floats(0.05, 20.0)
models = st.sampled_from(MODELS)


def _finger(seed, kind):
  """(J, C, f_min, f_max) of a random configuration: the paper's index finger or a random 4x8 one
  with offset per-tendon limits."""
  rng = np.random.default_rng(seed)
  if kind == "C4":
    return random_jacobian(rng, 4), 0.01 * presets.C4, np.full(8, 0.5), np.full(8, 100.0)
  c = random_coupling(rng, 4, 8)
  return (random_jacobian(rng, 4), c) + random_limits(rng, 8)


kinds = st.sampled_from(["C4", "random"])


@SETTINGS
@given(seed=seeds, kind=kinds, s=scales, model=models)
def test_fi_is_linear_in_the_force_limits(seed, kind, s, model):
  jac, c, lo, hi = _finger(seed, kind)
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
    fi_s = float(_fi(jac, c, s * lo, s * hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
  assert fi > 0
  assert fi_s == pytest.approx(s * fi, rel=1e-11)


@SETTINGS
@given(seed=seeds, kind=kinds, s=scales, model=models)
def test_fi_is_linear_in_the_moment_arms(seed, kind, s, model):
  jac, c, lo, hi = _finger(seed, kind)
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
    fi_s = float(_fi(jac, s * c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
  assert fi_s == pytest.approx(s * fi, rel=1e-11)


@SETTINGS
@given(seed=seeds, s=scales)
def test_fi_is_inversely_proportional_to_jacobian_scale(seed, s):
  """Longer links (J -> s J) give proportionally smaller fingertip forces: J^{+T} -> J^{+T} / s."""
  jac, c, lo, hi = _finger(seed, "C4")
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model="projection"))
    fi_s = float(_fi(s * jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model="projection"))
  assert fi_s == pytest.approx(fi / s, rel=1e-11)


@SETTINGS
@given(seed=seeds, kind=kinds, model=models)
def test_fi_is_invariant_under_tendon_permutation(seed, kind, model):
  """Relabelling tendons: columns of C permuted together with their limits."""
  jac, c, lo, hi = _finger(seed, kind)
  p = np.random.default_rng(seed + 7).permutation(c.shape[1])
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
    fi_p = float(_fi(jac, c[:, p], lo[p], hi[p], PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
  assert fi_p == pytest.approx(fi, rel=1e-12)


def test_fi_changes_when_limits_are_permuted_without_their_tendons():
  """Control: permuting the limits alone (offset limits) changes FI, so the property has teeth."""
  jac, c, lo, hi = _finger(5, "random")
  p = np.roll(np.arange(8), 1)
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model="projection"))
    fi_p = float(_fi(jac, c, lo[p], hi[p], PAPER_DIRECTIONS, PAPER_WEIGHTS, model="projection"))
  assert abs(fi_p - fi) > 1e-3 * fi


@SETTINGS
@given(seed=seeds, kind=kinds, model=models)
def test_fi_is_invariant_under_a_rotation_of_the_frame(seed, kind, model):
  jac, c, lo, hi = _finger(seed, kind)
  rng = np.random.default_rng(seed + 1)
  r = orthogonal(rng, 3)
  r = r * np.linalg.det(r)  # a proper rotation
  fmv = PAPER_DIRECTIONS[0]
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model=model))
    fi_r = float(_fi(r @ jac, c, lo, hi, PAPER_DIRECTIONS @ r.T, PAPER_WEIGHTS, model=model))
    # The same through a FingerSpec whose FMV and D are rotated together (it must validate).
    spec = FingerSpec(c, lo, hi, r @ fmv, PAPER_DIRECTIONS @ r.T, PAPER_WEIGHTS, -np.ones(4),
                      np.ones(4))
    if model == "projection":  # (one compilation of assess per coupling shape is enough)
      fi_spec = float(programs.assess(spec, r @ jac, _MASS, np.zeros(4), bias=np.zeros(4),
                                      model=model).fi)
      assert fi_spec == pytest.approx(fi, rel=1e-11)
  assert fi_r == pytest.approx(fi, rel=1e-11)


def test_fi_is_not_invariant_when_only_directions_rotate():
  """Control for the rotation property: rotating D alone does change FI (the test can fail)."""
  jac, c, lo, hi = _finger(3, "C4")
  r = orthogonal(np.random.default_rng(4), 3)
  with jax.enable_x64(True):
    fi = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS, PAPER_WEIGHTS, model="projection"))
    fi_r = float(_fi(jac, c, lo, hi, PAPER_DIRECTIONS @ r.T, PAPER_WEIGHTS, model="projection"))
  assert abs(fi_r - fi) > 1e-3 * fi


# --- JLI (eqs. 21-23) ------------------------------------------------------------------------

limits = st.tuples(st.floats(-3.0, 3.0), st.floats(0.05, 4.0))  # (q_min, width)


@SETTINGS
@given(lim=st.lists(limits, min_size=1, max_size=6), t=st.floats(0.0, 1.0))
def test_jli_one_at_mid_range_zero_at_limits_symmetric_bounded(lim, t):
  q_min = np.array([a for a, _ in lim])
  q_max = q_min + np.array([w for _, w in lim])
  mid = (q_min + q_max) / 2
  half = (q_max - q_min) / 2
  with jax.enable_x64(True):
    assert float(_jli(mid, q_min, q_max)) == pytest.approx(1.0, rel=1e-12)
    for k in range(len(lim)):  # any joint at a limit, or beyond it, makes JLI 0
      for value in (q_min[k], q_max[k], q_min[k] - 0.1, q_max[k] + 1.0):
        q = mid.copy()
        q[k] = value
        assert float(_jli(q, q_min, q_max)) == 0.0
    up = float(_jli(mid + t * half, q_min, q_max))
    down = float(_jli(mid - t * half, q_min, q_max))
    further = float(_jli(mid + min(1.0, t + 0.1) * half, q_min, q_max))
  assert 0.0 <= up <= 1.0
  assert up == pytest.approx(down, rel=1e-9, abs=1e-12)
  assert further <= up + 1e-15  # decreasing away from mid-range


def test_jli_hand_value():
  """q in [0, 2] at q = 1.5: grad h = 4 (3 - 2) / (4 0.5^2 1.5^2) = 16/9, P = 1/sqrt(25/9) = 3/5;
  with a second joint at mid-range the product is 3/5 too, and with two such joints 9/25."""
  with jax.enable_x64(True):
    assert float(_jli(np.array([1.5]), np.array([0.0]), np.array([2.0]))) == pytest.approx(0.6,
                                                                                           rel=1e-14)
    q = np.array([1.5, 0.0, 0.5])
    lo, hi = np.array([0.0, -1.0, 0.0]), np.array([2.0, 1.0, 2.0])
    assert float(_jli(q, lo, hi)) == pytest.approx(0.36, rel=1e-14)
    np.testing.assert_allclose(ftm_jax.metrics.joint_penalty(q, lo, hi), [0.6, 1.0, 0.6],
                               rtol=1e-14)
