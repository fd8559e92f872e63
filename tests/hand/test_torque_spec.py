"""The torque-driven example spec (assets/examples/menagerie_torque.toml): MuJoCo Menagerie's Shadow
Hand driven by its own actuators as joint torques (paper Sec. VI).

Skipped where ../shared (the Menagerie fixture) is absent. Checked: it loads; it has the same frame,
fingers, joints and tips as the tendon-driven example; every finger is torque-driven with C = I and
limits equal to the MJCF's ``forcerange * gear`` (hand-derived from the XML below, and recomputed from
the compiled model); and its metrics at real configurations (Jacobians, mass matrices and gravity from
MuJoCo's C API) equal HiGHS LPs.
"""

from __future__ import annotations

import tomllib

import jax
import mujoco
import numpy as np
import pytest

import ftm_jax
from hand_testlib import (MENAGERIE_SPEC, REPO, configs, mujoco_oracle, random_unit,
                          require_menagerie)

TORQUE_SPEC = REPO / "assets" / "examples" / "menagerie_torque.toml"

#: Hand-derived from right_hand_nomesh.xml: class "right_hand" sets <position forcerange="-1 1"/>;
#: "thbase" (THJ5) overrides it with -3 3 and "thproximal" (THJ4) with -2 2; no actuator sets a gear
#: (default 1). J1 and J2 of the four fingers are driven through fixed tendons rh_*FJ0 with coef 1 on
#: both joints, so each gets -1..1.
EXPECTED = {
    "thumb": ([-3, -2, -1, -1, -1], [3, 2, 1, 1, 1]),
    "index": ([-1] * 4, [1] * 4),
    "middle": ([-1] * 4, [1] * 4),
    "ring": ([-1] * 4, [1] * 4),
    "little": ([-1] * 5, [1] * 5),
}
MODELS = ("projection", "equilibrium")
CONFIGS_PER_FINGER = 12


@pytest.fixture(scope="module")
def torque_hand():
  require_menagerie()
  from ftm_jax.hand.model import load_hand
  return load_hand(TORQUE_SPEC)


def test_same_frame_fingers_and_tips_as_the_tendon_example():
  require_menagerie()
  tendon = tomllib.loads(MENAGERIE_SPEC.read_text(encoding="utf-8"))
  torque = tomllib.loads(TORQUE_SPEC.read_text(encoding="utf-8"))
  assert torque["mjcf"] == tendon["mjcf"] and torque["frame"] == tendon["frame"]
  assert list(torque["fingers"]) == list(tendon["fingers"])
  for name, t in tendon["fingers"].items():
    for key in ("joints", "tip", "fmv"):
      assert torque["fingers"][name][key] == t[key], (name, key)
  assert torque["defaults"]["actuation"] == "torque"
  assert torque["defaults"]["torque_from"] == "actuators"


def test_limits_are_the_actuators_forcerange_times_gear(torque_hand):
  m = torque_hand.mj_model
  for name, (lo, hi) in EXPECTED.items():
    f = torque_hand.finger(name)
    assert f.spec.actuation == "torque"
    np.testing.assert_array_equal(f.spec.coupling, np.eye(f.num_joints))
    np.testing.assert_array_equal(f.spec.f_min, lo, err_msg=name)
    np.testing.assert_array_equal(f.spec.f_max, hi, err_msg=name)
  # the same from the compiled model, independently of ftm_jax's reader
  for name in EXPECTED:
    f = torque_hand.finger(name)
    jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in f.joint_names]
    lo, hi = np.zeros(len(jids)), np.zeros(len(jids))
    for a in range(m.nu):
      gear, (flo, fhi) = m.actuator_gear[a, 0], m.actuator_forcerange[a]
      assert m.actuator_forcelimited[a]
      target = m.actuator_trnid[a, 0]
      if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
        coefs = {int(target): 1.0}
      else:
        adr, num = m.tendon_adr[target], m.tendon_num[target]
        coefs = {int(m.wrap_objid[w]): float(m.wrap_prm[w]) for w in range(adr, adr + num)}
      for k, j in enumerate(jids):
        if j in coefs:
          lo[k] += gear * coefs[j] * flo
          hi[k] += gear * coefs[j] * fhi
    np.testing.assert_array_equal(f.spec.f_min, lo, err_msg=name)
    np.testing.assert_array_equal(f.spec.f_max, hi, err_msg=name)


@jax.jit
def _metrics(jac, mass, coupling, f_min, f_max, directions, bias):
  def one(j, mm, b):
    forces = {mo: ftm_jax.peak_forces(j, coupling, f_min, f_max, directions, model=mo, bias=b,
                                      with_hit=True) for mo in MODELS}
    return forces, ftm_jax.acceleration_radius(j, mm, coupling, f_min, f_max, bias=b)
  return jax.vmap(one)(jac, mass, bias)


def _lp_oracle():
  """tests/metrics/ftm_lp_oracle.py, loaded by path (tests/metrics is not on sys.path here)."""
  import importlib.util
  path = REPO / "tests" / "metrics" / "ftm_lp_oracle.py"
  spec = importlib.util.spec_from_file_location("_ftm_lp_oracle_for_hand_tests", path)
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return mod


def test_torque_metrics_at_real_configurations_equal_highs(torque_hand, x64):
  """12 configurations per finger (60), half with gravity G(q) as the bias: both force models and the
  acceleration radius equal HiGHS to 1e-9 relative (MuJoCo C kinematics, float64)."""
  oracle = _lp_oracle()
  qs = {f: q[3:3 + CONFIGS_PER_FINGER] for f, q in configs(torque_hand, random_unit(11)).items()}
  ref = mujoco_oracle(torque_hand, qs)
  checked = 0
  for name in EXPECTED:
    spec = torque_hand.finger(name).spec
    r = ref[name]
    bias = r["gravity"] * (np.arange(CONFIGS_PER_FINGER) % 2 == 0)[:, None]
    forces, radius = _metrics(r["jac"], r["mass"], spec.coupling, spec.f_min, spec.f_max,
                              spec.directions, bias)
    for i in range(CONFIGS_PER_FINGER):
      lp = oracle.lp_peak_forces(r["jac"][i], spec.coupling, spec.f_min, spec.f_max,
                                 spec.directions, model=MODELS, bias=bias[i])
      for k, model in enumerate(MODELS):
        z, hit = (np.asarray(x[i]) for x in forces[model])
        assert np.isfinite(lp[k]).all() and hit.all(), (name, i, model)
        np.testing.assert_allclose(z, lp[k], rtol=1e-9, err_msg=f"{name}/{model}/{i}")
      rad, _, _ = oracle.lp_acceleration_radius(r["jac"][i], r["mass"][i], spec.coupling,
                                                spec.f_min, spec.f_max, bias[i])
      assert rad > 0
      np.testing.assert_allclose(float(radius[i]), rad, rtol=1e-9, err_msg=f"{name}/radius/{i}")
      checked += 1
  assert checked == 5 * CONFIGS_PER_FINGER
