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

Elementwise over a leading axis of wraps, with no dynamic indexing (the form XLA vectorises on the
CPU); equal to MuJoCo's C API and ``mjx``'s ``wrap`` (``tests/hand/test_wrapping.py``).

References:
  MuJoCo documentation, "Tendon wrapping" (``mju_wrap``, ``mju_wrapCircle``).
"""

from __future__ import annotations

import jax.numpy as jnp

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

def wrap_local(p0, p1, side, r, has_side, sphere: bool):
  """The tendon path from p0 to p1 around W spheres or cylinders, in each geom's own frame (centre
  at the origin; a cylinder's axis is z).

  Args:
    p0, p1: (W, 3) the segment's ends.
    side: (W, 3) side sites (ignored where not ``has_side``).
    r: (W,) radii.
    has_side: (W,) bool.
    sphere: spheres (True) or cylinders (False), static.

  Returns:
    ``(length, t0, t1)``: (W,) length of the wrapped part (-1: no wrap), (W, 3) the tangent points
    (0 where no wrap).
  """
  near = (jnp.linalg.norm(p0, axis=-1) < _MINVAL) | (jnp.linalg.norm(p1, axis=-1) < _MINVAL)
  if sphere:
    def unit(v):
      n = jnp.linalg.norm(v, axis=-1, keepdims=True)
      return v / jnp.where(n < _MINVAL, 1.0, n), n[..., 0]
    a0, _ = unit(p0)
    nrm, nn = unit(jnp.cross(p0, p1))
    alt = jnp.where(jnp.arange(3) == jnp.argmax(a0, axis=-1, keepdims=True), 0.0, 1.0)
    alt, _ = unit(jnp.cross(a0, alt))
    nrm = jnp.where((nn < _MINVAL)[:, None], alt, nrm)
    a1, _ = unit(jnp.cross(nrm, a0))
    proj = lambda v: (jnp.sum(v * a0, -1), jnp.sum(v * a1, -1))
  else:
    proj = lambda v: (v[:, 0], v[:, 1])
  (ax, ay), (bx, by), (sx, sy) = proj(p0), proj(p1), proj(side)
  sn = jnp.sqrt(sx * sx + sy * sy)
  tiny = sn < _MINVAL
  sx = jnp.where(tiny, 1.0, sx / jnp.where(tiny, 1.0, sn)) * r
  sy = jnp.where(tiny, 0.0, sy / jnp.where(tiny, 1.0, sn)) * r
  wlen, tax, tay, tbx, tby = circle(ax, ay, bx, by, sx, sy, has_side, r)
  bad = near | (wlen < 0)
  if sphere:
    t0 = a0 * tax[:, None] + a1 * tay[:, None]
    t1 = a0 * tbx[:, None] + a1 * tby[:, None]
  else:
    l0 = jnp.sqrt((p0[:, 0] - tax) ** 2 + (p0[:, 1] - tay) ** 2)
    l1 = jnp.sqrt((p1[:, 0] - tbx) ** 2 + (p1[:, 1] - tby) ** 2)
    tot = l0 + wlen + l1
    tot = tot + _MINVAL * (tot == 0)
    z0 = p0[:, 2] + (p1[:, 2] - p0[:, 2]) * l0 / tot
    z1 = p0[:, 2] + (p1[:, 2] - p0[:, 2]) * (l0 + wlen) / tot
    wlen = jnp.sqrt(wlen * wlen + (z1 - z0) ** 2)
    t0 = jnp.stack([tax, tay, z0], -1)
    t1 = jnp.stack([tbx, tby, z1], -1)
  return (jnp.where(bad, -1.0, wlen), jnp.where(bad[:, None], 0.0, t0),
          jnp.where(bad[:, None], 0.0, t1))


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
