"""Plain-text reports: the per-finger summary table and terminal progress (a chunk bar, or the
elapsed time)."""

from __future__ import annotations

import contextlib
import sys
import threading
import time


def summary_table(rows: list[dict]) -> str:
  """Format :meth:`FtmMap.summary` rows as an aligned text table: per finger the reachable voxels,
  the candidates, their median per reachable voxel, the share of a fresh sample's voxels the map
  misses (:mod:`ftm_jax.maps.coverage`), the metrics' ranges and the time."""
  head = ["finger", "voxels", "candidates", "per voxel", "missed", "FI (N)", "DMI", "JLI",
          "FtM (N)", "time (s)"]
  lines = []
  for r in rows:
    rng = lambda k, f: f"{r[k][0]:{f}} - {r[k][1]:{f}}"
    per = r.get("candidates_per_voxel")
    missed = r.get("missed_voxels")
    lines.append([r["finger"], str(r["voxels"]), str(r["candidates"]),
                  "-" if per is None else f"{per:g}",
                  "-" if missed is None else f"{100 * missed:.1f} %", rng("fi", ".2f"),
                  rng("dmi", ".3f"), rng("jli", ".3f"), rng("ftm", ".2f"), f"{r['seconds']:.2f}"])
  widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(head)]
  fmt = lambda cells: "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in
                                enumerate(zip(cells, widths)))
  return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(line) for line in lines])


class ProgressBar:
  """A text progress bar on stderr, usable as ``build_map(progress=...)`` callback."""

  def __init__(self, label: str = "", width: int = 30, stream=None):
    self.label = label
    self.width = width
    self.stream = stream or sys.stderr
    self.start = time.perf_counter()
    self.enabled = True

  def __call__(self, done, total):
    done, total = int(done), int(total)
    frac = done / max(total, 1)
    bar = "#" * int(round(frac * self.width))
    elapsed = time.perf_counter() - self.start
    self.stream.write(f"\r{self.label} [{bar:<{self.width}}] {done}/{total} chunks "
                      f"{elapsed:6.1f} s")
    if done >= total:
      self.stream.write("\n")
    self.stream.flush()


@contextlib.contextmanager
def elapsed_time(label: str = "", interval: float = 0.5, stream=None):
  """Show ``label`` and the seconds elapsed on one stderr line, refreshed every ``interval`` s by a
  host thread, while the ``with`` block runs (a final line on exit).

  The progress for a compiled call that carries no callback of its own (one with a
  ``jax.debug.callback`` is not written to JAX's persistent compilation cache): it counts the
  compile and the run together.
  """
  stream = stream or sys.stderr
  start, stop = time.perf_counter(), threading.Event()

  def show():
    stream.write(f"\r{label} {time.perf_counter() - start:6.1f} s")
    stream.flush()

  def tick():
    while not stop.wait(interval):
      show()
  thread = threading.Thread(target=tick, daemon=True)
  thread.start()
  try:
    yield
  finally:
    stop.set()
    thread.join()
    show()
    stream.write("\n")
    stream.flush()


def progress_for(label: str, *, quiet: bool, cached: bool):
  """A command's progress: ``(callback, context)`` for ``build_map(progress=callback)`` inside
  ``with context:``. Nothing when ``quiet``; the elapsed time (:func:`elapsed_time`) when ``cached``
  (the persistent compilation cache is on: an in-program callback would keep the map program out
  of it); else a :class:`ProgressBar` of the chunks done."""
  if quiet:
    return None, contextlib.nullcontext()
  if cached:
    return None, elapsed_time(label)
  return ProgressBar(label), contextlib.nullcontext()
