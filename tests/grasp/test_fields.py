"""The maps' fields: interpolation equal to the map's query, the exact distance transform."""

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.grasp import fields as gf


def test_interpolation_matches_the_map_query_and_is_differentiable(small_maps, sphere):
  fields = gf.fields_for(small_maps, sphere)
  fn = jax.jit(jax.vmap(gf.interpolate, in_axes=(None, None, None, None, 0)))  # one compile: the
  grad = jax.jit(jax.grad(lambda *a: gf.interpolate(*a)[1], argnums=4))         # grids are padded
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
  d = gf.distance_transform(mask, 0.5)
  pts = np.argwhere(mask)
  grid = np.stack(np.meshgrid(*[np.arange(s) for s in mask.shape], indexing="ij"), -1)
  brute = np.min(np.linalg.norm(grid[..., None, :] - pts, axis=-1), axis=-1) * 0.5
  np.testing.assert_allclose(d, brute, atol=1e-12)
