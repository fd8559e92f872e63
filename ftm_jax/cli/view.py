"""``ftm-jax view``: the interactive 3D viewer of saved maps, one self-contained HTML page.

    ftm-jax view MAPS... -o maps.html [--metric ftm|fi|dmi|jli] [--lod auto|full|surface|K]
                 [--hand SPEC | --no-hand] [--pose best|qpos0] [--title T] [--force]
"""

from __future__ import annotations

from pathlib import Path

from ftm_jax.cli import common
from ftm_jax.cli.common import hand_for, prepare_outputs
from ftm_jax.errors import FtmError

#: What to install when the viewer's plotting library is missing.
INSTALL_HINT = "the viewer needs plotly: pip install 'ftm_jax[view]'"


def add_parser(sub) -> None:
  """Register the ``view`` subcommand."""
  v = sub.add_parser("view", help="interactive 3D viewer of saved maps (one offline HTML file)",
                     description="Write one self-contained HTML page (plotly.js embedded, works "
                     "offline) showing every finger's reachable voxels in the hand frame, with a "
                     "checkbox per finger, the metric, a threshold, a slice plane and hover "
                     "values; the hand is drawn at a chosen pose.")
  v.add_argument("maps", nargs="+", metavar="MAPS",
                 type=common.PathArg("file_or_dir", "a map file (.npz) or a directory of maps"),
                 help="saved maps: .npz files and/or directories of them (one map per finger)")
  v.add_argument("-o", "--out", required=True,
                 type=common.PathArg("out_file", "an HTML file name"), help="HTML file to write")
  v.add_argument("--metric", choices=("ftm", "fi", "dmi", "jli"), default="ftm",
                 help="initial colouring (default ftm; the page switches it)")
  v.add_argument("--lod", default="auto", help="level of detail: auto (default), full, surface, "
                 "or a stride K >= 2 (every K-th voxel along each axis); see the README")
  v.add_argument("--hand", default=None, type=common.HandArg(), help="hand spec TOML or bundled name to draw (default: "
                 "from the maps' metadata)")
  v.add_argument("--no-hand", action="store_true", help="do not draw the hand")
  v.add_argument("--pose", choices=("best", "qpos0"), default="best",
                 help="the hand's pose: each finger at its best-FtM voxel's stored configuration "
                 "(best, default) or the model's qpos0")
  v.add_argument("--title", default=None, help="page title")
  v.add_argument("--force", action="store_true", help="overwrite an existing page")
  v.set_defaults(func=run)


def check_page_output(out: Path, force: bool) -> None:
  """Refuse an output that is a directory, sits under a file, or exists (without ``force``)."""
  if out.is_dir():
    raise FtmError("is a directory; give a file name such as maps.html", source=out, field="--out")
  parent = next((p for p in out.parents if p.exists()), None)
  if parent is not None and not parent.is_dir():
    raise FtmError(f"cannot write under {parent}: it is not a directory", source=out,
                   field="--out")
  prepare_outputs(out.parent, [out.name], force, flag="--out")


def load_sources(paths) -> dict:
  """Maps from files and directories, by finger.

  Raises:
    FtmError: for a missing, damaged or non-map file, an empty directory, or one finger twice.
  """
  from ftm_jax.maps.ftm_map import load_map, load_maps
  maps = {}
  for p in (Path(x) for x in paths):
    found = load_maps(p) if p.is_dir() else {None: load_map(p)}
    for m in found.values():
      if m.finger in maps:
        raise FtmError(f"finger {m.finger!r} given twice", source=p)
      maps[m.finger] = m
  return maps


def hand_to_draw(args, maps: dict, source: Path):
  """The hand a page draws: None with ``--no-hand``, else ``--hand`` or the one in the maps'
  metadata (:func:`~ftm_jax.cli.common.hand_for`).

  Raises:
    FtmError: if both options are given, or the hand cannot be found (saying how to go on).
  """
  if args.hand and args.no_hand:
    raise FtmError("give --hand SPEC or --no-hand, not both", field="--no-hand")
  if args.no_hand:
    return None
  try:
    return hand_for(next(iter(maps.values())), source, args.hand)
  except FtmError as e:
    if args.hand:
      raise
    raise FtmError(f"{e}, or --no-hand to draw none") from None


def in_hand_order(maps: dict, hand) -> dict:
  """The maps in the hand's finger order (fingers it does not have last), or as given."""
  if hand is None:
    return maps
  order = [n for n in hand.fingers if n in maps] + [n for n in maps if n not in hand.fingers]
  return {n: maps[n] for n in order}


def page_arguments(args):
  """The checks a page-writing command (view, compare) makes before loading anything.

  Returns:
    ``(view module, out Path, lod)``.

  Raises:
    FtmError: plotly missing, an output that exists (without ``--force``) or cannot be written, a
      bad ``--lod``, or both ``--hand`` and ``--no-hand``.
  """
  try:
    from ftm_jax.io import view as view_mod
  except ImportError as e:
    raise FtmError(f"{INSTALL_HINT} ({e})") from None
  out = Path(args.out)
  check_page_output(out, args.force)
  lod = view_mod.parse_lod(args.lod, field="--lod")
  if args.hand and args.no_hand:
    raise FtmError("give --hand SPEC or --no-hand, not both", field="--no-hand")
  return view_mod, out, lod


def run(args) -> int:
  """Write the viewer page of the given maps."""
  view_mod, out, lod = page_arguments(args)
  maps = load_sources(args.maps)
  hand = hand_to_draw(args, maps, Path(args.maps[0]))
  maps = in_hand_order(maps, hand)
  used = view_mod.resolve_lod(maps, lod)
  view_mod.view(maps, out, metric=args.metric, lod=used, hand=hand, pose=args.pose,
                title=args.title, overwrite=args.force)
  size = out.stat().st_size
  held = sum(int(view_mod.lod_voxels(m, used)[0].sum()) for m in maps.values())
  total = sum(m.num_reachable for m in maps.values())
  print(f"wrote {out} ({size / 1e6:.1f} MB): {len(maps)} finger(s), {held:,} of {total:,} "
        f"reachable voxels in the page (level of detail: {view_mod.describe_lod(used)})"
        + ("" if hand is None else f"; hand '{hand.name}' at the {args.pose} pose"))
  return 0
