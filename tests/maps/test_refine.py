"""Nullspace refinement of a map: it never lowers a voxel's FtM, and it raises the map's FtM; and
``build_map(..., refine=...)`` gives the same maps as ``refine_maps`` of the unrefined build.

Every refinement here uses the same settings (``SETTINGS``) on the maps tests' index-finger map, so
the session compiles one refinement program and ``build_map(..., refine=SETTINGS)`` reuses both it and
the map program of ``index_map`` (no new compile). Per-finger gains at larger sizes, and the
candidates refinement saves, are measured by ``python -m benchmarks design --cases refine``
(``benchmarks/bench_design.py``).
"""

import jax
import mujoco
import numpy as np
import pytest

from ftm_jax.errors import FtmError
from ftm_jax.maps import build_map, compare
from ftm_jax.maps import refine as R

FINGER = "index"

VOXELS = 256  # refined voxels (evenly spread over the map's reachable ones)
#: central differences: the refinement program compiles ~3x faster than with forward-mode derivatives
SETTINGS = R.RefineSettings(iterations=12, voxels=VOXELS, chunk_size=VOXELS, derivative="central")
FIELDS = ("q", "fi", "dmi", "jli", "ftm", "radius", "peak_forces", "reachable", "counts")


@pytest.fixture(scope="module")
def refined(shadow, index_map):
  """``refine_maps`` of the maps tests' index map with ``SETTINGS``."""
  return R.refine_maps(shadow, index_map, **SETTINGS._asdict())


def test_refinement_never_lowers_ftm(shadow, index_map, refined):
  hand = shadow
  meta = refined.metadata["refine"]
  assert refined.r_max == index_map.r_max
  assert np.all(refined.ftm >= index_map.ftm)  # never lower, voxel by voxel
  changed = refined.ftm != index_map.ftm
  assert int(changed.sum()) == meta["accepted"] > VOXELS // 10
  assert np.all(refined.ftm[changed] > index_map.ftm[changed] * (1 + 1e-6))
  for field in ("q", "fi", "dmi", "jli", "radius", "peak_forces", "reachable", "counts"):
    a, b = getattr(refined, field), getattr(index_map, field)
    np.testing.assert_array_equal(a[~changed], b[~changed], err_msg=field)
  # the refined configurations keep the fingertip in the voxel (MuJoCo C kinematics) and the joints
  # inside their limits
  f = hand.finger(FINGER)
  d = mujoco.MjData(hand.mj_model)
  idx = np.argwhere(changed)
  q = refined.q[changed]
  assert np.all(q > f.q_min) and np.all(q < f.q_max)
  for (i, j, k), qi in zip(idx[:32], q[:32]):
    d.qpos[:] = hand.qpos0
    d.qpos[f.qpos_adr] = qi
    mujoco.mj_kinematics(hand.mj_model, d)
    tip = d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset
    tip = np.asarray(hand.frame_rotation).T @ (tip - np.asarray(hand.frame_origin))
    vox, inside = refined.voxel_of(tip)
    assert inside and tuple(vox) == (i, j, k)
  gain = compare.refinement_gain(index_map, refined)
  assert gain["min_difference"] >= 0 and gain["gain_of_mean"] > 0
  # over the voxels it was asked to refine, the mean FtM rises markedly
  tried = R.select_voxels(index_map, VOXELS)
  before, after = index_map.ftm.reshape(-1)[tried], refined.ftm.reshape(-1)[tried]
  assert after.mean() > 1.05 * before.mean()
  assert meta["gain"]["improved"] == meta["accepted"]
  assert meta["gain"]["gain_of_mean"] == pytest.approx(gain["gain_of_mean"])
  print(f"refinement gain ({FINGER}, {VOXELS} of {gain['voxels']} voxels refined):", gain)


def test_build_map_refine_equals_refine_maps(shadow, index_map, refined, small_settings):
  """``build_map(..., refine=...)`` == ``refine_maps(hand, build_map(...), ...)``, field by field, and
  it never lowers a voxel's FtM; ``refine=0``/None build the unrefined map."""
  hand = shadow
  kw = dict(key=jax.random.key(0), **small_settings)
  built = build_map(hand, FINGER, refine=SETTINGS, **kw)
  for field in FIELDS:
    np.testing.assert_array_equal(getattr(built, field), getattr(refined, field), err_msg=field)
  assert built.r_max == refined.r_max == index_map.r_max
  assert np.all(built.ftm >= index_map.ftm)
  a, b = dict(built.metadata["refine"]), dict(refined.metadata["refine"])
  assert a.pop("via") == "build_map(refine=...)"
  seconds = a.pop("seconds")
  assert seconds > 0 and b.pop("seconds") > 0
  assert a == b  # settings, accepted voxels and gain recorded alike
  assert a["iterations"] == SETTINGS.iterations and a["accepted"] > 0
  assert built.metadata["seconds"] > seconds  # the map's time includes the refinement's
  for off in (0, None):
    plain = build_map(hand, FINGER, refine=off, **kw)
    assert "refine" not in plain.metadata
    for field in FIELDS:
      np.testing.assert_array_equal(getattr(plain, field), getattr(index_map, field), err_msg=field)


def test_refine_settings():
  assert R.refine_settings(None) is None and R.refine_settings(0) is None
  assert R.refine_settings(7) == R.RefineSettings(iterations=7)
  assert R.refine_settings(np.int64(3)).iterations == 3
  assert R.refine_settings({"iterations": 5, "derivative": "central"}) == R.RefineSettings(
      iterations=5, derivative="central")
  assert R.refine_settings(SETTINGS) is SETTINGS
  for bad in (-1, True, 2.5, "yes", {"iters": 3}):
    with pytest.raises(FtmError):
      R.refine_settings(bad)
