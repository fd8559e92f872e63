"""JAX's persistent compilation cache for ftm_jax's programs: compile once, reuse in later processes.

The map, pose, grasp and design programs take long to compile, and every new process (each CLI call)
would compile them again. With the cache on, XLA's compiled executables are
written to a directory and a later process with the same program, JAX version and device loads them
instead of compiling.

The CLI turns it on for every command (:func:`enable`). JAX does not write a program that calls back
into Python (``jax.debug.callback``), so with the cache on the CLI's map progress shows the elapsed
time from a host thread rather than chunks counted from inside the program
(:func:`ftm_jax.io.report.progress_for`). Library users call
``ftm_jax.compile_cache.enable()`` once (or set JAX's own ``jax_compilation_cache_dir``).

Where: ``$FTM_JAX_COMPILE_CACHE`` if set, else ``$XDG_CACHE_HOME/ftm_jax/xla``, else
``~/.cache/ftm_jax/xla``. ``FTM_JAX_COMPILE_CACHE=off`` (or ``0``, ``none``) turns it off.
Entries are keyed by JAX on the program, the compile options, the JAX/jaxlib version and the device,
so a stale entry is never used for a different program; deleting the directory is always safe.

References:
  JAX documentation, "Persistent compilation cache".
"""

from __future__ import annotations

import os
from pathlib import Path

import jax

#: Environment variable: the cache directory, or off / 0 / none to disable it.
ENV = "FTM_JAX_COMPILE_CACHE"
_OFF = ("off", "0", "none", "false", "no")
#: Programs that compile faster than this are not written (s).
MIN_COMPILE_SECONDS = 0.5


def default_dir() -> Path | None:
  """The cache directory the environment asks for, or None when it turns the cache off."""
  value = os.environ.get(ENV)
  if value is not None:
    return None if value.strip().lower() in _OFF else Path(value).expanduser()
  base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
  return Path(base) / "ftm_jax" / "xla"


def enable(path: str | os.PathLike | None = None) -> Path | None:
  """Turn JAX's persistent compilation cache on.

  Args:
    path: the cache directory (created when missing); default :func:`default_dir`.

  Returns:
    The directory in use, or None when the environment turns the cache off or the directory
    cannot be created (then JAX compiles as usual; nothing fails because of the cache).
  """
  target = Path(path).expanduser() if path is not None else default_dir()
  if target is None:
    return None
  try:
    target.mkdir(parents=True, exist_ok=True)
  except OSError:
    return None
  jax.config.update("jax_compilation_cache_dir", str(target))
  jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
  return target


def active() -> bool:
  """Whether JAX's persistent compilation cache has a directory in this process (:func:`enable`,
  or JAX's own ``jax_compilation_cache_dir``)."""
  return bool(jax.config.jax_compilation_cache_dir)
