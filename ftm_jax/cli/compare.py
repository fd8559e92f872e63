"""``ftm-jax compare``: two designs (or two maps of one hand) side by side, one HTML report.

    ftm-jax compare A B -o report.html [--labels A,B] [--lod auto|full|surface|K]
                    [--hand SPEC | --no-hand] [--pose best|qpos0] [--title T] [--force]
"""

from __future__ import annotations

from pathlib import Path

from ftm_jax.cli import common
from ftm_jax.cli.view import hand_to_draw, in_hand_order, load_sources, page_arguments
from ftm_jax.errors import FtmError


def add_parser(sub) -> None:
  """Register the ``compare`` subcommand."""
  c = sub.add_parser("compare", help="compare two designs or two maps of one hand (HTML report)",
                     description="Write one self-contained HTML report: per-finger statistics of A "
                     "and B side by side (reachable volume, FtM mean and percentiles, FI and DMI "
                     "ranges), FtM histograms, and FtM B - A on the voxels both reach in the 3D "
                     "viewer.")
  c.add_argument("a", metavar="A",
                 type=common.PathArg("file_or_dir", "a map file (.npz) or a directory of maps"),
                 help="design A: a saved map (.npz) or a directory of maps")
  c.add_argument("b", metavar="B",
                 type=common.PathArg("file_or_dir", "a map file (.npz) or a directory of maps"),
                 help="design B: a saved map (.npz) or a directory of maps")
  c.add_argument("-o", "--out", required=True,
                 type=common.PathArg("out_file", "an HTML file name"), help="HTML file to write")
  c.add_argument("--labels", default="A,B", help="the two designs' names, comma-separated "
                 "(default A,B)")
  c.add_argument("--lod", default="auto", help="level of detail of the difference viewer: auto "
                 "(default), full, surface or a stride K >= 2")
  c.add_argument("--hand", default=None, type=common.HandArg(), help="hand spec TOML or bundled name to draw (default: "
                 "from A's metadata)")
  c.add_argument("--no-hand", action="store_true", help="do not draw the hand")
  c.add_argument("--pose", choices=("best", "qpos0"), default="best",
                 help="the hand's pose (A's best-FtM voxels, or qpos0)")
  c.add_argument("--title", default=None, help="page title")
  c.add_argument("--force", action="store_true", help="overwrite an existing report")
  c.set_defaults(func=run)


def run(args) -> int:
  """Write the comparison report and print its headline per finger."""
  _, out, lod = page_arguments(args)
  from ftm_jax.io import compare as compare_mod  # plotly is there: page_arguments checked it
  labels = [s.strip() for s in args.labels.split(",")]
  if len(labels) != 2 or not all(labels):
    raise FtmError(f"give two names separated by a comma, got {args.labels!r}", field="--labels")
  maps_a, maps_b = load_sources([args.a]), load_sources([args.b])
  hand = hand_to_draw(args, maps_a, Path(args.a))
  maps_a, maps_b = in_hand_order(maps_a, hand), in_hand_order(maps_b, hand)
  stats = compare_mod.report(maps_a, maps_b, out, labels=labels, sources=(args.a, args.b),
                             lod=lod, hand=hand, pose=args.pose, title=args.title,
                             overwrite=args.force)
  print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB)")
  for n, s in stats.items():
    c = s["common"]
    if c is None:
      print(f"  {n:<8} {s['note']}")
      continue
    print(f"  {n:<8} FtM mean {s['a']['ftm_mean']:.3g} -> {s['b']['ftm_mean']:.3g} N; "
          f"{c['voxels']:,} common voxels, FtM {labels[1]} - {labels[0]} median "
          f"{c['dftm_p50']:+.3g} N, {labels[1]} higher on {c['b_higher'] * 100:.1f} %")
  return 0
