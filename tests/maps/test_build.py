"""build_map: masks, metric identities, an independent oracle, monotonicity in the candidate set,
determinism, the ``ik`` method against ``sample``, and return types (paper Sec. III-E).

Builds used (each compiles once; see conftest.py): the session ``small_maps`` (whole hand) and
``index_map`` (index finger, its program also serves as the ik pre-pass), plus two module builds here:
``big_maps`` (index, twice the candidates on index_map's grid) and ``ik_map``.
"""

from __future__ import annotations

import zlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.errors import FtmError
from ftm_jax.maps import FtmMap, Grid, build_map
from ftm_jax.maps import sampling
from ftm_jax.maps.selection import init_state, update_state
from ftm_jax.maps.ftm_map import ARRAYS
from ftm_jax.metrics.composite import Assessment

FINGERS = ("thumb", "index", "middle", "ring", "little")
METRICS = ("fi", "dmi", "jli", "ftm", "radius", "peak_forces", "q")


def score(m: FtmMap):
  """The builder's ranking score ``JLI * R * FI`` (FtM * R_max), per voxel."""
  return m.jli * m.radius * m.fi


@pytest.fixture(scope="module")
def big_maps(shadow, index_map, index_grid, small_settings):
  """The index finger with 2x index_map's candidates, same key and grid: the R_d points 0..2^16-1
  contain index_map's 0..2^15-1. Built with index_map's R_max, and again (same compiled program)
  normalised by its own R_max."""
  kw = dict(small_settings, candidates=2 * small_settings["candidates"])
  ref = build_map(shadow, "index", key=jax.random.key(0), grids={"index": index_grid},
                  r_max={"index": index_map.r_max}, **kw)
  own = build_map(shadow, "index", key=jax.random.key(0), grids={"index": index_grid}, **kw)
  return ref, own


IK = dict(candidates=4, ik_iterations=20)


@pytest.fixture(scope="module")
def ik_map(shadow, index_map, index_grid, small_settings):
  """The index finger by the ``ik`` method: 4 DLS seeds x 20 iterations per target voxel, on
  index_map's grid, with a pre-pass equal to index_map's build (so its program is reused), DMI
  normalised by index_map's R_max so FtM values compare on one scale."""
  s = small_settings
  ik = build_map(shadow, "index", method="ik", key=jax.random.key(0), voxel_size=s["voxel_size"],
                 chunk_size=s["chunk_size"], prepass=s["candidates"],
                 grids={"index": index_grid}, r_max={"index": index_map.r_max}, **IK)
  # the ik pre-pass: build_map's sample map with the first half of the split key (same program)
  pre = build_map(shadow, "index", key=jax.random.split(jax.random.key(0))[0],
                  grids={"index": index_grid}, **s)
  return ik, pre


def all_maps(small_maps, index_map, ik_map):
  return [*small_maps.values(), index_map, ik_map[0]]


# --- masks and identities -------------------------------------------------------------------------

def test_return_types(shadow, small_maps, index_map, small_settings):
  assert isinstance(index_map, FtmMap) and index_map.finger == "index", \
      "a single finger name returns one FtmMap"
  assert isinstance(small_maps, dict) and tuple(small_maps) == tuple(shadow.fingers) == FINGERS, \
      "finger=None returns a dict of every finger, in spec order"
  for name, m in small_maps.items():
    assert isinstance(m, FtmMap) and m.finger == name
    assert m.joint_names == shadow.finger(name).joint_names
    assert m.q.shape == m.shape + (shadow.finger(name).num_joints,), "q holds the finger's joints"
  # a list returns a dict (the same compiled program as index_map: it is also the determinism test)
  again = build_map(shadow, ["index"], key=jax.random.key(0), **small_settings)
  assert isinstance(again, dict) and list(again) == ["index"], "a list of names returns a dict"
  for name in ARRAYS:
    a, b = getattr(again["index"], name), getattr(index_map, name)
    assert a.dtype == b.dtype and np.array_equal(a, b), \
        f"two builds with the same key differ in '{name}': build_map must be deterministic"
  assert again["index"].r_max == index_map.r_max
  assert again["index"].metadata["key"] == index_map.metadata["key"]


def test_a_finger_map_does_not_depend_on_the_fingers_built_with_it(small_maps, index_map):
  """Each finger draws its candidates from its own stream: the index finger built alone and built
  with the whole hand (same key and settings) selects the same configuration in every voxel, on the
  same grid; the metrics agree to float32 rounding (the two programs fuse differently)."""
  both = small_maps["index"]
  assert both.shape == index_map.shape and np.array_equal(both.origin, index_map.origin)
  for name in ("reachable", "q", "counts"):
    np.testing.assert_array_equal(getattr(both, name), getattr(index_map, name), err_msg=name)
  for name in ("fi", "radius", "peak_forces", "jli", "ftm"):
    a, b = getattr(both, name), getattr(index_map, name)
    assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max(), name
  assert both.r_max == pytest.approx(index_map.r_max, rel=1e-5)


def test_merged_tendons_select_the_same_map_as_every_tendon(shadow, small_maps, small_settings):
  """The builder's metrics use the spec with parallel tendon columns merged (the same torque
  polytope: tests/metrics/test_merge_tendons.py); built with every tendon instead
  (``merge_tendons=False``), the thumb's and the index finger's maps select the same configuration
  in every voxel, and their metrics agree to float32 rounding."""
  full = build_map(shadow, ["thumb", "index"], key=jax.random.key(0), merge_tendons=False,
                   **small_settings)
  for name, m in full.items():
    merged = small_maps[name]
    assert merged.metadata["metric_tendons"][name] == shadow.finger(name).spec.num_tendons - 1
    assert m.metadata["metric_tendons"][name] == shadow.finger(name).spec.num_tendons
    for f in ("reachable", "q", "counts"):
      np.testing.assert_array_equal(getattr(merged, f), getattr(m, f), err_msg=(name, f))
    for f in ("fi", "radius", "peak_forces", "dmi", "ftm"):
      a, b = getattr(merged, f), getattr(m, f)
      assert np.abs(a - b).max() <= 1e-5 * np.abs(b).max(), (name, f)


def test_bad_arguments_raise_ftm_error(shadow):
  for kwargs, word in [(dict(finger="pinky"), "pinky"), (dict(finger=[]), "finger"),
                       (dict(finger="index", voxel_size=0.0), "voxel_size"),
                       (dict(finger="index", voxel_size=-0.002), "voxel_size"),
                       (dict(finger="index", method="newton"), "method"),
                       (dict(finger="index", candidates=0), "candidates"),
                       (dict(finger="index", candidates=-8), "candidates"),
                       (dict(finger="index", chunk_size=0), "chunk_size")]:
    with pytest.raises(FtmError, match=word):
      build_map(shadow, **kwargs)


def test_every_array_is_finite(small_maps, index_map, ik_map):
  for m in all_maps(small_maps, index_map, ik_map):
    for name in ARRAYS:
      a = np.asarray(getattr(m, name), np.float64)
      assert np.all(np.isfinite(a)), f"{m.finger} ({m.metadata['method']}): non-finite '{name}'"
    assert np.isfinite(m.r_max) and m.r_max > 0, f"{m.finger}: R_max must be a positive number"
    assert m.num_reachable > 1000, f"{m.finger}: only {m.num_reachable} reachable voxels at 4 mm"


def test_unreachable_voxels_are_zero_and_reachable_means_counted(small_maps, index_map, ik_map):
  for m in all_maps(small_maps, index_map, ik_map):
    assert m.reachable.dtype == bool
    np.testing.assert_array_equal(m.reachable, m.counts > 0,
                                  err_msg=f"{m.finger}: reachable must be exactly counts > 0")
    assert m.counts.min() >= 0
    off = ~m.reachable
    assert off.any(), f"{m.finger}: the grid has a margin, so some voxels must be unreachable"
    for name in METRICS:
      a = getattr(m, name)[off]
      assert np.all(a == 0), f"{m.finger}: unreachable voxels must hold 0 in '{name}', not {a.max()}"


def test_all_candidates_binned(small_maps, index_map):
  for m in [*small_maps.values(), index_map]:
    assert m.metadata["outside_grid"] == 0, f"{m.finger}: the grid must hold every candidate's tip"
    assert int(m.counts.sum()) == m.metadata["candidates"], \
        f"{m.finger}: every sampled candidate lands in exactly one voxel"


def test_dmi_is_normalised_radius(small_maps, index_map):
  for m in [*small_maps.values(), index_map]:
    r = m.reachable
    assert m.r_max == m.metadata["r_max_own"], "no reference given: R_max is the finger's own"
    np.testing.assert_allclose(m.dmi[r], m.radius[r] / m.r_max, rtol=2e-6, atol=0,
                               err_msg=f"{m.finger}: DMI must be R / R_max (eq. 20)")
    assert m.dmi.min() >= 0 and m.dmi.max() <= 1, f"{m.finger}: DMI outside [0, 1]"
    assert m.radius.max() <= m.r_max, "R_max is the largest R over all candidates"
    # R_max comes from every candidate, the stored radius from each voxel's best-FtM candidate,
    # so max DMI is 1 only if the largest-R candidate also wins its voxel. It comes close: the
    # largest-R poses sit in well-conditioned regions where FI and JLI are high too.
    assert m.dmi.max() > 0.95, f"{m.finger}: max DMI {m.dmi.max():.4f}, expected near 1"


def test_ftm_is_the_product(small_maps, index_map, ik_map):
  for m in all_maps(small_maps, index_map, ik_map):
    prod = (m.jli * m.dmi * m.fi).astype(m.ftm.dtype)
    assert np.array_equal(m.ftm, prod), \
        f"{m.finger}: FtM must equal JLI*DMI*FI (eq. 24) exactly, max diff {np.abs(m.ftm - prod).max()}"
    assert m.ftm.min() >= 0


def test_paper_index_figures(index_map):
  """The index finger's FI floor and FtM range land near the paper's (FI 38.17-89.32 N, FtM 0-62.67
  N; 2 mm voxels and many more candidates there). The FI maximum is far above 89 N here: the edge
  voxels hold only near-singular poses (docs/conventions.md)."""
  s = index_map.summary()
  assert 36.0 < s["fi"][0] < 42.0, f"lowest FI {s['fi'][0]:.2f} N, paper 38.17 N"
  assert s["fi"][1] > 89.32, "near-singular edge poses give FI above the paper's maximum"
  assert s["ftm"][0] < 1.0, f"FtM must fall to ~0 at the limits, min {s['ftm'][0]}"
  assert 40.0 < s["ftm"][1] < 75.0, f"highest FtM {s['ftm'][1]:.2f} N, paper 62.67 N"


# --- the oracle: stored configurations reproduce the stored metrics -------------------------------

def _check_voxels(m: FtmMap, spec, oracle, n: int, seed: int, kinematics: str = "mjx"):
  rng = np.random.default_rng(seed)
  idx = np.argwhere(m.reachable)
  pick = idx[rng.choice(len(idx), size=min(n, len(idx)), replace=False)]
  sel = tuple(pick.T)
  res = oracle(m.finger, m.q[sel], kinematics)
  where = f"{m.finger} ({m.metadata['method']}, oracle kinematics {kinematics})"
  np.testing.assert_allclose(res["fi"], m.fi[sel], rtol=1e-4, err_msg=f"{where}: FI of stored q")
  np.testing.assert_allclose(res["radius"], m.radius[sel], rtol=1e-4, atol=1e-3,
                             err_msg=f"{where}: R(P_acc) of stored q")
  np.testing.assert_allclose(res["jli"], m.jli[sel], rtol=1e-4, atol=1e-6,
                             err_msg=f"{where}: JLI of stored q")
  np.testing.assert_allclose(res["peak_forces"], m.peak_forces[sel], rtol=1e-4, atol=1e-3,
                             err_msg=f"{where}: peak forces of stored q")
  centre = m.origin + m.voxel_size * pick
  dist = np.max(np.abs(res["tip"] - centre), axis=-1)
  assert np.all(dist <= m.voxel_size / 2 + 1e-6), \
      f"{where}: stored q puts the tip {dist.max() * 1e3:.3f} mm from its voxel centre (half " \
      f"voxel {m.voxel_size * 500:.1f} mm)"
  q_min, q_max = np.asarray(spec.q_min), np.asarray(spec.q_max)
  assert np.all((m.q[sel] >= q_min) & (m.q[sel] <= q_max)), f"{where}: stored q outside the limits"


def test_stored_q_reproduces_metrics_index(shadow, small_maps, index_map, ik_map, oracle):
  spec = shadow.finger("index").spec
  _check_voxels(small_maps["index"], spec, oracle, 64, 1)
  _check_voxels(index_map, spec, oracle, 64, 2)
  _check_voxels(ik_map[0], spec, oracle, 64, 3)
  # more voxels, MuJoCo's C API for the kinematics
  _check_voxels(small_maps["index"], spec, oracle, 512, 5, "mujoco")
  _check_voxels(ik_map[0], spec, oracle, 512, 6, "mujoco")


def test_stored_q_reproduces_metrics_thumb(shadow, small_maps, oracle):
  """The thumb: 5 joints, C5 (an off-centre torque zonotope), D rotated to its FMV. Kinematics from
  MuJoCo's C API here (an implementation independent of the builder's MJX)."""
  _check_voxels(small_maps["thumb"], shadow.finger("thumb").spec, oracle, 256, 4, "mujoco")


def test_sample_map_is_the_best_of_every_candidate(shadow, index_map, oracle, small_settings):
  """Re-derive index_map from scratch: regenerate its 2^15 quasi-random configurations (R_d sequence
  in the finger's own stream: key 0 split as build_map does, folded with the CRC-32 of the finger's
  name), evaluate each with the oracle (MuJoCo C kinematics, float64, then
  the metrics in float32), bin the tips, and take the best
  JLI*R*FI per voxel. Counts, R_max (eq. 20: the largest R over all candidates) and the winners must
  match the compiled builder's."""
  spec = shadow.finger("index").spec
  n = small_settings["candidates"]
  _, k_run = jax.random.split(jax.random.key(0))
  k_index = jax.random.fold_in(k_run, zlib.crc32(b"index"))
  u = sampling.rd_points(k_index, 0, n, spec.num_joints, jnp.float32)
  q = np.asarray(sampling.configurations(u, spec.q_min, spec.q_max))
  res = oracle("index", q, "mujoco")
  vox, inside = index_map.voxel_of(res["tip"])
  assert inside.all(), "every candidate's tip lies in the grid"
  flat = np.ravel_multi_index(tuple(vox.T), index_map.shape)
  counts = np.bincount(flat, minlength=int(np.prod(index_map.shape))).reshape(index_map.shape)
  moved = int(np.abs(counts - index_map.counts).sum())
  assert moved <= 4, f"{moved} candidates binned differently from the oracle (float rounding at a " \
                     "voxel face may move one or two)"
  np.testing.assert_allclose(index_map.r_max, res["radius"].max(), rtol=1e-5,
                             err_msg="R_max must be the largest R over all candidates (eq. 20)")
  s = res["fi"].astype(np.float64) * res["radius"] * res["jli"]
  best = np.full(int(np.prod(index_map.shape)), -1.0)
  np.maximum.at(best, flat, s)
  stored = score(index_map).reshape(-1).astype(np.float64)
  reach = index_map.reachable.reshape(-1)
  ok = np.isclose(stored[reach], best[reach], rtol=1e-4, atol=1e-3)
  assert ok.mean() > 0.999, f"{np.count_nonzero(~ok)} of {ok.size} voxels do not keep the best " \
                            "candidate's score"


# --- monotonicity in the candidate set ------------------------------------------------------------

def test_more_candidates_never_lower_ftm_on_one_scale(index_map, big_maps):
  big, _ = big_maps
  assert big.r_max == index_map.r_max, "r_max={...} sets the normalisation"
  assert big.metadata["r_max_own"] >= index_map.r_max, "a superset's largest R cannot be smaller"
  assert np.all(big.counts >= index_map.counts), "the larger set contains the smaller"
  assert np.all(big.reachable >= index_map.reachable), "a reachable voxel stays reachable"
  assert big.num_reachable > index_map.num_reachable, "2x candidates reach new edge voxels"
  drop = index_map.ftm - big.ftm
  assert drop.max() <= 1e-5 * index_map.ftm.max(), \
      f"a voxel's FtM fell by {drop.max():.3g} N with more candidates on the same R_max"
  gain = big.ftm > index_map.ftm * (1 + 1e-6)
  assert gain[index_map.reachable].mean() > 0.2, "more candidates improve many voxels"


def test_plain_rebuild_renormalises_but_score_never_decreases(index_map, big_maps):
  """Without r_max, the larger build divides by its own R_max, which can only grow, so its FtM can
  fall; the unnormalised JLI*R*FI of each voxel never decreases."""
  ref, own = big_maps
  assert own.r_max == own.metadata["r_max_own"] == ref.metadata["r_max_own"]
  assert own.r_max >= index_map.r_max
  for name in ("q", "fi", "radius", "jli", "counts"):
    assert np.array_equal(getattr(own, name), getattr(ref, name)), \
        f"the normalisation must not change which candidate a voxel keeps ('{name}')"
  drop = score(index_map) - score(own)
  assert drop.max() <= 1e-5 * score(index_map).max(), "JLI*R*FI of a voxel fell"
  np.testing.assert_allclose(own.ftm, ref.ftm * (index_map.r_max / own.r_max), rtol=1e-5,
                             atol=1e-6, err_msg="plain FtM = FtM on the reference scale * "
                                                "R_ref / R_max_own")


def test_different_key_gives_a_different_map(shadow, index_map, index_grid, small_settings):
  other = build_map(shadow, "index", key=jax.random.key(1), grids={"index": index_grid},
                    **small_settings)
  both = other.reachable & index_map.reachable
  assert not np.array_equal(other.q[both], index_map.q[both]), "another key, other candidates"
  assert np.mean(np.any(other.q[both] != index_map.q[both], axis=-1)) > 0.9, \
      "another shift of the R_d sequence changes nearly every voxel's best pose"
  # ... but it samples the same workspace: statistics agree
  assert abs(other.num_reachable - index_map.num_reachable) < 0.03 * index_map.num_reachable
  np.testing.assert_allclose(other.r_max, index_map.r_max, rtol=0.02)
  np.testing.assert_allclose(other.ftm.max(), index_map.ftm.max(), rtol=0.15)


def test_a_padded_chunk_gives_the_map_of_an_unpadded_one(shadow, index_grid):
  """A chunk of 1024 is computed 1040 wide (linalg.unaliased: its rows would be 4 KiB apart), the
  16 extra candidates dead; chunks of 1000 are not padded. The same 5000 candidates (the first of
  the R_d stream) so give the same counts, R_max and winners, and the metrics to float32 rounding
  (the two programs round differently)."""
  kw = dict(voxel_size=0.004, candidates=5000, key=jax.random.key(2), grids={"index": index_grid},
            prune=False)
  a = build_map(shadow, "index", chunk_size=1024, **kw)
  b = build_map(shadow, "index", chunk_size=1000, **kw)
  np.testing.assert_array_equal(a.counts, b.counts)
  assert a.counts.sum() + a.metadata["outside_grid"] == 5000
  np.testing.assert_array_equal(a.reachable, b.reachable)
  np.testing.assert_array_equal(a.q, b.q)
  np.testing.assert_allclose(a.r_max, b.r_max, rtol=1e-5)
  for f in ("fi", "radius", "jli", "ftm"):
    np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-4, atol=1e-6, err_msg=f)
  assert a.metadata["evaluated_in_full"] == 5 * 1024 and b.metadata["evaluated_in_full"] == 5000


# --- the ik method --------------------------------------------------------------------------------

def _dilate(mask):
  out = mask.copy()
  for ax in range(3):
    for s in (-1, 1):
      sl_dst = [slice(None)] * 3
      sl_src = [slice(None)] * 3
      sl_dst[ax] = slice(1, None) if s == 1 else slice(None, -1)
      sl_src[ax] = slice(None, -1) if s == 1 else slice(1, None)
      out[tuple(sl_dst)] |= mask[tuple(sl_src)]
  return out


def test_ik_agrees_with_sample(index_map, ik_map):
  """``ik`` (4 seeds, 20 DLS iterations per voxel) against ``sample`` (2^15 candidates, ~8.5 per
  reachable voxel) on one grid and one R_max.

  Invariants: an ik candidate is kept only if it ends in its target voxel, and targets are the
  pre-pass's reachable voxels and their 6 face neighbours, so ik reaches nothing beyond that
  dilation; each voxel's metrics come from its stored pose (checked by the oracle test). The values
  agree statistically, not voxel by voxel: FI depends mostly on the tip position (close), FtM on the
  pose within the nullspace (4 random seeds versus ~8.5 samples per voxel: ik is lower on average).
  """
  (m, pre), s = ik_map, index_map
  assert m.metadata["method"] == "ik" and m.metadata["candidates"] == IK["candidates"]
  assert m.r_max == s.r_max
  assert np.all(m.counts <= IK["candidates"]), "at most one converged candidate per seed"
  targets = _dilate(pre.reachable)
  assert not np.any(m.reachable & ~targets), \
      "ik reached a voxel that is not a target (pre-pass voxels and their face neighbours)"
  assert m.metadata["evaluated"] == IK["candidates"] * int(targets.sum()), \
      "ik evaluates candidates x targets seeds"
  both = m.reachable & s.reachable
  cover = both.sum() / s.num_reachable
  assert cover > 0.95, f"ik converged in only {cover:.1%} of the voxels sample reaches"
  assert m.num_reachable > s.num_reachable, "ik reaches edge voxels the samples missed"
  fi_rel = np.abs(m.fi[both] - s.fi[both]) / s.fi[both]
  assert np.median(fi_rel) < 0.05, f"median relative FI difference {np.median(fi_rel):.3f}"
  a, b = s.ftm[both], m.ftm[both]
  rel = np.abs(a - b) / np.maximum(np.maximum(a, b), 1e-9)
  assert np.median(rel) < 0.6, f"median relative FtM difference {np.median(rel):.3f}"
  assert 0.85 * a.max() <= b.max() <= 1.15 * a.max(), \
      f"best FtM: ik {b.max():.2f} N, sample {a.max():.2f} N"
  np.testing.assert_allclose(m.metadata["r_max_own"], s.r_max, rtol=0.02,
                             err_msg="the largest R among converged ik poses ~ the samples'")
  print(f"\nik vs sample (index, 4 mm): sample {s.num_reachable} voxels, ik {m.num_reachable}, "
        f"both {both.sum()} ({cover:.1%} of sample's); median rel FI diff {np.median(fi_rel):.4f}; "
        f"median rel FtM diff {np.median(rel):.3f} (75th pct {np.percentile(rel, 75):.3f}); "
        f"ik >= sample in {np.mean(b >= a):.1%} of voxels; median FtM ratio ik/sample "
        f"{np.median(b / np.maximum(a, 1e-9)):.3f}; best FtM ik {b.max():.2f} N, sample "
        f"{a.max():.2f} N; R_max own ik {m.metadata['r_max_own']:.2f}, sample {s.r_max:.2f}")


# --- the per-voxel fold, on synthetic candidates --------------------------------------------------

def test_update_state_keeps_the_best_and_is_monotone():
  grid = Grid(origin=np.zeros(3), voxel_size=1.0, shape=(2, 1, 1))
  rng = np.random.default_rng(0)

  def chunk(n):
    flat = rng.integers(0, 2, n)
    valid = rng.random(n) < 0.8
    q = rng.random((n, 2)).astype(np.float32)
    a = Assessment(peak_forces=rng.random((n, 3)).astype(np.float32), hit=np.ones((n, 3), bool),
                   fi=rng.random(n).astype(np.float32), radius=rng.random(n).astype(np.float32),
                   jli=rng.random(n).astype(np.float32))
    return flat, valid, q, a

  fold = jax.jit(update_state)
  st = init_state(grid.size, 2, 3, jnp.float32)
  chunks = [chunk(16) for _ in range(4)]
  prev = np.asarray(st.score)
  for c in chunks:
    st = fold(st, *map(jnp.asarray, c[:3]), Assessment(*map(jnp.asarray, c[3])))
    cur = np.asarray(st.score)
    assert np.all(cur >= prev), "folding in more candidates lowered a voxel's score"
    prev = cur
  flat = np.concatenate([c[0] for c in chunks])
  valid = np.concatenate([c[1] for c in chunks])
  q = np.concatenate([c[2] for c in chunks])
  fi, radius, jli = (np.concatenate([getattr(c[3], k) for c in chunks]) for k in ("fi", "radius",
                                                                                   "jli"))
  s = jli * radius * fi
  for v in range(2):
    sel = valid & (flat == v)
    assert int(st.counts[v]) == sel.sum(), "counts = valid candidates in the voxel"
    i = np.flatnonzero(sel)[np.argmax(s[sel])]
    np.testing.assert_allclose(float(st.score[v]), s[i], rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(st.q[v]), q[i], err_msg="q of the best candidate")
    np.testing.assert_array_equal(float(st.fi[v]), fi[i])
