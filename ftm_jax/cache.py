"""The one cache of compiled programs, keyed by hashable static descriptions.

Every jit-compiled program ftm_jax builds (kinematics, map, pose, refinement, design score, LP
checks) is kept here, under a key made only of hashable static values: a finger chain
(:class:`ftm_jax.hand.chain.FingerChain`), grid shapes, settings, the dtype, and the abstract
signature (tree structure, shapes, dtypes) of the arguments it was compiled for. Never an object id,
and nothing is written into the objects a user holds: two hands with the same chains share their
programs, and a program compiled for one model structure is never handed arguments of another.

The cache is bounded (least recently used programs are dropped) and can be cleared.

References:
  JAX, "Ahead-of-time lowering and compilation" (``jax.jit(f).lower(...).compile()``).
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Callable, Hashable

import jax


def signature(args) -> Hashable:
  """The abstract signature of a pytree of arguments: its structure and each leaf's shape, dtype, weak
  type and (when spread over several devices) sharding: what decides whether a compiled program
  accepts it."""
  leaves, treedef = jax.tree_util.tree_flatten(args)
  spec = []
  for x in leaves:
    a = jax.typeof(x)
    placed = None  # arrays spread over several devices compile to a program of their own
    if isinstance(x, jax.Array) and len(x.sharding.device_set) > 1:
      placed = str(x.sharding)
    spec.append((tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False)), placed))
  return treedef, tuple(spec)


class ProgramCache:
  """A bounded, keyed store of compiled programs (least recently used ones are dropped).

  Attributes:
    maxsize: most entries kept.
    hits: lookups answered from the cache.
    misses: lookups that built a program.
  """

  def __init__(self, maxsize: int = 256):
    self.maxsize = int(maxsize)
    self._entries: collections.OrderedDict = collections.OrderedDict()
    self._lock = threading.Lock()
    self.hits = 0
    self.misses = 0

  def get(self, key: Hashable, build: Callable[[], Any]):
    """The entry under ``key``, built by ``build()`` on a miss."""
    with self._lock:
      if key in self._entries:
        self._entries.move_to_end(key)
        self.hits += 1
        return self._entries[key]
    value = build()
    with self._lock:
      self.misses += 1
      self._entries[key] = value
      while len(self._entries) > self.maxsize:
        self._entries.popitem(last=False)
    return value

  def compiled(self, key: Hashable, fn: Callable, args: tuple):
    """``jax.jit(fn)`` lowered and compiled for ``args`` (ahead of time), cached under ``key`` and
    the arguments' :func:`signature`.

    Returns:
      ``(compiled, seconds)``: the executable (call it with arguments like ``args``) and the time
      spent compiling it now (0.0 on a hit).
    """
    full = (key, signature(args))
    spent = []

    def build():
      t0 = time.perf_counter()
      out = jax.jit(fn).lower(*args).compile()
      spent.append(time.perf_counter() - t0)
      return out
    out = self.get(full, build)
    return out, (spent[0] if spent else 0.0)

  def clear(self) -> None:
    with self._lock:
      self._entries.clear()
      self.hits = self.misses = 0

  def __len__(self) -> int:
    return len(self._entries)

  def __contains__(self, key) -> bool:
    return key in self._entries


#: The process's program cache.
PROGRAMS = ProgramCache()


def program(key: Hashable, build: Callable[[], Any]):
  """``PROGRAMS.get(key, build)``: the program under ``key``, built on first use."""
  return PROGRAMS.get(key, build)


def compiled(key: Hashable, fn: Callable, args: tuple):
  """``PROGRAMS.compiled(key, fn, args)``: see :meth:`ProgramCache.compiled`."""
  return PROGRAMS.compiled(key, fn, args)
