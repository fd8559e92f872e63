"""build_map over several devices equals the one-device map (issue: maps sharded across GPUs).

Runs in a subprocess with four host CPU devices (``--xla_force_host_platform_device_count=4`` must be
set before JAX starts). The per-voxel selection (which candidate wins) must be identical; values of
the winner agree bitwise where XLA compiles the same arithmetic, and otherwise to 1e-6 of the field's
largest value (the sharded program is compiled separately and XLA may contract multiply-adds
differently; seen: R(P_acc) differs by ~2e-7 of R_max in float32).
"""

import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import numpy as np, jax
    from ftm_jax.hand.model import load_hand
    from ftm_jax.maps import build_map
    assert len(jax.devices()) == 4, jax.devices()
    hand = load_hand("shadow")
    kw = dict(voxel_size=0.004, candidates=3 * 4096 + 123, chunk_size=2048, key=jax.random.key(7))
    one = build_map(hand, ["index"], **kw)
    four = build_map(hand, ["index"], devices=jax.devices(), **kw)
    for name in one:
        a, b = one[name], four[name]
        for f in ("reachable", "counts", "q", "jli", "fi", "peak_forces"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (name, f)
        for f in ("radius", "dmi", "ftm"):
            x, y = getattr(a, f), getattr(b, f)
            assert np.abs(x - y).max() <= 1e-6 * np.abs(x).max(), (name, f, np.abs(x - y).max())
        assert abs(a.r_max - b.r_max) <= 1e-6 * a.r_max
        assert a.metadata["outside_grid"] == b.metadata["outside_grid"]
        assert a.num_reachable > 100
    print("OK")
""")


def test_four_host_devices_give_the_one_device_map():
  env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
             JAX_PLATFORMS="cpu")
  res = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env,
                       timeout=600)
  assert res.returncode == 0 and "OK" in res.stdout, res.stdout[-2000:] + res.stderr[-4000:]
