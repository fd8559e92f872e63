"""Two designs (or two maps of one hand) compared: per-finger statistics side by side, histograms,
and the difference of FtM on the voxels both reach, in the viewer of :mod:`ftm_jax.io.view`.

The statistics (:func:`finger_statistics`, :func:`difference`, :func:`compare_maps`) are numpy only;
:func:`report` writes the self-contained HTML page (plotly, the ``view`` extra). DMI and FtM of two
maps of a finger are put on one scale first: both are renormalised by ``R_ref = max(R_max A,
R_max B)`` (:func:`ftm_jax.maps.compare.renormalised_ftm`), so that a design whose fastest candidate
is faster does not look worse everywhere; the page says when this changed a value.

References:
  Li et al. 2024, eqs. 20 and 24.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, replace

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from ftm_jax.errors import FtmError
from ftm_jax.hand.model import Hand
from ftm_jax.io import view as view_mod
from ftm_jax.maps.compare import renormalised_ftm
from ftm_jax.maps.ftm_map import FtmMap

#: Percentiles of FtM reported per finger (the page's table shows :data:`TABLE_PERCENTILES`).
PERCENTILES = (5, 25, 50, 75, 95)
TABLE_PERCENTILES = (5, 50, 95)
#: The compared quantities: (key, label, unit).
QUANTITIES = (("ftm", "FtM", "N"), ("fi", "FI", "N"), ("dmi", "DMI", ""), ("jli", "JLI", ""))
COLORS = ("#5b7bb8", "#e8912d")


def _rescaled(m: FtmMap, name: str, r_ref: float | None) -> np.ndarray:
  """A field of ``m`` with DMI-carrying fields (DMI, FtM) renormalised by ``r_ref``."""
  if r_ref is None or name not in ("dmi", "ftm"):
    return np.asarray(getattr(m, name), np.float64)
  if name == "ftm":
    return renormalised_ftm(m, r_ref)
  return np.asarray(m.dmi, np.float64) * (float(m.r_max) / float(r_ref))


def finger_statistics(m: FtmMap, r_ref: float | None = None) -> dict:
  """Reachable volume and metric statistics of one finger's map, over its reachable voxels.

  Args:
    m: the map.
    r_ref: DMI reference to renormalise DMI and FtM by (None: the map's own ``R_max``).

  Returns:
    ``voxels``, ``volume_cm3``, ``ftm_mean``, ``ftm_p5`` ... ``ftm_p95``, ``ftm_max``, ``fi_min``,
    ``fi_max``, ``dmi_min``, ``dmi_max``, ``jli_mean``, ``r_max``; metrics 0 for an empty map.
  """
  r = np.asarray(m.reachable, bool)
  n = int(r.sum())
  out = {"voxels": n, "volume_cm3": n * m.voxel_size ** 3 * 1e6, "r_max": float(m.r_max)}
  ftm = _rescaled(m, "ftm", r_ref)[r]
  fi, dmi, jli = (_rescaled(m, k, r_ref)[r] for k in ("fi", "dmi", "jli"))
  out["ftm_mean"] = float(ftm.mean()) if n else 0.0
  for p in PERCENTILES:
    out[f"ftm_p{p}"] = float(np.percentile(ftm, p)) if n else 0.0
  out["ftm_max"] = float(ftm.max()) if n else 0.0
  out["fi_min"], out["fi_max"] = (float(fi.min()), float(fi.max())) if n else (0.0, 0.0)
  out["dmi_min"], out["dmi_max"] = (float(dmi.min()), float(dmi.max())) if n else (0.0, 0.0)
  out["jli_mean"] = float(jli.mean()) if n else 0.0
  return out


@dataclass(frozen=True)
class Difference:
  """Two maps of one finger on the voxels both reach.

  Attributes:
    finger: the finger.
    ijk: (N, 3) grid indices of the common voxels in map A's grid.
    a, b: quantity -> (N,) values of A and B there (DMI and FtM on the common scale ``r_ref``).
    r_ref: the common DMI reference.
    only_a, only_b: voxels only A (only B) reaches.
  """
  finger: str
  ijk: np.ndarray
  a: dict
  b: dict
  r_ref: float
  only_a: int
  only_b: int

  def delta(self, name: str) -> np.ndarray:
    """B - A of a quantity on the common voxels."""
    return self.b[name] - self.a[name]


def _offset(a: FtmMap, b: FtmMap) -> np.ndarray:
  """B's grid index of A's voxel (0, 0, 0), checking that the two grids share voxel centres."""
  if not np.isclose(a.voxel_size, b.voxel_size, rtol=1e-9, atol=0.0):
    raise FtmError(f"the maps' voxel sizes differ ({a.voxel_size * 1000:g} mm and "
                   f"{b.voxel_size * 1000:g} mm): voxels cannot be matched", finger=a.finger)
  shift = (np.asarray(a.origin, np.float64) - np.asarray(b.origin, np.float64)) / a.voxel_size
  off = np.rint(shift)
  if np.abs(shift - off).max() > 1e-6:
    raise FtmError("the maps' grids are offset by a fraction of a voxel: voxels cannot be matched",
                   finger=a.finger)
  return off.astype(np.int64)


def difference(a: FtmMap, b: FtmMap) -> Difference:
  """Match the voxels of two maps of one finger and take both maps' values on the common ones.

  Args:
    a, b: maps of the same finger with the same voxel size (grids on one lattice, as ``build_map``
      makes them; their extents may differ).

  Returns:
    The :class:`Difference`.

  Raises:
    FtmError: if the fingers differ or the grids cannot be matched.
  """
  if a.finger != b.finger:
    raise FtmError(f"cannot compare finger {a.finger!r} with finger {b.finger!r}")
  off = _offset(a, b)
  ia = np.argwhere(np.asarray(a.reachable, bool))
  ib = ia + off
  inside = np.all((ib >= 0) & (ib < np.asarray(b.shape)), axis=1)
  hit = np.zeros(len(ia), bool)
  hit[inside] = np.asarray(b.reachable, bool)[tuple(ib[inside].T)]
  r_ref = max(float(a.r_max), float(b.r_max))
  ta, tb = tuple(ia[hit].T), tuple(ib[hit].T)
  va = {k: _rescaled(a, k, r_ref)[ta] for k, _, _ in QUANTITIES}
  vb = {k: _rescaled(b, k, r_ref)[tb] for k, _, _ in QUANTITIES}
  n = int(hit.sum())
  return Difference(finger=a.finger, ijk=ia[hit], a=va, b=vb, r_ref=r_ref,
                    only_a=int(len(ia) - n), only_b=int(b.num_reachable - n))


def compare_maps(maps_a: dict, maps_b: dict) -> dict:
  """Per-finger statistics of two sets of maps side by side, and their difference.

  Args:
    maps_a, maps_b: finger -> FtmMap (e.g. two designs of one hand).

  Returns:
    finger -> ``{"a": stats or None, "b": stats or None, "r_ref": float or None,
    "common": {...} or None, "note": str}``, fingers in A's order then B's. ``stats`` are
    :func:`finger_statistics` on the common scale; ``common`` has ``voxels``, ``only_a``,
    ``only_b`` and ``dftm_mean``, ``dftm_p5``, ``dftm_p50``, ``dftm_p95``, ``b_higher`` (the
    fraction of common voxels where B's FtM is higher), ``a_higher``. A finger in only one set, or
    whose grids cannot be matched, has ``common`` None and a ``note`` saying why.

  Raises:
    FtmError: if the two sets have no finger in common.
  """
  names = list(maps_a) + [n for n in maps_b if n not in maps_a]
  if not set(maps_a) & set(maps_b):
    raise FtmError(f"the two sets of maps have no finger in common ({sorted(maps_a)} and "
                   f"{sorted(maps_b)})")
  out = {}
  for n in names:
    a, b = maps_a.get(n), maps_b.get(n)
    r_ref = max(float(a.r_max), float(b.r_max)) if a is not None and b is not None else None
    row = {"a": None if a is None else finger_statistics(a, r_ref),
           "b": None if b is None else finger_statistics(b, r_ref),
           "r_ref": r_ref, "common": None, "note": "", "difference": None}
    if a is None or b is None:
      row["note"] = f"only in {'B' if a is None else 'A'}"
    else:
      try:
        d = difference(a, b)
      except FtmError as e:
        row["note"] = str(e)
      else:
        dftm = d.delta("ftm")
        k = len(dftm)
        pct = (lambda p: float(np.percentile(dftm, p))) if k else (lambda p: 0.0)
        row["difference"] = d
        row["common"] = {"voxels": k, "only_a": d.only_a, "only_b": d.only_b,
                         "dftm_mean": float(dftm.mean()) if k else 0.0, "dftm_p5": pct(5),
                         "dftm_p50": pct(50), "dftm_p95": pct(95),
                         "b_higher": float((dftm > 0).mean()) if k else 0.0,
                         "a_higher": float((dftm < 0).mean()) if k else 0.0}
        if a.r_max != b.r_max:
          row["note"] = (f"DMI and FtM of both on R_ref = {r_ref:.4g} m/s² (R_max A "
                         f"{a.r_max:.4g}, B {b.r_max:.4g})")
    out[n] = row
  return out


# ------------------------------------------------------------------------------------------ page

def _num(x: float, digits: int = 3) -> str:
  return f"{x:,.{digits}g}" if abs(x) < 1e4 else f"{x:,.0f}"


def _pair(a: dict | None, b: dict | None, key: str, digits: int = 3, lo: str | None = None) -> str:
  """A cell holding A's value, B's value and the change (``lo``: a range ``lo``-``key``)."""
  fmt = (lambda s: f"{_num(s[lo], digits)}&ndash;{_num(s[key], digits)}") if lo else \
      (lambda s: _num(s[key], digits))
  va = fmt(a) if a else "&ndash;"
  vb = fmt(b) if b else "&ndash;"
  change = ""
  if a and b:
    d = b[key] - a[key]
    cls = "ftm-up" if d > 0 else ("ftm-down" if d < 0 else "ftm-same")
    rel = f"{d / abs(a[key]) * 100:+.1f} %" if a[key] else f"{d:+.3g}"
    change = f'<div class="{cls}">{"max " if lo else ""}{rel}</div>'
  return f"<td><div>{va}</div><div>{vb}</div>{change}</td>"


def statistics_table(stats: dict, labels=("A", "B")) -> str:
  """The per-finger statistics of :func:`compare_maps` as an HTML table: a row per finger, each
  cell A's value over B's and the relative change; then the voxels both reach and FtM B - A there.
  Notes (a common DMI scale, fingers in one set only) follow the table."""
  la, lb = (html.escape(x) for x in labels)
  cols = [("volume_cm3", "reachable volume (cm³)", 4, None), ("ftm_mean", "FtM mean (N)", 3, None)]
  cols += [(f"ftm_p{p}", f"FtM p{p} (N)", 3, None) for p in TABLE_PERCENTILES]
  cols += [("ftm_max", "FtM max (N)", 3, None), ("fi_max", "FI range (N)", 4, "fi_min"),
           ("dmi_max", "DMI range", 3, "dmi_min"), ("jli_mean", "JLI mean", 3, None)]
  head = ("<tr><th>finger</th><th></th>" + "".join(f"<th>{t}</th>" for _, t, _, _ in cols)
          + f"<th>voxels: both / only {la} / only {lb}</th><th>FtM {lb} &minus; {la} where both "
          f"reach (N): median (p5 to p95)</th><th>FtM higher in {lb} / {la}</th></tr>")
  rows, notes = [head], []
  for finger, row in stats.items():
    a, b, c = row["a"], row["b"], row["common"]
    cells = "".join(_pair(a, b, key, digits, lo) for key, _, digits, lo in cols)
    if c:
      extra = (f"<td>{c['voxels']:,} / {c['only_a']:,} / {c['only_b']:,}</td>"
               f"<td>{c['dftm_p50']:+.3g} ({c['dftm_p5']:+.3g} to {c['dftm_p95']:+.3g})</td>"
               f"<td>{c['b_higher'] * 100:.1f} % / {c['a_higher'] * 100:.1f} %</td>")
    else:
      extra = '<td colspan="3">&ndash;</td>'
    rows.append(f'<tr><td class="ftm-finger-cell">{html.escape(finger)}</td>'
                f'<td class="ftm-labels"><div>{la}</div><div>{lb}</div><div>change</div></td>'
                f"{cells}{extra}</tr>")
    if row["note"]:
      notes.append(f"<li>{html.escape(finger)}: {html.escape(row['note'])}</li>")
  out = ('<div class="ftm-scroll"><table class="ftm-table ftm-compare">\n' + "\n".join(rows)
         + "\n</table></div>\n")
  return out + (f'<ul class="ftm-notes">{"".join(notes)}</ul>\n' if notes else "")


def histogram_figure(maps_a: dict, maps_b: dict, stats: dict, labels=("A", "B"),
                     bins: int = 40) -> go.Figure:
  """Per finger: FtM histograms of A and B over their reachable voxels (top row, common scale) and
  the histogram of FtM B - A over the voxels both reach (bottom row)."""
  names = list(stats)
  fig = make_subplots(rows=2, cols=len(names), subplot_titles=[html.escape(n) for n in names]
                      + ["" for _ in names], vertical_spacing=0.16, horizontal_spacing=0.04)
  for col, n in enumerate(names, start=1):
    row, r_ref = stats[n], stats[n]["r_ref"]
    vals = [None if ms.get(n) is None else _rescaled(ms[n], "ftm", r_ref)[ms[n].reachable]
            for ms in (maps_a, maps_b)]
    top = max([float(v.max()) for v in vals if v is not None and v.size] or [1.0]) or 1.0
    edges = np.linspace(0.0, top, bins + 1)
    for k, (v, lab) in enumerate(zip(vals, labels)):
      if v is None:
        continue
      counts, _ = np.histogram(v, edges)
      fig.add_trace(go.Bar(x=0.5 * (edges[1:] + edges[:-1]), y=counts, width=np.diff(edges),
                           name=lab, legendgroup=lab, showlegend=col == 1, opacity=0.6,
                           marker_color=COLORS[k],
                           hovertemplate=f"{html.escape(lab)}: %{{y}} voxels with FtM "
                                         "%{x:.3g} N<extra></extra>"), row=1, col=col)
    d = row["difference"]
    if d is not None and len(d.ijk):
      dv = d.delta("ftm")
      lim = float(np.abs(dv).max())
      if lim == 0:
        fig.add_annotation(text=f"equal on all {len(dv):,}<br>common voxels", showarrow=False,
                           x=0, y=0.5, row=2, col=col, font=dict(size=13, color="#5f6368"))
        fig.update_xaxes(range=[-1, 1], row=2, col=col)
        fig.update_yaxes(range=[0, 1], showticklabels=False, row=2, col=col)
      else:
        e2 = np.linspace(-lim, lim, bins + 1)
        counts, _ = np.histogram(dv, e2)
        fig.add_trace(go.Bar(x=0.5 * (e2[1:] + e2[:-1]), y=counts, width=np.diff(e2),
                             marker_color="#7f7f7f", showlegend=False, name="B - A",
                             hovertemplate="%{y} common voxels with FtM B - A %{x:+.3g} N"
                                           "<extra></extra>"), row=2, col=col)
    fig.update_xaxes(title_text="FtM (N)", row=1, col=col)
    fig.update_xaxes(title_text=f"FtM {labels[1]} − {labels[0]} (N)", row=2, col=col)
  fig.update_yaxes(title_text="voxels", row=1, col=1)
  fig.update_yaxes(title_text="common voxels", row=2, col=1)
  fig.update_layout(barmode="overlay", height=580, template="plotly_white",
                    margin=dict(l=60, r=20, t=70, b=50),
                    legend=dict(orientation="h", x=0, xanchor="left", y=1.13))
  return fig


def difference_clouds(stats: dict, maps_a: dict, lod, labels=("A", "B")):
  """The viewer's clouds (one per finger reached by both) and fields (FtM, FI, DMI, JLI, B - A).

  Args:
    stats: :func:`compare_maps`' result.
    maps_a: A's maps (their grids place the common voxels).
    lod: a resolved level of detail, applied to the common voxels.
    labels: the two designs' names.

  Returns:
    ``(clouds, fields)``; data columns: the four differences, then A and B of each quantity.
  """
  la, lb = (html.escape(x) for x in labels)
  parts = []
  for n, row in stats.items():
    d = row["difference"]
    if d is None:
      continue
    m = maps_a[n]
    common = np.zeros(m.shape, bool)
    common[tuple(d.ijk.T)] = True
    keep, stride = view_mod.lod_voxels(replace(m, reachable=common), lod)
    sel = keep[tuple(d.ijk.T)]
    ijk, origin, step = view_mod.lattice_of(m, keep, stride)
    cols = [d.delta(k)[sel] for k, _, _ in QUANTITIES]
    for k, _, _ in QUANTITIES:
      cols += [d.a[k][sel], d.b[k][sel]]
    parts.append((n, d, ijk, origin, step, np.stack(cols, axis=1).astype(np.float32)))
  at = view_mod.label_points([(o + s * ijk).astype(np.float64) for _, _, ijk, o, s, _ in parts])
  clouds = []
  q = len(QUANTITIES)
  for (n, d, ijk, origin, step, data), label_at in zip(parts, at):
    lines = [f"<b>{html.escape(n)}</b>  (%{{x:.1f}}, %{{y:.1f}}, %{{z:.1f}}) mm"]
    for i, (k, label, unit) in enumerate(QUANTITIES):
      u = f" {unit}" if unit else ""
      fmt = ".3g" if unit else ".3f"
      lines.append(f"{label}: {la} %{{customdata[{q + 2 * i}]:{fmt}}}{u} → {lb} "
                   f"%{{customdata[{q + 2 * i + 1}]:{fmt}}}{u}  (Δ %{{customdata[{i}]:+{fmt}}}{u})")
    mean = float(d.delta("ftm").mean()) if len(d.ijk) else 0.0
    clouds.append(view_mod.Cloud(
        name=n, ijk=ijk, origin=origin, step=step, data=data,
        hovertemplate="<br>".join(lines) + "<extra></extra>", reachable=len(d.ijk),
        label_at=label_at, label=f"{n} (mean ΔFtM {mean:+.3g} N)",
        stride=int(round(step / (maps_a[n].voxel_size * 1000.0)))))
  fields = []
  for i, (k, label, unit) in enumerate(QUANTITIES):
    vals = [s["difference"].delta(k) for s in stats.values() if s["difference"] is not None]
    title = f"{label} {labels[1]} − {labels[0]}" + (f" ({unit})" if unit else "")
    fields.append(view_mod.make_field(f"d{k}", title, unit, i, vals, diverging=True))
  return clouds, fields


def _sources(maps_a: dict, maps_b: dict, labels, sources) -> str:
  rows = []
  for lab, maps, src in zip(labels, (maps_a, maps_b), sources):
    m = next(iter(maps.values()))
    meta = m.metadata
    rows.append(f"<tr><td><b>{html.escape(lab)}</b></td><td>{html.escape(str(src))}</td>"
                f"<td>{html.escape(str(meta.get('hand', '?')))}</td>"
                f"<td>{html.escape(str(meta.get('hand_source', '?')))}</td>"
                f"<td>{html.escape(', '.join(maps))}</td><td>{m.voxel_size * 1000:g} mm</td>"
                f"<td>{html.escape(str(meta.get('method', '?')))}, "
                f"{meta.get('candidates', '?')}</td>"
                f"<td>{html.escape(str(meta.get('dtype', '?')))}</td></tr>")
  return ('<table class="ftm-table ftm-sources"><tr><th></th><th>maps</th><th>hand</th>'
          "<th>hand spec</th><th>fingers</th><th>voxel</th><th>method, candidates</th>"
          "<th>dtype</th></tr>\n" + "\n".join(rows) + "\n</table>\n")


def report(maps_a, maps_b, path, *, labels=("A", "B"), sources=("", ""), lod="auto",
           hand: Hand | None = None, pose="best", title: str | None = None,
           overwrite: bool = False) -> dict:
  """Write the comparison page of two designs (or two maps of one hand).

  Args:
    maps_a, maps_b: an FtmMap or a dict finger -> FtmMap each.
    path: the HTML file to write (self-contained, offline).
    labels: the two designs' names.
    sources: where each set came from (shown in the page).
    lod: level of detail of the difference viewer (:func:`ftm_jax.io.view.lod_voxels`), applied
      to the voxels both reach.
    hand: the hand drawn in the difference viewer (None: none); drawn at A's ``pose``.
    pose: ``best`` (A's best-FtM voxels), ``qpos0`` or a dict finger -> q.
    title: page title.
    overwrite: replace an existing file.

  Returns:
    :func:`compare_maps`' statistics.

  Raises:
    FtmError: if the sets share no finger, for a bad level of detail or pose, or if the page exists
      or cannot be written.
  """
  maps_a, maps_b = view_mod.as_maps(maps_a), view_mod.as_maps(maps_b)
  labels = tuple(str(x) for x in labels)
  stats = compare_maps(maps_a, maps_b)
  common = {n: maps_a[n] for n, s in stats.items() if s["difference"] is not None}
  used = view_mod.lod_for_count(sum(len(s["difference"].ijk) for s in stats.values()
                                    if s["difference"] is not None), lod)
  clouds, fields = difference_clouds(stats, maps_a, used, labels)
  title = title or f"{labels[0]} vs {labels[1]}: FtM maps compared"
  body = [f"<header><h1>{html.escape(title)}</h1></header>\n",
          _sources(maps_a, maps_b, labels, sources),
          "<h2>Per-finger statistics</h2>\n<p>Over each map's reachable voxels; DMI and FtM of "
          "both maps of a finger are on one scale, R_ref = max(R_max A, R_max B). Volume: reachable "
          "voxels times the voxel volume.</p>\n", statistics_table(stats, labels),
          "<h2>Histograms</h2>\n", view_mod.figure_section(histogram_figure(
              maps_a, maps_b, stats, labels), "ftm-histograms")]
  if clouds:
    extras = []
    if hand is not None:
      q = view_mod.resolve_pose(common, hand, pose)
      extras.append(view_mod.hand_trace(hand, q, f"hand ({labels[0]}, "
                                        f"{pose if isinstance(pose, str) else 'given'} pose)"))
    fig = view_mod.build_figure(clouds, fields, field="dftm", extras=extras, menus=False,
                                draw=False)
    held = sum(len(c.ijk) for c in clouds)
    note = (f"Voxels both reach, coloured by {html.escape(labels[1])} &minus; "
            f"{html.escape(labels[0])} (blue: {html.escape(labels[1])} higher, red: "
            f"{html.escape(labels[0])} higher; scale clipped at the 99th percentile of |Δ|). The "
            f"page holds {held:,} voxels ({html.escape(view_mod.describe_lod(used))}); the "
            "threshold keeps voxels with |Δ| at or above it.")
    body += ["<h2>Difference on the voxels both reach</h2>\n",
             view_mod.viewer_section(fig, clouds, fields, field="dftm", element_id="ftm-diff",
                                     note=note)]
  else:
    body.append("<p>No finger is reached by both on matching grids: no difference to show.</p>\n")
  view_mod.write_page(path, view_mod.page(title, "".join(body)), overwrite=overwrite)
  return stats

