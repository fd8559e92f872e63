"""float64 through every public path: under ``jax_enable_x64`` the map builder (sampling), the
nullspace refinement, the pose lookup, the grasp search and the design score run with the same code
and return float64 results consistent with the float32 ones (small cases: each compiles once)."""

import jax
import numpy as np
import pytest

FINGERS = ("thumb", "index", "middle")
SETTINGS = dict(voxel_size=0.006, candidates=1 << 12, chunk_size=1 << 12)


@pytest.fixture(scope="module")
def run64():
  """Every path once in float64, in one x64 context (the MJX model is put on the device in
  float64 inside it)."""
  import warnings

  from ftm_jax.design import objective as O
  from ftm_jax.grasp import optimize_grasp, sphere_problem
  from ftm_jax.hand.model import load_hand
  from ftm_jax.maps import build_map, refine_maps
  out = {}
  with jax.enable_x64(True), warnings.catch_warnings():
    warnings.simplefilter("ignore")
    hand = load_hand("shadow")
    maps = build_map(hand, list(FINGERS), key=jax.random.key(0), **SETTINGS)
    out["maps"] = maps
    out["refined"] = refine_maps(hand, maps["index"], iterations=2, voxels=16, chunk_size=16,
                                 derivative="central")
    m = maps["index"]
    out["pose"] = m.best_pose(hand, m.centers()[m.reachable][:8])
    out["grasp"] = optimize_grasp(maps, sphere_problem(0.025), key=jax.random.key(0), starts=4,
                                  steps=20)
    grid = m.grid
    prog = O.score_program(hand, "index", grid, candidates=1 << 10, chunk_size=1 << 10)
    (score, aux), grads = prog.value_and_grad(O.initial_design(hand, "index"), jax.random.key(0),
                                              float(m.r_max), O.workspace_objective(grid))
    out["design"] = (float(score), np.asarray(grads.moment_arms), aux.ftm.dtype)
  return out


def test_maps_are_float64_and_agree_with_float32(run64, shadow):
  import warnings

  from ftm_jax.maps import build_map
  with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    m32 = build_map(shadow, "index", key=jax.random.key(0), **SETTINGS)
  m64 = run64["maps"]["index"]
  for name in ("q", "fi", "dmi", "jli", "ftm", "radius", "peak_forces"):
    assert getattr(m64, name).dtype == np.float64, name
  # the same candidates in both precisions: the same voxels, nearly every voxel the same pose
  assert np.array_equal(m64.reachable, m32.reachable)
  same = np.all(np.isclose(m64.q, m32.q, atol=1e-5), axis=-1)[m64.reachable]
  assert same.mean() > 0.95
  r = m64.reachable
  np.testing.assert_allclose(m64.fi[r][same], m32.fi[r][same], rtol=1e-3)


def test_refinement_pose_grasp_and_design_run_in_float64(run64):
  refined, m = run64["refined"], run64["maps"]["index"]
  assert refined.ftm.dtype == np.float64 and np.all(refined.ftm >= m.ftm)
  pose = run64["pose"]
  assert pose.ftm.dtype == np.float64 and pose.q.dtype == np.float64
  assert np.all(pose.reachable) and np.all(np.isfinite(pose.ftm))
  g = run64["grasp"]
  assert g.feasible and g.objective > 0 and np.asarray(g.params).dtype == np.float64
  score, grad, dtype = run64["design"]
  assert dtype == np.float64 and score > 0 and np.all(np.isfinite(grad)) and np.any(grad != 0)
