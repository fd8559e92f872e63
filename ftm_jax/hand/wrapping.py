"""Shortest tendon paths around wrapping spheres and cylinders: MuJoCo's spatial-tendon wrapping.

A tendon segment from ``x0`` to ``x1`` that passes a sphere or cylinder of radius r either clears it
(a straight segment) or wraps it: straight to a tangent point ``t0``, along the surface to ``t1``,
straight to ``x1``. In the geom's frame the problem is planar: the sphere's plane through its centre,
``x0`` and ``x1``; the cylinder's cross-section, the axial coordinate then interpolated along the
unrolled path (a helix, length ``sqrt(arc^2 + dz^2)``). In the plane, the tangent points of
``a`` are ``(r^2 a +- r sqrt(|a|^2 - r^2) a_perp) / |a|^2`` (the same side for ``b``), and of the two
candidate paths the one is taken that winds like the polyline ``a -> side -> b`` when the geom has a
side site (its arc ``r |w(a, side) + w(side, b) - w(a, t0) - w(t1, b)|``, w the signed winding angle),
else the shorter whose straight parts do not cross (its arc the angle from t0 to t1). No wrap
(length -1, points 0) when an endpoint is inside the circle, the radius or the segment is
degenerate, the segment clears the circle (with a side site: and winds like the polyline), or the
chosen path crosses itself.

Elementwise, on points given as 3-tuples of scalars (:func:`wrap_point`) or as arrays with a leading
axis of wraps (:func:`wrap_local`), with no dynamic indexing (the form XLA vectorises on the CPU);
equal to MuJoCo's C API and ``mjx``'s ``wrap`` (``tests/hand/test_tendons.py``).

References:
  MuJoCo documentation, "Tendon wrapping" (``mju_wrap``, ``mju_wrapCircle``).
"""

from __future__ import annotations

import jax.numpy as jnp

from ftm_jax.geometry import vec3

_MINVAL = 1e-15  # mjMINVAL


def _wind(px, py, qx, qy):
  """Signed angle from p to q about the origin, in (-pi, pi] (0 when either is zero)."""
  y, x = px * qy - py * qx, px * qx + py * qy
  nz = (x != 0) | (y != 0)
  return jnp.where(nz, jnp.arctan2(jnp.where(nz, y, 0.0), jnp.where(nz, x, 1.0)), 0.0)

def _crosses(ax, ay, bx, by, cx, cy, ex, ey):
  """Whether segment a-b crosses segment c-e (parallel segments: no)."""
  det = (ey - cy) * (bx - ax) - (ex - cx) * (by - ay)
  small = jnp.abs(det) < _MINVAL
  den = jnp.where(small, 1.0, det)
  s = ((ex - cx) * (ay - cy) - (ey - cy) * (ax - cx)) / den
  t = ((bx - ax) * (ay - cy) - (by - ay) * (ax - cx)) / den
  return ~small & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)


def circle(ax, ay, bx, by, sx, sy, has_side, r):
  """The path from a to b around the circle of radius r about the origin (planar, elementwise).

  Args:
    ax, ay, bx, by: the endpoints' coordinates, arrays of one shape.
    sx, sy: the side point (on the circle), used where ``has_side``.
    has_side: bool, whether the wrap has a side site.
    r: radius.

  Returns:
    ``(arc, t0x, t0y, t1x, t1y)``: the arc length on the circle (-1: no wrap) and the tangent
    points (0 where no wrap).
  """
  la, lb, r2 = ax * ax + ay * ay, bx * bx + by * by, r * r
  dx, dy = bx - ax, by - ay
  dd = dx * dx + dy * dy
  h = jnp.clip(-(dx * ax + dy * ay) / jnp.maximum(_MINVAL, dd), 0.0, 1.0)
  cx, cy = ax + h * dx, ay + h * dy
  clear = cx * cx + cy * cy > r2
  wside = _wind(ax, ay, sx, sy) + _wind(sx, sy, bx, by)
  straight = jnp.where(has_side, clear & (jnp.abs(wside - _wind(ax, ay, bx, by)) < jnp.pi), clear)
  ra = jnp.sqrt(jnp.maximum(_MINVAL, la - r2))
  rb = jnp.sqrt(jnp.maximum(_MINVAL, lb - r2))
  na, nb = jnp.maximum(_MINVAL, la), jnp.maximum(_MINVAL, lb)
  def tangents(sgn):
    tax = (ax * r2 + sgn * r * ay * ra) / na
    tay = (ay * r2 - sgn * r * ax * ra) / na
    tbx = (bx * r2 - sgn * r * by * rb) / nb
    tby = (by * r2 + sgn * r * bx * rb) / nb
    good = -((tax - tbx) ** 2 + (tay - tby) ** 2)
    good = jnp.where(_crosses(ax, ay, tax, tay, bx, by, tbx, tby), -10000.0, good)
    return tax, tay, tbx, tby, good
  p, m = tangents(1.0), tangents(-1.0)
  ccw = jnp.where(has_side, wside > 0, p[4] <= m[4])  # True: the sgn = -1 solution
  tax, tay, tbx, tby = (jnp.where(ccw, mi, pi) for pi, mi in zip(p[:4], m[:4]))
  crossing = _crosses(ax, ay, tax, tay, bx, by, tbx, tby)
  arc = wside - _wind(ax, ay, tax, tay) - _wind(tbx, tby, bx, by)
  cr = tay * tbx - tax * tby
  ang = jnp.arctan2(jnp.abs(cr), tax * tbx + tay * tby)  # in [0, pi]; acos would lose digits near 0
  flip = ((cr > 0) & ccw) | ((cr < 0) & ~ccw)
  ang = jnp.where(flip, 2 * jnp.pi - ang, ang)
  wlen = jnp.where(has_side, r * jnp.abs(arc), r * ang)
  bad = (la < r2) | (lb < r2) | (r < _MINVAL) | (dd < _MINVAL) | straight | crossing
  z = jnp.zeros_like(tax)
  return (jnp.where(bad, -1.0, wlen), jnp.where(bad, z, tax), jnp.where(bad, z, tay),
          jnp.where(bad, z, tbx), jnp.where(bad, z, tby))

def wrap_point(p0, p1, side, r, has_side, sphere: bool):
  """The tendon path from p0 to p1 around one sphere or cylinder, in the geom's own frame (centre
  at the origin; a cylinder's axis is z). Points are 3-tuples (:mod:`ftm_jax.geometry.vec3`) of
  scalars or of arrays of one shape, elementwise over it (:func:`wrap_local` passes the columns of
  W wraps).

  Args:
    p0, p1: the segment's ends.
    side: the side site (ignored where not ``has_side``).
    r: the radius.
    has_side: bool, whether the wrap has a side site.
    sphere: a sphere (True) or a cylinder (False), static.

  Returns:
    ``(length, t0, t1)``: the length of the wrapped part (-1: no wrap) and the tangent points
    (3-tuples; 0 where no wrap).
  """
  near = (vec3.norm(p0) < _MINVAL) | (vec3.norm(p1) < _MINVAL)
  if sphere:
    def unit(v):
      n = vec3.norm(v)
      return vec3.scale(1.0 / jnp.where(n < _MINVAL, 1.0, n), v), n
    a0, _ = unit(p0)
    nrm, nn = unit(vec3.cross(p0, p1))
    # ones with a 0 at a0's first largest entry (jnp.argmax's choice)
    first = (a0[0] >= a0[1]) & (a0[0] >= a0[2])
    second = ~first & (a0[1] >= a0[2])
    alt = (jnp.where(first, 0.0, 1.0), jnp.where(second, 0.0, 1.0),
           jnp.where(first | second, 1.0, 0.0))
    alt, _ = unit(vec3.cross(a0, alt))
    nrm = vec3.where(nn < _MINVAL, alt, nrm)
    a1, _ = unit(vec3.cross(nrm, a0))
    proj = lambda v: (vec3.dot(v, a0), vec3.dot(v, a1))
  else:
    proj = lambda v: (v[0], v[1])
  (ax, ay), (bx, by), (sx, sy) = proj(p0), proj(p1), proj(side)
  sn = jnp.sqrt(sx * sx + sy * sy)
  tiny = sn < _MINVAL
  sx = jnp.where(tiny, 1.0, sx / jnp.where(tiny, 1.0, sn)) * r
  sy = jnp.where(tiny, 0.0, sy / jnp.where(tiny, 1.0, sn)) * r
  wlen, tax, tay, tbx, tby = circle(ax, ay, bx, by, sx, sy, has_side, r)
  bad = near | (wlen < 0)
  if sphere:
    t0 = vec3.add(vec3.scale(tax, a0), vec3.scale(tay, a1))
    t1 = vec3.add(vec3.scale(tbx, a0), vec3.scale(tby, a1))
  else:
    l0 = jnp.sqrt((p0[0] - tax) ** 2 + (p0[1] - tay) ** 2)
    l1 = jnp.sqrt((p1[0] - tbx) ** 2 + (p1[1] - tby) ** 2)
    tot = l0 + wlen + l1
    tot = tot + _MINVAL * (tot == 0)
    z0 = p0[2] + (p1[2] - p0[2]) * l0 / tot
    z1 = p0[2] + (p1[2] - p0[2]) * (l0 + wlen) / tot
    wlen = jnp.sqrt(wlen * wlen + (z1 - z0) ** 2)
    t0, t1 = (tax, tay, z0), (tbx, tby, z1)
  zero = (0.0, 0.0, 0.0)
  return jnp.where(bad, -1.0, wlen), vec3.where(bad, zero, t0), vec3.where(bad, zero, t1)


def wrap_local(p0, p1, side, r, has_side, sphere: bool):
  """:func:`wrap_point` of W wraps given as arrays.

  Args:
    p0, p1: (W, 3) the segments' ends, each in its geom's frame.
    side: (W, 3) side sites (ignored where not ``has_side``).
    r: (W,) radii.
    has_side: (W,) bool.
    sphere: spheres (True) or cylinders (False), static.

  Returns:
    ``(length, t0, t1)``: (W,) length of the wrapped part (-1: no wrap), (W, 3) the tangent points
    (0 where no wrap).
  """
  cols = lambda v: (v[:, 0], v[:, 1], v[:, 2])
  wlen, t0, t1 = wrap_point(cols(p0), cols(p1), cols(side), r, has_side, sphere)
  return wlen, jnp.stack(t0, -1), jnp.stack(t1, -1)


def wrap(x0, x1, gpos, gmat, r, side, has_side, sphere: bool):
  """:func:`wrap_local` of points in the world frame.

  Args:
    x0, x1: (W, 3) the segment's ends (world).
    gpos: (W, 3) the geoms' centres; gmat: (W, 3, 3) their orientations (columns: axes).
    r: (W,) radii.
    side: (W, 3) side sites (world; ignored where not ``has_side``).
    has_side: (W,) bool.
    sphere: spheres (True) or cylinders (False), static.

  Returns:
    ``(length, t0, t1)``: (W,) length of the wrapped part (-1: no wrap), (W, 3) the tangent points
    (world; 0 where no wrap).
  """
  loc = lambda x: jnp.sum(gmat * (x - gpos)[:, :, None], axis=1)  # gmat^T (x - gpos)
  wlen, t0, t1 = wrap_local(loc(x0), loc(x1), loc(side), r, has_side, sphere)
  glob = lambda t: jnp.sum(gmat * t[:, None, :], axis=-1) + gpos
  bad = (wlen < 0)[:, None]
  return wlen, jnp.where(bad, 0.0, glob(t0)), jnp.where(bad, 0.0, glob(t1))
