"""The persistent compilation cache (ftm_jax.compile_cache): where it goes, how it is turned off,
that a second process loads a program the first one compiled instead of compiling it again, and
that ``ftm-jax map`` with its default progress writes its map program there (JAX leaves out
programs with a ``jax.debug.callback``, which the chunk progress bar is)."""

import json
import os
import subprocess
import sys
from pathlib import Path

from ftm_jax import compile_cache

ROOT = Path(__file__).resolve().parents[1]

# One small program (written whatever its compile time), then JAX's own cache-hit event.
_SCRIPT = r"""
import json, sys, time
from ftm_jax import compile_cache
where = compile_cache.enable(sys.argv[1])
import jax, jax.numpy as jnp
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # this small program too
from jax._src import monitoring
hits = []
monitoring.register_event_listener(lambda name, **kw: hits.append(name))
def f(x):
  for i in range(400):
    x = jnp.sin(x) * 1.0001 + jnp.cos(x * i)
  return x
t = time.perf_counter()
jax.jit(f).lower(jnp.ones(8)).compile()
print(json.dumps({"dir": str(where), "seconds": time.perf_counter() - t,
                  "hit": "/jax/compilation_cache/cache_hits" in hits}))
"""


def _run(cache_dir):
  env = dict(os.environ)
  env.pop(compile_cache.ENV, None)
  out = subprocess.run([sys.executable, "-c", _SCRIPT, str(cache_dir)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300, check=True)
  return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_the_compiled_program(tmp_path):
  cache = tmp_path / "xla"
  first = _run(cache)
  assert first["dir"] == str(cache) and not first["hit"]
  assert any(cache.iterdir()), "nothing was written to the cache"
  second = _run(cache)
  assert second["hit"], "the second process compiled again"
  print(f"compile {first['seconds']:.2f} s, from the cache {second['seconds']:.2f} s")


def test_the_environment_picks_or_turns_off_the_directory(monkeypatch, tmp_path):
  for off in ("off", "0", "None", "false"):
    monkeypatch.setenv(compile_cache.ENV, off)
    assert compile_cache.default_dir() is None and compile_cache.enable() is None
  monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "c"))
  assert compile_cache.default_dir() == tmp_path / "c"
  monkeypatch.delenv(compile_cache.ENV)
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
  assert compile_cache.default_dir() == tmp_path / "xdg" / "ftm_jax" / "xla"


def test_an_unusable_directory_leaves_the_cache_off(tmp_path):
  blocker = tmp_path / "file"
  blocker.write_text("not a directory")
  assert compile_cache.enable(blocker / "xla") is None


def test_the_cli_map_program_goes_into_the_cache(tmp_path):
  cache = tmp_path / "xla"
  env = dict(os.environ, **{compile_cache.ENV: str(cache)})
  args = [sys.executable, "-m", "ftm_jax.cli", "map", "--finger", "index", "--voxel-size", "0.006",
          "--candidates", "2048", "--no-plot", "--out", str(tmp_path / "m")]
  res = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
  assert res.returncode == 0, res.stderr[-3000:]
  names = sorted(p.name.split("-")[0] for p in cache.iterdir())
  assert "jit_run" in names, names  # the map program, not only the grid-sizing one
  assert "  building" in res.stderr and "chunks" not in res.stderr  # the elapsed time was shown
  assert compile_cache.active() is False  # this test process never turned it on
