"""The shared checks of the command line (ftm_jax.cli.common): the reach ball that bounds a finger's
grid, the voxel-size and chunk bounds, seeds of any size, the number and path types."""

from __future__ import annotations

import argparse

import jax
import numpy as np
import pytest

from ftm_jax.cli import common
from ftm_jax.errors import FtmError
from ftm_jax.hand.mujoco_c import mujoco_kinematics
from ftm_jax.maps.grid import make_grid


@pytest.fixture(scope="module")
def hand():
  from ftm_jax.hand.model import load_hand
  return load_hand("shadow")


@pytest.mark.parametrize("finger", ["thumb", "index", "little"])
def test_reach_ball_holds_every_fingertip(hand, finger):
  """Tips of random configurations within the limits (and the limits' corners) lie in the ball, and
  the ball is not loose beyond reason (the farthest tip reaches most of its radius)."""
  centre, radius = common.reach(hand, finger)
  f = hand.finger(finger)
  rng = np.random.default_rng(0)
  qs = rng.uniform(f.q_min, f.q_max, (400, f.num_joints))
  corners = np.array(np.meshgrid(*zip(f.q_min, f.q_max), indexing="ij")).reshape(f.num_joints, -1).T
  far = 0.0
  for q in np.concatenate([qs, corners]):
    tip = mujoco_kinematics(hand, {finger: q})[finger][0]
    d = float(np.linalg.norm(tip - centre))
    assert d <= radius * (1 + 1e-9), (q, d, radius)
    far = max(far, d)
  assert far > 0.8 * radius, (far, radius)
  # so make_grid over the ball covers the grid of any tip box the builder can see
  lo, hi = centre - radius, centre + radius
  g = make_grid(lo, hi, 0.004)
  assert g.size >= make_grid(lo + 0.01, hi - 0.01, 0.004).size


def test_voxel_size_bounds(hand):
  common.check_voxel_size(hand, ["index"], 0.002)
  with pytest.raises(FtmError, match="int32 voxel indices") as e:
    common.check_voxel_size(hand, ["index"], 1e-4)
  assert e.value.field == "--voxel-size"
  with pytest.raises(FtmError, match="wider than the whole workspace"):
    common.check_voxel_size(hand, ["index"], 1.0)


def test_voxel_size_against_memory(hand, monkeypatch):
  """Below the int32 bound, the map's arrays must fit in this machine's memory."""
  monkeypatch.setattr(common, "physical_memory", lambda: 1 << 30)
  common.check_voxel_size(hand, ["index"], 0.002)
  with pytest.raises(FtmError, match="more than this machine's 1 GiB"):
    common.check_voxel_size(hand, ["index"], 0.0004)


def test_chunk_bounds(hand):
  common.check_chunk(hand, ["index"], 1 << 20, 1 << 14, "sample", 1 << 20)
  common.check_chunk(hand, ["index"], (1 << 32) - 1, 1 << 14, "sample", 1 << 20)  # 2^32 exactly
  with pytest.raises(FtmError, match="beyond the 2\\^32"):
    common.check_chunk(hand, ["index"], (1 << 32) - 1, 3 << 20, "sample", 1 << 20)
  with pytest.raises(FtmError, match="GiB"):
    common.check_chunk(hand, list(hand.fingers), None, common.INT32_MAX, "ik", 1 << 20)


def test_seed_key_any_integer():
  """0 .. 2^32-1: jax.random.key(seed) itself (earlier maps keep their keys); any other integer a
  key of its own (jax.random.key alone maps 2^32 to the key of 0, and fails beyond 64 bits)."""
  data = lambda k: tuple(np.asarray(jax.random.key_data(k)).tolist())
  for s in (0, 1, 12345, (1 << 32) - 1):
    assert data(common.seed_key(s)) == data(jax.random.key(s))
  seeds = [0, 1, (1 << 32) - 1, 1 << 32, (1 << 32) + 1, -1, -(1 << 32), 1 << 64, -(1 << 64),
           10 ** 30, -(10 ** 30), (1 << 96) + 5]
  keys = {data(common.seed_key(s)) for s in seeds}
  assert len(keys) == len(seeds)
  assert data(common.seed_key(10 ** 30)) == data(common.seed_key(10 ** 30)), "deterministic"


@pytest.mark.parametrize("text, value", [("7", 7), ("1e6", 1_000_000), ("1_000", 1000), ("-0", 0)])
def test_whole_accepts(text, value):
  assert common.Whole(0)(text) == value


@pytest.mark.parametrize("text", ["1.5", "nan", "inf", "-1", "1e30", "seven", ""])
def test_whole_refuses(text):
  with pytest.raises(argparse.ArgumentTypeError):
    common.Whole(0, 100)(text)


@pytest.mark.parametrize("text", ["0", "-1e-3", "nan", "-inf", "inf", "1e39", "x"])
def test_length_refuses(text):
  with pytest.raises(argparse.ArgumentTypeError):
    common.LENGTH(text)
