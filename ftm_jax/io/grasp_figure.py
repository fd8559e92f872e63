"""A picture of a grasp answer (the paper's Fig. 7): workspaces, object, contacts, fingers in pose.

Imports matplotlib (the ``plots`` extra) when called; nothing in the core imports this module.

References:
  Li et al. 2024, Fig. 7.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import mujoco

from ftm_jax.errors import FtmError
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp.result import GraspResult
from ftm_jax.hand.model import Hand
from ftm_jax.hand.mujoco_c import mj_data_at
from ftm_jax.io.plots import save_png

COLOURS = {"thumb": "tab:red", "index": "tab:blue", "middle": "tab:green", "ring": "tab:purple",
           "little": "tab:orange"}


def finger_polylines(hand: Hand, q: dict) -> dict:
  """Finger name -> (k, 3) hand-frame polyline: the finger's joint bodies (base first), fingertip.

  Body positions come from MuJoCo's C API (``mj_kinematics`` on ``hand.mj_model``) at the given
  configurations (other joints at ``hand.qpos0``), moved into the hand frame with
  ``hand.frame_rotation`` / ``hand.frame_origin``.

  Args:
    hand: the hand.
    q: finger name -> (m,) configuration.

  Returns:
    finger name -> polyline points (m).
  """
  m = hand.mj_model
  d = mj_data_at(hand, q)
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  out = {}
  for n in q:
    f = hand.finger(n)
    bodies = []
    for j in f.joint_names:
      b = int(m.jnt_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)])
      if b not in bodies:
        bodies.append(b)
    if f.tip_body not in bodies:
      bodies.append(int(f.tip_body))
    pts = [d.xpos[b].copy() for b in bodies]
    pts.append(d.xpos[f.tip_body] + d.xmat[f.tip_body].reshape(3, 3) @ f.tip_offset)
    out[n] = (np.asarray(pts) - org) @ rot
  return out


def grasp_figure(hand: Hand, maps: dict, problem: gp.GraspProblem, result: GraspResult, path, *,
                 q: dict | None = None, title: str | None = None, max_points: int = 3000,
                 seed: int = 0) -> Path:
  """Draw a grasp answer in 3D and save it.

  Fingertip workspaces (reachable voxel centres of each finger, a light random subsample), the object
  (a sphere of radius ``problem.size`` for a ``"sphere"`` problem, else its contacts' hull points),
  the contacts (filled: assigned, with the finger's FMV as an arrow; hollow: unused), and each finger
  as a polyline through its bodies in configuration ``q`` (e.g. from
  :func:`ftm_jax.grasp.verify.verify_grasp`; without it, the map's stored configuration of the
  contact's voxel).

  Args:
    hand: the hand.
    maps: finger name -> map.
    problem: the problem.
    result: a feasible :class:`~ftm_jax.grasp.search.GraspResult`.
    path: image file to write (PNG; ``.png`` appended when missing, written atomically).
    q: optional finger name -> configuration to draw.
    title: figure title.
    max_points: workspace points drawn per finger.
    seed: subsampling seed.

  Returns:
    The path written (:func:`ftm_jax.io.plots.png_path`).
  """
  import matplotlib
  matplotlib.use("Agg")
  import matplotlib.pyplot as plt

  if not result.feasible:
    raise FtmError("the grasp result is not feasible: nothing to draw", field="result")
  if q is None:
    q = {n: maps[n].stored_q(result.contacts[n]) for n in problem.fingers}
  rng = np.random.default_rng(seed)
  fig = plt.figure(figsize=(9, 8))
  ax = fig.add_subplot(projection="3d")
  mm = 1000.0
  for n in problem.fingers:
    c = maps[n].centers()[maps[n].reachable]
    if len(c) > max_points:
      c = c[rng.choice(len(c), max_points, replace=False)]
    ax.scatter(*(mm * c.T), s=4, alpha=0.25, color=COLOURS.get(n, "grey"), linewidths=0)
  pose = result.pose
  centre = pose.centre(problem)
  if problem.name == "sphere":
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, np.pi, 20))
    r = problem.size
    xs = centre[0] + r * np.cos(u) * np.sin(v)
    ys = centre[1] + r * np.sin(u) * np.sin(v)
    zs = centre[2] + r * np.cos(v)
    ax.plot_surface(mm * xs, mm * ys, mm * zs, color="0.6", alpha=0.25, linewidth=0)
  world = pose.transform(problem.contacts)
  used = set(result.assignment.values())
  for k, p in enumerate(world):
    if k not in used:
      ax.scatter(*(mm * p), s=40, facecolors="none", edgecolors="k")
  for n in problem.fingers:
    p = result.contacts[n]
    col = COLOURS.get(n, "k")
    ax.scatter(*(mm * p), s=60, color=col, edgecolors="k", depthshade=False, label=n)
    d0 = np.asarray(maps[n].directions[0])
    ax.quiver(*(mm * p), *(10.0 * d0), color=col, arrow_length_ratio=0.3)
  lines = finger_polylines(hand, q)
  for n, line in lines.items():
    ax.plot(*(mm * line.T), "-o", color=COLOURS.get(n, "k"), lw=2.5, ms=3)
  bases = np.asarray([line[0] for line in lines.values()])
  if len(bases) > 1:  # the palm, as the outline through the fingers' base bodies
    ax.plot(*(mm * bases.T), "-", color="0.4", lw=4, alpha=0.6)
  ax.set_xlabel("X (mm)")
  ax.set_ylabel("Y (mm)")
  ax.set_zlabel("Z (mm)")
  pts = np.concatenate([mm * world, *[mm * ln for ln in lines.values()]])
  mid, half = pts.mean(axis=0), max(np.ptp(pts, axis=0).max() / 2, 30.0)
  for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
    setter(c - half, c + half)
  ax.legend(loc="upper left")
  what = ("eq. 32" if getattr(result, "quality", "ftm") == "ftm"
          else "wrench quality (N)")
  ax.set_title(title or f"{problem.name}: {what} = {result.objective:.4g} ({result.method})")
  return save_png(fig, path, dpi=120, bbox_inches="tight")
