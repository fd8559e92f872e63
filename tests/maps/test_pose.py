"""Online pose lookup (ftm_jax.maps.pose.best_pose) on the shared small maps (4 mm, 2^15 candidates).

Targets (one batch of T = 256, so one compiled program serves every test here):

* ``fk``: fingertips of random configurations within the joint limits (MuJoCo C API), in reachable
  voxels: reachable by construction. Claim: the refined tip is within 0.1 mm of every one.
* ``interior``: uniform random points in voxels whose 26 neighbours are all reachable. Same claim.
* ``boundary``: uniform random points in any reachable voxel. A voxel the workspace only touches is
  partly outside it (measured: 17 % of such points in the index finger's map are farther than 0.1 mm
  from every configuration; a 64-seed, 300-step DLS multi-start gets no closer than best_pose, to
  1.2 um); there the claim is that the refinement never moves the tip away from the target.
* ``stored``: the tips of stored poses: best_pose returns the stored pose and the stored metrics.
* ``unreachable``: centres of unreachable voxels and points off the grid: flagged, metrics 0, q 0.
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

from ftm_jax.hand.mujoco_c import mujoco_kinematics
from ftm_jax.maps import pose

T = 256
FINGER = "index"
COUNTS = dict(fk=120, interior=48, boundary=64, stored=8, unreachable=8, off_grid=8)


def mujoco_tips(hand, finger, qs):
  """Fingertip positions (N, 3) in the hand frame from MuJoCo's C API (float64)."""
  return np.stack([mujoco_kinematics(hand, {finger: q})[finger][0] for q in qs])


def _neighbours_reachable(mp, idx):
  offs = np.stack(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij"), -1).reshape(-1, 3)
  j = idx[:, None, :] + offs[None]
  inside = np.all((j >= 0) & (j < np.asarray(mp.shape)), axis=-1)
  jc = np.clip(j, 0, np.asarray(mp.shape) - 1)
  return np.all(inside & mp.reachable[jc[..., 0], jc[..., 1], jc[..., 2]], axis=1)


@pytest.fixture(scope="module")
def case(shadow, small_maps):
  """The map, the targets (dict of slices into one (T, 3) batch) and best_pose's results."""
  mp = small_maps[FINGER]
  f = shadow.finger(FINGER)
  rng = np.random.default_rng(20240618)
  parts = {}
  q = f.q_min + (f.q_max - f.q_min) * rng.uniform(0.0, 1.0, (4 * COUNTS["fk"], f.num_joints))
  tips = mujoco_tips(shadow, FINGER, q)
  vox, inside = mp.voxel_of(tips)
  ok = inside & mp.reachable[tuple(np.clip(vox, 0, np.asarray(mp.shape) - 1).T)]
  parts["fk"] = tips[ok][:COUNTS["fk"]]
  reach = np.argwhere(mp.reachable)
  inner = reach[_neighbours_reachable(mp, reach)]
  jitter = lambda idx: mp.origin + mp.voxel_size * (idx + rng.uniform(-0.5, 0.5, idx.shape))
  parts["interior"] = jitter(inner[rng.integers(0, len(inner), COUNTS["interior"])])
  parts["boundary"] = jitter(reach[rng.integers(0, len(reach), COUNTS["boundary"])])
  sv = reach[rng.integers(0, len(reach), COUNTS["stored"])]
  parts["stored"] = mujoco_tips(shadow, FINGER, mp.q[tuple(sv.T)])
  un = np.argwhere(~mp.reachable)
  pick = un[rng.integers(0, len(un), COUNTS["unreachable"])]
  parts["unreachable"] = mp.origin + mp.voxel_size * pick
  far = mp.origin + mp.voxel_size * np.asarray(mp.shape)
  parts["off_grid"] = far + rng.uniform(0.0, 0.05, (COUNTS["off_grid"], 3)) * np.array([1, -1, 1])
  assert all(len(v) == COUNTS[k] for k, v in parts.items()), {k: len(v) for k, v in parts.items()}
  targets = np.concatenate(list(parts.values()))
  assert len(targets) == T
  slices, start = {}, 0
  for k, v in parts.items():
    slices[k] = slice(start, start + len(v))
    start += len(v)
  res = jax.tree_util.tree_map(np.asarray, pose.best_pose(mp, shadow, targets))
  start_res = jax.tree_util.tree_map(np.asarray, pose.best_pose(mp, shadow, targets, iterations=0))
  return dict(map=mp, targets=targets, s=slices, res=res, start=start_res, voxels=sv)


def test_reachable_targets_are_reached_within_0_1_mm(case):
  r, s = case["res"], case["s"]
  for kind in ("fk", "interior", "stored"):
    assert r.reachable[s[kind]].all(), kind
    err = r.tip_error[s[kind]]
    assert err.max() <= 1e-4, f"{kind}: worst tip error {err.max():.3g} m"
    assert r.converged[s[kind]].all()
  assert r.tip_error[s["fk"]].max() <= 1e-5  # measured ~1.5e-7 m (float32 kinematics)


def test_refinement_never_moves_the_tip_away(case, shadow):
  r, r0, s = case["res"], case["start"], case["s"]
  f = shadow.finger(FINGER)
  reach = r.reachable
  assert np.all(r.tip_error[reach] <= r0.tip_error[reach] + 1e-7)
  # the stored pose is within the target's voxel: at most sqrt(3) voxel edges away
  assert np.all(r0.tip_error[reach] <= np.sqrt(3) * case["map"].voxel_size * (1 + 1e-5))
  np.testing.assert_array_equal(r0.q, r.stored_q)
  assert np.all((r.q[reach] >= f.q_min - 1e-6) & (r.q[reach] <= f.q_max + 1e-6))
  for name in pose.PoseResult._fields:
    assert np.all(np.isfinite(getattr(r, name))), name
  b = r.tip_error[s["boundary"]]
  assert np.mean(b <= 1e-4) >= 0.6  # most boundary-voxel points are inside the workspace
  assert 0 < int(r.steps) <= pose.ITERATIONS


def test_stored_tip_gives_the_stored_pose_and_metrics(case):
  r, mp, sl, v = case["res"], case["map"], case["s"]["stored"], case["voxels"]
  np.testing.assert_allclose(r.q[sl], mp.q[tuple(v.T)], atol=1e-5)
  for name in ("fi", "dmi", "jli", "ftm", "radius"):
    np.testing.assert_allclose(getattr(r, name)[sl], getattr(mp, name)[tuple(v.T)], rtol=2e-4,
                               atol=1e-6, err_msg=name)


def test_metrics_at_the_refined_pose_match_the_oracle(case, oracle):
  r, mp = case["res"], case["map"]
  reach = r.reachable
  ref = oracle(FINGER, r.q[reach])
  np.testing.assert_allclose(r.tip[reach], ref["tip"], atol=1e-6)
  for name in ("fi", "radius", "jli"):  # float32, fused (trailing-batch) vs per-configuration path
    scale = np.abs(ref[name]).max()
    np.testing.assert_allclose(getattr(r, name)[reach], ref[name], rtol=1e-4, atol=1e-5 * scale,
                               err_msg=name)
  np.testing.assert_allclose(r.dmi[reach], ref["radius"] / mp.r_max, rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(r.ftm, r.fi * r.dmi * r.jli, rtol=1e-5, atol=1e-7)


def test_unreachable_and_off_grid_targets_are_flagged(case):
  r, s = case["res"], case["s"]
  for kind in ("unreachable", "off_grid"):
    sl = s[kind]
    assert not r.reachable[sl].any() and not r.converged[sl].any(), kind
    for name in ("fi", "dmi", "jli", "ftm", "radius", "peak_forces", "q", "stored_q"):
      assert np.all(getattr(r, name)[sl] == 0.0), (kind, name)
    assert np.all(np.isfinite(r.tip_error[sl]))


def test_map_method_and_cli(case, shadow, tmp_path, monkeypatch, capsys):
  """FtmMap.best_pose is the same call; ``ftm-jax pose MAP X Y Z --json`` loads the hand named by the
  map's metadata (hand_source) and prints the refined pose of one target."""
  mp, targets = case["map"], case["targets"]
  again = mp.best_pose(shadow, targets)
  np.testing.assert_array_equal(np.asarray(again.q), case["res"].q)
  path = mp.save(tmp_path / "index.npz")
  import ftm_jax.hand.model as model
  seen = []

  def fake_load(name_or_path="shadow"):  # the session's hand: its compiled programs are reused
    seen.append(str(name_or_path))
    return shadow
  monkeypatch.setattr(model, "load_hand", fake_load)
  from ftm_jax import cli
  x = targets[case["s"]["fk"]][0]
  assert cli.main(["pose", str(path), *(f"{v:.9f}" for v in x), "--json"]) == 0
  doc = json.loads(capsys.readouterr().out)
  assert seen == [mp.metadata["hand_source"]]
  assert doc["reachable"] and doc["converged"] and doc["tip_error_m"] <= 1e-4
  assert doc["joints"] == list(mp.joint_names) and len(doc["q_rad"]) == len(mp.joint_names)
  assert cli.main(["pose", str(path), "1", "1", "1"]) == 0
  assert "unreachable" in capsys.readouterr().out
