"""The hand and the object in one MuJoCo model, and MuJoCo's own collision detection on it.

:func:`grasp_scene` loads the hand's MJCF with MuJoCo's ``MjSpec``, appends the object as a free
body (its :class:`~ftm_jax.grasp.objects.Shape`, mass, principal inertia and friction) and compiles
the model; the hand's collision geoms (:func:`ftm_jax.hand.links.collision_geoms`) get
``contype = conaffinity = 1`` (the bundled hand switches collisions off in its MJCF), the other hand
geoms 0, so MuJoCo's narrow phase sees exactly the links the searches model. :func:`collisions`
places the fingers and the object and reports every contact MuJoCo finds (``mj_fwdPosition``: its
distance, negative when penetrating), classified as fingertip-object (the touch the grasp intends),
other link-object, and link-link.

References:
  Todorov, Erez, Tassa, "MuJoCo: a physics engine for model-based control", IROS 2012.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from ftm_jax import cache
from ftm_jax.grasp import objects as go
from ftm_jax.grasp import problem as gp
from ftm_jax.grasp import rotations as gr
from ftm_jax.hand import links
from ftm_jax.errors import FtmError
from ftm_jax.hand.mjcf_assets import model_spec
from ftm_jax.hand.model import Hand, model_fingerprint

#: Name of the object's body, joint and geom in the scene.
OBJECT = "ftm_grasp_object"


class Scene(NamedTuple):
  """A compiled hand + object model.

  Attributes:
    model: the ``mujoco.MjModel`` (treat as read-only; simulations copy what they change).
    body: the object's body id.
    geom: the object's geom id.
    qpos_adr: address of the object's free joint in qpos (7: position, quaternion w x y z).
    dof_adr: address of its 6 DoFs in qvel.
    hand_geoms: (ngeom,) bool, the hand's collision geoms.
    designed: geom pairs (sorted id tuples) of the hand that already penetrate at its reference
      configuration ``qpos0`` (a model's designed overlaps, e.g. a proximal link reaching into the
      palm plate): not reported.
  """
  model: mujoco.MjModel
  body: int
  geom: int
  qpos_adr: int
  dof_adr: int
  hand_geoms: np.ndarray
  designed: frozenset = frozenset()


class Contact(NamedTuple):
  """A contact MuJoCo found.

  Attributes:
    kind: ``"fingertip-object"``, ``"link-object"`` or ``"link-link"``.
    geoms: the two geom names (or ``"geom <id>"``).
    bodies: their body names.
    finger: the grasping finger of the (first) hand geom, or None.
    depth: penetration (m; ``-dist``, negative for a gap within the margin).
    allowed: the penetration its kind allows (m).
  """
  kind: str
  geoms: tuple
  bodies: tuple
  finger: str | None
  depth: float
  allowed: float

  @property
  def excessive(self) -> bool:
    return self.depth > self.allowed


def _name(m, kind, i) -> str:
  return mujoco.mj_id2name(m, kind, i) or f"{'geom' if kind == mujoco.mjtObj.mjOBJ_GEOM else 'body'} {i}"


def _build(hand: Hand, shape: go.Shape, mass: float, friction: float) -> Scene:
  spec, _ = model_spec(hand.mjcf, source=hand.source)  # unusable meshes left out, as at load
  if model_fingerprint(spec.compile()) != hand.fingerprint:
    raise FtmError("the hand's model is not its MJCF file's (a redesigned hand, e.g. from "
                   "ftm_jax.design.design_hand): the grasp scene is built from the file, so save "
                   "the redesigned model as MJCF and load that to verify grasps with it",
                   source=hand.source, field="mjcf")
  body = spec.worldbody.add_body(name=OBJECT)
  body.add_freejoint(name=OBJECT)
  kind, size = go.mujoco_geom(shape)
  inertia = go.inertia(shape, mass)
  body.mass = float(mass)
  body.inertia = [float(v) for v in inertia]
  body.explicitinertial = True
  body.add_geom(name=OBJECT, type=getattr(mujoco.mjtGeom, kind), size=size,
                friction=[float(friction), 0.005, 0.0001], contype=1, conaffinity=1, condim=3,
                group=0, rgba=[0.6, 0.6, 0.65, 1.0])
  m = spec.compile()
  n_hand = hand.mj_model.ngeom
  on = links.collision_geoms(hand.mj_model)
  m.geom_contype[:n_hand] = on.astype(np.int32)
  m.geom_conaffinity[:n_hand] = on.astype(np.int32)
  m.geom_friction[:n_hand, 0] = float(friction)
  # MuJoCo's broad phase also reads each body's union of its geoms' bits (compiled aggregates)
  for attr in ("body_contype", "body_conaffinity"):
    if hasattr(m, attr):
      agg = getattr(m, attr)
      agg[:] = 0
      for g in range(m.ngeom):
        agg[m.geom_bodyid[g]] |= int(m.geom_contype[g] if attr == "body_contype"
                                     else m.geom_conaffinity[g])
  bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OBJECT)
  gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, OBJECT)
  jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, OBJECT)
  hand_geoms = np.zeros(m.ngeom, bool)
  hand_geoms[:n_hand] = on
  scene = Scene(m, bid, gid, int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid]), hand_geoms)
  d = mujoco.MjData(m)
  d.qpos[:hand.mj_model.nq] = hand.qpos0
  d.qpos[scene.qpos_adr:scene.qpos_adr + 7] = [1e3, 1e3, 1e3, 1.0, 0.0, 0.0, 0.0]  # far away
  mujoco.mj_fwdPosition(m, d)
  designed = frozenset(tuple(sorted((int(c.geom1), int(c.geom2)))) for c in d.contact[:d.ncon]
                       if c.dist < 0)
  return scene._replace(designed=designed)


def grasp_scene(hand: Hand, problem: gp.GraspProblem) -> Scene:
  """The hand with the problem's object (shape, mass, friction), compiled once per hand and object
  and kept in :mod:`ftm_jax.cache`.

  Raises:
    ValueError: the problem has no shape.
  """
  if problem.shape is None:
    raise ValueError("the problem has no object shape")
  key = ("grasp.scene", hand.fingerprint, problem.shape, float(problem.mass),
         float(problem.friction))
  return cache.program(key, lambda: _build(hand, problem.shape, problem.mass, problem.friction))


def object_qpos(hand: Hand, problem: gp.GraspProblem, pose: gr.ObjectPose) -> np.ndarray:
  """(7,) free-joint qpos of the object (its centre and orientation in the world frame)."""
  rot, org = np.asarray(hand.frame_rotation), np.asarray(hand.frame_origin)
  centre = rot @ pose.centre(problem) + org
  r_world = rot @ pose.rotation_matrix()
  quat = np.zeros(4)
  mujoco.mju_mat2Quat(quat, r_world.reshape(-1))
  return np.concatenate([centre, quat])


def place(scene: Scene, hand: Hand, problem: gp.GraspProblem, pose: gr.ObjectPose, q: dict,
          data: mujoco.MjData | None = None) -> mujoco.MjData:
  """MjData with the fingers at ``q`` (others at ``hand.qpos0``) and the object at ``pose``,
  after ``mj_fwdPosition`` (kinematics and collision detection)."""
  m = scene.model
  d = mujoco.MjData(m) if data is None else data
  d.qpos[:hand.mj_model.nq] = hand.qpos0
  for n, qn in q.items():
    d.qpos[hand.finger(n).qpos_adr] = np.asarray(qn, np.float64)
  d.qpos[scene.qpos_adr:scene.qpos_adr + 7] = object_qpos(hand, problem, pose)
  d.qvel[:] = 0
  mujoco.mj_fwdPosition(m, d)
  return d


def collisions(scene: Scene, hand: Hand, problem: gp.GraspProblem, pose: gr.ObjectPose, q: dict,
               *, tolerance: float, contact_tolerance: float, allowances: dict) -> list[Contact]:
  """Every contact MuJoCo detects with the fingers at ``q`` and the object at ``pose``.

  Args:
    scene: :func:`grasp_scene`.
    hand: the hand.
    problem: the problem.
    pose: the object pose.
    q: finger name -> configuration of the grasping fingers.
    tolerance: penetration allowed of link-link and link-object contacts (m).
    contact_tolerance: of a grasping finger's fingertip-body geoms against the object, beyond
      ``allowances[finger]`` (m).
    allowances: finger -> depth of its fingertip point inside its own fingertip-body geoms (m).

  Returns:
    The contacts (:class:`Contact`), deepest first.
  """
  m = scene.model
  d = place(scene, hand, problem, pose, q)
  tip_of = {int(hand.finger(n).tip_body): n for n in q}
  bodies_of = {}
  for n in q:
    for b in links.finger_bodies(hand, n):
      bodies_of[b] = n
  out = []
  for c in d.contact[:d.ncon]:
    g1, g2 = int(c.geom1), int(c.geom2)
    if tuple(sorted((g1, g2))) in scene.designed:
      continue
    if g2 == scene.geom:
      g1, g2 = g2, g1
    b1, b2 = int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])
    depth = -float(c.dist)
    if g1 == scene.geom:
      finger = bodies_of.get(b2)
      if b2 in tip_of:
        kind, allowed = "fingertip-object", allowances.get(tip_of[b2], 0.0) + contact_tolerance
      else:
        kind, allowed = "link-object", tolerance
    else:
      finger = bodies_of.get(b1, bodies_of.get(b2))
      kind, allowed = "link-link", tolerance
    out.append(Contact(kind, (_name(m, mujoco.mjtObj.mjOBJ_GEOM, g1),
                              _name(m, mujoco.mjtObj.mjOBJ_GEOM, g2)),
                       (_name(m, mujoco.mjtObj.mjOBJ_BODY, b1),
                        _name(m, mujoco.mjtObj.mjOBJ_BODY, b2)), finger, depth, allowed))
  return sorted(out, key=lambda c: -c.depth)
