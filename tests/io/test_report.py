"""The CLI's text output: the summary table and the progress bar."""

from __future__ import annotations

import io

from ftm_jax.io.report import ProgressBar, summary_table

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
