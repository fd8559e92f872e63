"""Fixtures for the hand tests; the helpers they use are in hand_testlib.py.

``shadow_hand`` is session-scoped so that its jit-compiled MJX functions (cached on the Hand) are
built once for all test modules. ``results`` starts the subprocesses that compute the batched ftm_jax
side (float32 and float64) at its first use.
"""

from __future__ import annotations

import numpy as np
import pytest

from hand_testlib import (DTYPES, FINGERS, Results, Worker, batch_configs, load,
                          mujoco_oracle)


@pytest.fixture(scope="session")
def shadow_hand():
  return load("shadow")


@pytest.fixture(scope="session")
def results(tmp_path_factory):
  """``results(which, dtype) -> Results``, computed once per (hand, float type) per session.

  The ftm_jax side runs in two subprocesses (float32, float64), started when this fixture is first
  used; ``results.reference(which, dtype)`` gives the configurations and the C API oracle without
  waiting for them.
  """
  workers = {dt: Worker(dt, tmp_path_factory.mktemp(dt)) for dt in DTYPES}
  refs, cache = {}, {}

  def reference(which: str, dtype: str) -> Results:
    if (which, dtype) not in refs:
      hand = load(which)  # numpy / C API only
      q = batch_configs(hand, dtype)
      refs[which, dtype] = Results(hand, q, None, mujoco_oracle(hand, q))
    return refs[which, dtype]

  def get(which: str, dtype: str) -> Results:
    if (which, dtype) not in cache:
      r = reference(which, dtype)
      q, ftm = workers[dtype].get(which)
      for f in FINGERS:
        np.testing.assert_array_equal(q[f], r.q[f])
      cache[which, dtype] = Results(r.hand, r.q, ftm, r.ref)
    return cache[which, dtype]

  get.reference = reference
  yield get
  for w in workers.values():
    w.close()
