"""Fixtures for the map tests.

Every distinct ``build_map`` configuration compiles its own XLA program (15-60 s on a 2-core CPU), so
the map tests share a handful of builds:

* ``small_maps`` (tests/conftest.py): the whole hand at the SMALL_MAP settings.
* ``index_map``: the index finger alone at the SMALL_MAP settings, grid sized by the builder. The same
  call is what ``ftm-jax map --finger index --voxel-size 0.004 --candidates 32768 --chunk-size 8192``
  makes, and it is also the quasi-random pre-pass of the ``ik`` build (same grid, candidates, chunk),
  so one compiled program serves all three.

``oracle`` evaluates configurations the slow, independent way: ``finger_kinematics`` + ``assess``
(one configuration at a time, vmapped), not the builder's fused trailing-batch pipeline.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest


def _root_small_map():
  # tests/conftest.py is itself imported as "conftest"; load it by path to read SMALL_MAP
  path = Path(__file__).resolve().parents[1] / "conftest.py"
  spec = importlib.util.spec_from_file_location("_ftm_root_conftest", path)
  mod = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(mod)
  return dict(mod.SMALL_MAP)


SMALL_MAP = _root_small_map()

ORACLE_BATCH = 4096


@pytest.fixture(scope="session")
def index_map(shadow):
  """The index finger's map at the SMALL_MAP settings, key 0 (its own grid)."""
  from ftm_jax.maps import build_map
  return build_map(shadow, "index", key=jax.random.key(0), **SMALL_MAP)


@pytest.fixture(scope="session")
def index_grid(index_map):
  from ftm_jax.maps import Grid
  return Grid(origin=np.asarray(index_map.origin), voxel_size=index_map.voxel_size,
              shape=index_map.shape)


def _pad_batches(fn, arrays):
  """Run ``fn`` on (N, ...) arrays in padded batches of ORACLE_BATCH (one compile per function)."""
  n = len(arrays[0])
  outs = []
  for s in range(0, n, ORACLE_BATCH):
    part = [a[s:s + ORACLE_BATCH] for a in arrays]
    k = len(part[0])
    pad = [np.concatenate([p, np.repeat(p[:1], ORACLE_BATCH - k, axis=0)]) for p in part]
    res = fn(*map(jnp.asarray, pad))
    outs.append({key: np.asarray(v)[:k] for key, v in res.items()})
  return {key: np.concatenate([o[key] for o in outs]) for key in outs[0]}


@pytest.fixture(scope="session")
def oracle(shadow):
  """``oracle(finger, q (N, m), kinematics="mjx"|"mujoco") -> dict`` of tip, fi, radius, jli,
  peak_forces (numpy), one configuration at a time: ``metrics.assess`` (vmapped, jitted once per
  finger) on the kinematics of ``finger_kinematics`` (MJX, called per configuration: its compiled
  program is cached on the hand) or of MuJoCo's C API (``mj_kinematics``, ``mj_comPos``, ``mj_crb``,
  ``mj_fullM``, ``mj_jac``: :func:`benchmarks.baselines.mujoco_fingertips`, the loop that the
  kinematics benchmark times), an implementation independent of MJX, fast enough for every
  candidate of a map."""
  from benchmarks.baselines import mujoco_fingertips
  from ftm_jax.hand.kinematics import finger_kinematics
  from ftm_jax.metrics import assess

  fns = {}

  def mjx_kinematics(finger, qs):
    ks = [finger_kinematics(shadow, finger, jnp.asarray(q)) for q in qs]
    return tuple(np.stack([np.asarray(getattr(k, f)) for k in ks]) for f in ("tip", "jac", "mass"))

  def mujoco_kinematics(finger, qs):
    kin = mujoco_fingertips(shadow, {finger: qs})[finger]
    return kin["tip"], kin["jac"], kin["mass"]

  def run(finger, q, kinematics="mjx"):
    q = np.asarray(q, np.float32)
    if finger not in fns:
      spec = shadow.finger(finger).spec
      fns[finger] = jax.jit(jax.vmap(lambda j, m, q: assess(spec, j, m, q)._asdict()))
    kin = mjx_kinematics if kinematics == "mjx" else mujoco_kinematics
    tip, jac, mass = kin(finger, q if kinematics == "mjx" else q.astype(np.float64))
    out = _pad_batches(fns[finger], [jac.astype(np.float32), mass.astype(np.float32), q])
    return dict(tip=np.asarray(tip), **out)

  return run


@pytest.fixture(scope="session")
def small_settings():
  """tests/conftest.py's SMALL_MAP (voxel_size, candidates, chunk_size)."""
  return dict(SMALL_MAP)
