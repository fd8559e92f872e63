"""Import ``mujoco.mjx`` once, quietly.

mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is absent; that
line is noise for ftm_jax users (which never use Warp), so the import runs with stdout captured.
"""

from __future__ import annotations

import contextlib
import functools
import io


@functools.cache
def mjx():
  """The ``mujoco.mjx`` module."""
  with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx as module
  return module
