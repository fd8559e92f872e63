"""The problem's pieces: the sphere's contacts, rotations, the interpolation, the distance field."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax import FtmError
from ftm_jax.grasp import problem as gp


def test_sphere_contacts_are_on_the_sphere_and_a_tripod(shadow):
  p = gp.sphere_problem(0.025)
  assert p.contacts.shape == (3, 3) and p.fingers == ("thumb", "index", "middle")
  np.testing.assert_allclose(np.linalg.norm(p.contacts, axis=1), 0.025, atol=1e-12)
  np.testing.assert_allclose(p.normals * 0.025, p.contacts, atol=1e-12)
  # index-middle chord is the finger spacing; all three on one great circle (coplanar with centre)
  assert math.isclose(np.linalg.norm(p.contacts[1] - p.contacts[2]), 0.022, abs_tol=1e-12)
  assert abs(np.linalg.det(p.contacts)) < 1e-12
  # at the identity pose every finger's FMV points into the sphere (eq. 33 holds)
  for k, name in enumerate(p.fingers):
    d0 = np.asarray(shadow.fingers[name].spec.fmv)
    assert d0 @ (p.centre - p.contacts[k]) > 0
  # the thumb's FMV points at the centre
  d0 = np.asarray(shadow.fingers["thumb"].spec.fmv)
  np.testing.assert_allclose(-p.contacts[0] / 0.025, d0, atol=1e-12)


def test_bad_problems_raise_ftm_error():
  with pytest.raises(FtmError, match="contacts"):
    gp.make_problem(np.zeros((3, 2)), ["thumb"])
  with pytest.raises(FtmError, match="twice"):
    gp.make_problem(np.eye(3), ["thumb", "thumb"])
  with pytest.raises(FtmError, match="only 1 contacts"):
    gp.make_problem(np.ones((1, 3)), ["thumb", "index"])
  with pytest.raises(FtmError, match="radius"):
    gp.sphere_problem(-1.0)


def test_assignments_are_all_injective_maps():
  a = gp.assignments(2, 3)
  assert a.shape == (6, 2) == (gp.num_assignments(2, 3), 2)
  assert len({tuple(r) for r in a}) == 6 and all(r[0] != r[1] for r in a)


def test_quaternion_rotation_is_orthonormal_and_scale_free():
  rng = np.random.default_rng(0)
  for _ in range(20):
    u = rng.normal(size=4)
    r = np.asarray(gp.quaternion_to_matrix(jnp.asarray(u * 3.7)))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-5)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-5)
    phi = gp.quaternion_to_rotation_vector(u)
    np.testing.assert_allclose(np.abs(gp.rotation_vector_to_quaternion(phi)),
                               np.abs(u / np.linalg.norm(u)), atol=1e-9)
    pose = gp.ObjectPose(np.zeros(3), u / np.linalg.norm(u))
    np.testing.assert_allclose(pose.rotation_matrix(), r, atol=1e-5)


def test_interpolation_matches_the_map_query_and_is_differentiable(small_maps, sphere):
  fields = gp.fields_for(small_maps, sphere)
  fn = jax.jit(jax.vmap(gp.interpolate, in_axes=(None, None, None, None, 0)))  # one compile: the
  grad = jax.jit(jax.grad(lambda *a: gp.interpolate(*a)[1], argnums=4))         # grids are padded
  rng = np.random.default_rng(1)
  for i, name in enumerate(sphere.fingers):
    m = small_maps[name]
    args = (fields.grid[i], fields.shape[i], fields.origin[i], fields.voxel_size[i])
    pts = m.centers()[m.reachable][rng.integers(0, m.num_reachable, 300)]
    pts = pts + rng.uniform(-m.voxel_size, m.voxel_size, pts.shape)
    ftm, dist, reach = fn(*args, jnp.asarray(pts, jnp.float32))
    np.testing.assert_allclose(np.asarray(ftm), np.asarray(m.query(pts)), rtol=1e-5, atol=1e-5)
    idx, inside = m.voxel_of(pts)
    want = inside & m.reachable[tuple(np.clip(idx, 0, np.asarray(m.shape) - 1).T)]
    np.testing.assert_array_equal(np.asarray(reach), want)
    assert np.all(np.asarray(dist)[want] <= 3 ** 0.5 * m.voxel_size)  # corners: a diagonal away
    # off the grid the distance still pulls back in: its gradient is a unit vector
    g = np.asarray(grad(*args, jnp.asarray(m.origin - 0.05, jnp.float32)))
    assert np.all(np.isfinite(g)) and np.linalg.norm(g) > 0.5


def test_distance_transform_is_exact():
  rng = np.random.default_rng(2)
  mask = rng.uniform(size=(7, 6, 5)) < 0.05
  mask[3, 2, 1] = True
  d = gp.distance_transform(mask, 0.5)
  pts = np.argwhere(mask)
  grid = np.stack(np.meshgrid(*[np.arange(s) for s in mask.shape], indexing="ij"), -1)
  brute = np.min(np.linalg.norm(grid[..., None, :] - pts, axis=-1), axis=-1) * 0.5
  np.testing.assert_allclose(d, brute, atol=1e-12)
