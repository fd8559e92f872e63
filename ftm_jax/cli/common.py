"""What every ``ftm-jax`` subcommand shares: argument helpers and the output check."""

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
