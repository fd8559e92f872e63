"""What every ``ftm-jax`` subcommand shares: argument helpers, the output check, and finding the
hand a saved map was made from."""

from __future__ import annotations

from pathlib import Path

from ftm_jax.errors import FtmError

#: Exit status of a command given bad input (argparse's own status for usage errors).
EXIT_USAGE = 2


def finger_list(arg) -> list[str] | None:
  """``"a,b"`` -> ``["a", "b"]``; None or an empty list -> None (every finger)."""
  if arg is None:
    return None
  names = [s.strip() for s in arg.split(",") if s.strip()]
  return names or None


def check_outputs(paths, force: bool) -> None:
  """Refuse to overwrite existing outputs unless ``force``.

  Raises:
    FtmError: naming the first existing file, if any exist and ``force`` is False.
  """
  existing = [str(p) for p in paths if Path(p).exists()]
  if existing and not force:
    raise FtmError(f"would overwrite {existing}; pass --force to replace them, or choose another "
                   "--out", source=Path(existing[0]).parent)


def hand_for(ftm_map, source, override=None):
  """The hand a saved map was made from: ``override`` (a spec path or bundled name) if given, else
  the map's ``hand_source`` if that file exists, else its bundled hand by name.

  Raises:
    FtmError: if none of these can be found, saying to pass ``--hand SPEC``.
  """
  from ftm_jax.hand.model import BUNDLED, load_hand
  if override:
    return load_hand(override)
  meta = ftm_map.metadata or {}
  path = meta.get("hand_source")
  if path and Path(path).is_file():
    return load_hand(Path(path))
  name = meta.get("hand")
  if name in BUNDLED:
    return load_hand(name)
  raise FtmError(f"cannot find the hand the map was made from (hand_source {path!r} does not "
                 f"exist, hand {name!r} is not bundled); pass --hand SPEC", source=source,
                 field="hand_source")
