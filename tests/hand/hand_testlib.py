"""Helpers for the hand tests (tests/hand): paths, random configurations, the MuJoCo C API oracle,
the batched ftm_jax side and the subprocess that computes it. The fixtures are in conftest.py.

A module of its own (not conftest): tests/conftest.py is imported as "conftest" too, so test modules
import their helpers from here by a name no other directory uses.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO / ".." / "shared"
MENAGERIE_DIR = SHARED / "fixtures" / "menagerie_shadow_hand"
MENAGERIE_XML = MENAGERIE_DIR / "right_hand_nomesh.xml"
MENAGERIE_SPEC = REPO / "assets" / "examples" / "menagerie_shadow_hand.toml"
BUNDLED_XML = REPO / "assets" / "mjcf" / "shadow_hand.xml"
BUNDLED_SPEC = REPO / "assets" / "mjcf" / "shadow_hand.toml"
FINGERS = ("thumb", "index", "middle", "ring", "little")
N_CONFIGS = 1000


def require_menagerie():
  """Skip the calling test when the third-party fixture (../shared) is not present."""
  if not MENAGERIE_XML.is_file():
    pytest.skip(f"Menagerie fixture not found at {MENAGERIE_XML} (../shared is absent)")


def load(which: str):
  """A fresh Hand: ``"shadow"`` (bundled) or ``"menagerie"`` (the example spec for the fixture)."""
  from ftm_jax.hand.model import load_hand
  if which == "shadow":
    return load_hand("shadow")
  require_menagerie()
  return load_hand(MENAGERIE_SPEC)


def spec_fingers(hand) -> dict:
  """The spec file's finger tables, read with tomllib (independently of ftm_jax's parser)."""
  raw = tomllib.loads(Path(hand.source).read_text(encoding="utf-8"))
  return raw["fingers"]


def joint_ids(m, names) -> np.ndarray:
  ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names])
  assert (ids >= 0).all(), names
  return ids


def random_unit(seed: int, n: int = N_CONFIGS) -> dict[str, np.ndarray]:
  """Per finger, (n, m) samples in [0, 1]; rows 0 and 1 map to the lower and upper joint limits."""
  rng = np.random.default_rng(seed)
  sizes = {"thumb": 5, "index": 4, "middle": 4, "ring": 4, "little": 5}
  out = {}
  for f in FINGERS:
    u = rng.uniform(size=(n, sizes[f]))
    u[0], u[1] = 0.0, 1.0
    out[f] = u
  return out


def configs(hand, unit: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
  """Scale unit samples into each finger's MJCF joint ranges (read from the compiled model).

  Row 2 is replaced by q = 0 (inside every range of both Shadow models).
  """
  m = hand.mj_model
  out = {}
  for f, table in spec_fingers(hand).items():
    jid = joint_ids(m, table["joints"])
    assert m.jnt_limited[jid].all()
    lo, hi = m.jnt_range[jid, 0], m.jnt_range[jid, 1]
    q = np.clip(lo + unit[f] * (hi - lo), lo, hi)
    assert ((lo <= 0) & (0 <= hi)).all()
    q[2] = 0.0
    assert ((lo <= q) & (q <= hi)).all()
    out[f] = q
  return out


def mujoco_oracle(hand, qs: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
  """MuJoCo C API (float64) results for all fingers set at once, in the hand frame.

  For each configuration: qpos = qpos0 with every finger's joints set, qvel = 0, mj_forward; the tip
  is the site position (tip = {site}) or xpos + xmat @ offset (tip = {body, offset}); the Jacobian is
  mj_jacSite / mj_jac at that point; the mass block comes from mj_fullM; gravity is qfrc_bias.
  """
  m = hand.mj_model
  d = mujoco.MjData(m)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  tables = spec_fingers(hand)
  n = len(next(iter(qs.values())))
  info = {}
  for f, t in tables.items():
    jid = joint_ids(m, t["joints"])
    tip = t["tip"]
    if "site" in tip:
      sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, tip["site"])
      assert sid >= 0
      info[f] = dict(qadr=m.jnt_qposadr[jid], dof=m.jnt_dofadr[jid], site=sid)
    else:
      bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, tip["body"])
      assert bid >= 0
      info[f] = dict(qadr=m.jnt_qposadr[jid], dof=m.jnt_dofadr[jid], body=bid,
                     offset=np.asarray(tip.get("offset", [0, 0, 0]), float))
  out = {f: dict(tip=np.zeros((n, 3)), jac=np.zeros((n, 3, len(i["dof"]))),
                 mass=np.zeros((n, len(i["dof"]), len(i["dof"]))),
                 gravity=np.zeros((n, len(i["dof"])))) for f, i in info.items()}
  full = np.zeros((m.nv, m.nv))
  jacp = np.zeros((3, m.nv))
  for k in range(n):
    d.qpos[:] = m.qpos0
    for f, i in info.items():
      d.qpos[i["qadr"]] = qs[f][k]
    d.qvel[:] = 0
    mujoco.mj_forward(m, d)
    mujoco.mj_fullM(m, d, full)
    for f, i in info.items():
      if "site" in i:
        x = d.site_xpos[i["site"]].copy()
        mujoco.mj_jacSite(m, d, jacp, None, i["site"])
      else:
        b = i["body"]
        x = d.xpos[b] + d.xmat[b].reshape(3, 3) @ i["offset"]
        mujoco.mj_jac(m, d, jacp, None, x, b)
      dof = i["dof"]
      o = out[f]
      o["tip"][k] = rot.T @ (x - org)
      o["jac"][k] = rot.T @ jacp[:, dof]
      o["mass"][k] = full[np.ix_(dof, dof)]
      o["gravity"][k] = d.qfrc_bias[dof]
  return out


def rel_err(a, b) -> float:
  """Relative error of a batch: max|a - b| / max|b| over all its entries ("per array").

  Robust to entries that are zero or pass through zero (a tip near the hand-frame origin, a gravity
  torque of a hanging finger): the scale is the array's largest magnitude.
  """
  a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
  assert a.shape == b.shape, (a.shape, b.shape)
  return float(np.abs(a - b).max() / np.abs(b).max())


def rel_err_each(a, b) -> np.ndarray:
  """Per configuration: max|a - b| / max|b| over one configuration's entries; (n, ...) -> (n,)."""
  a = np.asarray(a, np.float64).reshape(len(a), -1)
  b = np.asarray(b, np.float64).reshape(len(b), -1)
  return np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)


FIELDS = ("tip", "jac", "mass", "gravity")


def ftm_batch(hand, qs: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
  """ftm_jax for all fingers at every configuration: jit(vmap(compiled_kinematics(...))), one compile.

  The configurations are cast to the MJX model's float type.
  """
  import jax
  import jax.numpy as jnp
  from ftm_jax.hand.kinematics import compiled_kinematics
  names = tuple(hand.fingers)
  fn = compiled_kinematics(hand, names, gravity=True)
  mx = hand.mjx_model
  dt = mx.body_pos.dtype
  batched = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
  out = batched(mx, tuple(jnp.asarray(qs[n], dt) for n in names))
  return {n: {k: np.asarray(getattr(r, k)) for k in FIELDS} for n, r in zip(names, out)}


SEED = 20240
DTYPES = ("float32", "float64")


def batch_configs(hand, dtype: str) -> dict[str, np.ndarray]:
  """The shared 1,000 configurations per finger, as float64 holding values exact in ``dtype``."""
  q = configs(hand, random_unit(SEED))
  return {f: v.astype(dtype).astype(np.float64) for f, v in q.items()}


class Results:
  """ftm_jax and MuJoCo C API results for one hand and one float type, at the same configurations.

  Attributes:
    hand: a Hand of that model, as loaded in this process (the oracle's model).
    q: finger -> (N, m) configurations, float64 (exactly the values ftm_jax saw).
    ftm: finger -> field -> (N, ...) ftm_jax results (None from ``results.reference``).
    ref: finger -> field -> (N, ...) C API results at ``q``.
  """

  def __init__(self, hand, q, ftm, ref):
    self.hand, self.q, self.ftm, self.ref = hand, q, ftm, ref


# Run by a subprocess: ftm_jax results for the hands in argv[2:], saved to argv[1]/<hand>.npz.
# JAX_ENABLE_X64 in its environment picks the float type.
_SCRIPT = """
import sys
from pathlib import Path
import numpy as np
sys.path.insert(0, {here!r})
import jax
import hand_testlib as c
dtype = "float64" if jax.config.jax_enable_x64 else "float32"
out = Path(sys.argv[1])
for which in sys.argv[2:]:
  hand = c.load(which)
  assert hand.mjx_model.body_pos.dtype == np.dtype(dtype), hand.mjx_model.body_pos.dtype
  q = c.batch_configs(hand, dtype)
  ftm = c.ftm_batch(hand, q)
  arrays = {{f"q/{{f}}": v for f, v in q.items()}}
  arrays.update({{f"{{f}}/{{k}}": v for f, d in ftm.items() for k, v in d.items()}})
  np.savez(out / (which + ".tmp.npz"), **arrays)
  (out / (which + ".tmp.npz")).rename(out / (which + ".npz"))
"""


class Worker:
  """The ftm_jax side for one float type, computed in a subprocess (JAX_ENABLE_X64=0 or 1).

  float64 this way cannot leak x64 into this process (and the MJX model is put while x64 is on);
  both compile in parallel with this process (the suite's other compiles), on a 2-core machine.
  """

  def __init__(self, dtype: str, out_dir: Path):
    self.out = out_dir
    hands = ["shadow"] + (["menagerie"] if MENAGERIE_XML.is_file() else [])
    env = {**os.environ, "JAX_ENABLE_X64": "1" if dtype == "float64" else "0",
           "JAX_PLATFORMS": "cpu"}
    code = _SCRIPT.format(here=str(Path(__file__).resolve().parent))
    self.log = open(out_dir / "worker.log", "w+b")
    self.proc = subprocess.Popen([sys.executable, "-c", code, str(out_dir), *hands], cwd=REPO,
                                 env=env, stdout=self.log, stderr=subprocess.STDOUT)

  def get(self, which: str) -> tuple[dict, dict]:
    path = self.out / f"{which}.npz"  # written atomically (rename) when that hand is done
    deadline = time.monotonic() + 900
    while not path.is_file() and self.proc.poll() is None and time.monotonic() < deadline:
      time.sleep(0.05)
    if not path.is_file():
      self.log.seek(0)
      raise AssertionError(f"ftm_jax subprocess failed (rc {self.proc.poll()}):\n"
                           + self.log.read().decode(errors="replace")[-4000:])
    with np.load(path) as z:
      q = {f: z[f"q/{f}"] for f in FINGERS}
      ftm = {f: {k: z[f"{f}/{k}"] for k in FIELDS} for f in FINGERS}
    return q, ftm

  def close(self):
    if self.proc.poll() is None:
      self.proc.kill()
      self.proc.wait()
    self.log.close()
