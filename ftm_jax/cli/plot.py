"""``ftm-jax plot``: pictures of a saved map (a file) or maps (a directory).

    ftm-jax plot MAP_OR_DIR --out FIG.png [--axis 0|1|2] [--index I] [--force]

``--out`` names the first picture; ``.png`` is appended when it has another suffix or none. One map
gives ``FIG.png`` (the Fig. 5 slices) and ``FIG_3d.png``; a directory of maps gives ``FIG.png`` (all
fingers in 3D) and ``FIG_<finger>.png`` per finger. Those exact files are checked before anything
is drawn (none may exist without ``--force``), written together, and reported.
"""

from __future__ import annotations

from pathlib import Path

from ftm_jax.cli import common


def add_parser(sub) -> None:
  """Register the ``plot`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  pl = sub.add_parser("plot", help="plot a saved map (file) or maps (directory)")
  pl.add_argument("map", metavar="MAP_OR_DIR",
                  type=common.PathArg("file_or_dir", "a map file (.npz) or a directory of maps"),
                  help="a saved map (.npz) or a directory of them")
  pl.add_argument("--out", required=True, type=common.PathArg("out_file", "a PNG file name"),
                  help="the first picture (.png appended when missing)")
  pl.add_argument("--axis", type=int, choices=(0, 1, 2), default=None,
                  help="axis normal to the slices: 0 (X), 1 (Y), 2 (Z) (default: the thinnest)")
  pl.add_argument("--index", type=common.Whole(0), default=None,
                  help="layer along --axis (default: the one with the most reachable voxels)")
  pl.add_argument("--force", action="store_true", help="overwrite existing pictures")
  pl.set_defaults(func=run)


def run(args) -> int:
  """Draw the slices and the 3D view of the saved map(s).

  Args:
    args: the parsed arguments.

  Returns:
    The exit status.
  """
  from ftm_jax.errors import FtmError
  from ftm_jax.io import plots
  from ftm_jax.maps.ftm_map import load_map, load_maps

  src = Path(args.map)
  maps = load_maps(src) if src.is_dir() else {None: load_map(src)}
  for m in maps.values():
    try:
      plots.check_slice(m, args.axis, args.index)
    except FtmError as e:
      raise FtmError(e.message, source=src, finger=m.finger, field=f"--{e.field}") from None
  out = plots.png_path(args.out)
  if len(maps) == 1:
    names = [out.name, f"{out.stem}_3d{out.suffix}"]
  else:
    names = [out.name] + [f"{out.stem}_{common.file_stem(n, 'finger')}{out.suffix}" for n in maps]
  outputs = common.prepare_outputs(out.parent, names, args.force)
  with common.transaction(outputs) as staged:
    if len(maps) == 1:
      m = next(iter(maps.values()))
      plots.slice_figure(m, staged.stage(names[0]), axis=args.axis, index=args.index)
      plots.hand_figure({m.finger: m}, staged.stage(names[1]))
    else:
      plots.hand_figure(maps, staged.stage(names[0]))
      for n, name in zip(maps, names[1:]):
        plots.slice_figure(maps[n], staged.stage(name), axis=args.axis, index=args.index)
  print("wrote " + ", ".join(str(t) for t in outputs.targets))
  return 0
