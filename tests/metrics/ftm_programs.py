"""Compiled ftm_jax programs shared by the metric test modules.

Compiling the exact-zonotope metrics (and their gradients) costs seconds per program on a 2-core CPU,
so the tests share these: every caller uses the index-finger shapes (J (3, 4), M (4, 4), C (4, 8),
limits (8,), R directions (R, 3), weights (R,), bias (4,)) and gets one compilation per dtype.
"""

from __future__ import annotations

import jax

import ftm_jax

R = 9  # directions per call (the paper's r)
ARGS = ("J", "M", "C", "f_min", "f_max", "D", "w", "bias")
GRAD_ARGNUMS = (0, 1, 2, 3, 4, 7)


def _fi(model):
  def fi(jac, mass, c, lo, hi, dirs, w, bias):
    return ftm_jax.force_index(jac, c, lo, hi, dirs, w, model=model, bias=bias)
  return fi


def _radius(jac, mass, c, lo, hi, dirs, w, bias):
  return ftm_jax.acceleration_radius(jac, mass, c, lo, hi, bias=bias)


METRICS = {"FI projection": _fi("projection"), "FI equilibrium": _fi("equilibrium"),
           "R(P_acc)": _radius}


@jax.jit
def everything(jac, mass, c, lo, hi, dirs, w, bias):
  """Peak forces and hits of both models, FI of both, R(P_acc) for one configuration."""
  out = {}
  for model in ("projection", "equilibrium"):
    z, hit = ftm_jax.peak_forces(jac, c, lo, hi, dirs, model=model, bias=bias, with_hit=True)
    out[model], out[model + " hit"] = z, hit
  for name, f in METRICS.items():
    out[name] = f(jac, mass, c, lo, hi, dirs, w, bias)
  return out


#: jit(jax.grad) of each metric w.r.t. J, M, C, f_min, f_max and bias.
GRADS = {name: jax.jit(jax.grad(f, argnums=GRAD_ARGNUMS)) for name, f in METRICS.items()}

assess = jax.jit(ftm_jax.assess, static_argnames="model")
