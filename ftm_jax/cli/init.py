"""``ftm-jax init MODEL [-o SPEC] [--force]``: write a hand spec for a model, to review.

From an MJCF (or a URDF, which MuJoCo compiles) this finds the palm, the finger chains, each
fingertip, each finger's MJCF actuators and tendons with their limits, the paper's hand frame and
each finger's FMV (:mod:`ftm_jax.hand.discover`), and writes a commented TOML spec: by default
``MODEL`` with the suffix ``.toml`` beside the model, never over an existing file without
``--force``. Mesh files that are missing or Git LFS pointers are left out with a warning (an error
if a body's mass depends on one). The spec says what it could not find (force limits the model does
not state); ``ftm-jax inspect SPEC`` then prints how each finger is actuated.
"""

from __future__ import annotations

from pathlib import Path

from ftm_jax.cli import common
from ftm_jax.errors import FtmError


def add_parser(sub) -> None:
  """Register the ``init`` subcommand.

  Args:
    sub: the parent parser's subparsers.
  """
  p = sub.add_parser("init", help="write a hand spec (TOML) for an MJCF or URDF model, to review",
                     description="Find a model's fingers, fingertips, tendons and actuators, hand "
                     "frame and FMVs, and write a commented hand spec to review.")
  p.add_argument("model", metavar="MODEL", type=common.PathArg("file", "an MJCF or URDF file"),
                 help="the MJCF (.xml) or URDF (.urdf) model")
  p.add_argument("-o", "--out", default=None,
                 type=common.PathArg("out_file", "a TOML file name"),
                 help="the spec to write (default: MODEL with the suffix .toml)")
  p.add_argument("--force", action="store_true", help="overwrite an existing spec")
  p.set_defaults(func=run)


def run(args) -> int:
  """Write the spec and print where it went and what to review.

  Args:
    args: the parsed arguments.

  Returns:
    The exit status (0).
  """
  from ftm_jax.hand.discover import discover, spec_text
  model = Path(args.model)
  out = Path(args.out) if args.out is not None else model.with_suffix(".toml")
  if out.resolve() == model.resolve():
    raise FtmError("is the model itself; give another spec file name", source=out, field="--out")
  if out.exists() and not args.force:
    raise FtmError("exists; pass --force to replace it, or choose another -o", source=out,
                   field="--out")
  outputs = common.prepare_outputs(out.parent, [out.name], args.force, flag="--out")
  found = discover(model)
  text = spec_text(found, out)
  with common.transaction(outputs) as tx:
    tx.stage(out.name).write_text(text, encoding="utf-8")
  print(f"wrote {out}: palm {found.palm!r}, {len(found.fingers)} finger(s)")
  for f in found.fingers:
    inputs = ", ".join(f.actuators) if f.actuators else "none found"
    tip = f"site {f.tip_site!r}" if f.tip_site else f"body {f.tip_body!r} + offset"
    print(f"  {f.name:<8} {len(f.joints)} joints, tip {tip}, inputs: {inputs}")
  missing = [f.name for f in found.fingers
             if not f.actuators or any(lo != lo or hi != hi for lo, hi in f.limits)]
  if missing:
    print(f"review: give the force limits of {', '.join(missing)} (marked in the spec) before "
          "building maps")
  print(f"next: ftm-jax inspect {out}")
  return 0
