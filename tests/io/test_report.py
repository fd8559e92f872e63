"""The CLI's text output: the summary table and the progress (chunk bar, elapsed time)."""

from __future__ import annotations

import contextlib
import io
import threading
import time

from ftm_jax.io.report import ProgressBar, elapsed_time, progress_for, summary_table

ROW = {"finger": "index", "voxels": 3836, "candidates": 32768, "fi": (39.2028, 2512.27),
       "dmi": (0.0, 0.99878), "jli": (1.6e-7, 0.9998), "ftm": (0.0, 52.7501), "seconds": 1.234}


def test_summary_table_aligns_rows():
  rows = [ROW, dict(ROW, finger="thumb", voxels=7085, fi=(28.03, 170.86))]
  lines = summary_table(rows).splitlines()
  assert len(lines) == 4, "header, rule, one line per finger"
  assert lines[0].split()[0] == "finger" and "FtM (N)" in lines[0]
  assert set(lines[1].replace(" ", "")) == {"-"}
  assert len({len(l) for l in lines}) == 1, "every line has the same width"
  assert lines[2].split()[:3] == ["index", "3836", "32768"]
  assert "39.20 - 2512.27" in lines[2] and "0.000 - 0.999" in lines[2]
  assert "0.00 - 52.75" in lines[2] and lines[2].endswith("1.23")
  assert lines[3].startswith("thumb")


def test_progress_bar():
  s = io.StringIO()
  bar = ProgressBar("build", width=10, stream=s)
  bar(1, 2)
  assert "[#####     ] 1/2 chunks" in s.getvalue() and not s.getvalue().endswith("\n")
  bar(4, 4)
  assert "[##########] 4/4 chunks" in s.getvalue() and s.getvalue().endswith("\n")


def test_elapsed_time_ticks_while_the_block_runs_and_ends_the_line():
  s = io.StringIO()
  before = threading.active_count()
  with elapsed_time("build", interval=0.05, stream=s):
    time.sleep(0.3)
  out = s.getvalue()
  assert out.endswith("\n") and out.count("\rbuild ") >= 2  # a tick, then the final line
  last = float(out.strip().split("\r")[-1].split()[1])
  assert 0.3 <= last < 5.0
  assert threading.active_count() == before  # the ticker thread has ended


def test_progress_for_each_case():
  bar, ctx = progress_for("b", quiet=True, cached=False)
  assert bar is None and isinstance(ctx, contextlib.nullcontext)
  bar, ctx = progress_for("b", quiet=False, cached=False)
  assert isinstance(bar, ProgressBar) and isinstance(ctx, contextlib.nullcontext)
  bar, ctx = progress_for("b", quiet=False, cached=True)  # no in-program callback
  assert bar is None and not isinstance(ctx, contextlib.nullcontext)
