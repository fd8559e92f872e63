"""The IK steps: damped least squares toward a target, joint clamping, the nullspace basis and the
refinement step (against plain linear algebra and MuJoCo's C kinematics)."""

import jax
import jax.numpy as jnp
import numpy as np

from ftm_jax.hand import ik
from ftm_jax.hand.mujoco_c import mujoco_kinematics


def test_nullspace_basis_is_orthonormal_and_in_the_nullspace():
  rng = np.random.default_rng(0)
  basis = jax.jit(jax.vmap(ik.nullspace_basis))
  for m in (4, 5):
    jac = rng.standard_normal((8, 3, m))
    u = np.asarray(basis(jnp.asarray(jac)))[0]
    jac = jac[0]
    assert u.shape == (m, m - 3)
    np.testing.assert_allclose(u.T @ u, np.eye(m - 3), atol=1e-5)
    np.testing.assert_allclose(jac @ u, 0.0, atol=1e-5)




def test_dls_correction_is_the_damped_least_squares_solution():
  """``J^T (J J^T + l^2 I)^{-1} e`` equals the minimiser of ``|J dq - e|^2 + l^2 |dq|^2``."""
  rng = np.random.default_rng(3)
  for m in (3, 4, 5):
    jac, err = rng.standard_normal((3, m)), rng.standard_normal(3)
    lam2 = 1e-2 ** 2 * np.trace(jac @ jac.T) / 3
    want = np.linalg.solve(jac.T @ jac + lam2 * np.eye(m), jac.T @ err)
    with jax.enable_x64(True):
      got = np.asarray(ik.dls_correction(jnp.asarray(jac), jnp.asarray(err), 1e-2))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_dls_steps_reach_a_reachable_target_within_the_limits(shadow):
  """Repeated clamped DLS steps on MuJoCo's C kinematics bring the index fingertip onto the tip of
  another configuration, and every iterate stays inside the joint limits."""
  f = shadow.finger("index")
  rng = np.random.default_rng(4)
  lo, hi = f.q_min, f.q_max
  goal_q = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=lo.shape)
  target = mujoco_kinematics(shadow, {"index": goal_q})["index"][0]
  q = lo + (hi - lo) * 0.5
  step = jax.jit(lambda j, e, q: ik.clamped_step(j, e, q, jnp.asarray(lo), jnp.asarray(hi), 1e-2,
                                                 0.01))
  for _ in range(60):
    tip, jac, _ = mujoco_kinematics(shadow, {"index": q})["index"]
    q = np.asarray(step(jnp.asarray(jac, jnp.float32), jnp.asarray(target - tip, jnp.float32),
                        jnp.asarray(q, jnp.float32)), np.float64)
    assert np.all(q > lo) and np.all(q < hi)
  tip = mujoco_kinematics(shadow, {"index": q})["index"][0]
  assert np.linalg.norm(tip - target) < 1e-5
