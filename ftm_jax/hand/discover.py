"""A hand spec written from a model: ``ftm-jax init MODEL.xml``.

From a compiled MJCF (or URDF, which MuJoCo compiles) this finds what a spec needs, for the user to
review:

* the palm: the body from which the most jointed chains branch;
* the fingers: one per jointed subtree of the palm, along its deepest path; the joints are the
  hinge and slide joints on that path, proximal to distal; a finger is named after the words its
  bodies and joints carry (thumb, index, middle, ring, little), else ``finger1, ...``;
* each fingertip: a site on the last body whose name says "tip" (else any site there), else the
  farthest point of the last body's collision geoms along the finger at mid-range;
* each finger's inputs: ``coupling = "mjcf"`` when MJCF actuators act on it (their limits where the
  MJCF gives them; the spec must give the rest);
* the hand frame, given relative to the palm body: X from the palm toward the fingers' bases, Z
  against the way the fingertips move when the straight fingers (every joint at the end of its range
  nearest 0) begin to flex (the palm faces -Z), Y = Z x X; the origin at the index finger's
  first joint (else at the centroid of the fingers' first joints): the paper's frame;
* each finger's FMV: the direction its fingertip moves when the straight finger (every joint at the
  end of its range nearest 0) flexes, every joint at once (a joint flexes toward the larger side of
  its range; a symmetric one, abduction, not at all; coupled joints follow their equalities). This
  is how the paper's FMVs of the Shadow Hand's fingers read, [0, 0, -1]: the same direction taken
  at mid-range, where the finger is curled, points back along -X (88 degrees away on the bundled
  index finger), so it is not used.

References:
  Li et al. 2024, Sec. IV (the hand frame and the FMVs of the Shadow Hand).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from ftm_jax.errors import FtmError
from ftm_jax.hand import mjcf, spec_file
from ftm_jax.hand.mjcf_assets import compile_model

_SCALAR = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
#: Finger names by how their joints' names begin once the hand's common prefix is gone (checked in
#: this order: "th" before the others).
FINGER_WORDS = (("thumb", ("thumb", "th")), ("index", ("index", "ff", "if", "first")),
                ("middle", ("middle", "mf")), ("ring", ("ring", "rf")),
                ("little", ("little", "pinky", "lf", "pf")))


class FoundFinger(NamedTuple):
  """A finger found in a model."""
  name: str
  joints: tuple[str, ...]
  tip_site: str | None
  tip_body: str
  tip_offset: np.ndarray
  actuators: tuple[str, ...]
  limits: tuple[tuple[float, float], ...]
  fmv: np.ndarray
  coupled: tuple[str, ...]


class FoundHand(NamedTuple):
  """What :func:`discover` found."""
  model: Path
  palm: str
  rotation: np.ndarray
  origin: np.ndarray
  fingers: tuple[FoundFinger, ...]
  name: str = ""


def _children(m):
  kids = {b: [] for b in range(m.nbody)}
  for b in range(1, m.nbody):
    kids[int(m.body_parentid[b])].append(b)
  return kids


def _joints_of(m, body):
  return [j for j in range(m.njnt) if int(m.jnt_bodyid[j]) == body
          and int(m.jnt_type[j]) in _SCALAR]


def _deepest_path(m, kids, root):
  """The path root -> leaf through the subtree of ``root`` with the most joints."""
  best, best_n = [root], len(_joints_of(m, root))
  for c in kids[root]:
    path = _deepest_path(m, kids, c)
    n = sum(len(_joints_of(m, b)) for b in path) + len(_joints_of(m, root))
    if n > best_n:
      best, best_n = [root] + path, n
  return best


def _jointed(m, kids, b) -> bool:
  return bool(_joints_of(m, b)) or any(_jointed(m, kids, c) for c in kids[b])


def _common_prefix(names) -> str:
  return os.path.commonprefix([n.lower() for n in names]) if names else ""


def _name_finger(stem: str, taken: set) -> str | None:
  """The finger name a chain's joint-name stem (its joints' common prefix without the hand's)
  begins with, if free."""
  stem = re.sub(r"^[^a-z]+", "", stem.lower())
  for name, keys in FINGER_WORDS:
    if name not in taken and any(stem.startswith(k) for k in keys):
      return name
  return None


def _geom_reach(m, d, g, direction) -> np.ndarray:
  """The point of geom g farthest along a world direction (world coordinates)."""
  c = d.geom_xpos[g]
  rot = d.geom_xmat[g].reshape(3, 3)
  size = m.geom_size[g]
  kind = int(m.geom_type[g])
  local = rot.T @ direction
  if kind == int(mujoco.mjtGeom.mjGEOM_BOX):
    return c + rot @ (np.sign(local) * size)
  if kind == int(mujoco.mjtGeom.mjGEOM_SPHERE):
    return c + size[0] * direction
  if kind in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_CYLINDER)):
    axis = rot[:, 2]
    end = c + np.sign(axis @ direction) * size[1] * axis
    radial = direction - (axis @ direction) * axis
    radial = radial / max(np.linalg.norm(radial), 1e-12)
    if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
      return end + size[0] * direction
    return end + size[0] * radial
  return c + float(m.geom_rbound[g]) * direction


def _flexion(lo, hi) -> np.ndarray:
  """Per joint +1/-1 toward the larger side of its range from 0, 0 for a symmetric range."""
  out = np.sign(np.abs(hi) - np.abs(lo))
  out[np.abs(np.abs(hi) - np.abs(lo)) <= 0.05 * (hi - lo)] = 0.0
  return out


def discover(path) -> FoundHand:
  """Find a hand's palm, fingers, fingertips, inputs, hand frame and FMVs in a model.

  Args:
    path: the MJCF or URDF file.

  Returns:
    A :class:`FoundHand`.

  Raises:
    FtmError: the model cannot be loaded, or it has no jointed chains.
  """
  path = Path(path)
  if not path.is_file():
    raise FtmError("model file not found" if not path.exists() else
                   "is a directory; expected an MJCF or URDF file", source=path)
  m, _ = compile_model(path)
  kids = _children(m)
  counts = {b: sum(_jointed(m, kids, c) for c in kids[b]) for b in range(m.nbody)}
  palm = max(range(m.nbody), key=lambda b: (counts[b], -b))
  if counts[palm] == 0:
    raise FtmError("no jointed chain found: the model has no hinge or slide joints", source=path)
  d = mujoco.MjData(m)
  mujoco.mj_forward(m, d)
  roots = [c for c in kids[palm] if _jointed(m, kids, c)]
  chains = []
  for r in roots:
    bodies = _deepest_path(m, kids, r)
    jids = [j for b in bodies for j in _joints_of(m, b)]
    chains.append((bodies, jids, _common_prefix([m.joint(j).name for j in jids])))
  hand_prefix = _common_prefix([stem for _, _, stem in chains])
  taken: set = set()
  names = []
  for _, _, stem in chains:
    n = _name_finger(stem[len(hand_prefix):], taken)
    names.append(n)
    if n:
      taken.add(n)
  k = 1
  for i, n in enumerate(names):
    if n is None:
      while f"finger{k}" in taken:
        k += 1
      names[i] = f"finger{k}"
      taken.add(names[i])
  # mid-range configuration of every finger
  qmid = np.array(m.qpos0, np.float64)
  for _, jids, _ in chains:
    for j in jids:
      lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (-0.5, 0.5)
      qmid[m.jnt_qposadr[j]] = 0.5 * (lo + hi)
  d.qpos[:] = qmid
  mujoco.mj_forward(m, d)
  base = {n: d.xanchor[jids[0]].copy() for n, (_, jids, _) in zip(names, chains)}
  palm_pos, palm_rot = d.xpos[palm].copy(), d.xmat[palm].reshape(3, 3).copy()
  fingers_centre = np.mean([base[n] for n in names if n != "thumb"] or list(base.values()),
                           axis=0)
  x_axis = fingers_centre - palm_pos
  if np.linalg.norm(x_axis) < 1e-9:
    x_axis = palm_rot[:, 2]
  x_axis = x_axis / np.linalg.norm(x_axis)
  jacp = np.zeros((3, m.nv))
  # the palm's normal: where the fingertips move when the fingers flex from straight (every joint
  # at the end of its range nearest 0); at mid-range a curled finger's tip moves back along X
  q_ext = np.array(m.qpos0, np.float64)
  for _, jids, _ in chains:
    for j in jids:
      lo, hi = m.jnt_range[j] if m.jnt_limited[j] else (0.0, 0.0)
      q_ext[m.jnt_qposadr[j]] = min(max(0.0, lo), hi)
  d_ext = mujoco.MjData(m)
  d_ext.qpos[:] = q_ext
  mujoco.mj_forward(m, d_ext)
  normal_dirs = {}
  found = []
  for n, (bodies, jids, _) in zip(names, chains):
    leaf = bodies[-1]
    sites = [s for s in range(m.nsite) if int(m.site_bodyid[s]) == leaf]
    tipped = [s for s in sites if "tip" in m.site(s).name.lower()] or sites
    along = d.xpos[leaf] - d.xanchor[jids[0]]
    along = along / max(np.linalg.norm(along), 1e-12)
    if tipped:
      site = tipped[0]
      tip_site, point = m.site(site).name, d.site_xpos[site].copy()
      offset = np.asarray(m.site_pos[site], np.float64)
    else:
      geoms = [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == leaf
               and (m.geom_contype[g] or m.geom_conaffinity[g])]
      geoms = geoms or [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) == leaf]
      if geoms:
        pts = [_geom_reach(m, d, g, along) for g in geoms]
        point = max(pts, key=lambda p: float(p @ along))
      else:
        point = d.xpos[leaf].copy()
      tip_site = None
      offset = d.xmat[leaf].reshape(3, 3).T @ (point - d.xpos[leaf])
    lo = np.array([m.jnt_range[j, 0] for j in jids])
    hi = np.array([m.jnt_range[j, 1] for j in jids])
    s = _flexion(lo, hi)
    dofs = [int(m.jnt_dofadr[j]) for j in jids]
    coupling = mjcf.joint_coupling(m, jids)
    if coupling is not None:  # flex the free joints; the coupled ones follow
      flexed = np.zeros(len(jids))
      flexed[list(coupling.free)] = s[list(coupling.free)]
      for dep in coupling.dependent:
        slope = dep.poly[1] if dep.source >= 0 and len(dep.poly) > 1 else 0.0
        flexed[dep.joint] = slope * flexed[dep.source] if dep.source >= 0 else sum(
            a * flexed[j] for j, a in dep.linear)
      s = flexed
    tip_ext = d_ext.xpos[leaf] + d_ext.xmat[leaf].reshape(3, 3) @ offset
    mujoco.mj_jac(m, d_ext, jacp, None, tip_ext, leaf)
    flex = jacp[:, dofs] @ s
    normal_dirs[n] = flex / max(np.linalg.norm(flex), 1e-12)
    acts, limits = (), ()
    try:
      inputs, lim = mjcf.inputs(m, jids, mode="mjcf", samples=[qmid])
      acts = tuple(i.name for i in inputs)
      limits = tuple(zip(lim.lower.tolist(), lim.upper.tolist()))
    except FtmError:
      pass
    found.append((n, tuple(m.joint(j).name for j in jids), tip_site, m.body(leaf).name, offset,
                  acts, limits, tuple(m.joint(jids[dep.joint]).name for dep in
                                      (coupling.dependent if coupling else ()))))
  # Z against the fingers' flexion, orthogonal to X
  flex_mean = np.mean([v for n, v in normal_dirs.items() if n != "thumb"]
                      or list(normal_dirs.values()), axis=0)
  z_axis = -(flex_mean - (flex_mean @ x_axis) * x_axis)
  if np.linalg.norm(z_axis) < 1e-9:
    z_axis = np.cross(x_axis, [0.0, 0.0, 1.0] if abs(x_axis[2]) < 0.9 else [1.0, 0.0, 0.0])
  z_axis = z_axis / np.linalg.norm(z_axis)
  y_axis = np.cross(z_axis, x_axis)
  frame_world = np.stack([x_axis, y_axis, z_axis], axis=1)  # columns: hand axes in world
  origin_world = base.get("index", fingers_centre)
  rotation = palm_rot.T @ frame_world
  origin = palm_rot.T @ (origin_world - palm_pos)
  out = []
  for n, joints, tip_site, tip_body, offset, acts, limits, coupled in found:
    fmv = frame_world.T @ normal_dirs[n]
    out.append(FoundFinger(n, joints, tip_site, tip_body, np.asarray(offset), acts, limits,
                           fmv / np.linalg.norm(fmv), coupled))
  model_name = m.names.split(b"\0", 1)[0].decode("utf-8", "replace")
  return FoundHand(path, m.body(palm).name, rotation, origin, tuple(out),
                   model_name or path.stem)


def _vec(x, digits=6) -> str:
  return "[" + ", ".join(f"{float(v):.{digits}g}" for v in np.asarray(x).reshape(-1)) + "]"


def spec_text(found: FoundHand, spec_path) -> str:
  """The commented TOML hand spec of a :class:`FoundHand`, with the MJCF relative to the spec."""
  spec_path = Path(spec_path).resolve()
  mjcf_value = _mjcf_value(found.model, spec_path)
  lines = [
      f"# ftm_jax hand spec written by `ftm-jax init` from {found.model.name}: REVIEW IT.",
      "# Every value below was found in the model as docs/conventions.md and ftm_jax.hand.discover",
      "# describe; check the fingers, tips, frame and FMVs (`ftm-jax inspect SPEC` prints them)",
      "# and give the force limits the model does not state.",
      "schema = 1",
      f"name = {_toml_string(found.name or found.model.stem)}",
      f"mjcf = {_toml_string(mjcf_value)}",
      "",
      "# The paper's hand frame (palm facing -Z, fingers along +X, Y = Z x X), given in the palm",
      f"# body's frame: columns of `rotation` are the hand's X, Y, Z axes in {found.palm!r}",
      "# coordinates, `origin` the hand frame's origin there (m).",
      "[frame]",
      f"body = \"{found.palm}\"",
      "rotation = [" + ",\n            ".join(_vec(r) for r in found.rotation) + "]",
      f"origin = {_vec(found.origin)}",
      "",
      "[defaults]",
      "directions = \"paper\"   # the paper's nine directions (eq. 27) turned to each FMV",
      "",
  ]
  for f in found.fingers:
    lines.append(f"[fingers.{f.name}]")
    lines.append("joints = [" + ", ".join(f"\"{j}\"" for j in f.joints) + "]")
    if f.tip_site:
      lines.append(f"tip = {{ site = \"{f.tip_site}\" }}")
    else:
      lines.append(f"tip = {{ body = \"{f.tip_body}\", offset = {_vec(f.tip_offset)} }}"
                   "   # farthest point of its collision geoms")
    if f.coupled:
      lines.append(f"# {', '.join(f.coupled)} follow(s) the other joints by the MJCF's equality "
                   "constraints")
    if f.actuators:
      lines.append("# moment arms from the MJCF's tendons and actuators: " + ", ".join(f.actuators))
      lines.append("coupling = \"mjcf\"")
      lo = [a for a, _ in f.limits]
      hi = [b for _, b in f.limits]
      if any(math.isnan(v) for v in lo + hi):
        lines.append("# the MJCF gives no force range for some inputs: give one value per input")
        lines.append("# (N; N m for a joint actuator), in the order above; tendons only pull "
                     "(f_min = 0)")
        lines.append("# f_min = [" + ", ".join("0.0" if math.isnan(v) else f"{v:g}" for v in lo)
                     + "]")
        lines.append("# f_max = [" + ", ".join("?" if math.isnan(v) else f"{v:g}" for v in hi)
                     + "]")
      else:
        lines.append(f"# limits from the MJCF's forceranges: {list(zip(lo, hi))}")
    else:
      lines.append("# no MJCF actuator drives this finger: give its coupling (a matrix, one row per "
                   "joint, or a preset C4/C5),")
      lines.append("# moment_arm (m) and f_min/f_max (N)")
      lines.append("coupling = \"mjcf\"")
    lines.append(f"fmv = {_vec(f.fmv, 4)}   # where the straight finger's tip moves as it flexes (hand frame)")
    lines.append("")
  return "\n".join(lines)


def _toml_string(text: str) -> str:
  """A TOML basic string (JSON's escapes are TOML's)."""
  return json.dumps(text, ensure_ascii=False)


def _mjcf_value(model: Path, spec_path: Path) -> str:
  """How the spec names the model: ``menagerie:...`` when it lies under the Menagerie root
  (:func:`~ftm_jax.hand.spec_file.menagerie_root`), else relative to the spec's directory (absolute
  on another drive)."""
  target = model.absolute()
  try:
    root = spec_file.menagerie_root(spec_path).absolute()
  except FtmError:
    root = None
  if root is not None:
    try:
      return spec_file.MENAGERIE_PREFIX + target.relative_to(root).as_posix()
    except ValueError:
      pass
  try:
    return Path(os.path.relpath(str(target), str(spec_path.parent))).as_posix()
  except ValueError:  # another drive (Windows)
    return target.as_posix()
