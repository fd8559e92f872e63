"""The grasp held in MuJoCo (ftm_jax.grasp.simulate), with short hold and ramp times.

Oracles: an object no finger touches falls (free fall covers the 3 mm tolerance in 25 ms), so it is
held in no direction and holds no disturbance; on the verified grasp, the summary is consistent
with the six directions (held iff all held; the largest disturbance is the smallest over them and
no more than the ramp reached) and the run is deterministic (MuJoCo's step is).
"""

import numpy as np

from ftm_jax.grasp import simulate_grasp, verify_grasp

SHORT = dict(hold_time=0.1, ramp_time=0.2, settle_time=0.05)


def test_untouched_object_falls_in_every_direction(shadow, small_maps, sphere, grasp):
  shift = np.array([0.0, 0.0, 0.06])  # 6 cm above the grasp: out of every fingertip's reach
  far = grasp._replace(contacts={n: c + shift for n, c in grasp.contacts.items()},
                       pose=grasp.pose._replace(position=grasp.pose.position + shift))
  q = {n: small_maps[n].stored_q(grasp.contacts[n]) for n in sphere.fingers}
  sim = simulate_grasp(shadow, sphere, far, q, **SHORT)
  assert not sim.held and sim.largest_disturbance == 0.0
  for d in sim.directions:
    assert not d.held and d.disturbance == 0.0
    # it left the tolerance within the hold (free fall: 3 mm after sqrt(2 * 3e-3 / 9.81) = 25 ms)
    assert d.slipped_at is not None and d.slipped_at <= 0.05
  assert sim.status.startswith("slipped under gravity along +x, +y, +z, -x, -y, -z")


def test_simulation_summary_is_consistent_and_deterministic(shadow, small_maps, sphere, verified):
  res = verified if verified.feasible else verified.alternatives[0]
  q = {n: c.q for n, c in res.verification.fingers.items()}
  sim = simulate_grasp(shadow, sphere, res, q, **SHORT)
  assert len(sim.directions) == 6
  assert sim.held == all(d.held for d in sim.directions)
  assert sim.largest_disturbance == min(d.disturbance for d in sim.directions)
  top = sim.settings["ramp_rate_n_per_s"] * SHORT["ramp_time"]
  for d in sim.directions:
    assert 0.0 <= d.disturbance <= top + 1e-9
    assert d.held or d.disturbance == 0.0
  again = simulate_grasp(shadow, sphere, res, q, **SHORT)
  assert [d._asdict() for d in again.directions] == [d._asdict() for d in sim.directions]
