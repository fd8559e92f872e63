"""Rotations of the search vector: orthonormal, scale-free, consistent with ObjectPose."""

import jax.numpy as jnp
import numpy as np
import pytest

from ftm_jax.grasp import rotations as gr


def test_quaternion_rotation_is_orthonormal_and_scale_free():
  rng = np.random.default_rng(0)
  for _ in range(20):
    u = rng.normal(size=4)
    r = np.asarray(gr.quaternion_to_matrix(jnp.asarray(u * 3.7)))
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-5)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-5)
    phi = gr.quaternion_to_rotation_vector(u)
    np.testing.assert_allclose(np.abs(gr.rotation_vector_to_quaternion(phi)),
                               np.abs(u / np.linalg.norm(u)), atol=1e-9)
    pose = gr.ObjectPose(np.zeros(3), u / np.linalg.norm(u))
    np.testing.assert_allclose(pose.rotation_matrix(), r, atol=1e-5)
