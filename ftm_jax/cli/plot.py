"""``ftm-jax plot``: pictures of a saved map (a file) or maps (a directory).

    ftm-jax plot MAP_OR_DIR --out FIG.png [--axis 0|1|2] [--index I] [--force]
"""

from __future__ import annotations

from pathlib import Path

from ftm_jax.cli.common import check_outputs


def add_parser(sub) -> None:
  """Register the ``plot`` subcommand."""
  pl = sub.add_parser("plot", help="plot a saved map (file) or maps (directory)")
  pl.add_argument("map")
  pl.add_argument("--out", required=True)
  pl.add_argument("--axis", type=int, choices=(0, 1, 2), default=None)
  pl.add_argument("--index", type=int, default=None)
  pl.add_argument("--force", action="store_true")
  pl.set_defaults(func=run)



def run(args) -> int:
  """Draw the slices and the 3D view of the saved map(s)."""
  from ftm_jax.io import plots
  from ftm_jax.maps.ftm_map import load_map, load_maps

  src = Path(args.map)
  maps = load_maps(src) if src.is_dir() else {None: load_map(src)}
  out = Path(args.out)
  if len(maps) == 1:
    m = next(iter(maps.values()))
    targets = [out, out.with_name(out.stem + "_3d" + out.suffix)]
    check_outputs(targets, args.force)
    plots.slice_figure(m, targets[0], axis=args.axis, index=args.index)
    plots.hand_figure({m.finger: m}, targets[1])
  else:
    targets = [out] + [out.with_name(f"{out.stem}_{n}{out.suffix}") for n in maps]
    check_outputs(targets, args.force)
    plots.hand_figure(maps, out)
    for n, m in maps.items():
      plots.slice_figure(m, out.with_name(f"{out.stem}_{n}{out.suffix}"), axis=args.axis,
                         index=args.index)
  print("wrote " + ", ".join(str(t) for t in targets))
  return 0
