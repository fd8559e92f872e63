/* ftm_jax map viewer: the controls of a page written by ftm_jax.io.view (plotly.js embedded).
 *
 * A viewer section holds a plotly figure whose voxel traces ("clouds") are empty, and a config with
 * each cloud's voxels (lattice indices and a row of values per voxel, base64 little-endian arrays),
 * the fields they can be coloured by (a column of those rows) and the slice plane's trace. On every
 * change of a control the script selects the voxels shown (finger on, field >= threshold, slice),
 * keeps those with a face neighbour not shown (the others are hidden behind them: the same rule as
 * ftm_jax.io.view.drawn_mask) and restyles the traces.
 * window.ftmViewers[id] exposes the state for tests; its firstRenderMs is performance.now() (ms
 * since navigation start) once the first frame has been drawn.
 */
(function () {
  "use strict";
  var TYPES = {f4: Float32Array, f8: Float64Array, i2: Int16Array, i4: Int32Array};
  var AXES = ["X", "Y", "Z"];

  function decode(v) {
    var bytes;
    if (typeof Uint8Array.fromBase64 === "function") {
      bytes = Uint8Array.fromBase64(v.bdata);
    } else {
      var bin = atob(v.bdata);
      bytes = new Uint8Array(bin.length);
      for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    }
    var T = TYPES[v.dtype];
    return new T(bytes.buffer, bytes.byteOffset, bytes.byteLength / T.BYTES_PER_ELEMENT);
  }

  function el(tag, attrs, text) {
    var e = document.createElement(tag);
    Object.keys(attrs || {}).forEach(function (k) { e.setAttribute(k, attrs[k]); });
    if (text !== undefined) e.textContent = text;
    return e;
  }

  function fmt(v) {
    if (!isFinite(v)) return String(v);
    var a = Math.abs(v);
    return a !== 0 && (a < 1e-3 || a >= 1e5) ? v.toExponential(2) : String(+v.toPrecision(4));
  }

  function nextFrame() {
    return new Promise(function (r) {
      requestAnimationFrame(function () { requestAnimationFrame(r); });
    });
  }

  function count(n) { return n.toLocaleString("en-US"); }

  /* One cloud's voxels: positions (mm), rows of values, and a dense lattice for neighbour tests. */
  function makeCloud(c) {
    var ijk = decode(c.ijk), data = decode(c.data), n = c.n, K = c.columns;
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (var i = 0; i < n; i++) {
      for (var a = 0; a < 3; a++) {
        var v = ijk[3 * i + a];
        if (v < lo[a]) lo[a] = v;
        if (v > hi[a]) hi[a] = v;
      }
    }
    if (n === 0) lo = hi = [0, 0, 0];
    var dims = [hi[0] - lo[0] + 3, hi[1] - lo[1] + 3, hi[2] - lo[2] + 3];  // one empty layer around
    var cell = new Int32Array(n);
    var pos = [new Float32Array(n), new Float32Array(n), new Float32Array(n)];
    var rows = new Array(n);
    for (var j = 0; j < n; j++) {
      var x = ijk[3 * j] - lo[0] + 1, y = ijk[3 * j + 1] - lo[1] + 1;
      var z = ijk[3 * j + 2] - lo[2] + 1;
      cell[j] = (x * dims[1] + y) * dims[2] + z;
      for (var b = 0; b < 3; b++) pos[b][j] = c.origin[b] + c.step * ijk[3 * j + b];
      rows[j] = data.subarray(j * K, (j + 1) * K);
    }
    return {cfg: c, n: n, K: K, data: data, rows: rows, pos: pos, cell: cell,
            strides: [dims[1] * dims[2], dims[2], 1],
            grid: new Uint8Array(dims[0] * dims[1] * dims[2]),
            visible: true, shown: n, drawn: 0, labelShown: true};
  }

  function mount(id) {
    performance.mark("ftm-start");
    var root = document.getElementById(id);
    var fig = JSON.parse(root.querySelector("script.ftm-figure").textContent);
    var cfg = JSON.parse(root.querySelector("script.ftm-config").textContent);
    var gd = root.querySelector(".ftm-plot");
    var controls = root.querySelector(".ftm-controls");
    var clouds = cfg.clouds.map(makeCloud);
    var cloudOfTrace = {};
    clouds.forEach(function (c, k) { cloudOfTrace[c.cfg.trace] = k; });
    var state = {field: cfg.field, threshold: 0, axis: -1, mode: "layer", pos: 0};

    // --- controls -------------------------------------------------------------------------------
    var fingers = el("fieldset", {"class": "ftm-fingers"});
    fingers.appendChild(el("legend", {}, "Show"));
    var boxes = clouds.map(function (c, k) {
      var lab = el("label", {"class": "ftm-finger"});
      var box = el("input", {type: "checkbox", "data-cloud": String(k), "data-name": c.cfg.name});
      box.checked = true;
      lab.appendChild(box);
      lab.appendChild(el("span", {"class": "ftm-finger-name"}, " " + c.cfg.name + " "));
      lab.appendChild(el("span", {"class": "ftm-finger-count"}, ""));
      fingers.appendChild(lab);
      box.addEventListener("change", function () { setVisible(k, box.checked); });
      return box;
    });
    var colour = el("fieldset", {"class": "ftm-colour"});
    colour.appendChild(el("legend", {}, "Colour by"));
    var select = el("select", {"class": "ftm-field", "aria-label": "metric"});
    cfg.fields.forEach(function (f, i) {
      var o = el("option", {value: f.key}, f.title);
      if (i === cfg.field) o.selected = true;
      select.appendChild(o);
    });
    colour.appendChild(select);
    var thr = el("fieldset", {"class": "ftm-threshold-box"});
    thr.appendChild(el("legend", {}, "Show voxels with"));
    var thrLabel = el("span", {"class": "ftm-threshold-label"}, "");
    var thrRange = el("input", {type: "range", "class": "ftm-threshold", min: "0", max: "100",
                                step: "0.5", value: "0", "aria-label": "threshold percentile"});
    var thrValue = el("input", {type: "number", "class": "ftm-threshold-value", step: "any",
                                value: "0", "aria-label": "threshold value"});
    var thrUnit = el("span", {"class": "ftm-unit"}, "");
    [thrLabel, thrValue, thrUnit, thrRange].forEach(function (e) { thr.appendChild(e); });
    var sl = el("fieldset", {"class": "ftm-slice-box"});
    sl.appendChild(el("legend", {}, "Slice"));
    var axisSel = el("select", {"class": "ftm-slice-axis", "aria-label": "slice axis"});
    axisSel.appendChild(el("option", {value: "-1"}, "off"));
    AXES.forEach(function (a, i) { axisSel.appendChild(el("option", {value: String(i)}, a)); });
    var modeSel = el("select", {"class": "ftm-slice-mode", "aria-label": "slice mode"});
    var modes = [["layer", "one layer"], ["below", "keep \u2264"], ["above", "keep \u2265"]];
    modes.forEach(function (m) { modeSel.appendChild(el("option", {value: m[0]}, m[1])); });
    var posRange = el("input", {type: "range", "class": "ftm-slice-pos",
                                "aria-label": "slice position"});
    var posText = el("span", {"class": "ftm-slice-value"}, "");
    [axisSel, modeSel, posRange, posText].forEach(function (e) { sl.appendChild(e); });
    var status = el("div", {"class": "ftm-count"}, "");
    [fingers, colour, thr, sl, status].forEach(function (e) { controls.appendChild(e); });

    function field() { return cfg.fields[state.field]; }

    function setSliceControls() {
      var on = state.axis >= 0;
      modeSel.disabled = posRange.disabled = !on;
      if (!on) return;
      var b = cfg.bounds[state.axis];
      posRange.min = String(b[0]);
      posRange.max = String(b[1]);
      posRange.step = String(cfg.slice_step);
      if (!(state.pos >= b[0] && state.pos <= b[1])) state.pos = 0.5 * (b[0] + b[1]);
      posRange.value = String(state.pos);
      state.pos = +posRange.value;
    }

    function setFieldControls() {
      var f = field();
      var name = f.title.replace(/ \([^)]*\)$/, "");  // the title without its unit
      thrLabel.textContent = (f.absolute ? "|" + name + "|" : name) + " \u2265";
      thrUnit.textContent = f.unit;
      thrRange.value = "0";
      thrValue.value = "0";
      state.threshold = 0;
    }

    // --- the voxels drawn -----------------------------------------------------------------------
    function drawn(c) {
      var f = field(), col = f.column, K = c.K, t = state.threshold, data = c.data;
      var coord = state.axis < 0 ? null : c.pos[state.axis], half = c.cfg.step / 2;
      var grid = c.grid, cell = c.cell, s = c.strides, n = c.n, shown = 0;
      var pass = new Uint8Array(n);
      grid.fill(0);
      for (var i = 0; i < n; i++) {
        var v = data[i * K + col];
        if ((f.absolute ? Math.abs(v) : v) < t) continue;
        if (coord) {
          var d = coord[i] - state.pos;
          var out = state.mode === "layer" ? Math.abs(d) > half
                    : (state.mode === "below" ? d > 1e-6 : d < -1e-6);
          if (out) continue;
        }
        pass[i] = 1; grid[cell[i]] = 1; shown++;
      }
      var idx = new Uint32Array(shown), m = 0;
      for (var j = 0; j < n; j++) {
        if (!pass[j]) continue;
        var g = cell[j];
        var inner = grid[g - s[0]] && grid[g + s[0]] && grid[g - s[1]] && grid[g + s[1]] &&
                    grid[g - 1] && grid[g + 1];
        if (inner) continue;  // hidden behind its six neighbours
        idx[m++] = j;
      }
      var xs = new Float32Array(m), ys = new Float32Array(m), zs = new Float32Array(m);
      var colour = new Float32Array(m), rows = new Array(m);
      for (var k = 0; k < m; k++) {
        var p = idx[k];
        xs[k] = c.pos[0][p]; ys[k] = c.pos[1][p]; zs[k] = c.pos[2][p];
        colour[k] = data[p * K + col]; rows[k] = c.rows[p];
      }
      c.shown = shown; c.drawn = m;
      return {x: xs, y: ys, z: zs, color: colour, customdata: rows};
    }

    function planeCoords() {
      var b = cfg.bounds, a = state.axis, u = (a + 1) % 3, w = (a + 2) % 3;
      var corners = [[b[u][0], b[w][0]], [b[u][1], b[w][0]], [b[u][1], b[w][1]], [b[u][0], b[w][1]],
                     [b[u][0], b[w][0]]];  // the plane's outline, closed
      var out = [[], [], []];
      corners.forEach(function (p) {
        out[a].push(state.pos); out[u].push(p[0]); out[w].push(p[1]);
      });
      return out;
    }

    function dataUpdate() {
      // the clouds' voxels and the slice plane, in one update (one redraw)
      var upd = {x: [], y: [], z: [], customdata: [], "marker.color": [], visible: []};
      clouds.forEach(function (c) {
        var d = drawn(c);
        upd.x.push(d.x); upd.y.push(d.y); upd.z.push(d.z); upd.customdata.push(d.customdata);
        upd["marker.color"].push(d.color); upd.visible.push(c.visible);
      });
      var pc = state.axis < 0 ? [[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]] : planeCoords();
      upd.x.push(pc[0]); upd.y.push(pc[1]); upd.z.push(pc[2]); upd.customdata.push(null);
      upd["marker.color"].push(null); upd.visible.push(state.axis >= 0);
      return upd;
    }

    function traceList() {
      return clouds.map(function (c) { return c.cfg.trace; }).concat([cfg.plane_trace]);
    }

    function layoutUpdate() {
      var f = field();
      return {"coloraxis.colorscale": f.colorscale, "coloraxis.cmin": f.cmin,
              "coloraxis.cmax": f.cmax, "coloraxis.colorbar.title.text": f.colorbar_title};
    }

    function showCounts() {
      var shown = 0, total = 0, drawnAll = 0;
      clouds.forEach(function (c, k) {
        shown += c.visible ? c.shown : 0;
        drawnAll += c.visible ? c.drawn : 0;
        total += c.n;
        boxes[k].parentNode.querySelector(".ftm-finger-count").textContent =
            "(" + (c.visible && c.shown !== c.n ? count(c.shown) + " / " : "") + count(c.n) + ")";
      });
      status.textContent = count(shown) + " of " + count(total) + " voxels shown (" +
          count(drawnAll) + " visible ones drawn)";
      status.setAttribute("data-shown", String(shown));
      status.setAttribute("data-drawn", String(drawnAll));
      posText.textContent = state.axis < 0 ? "" : AXES[state.axis] + " = " + fmt(state.pos) + " mm";
    }

    var busy = false, dirty = false, colouredBy = state.field;
    function labelUpdate(lay) {
      // a finger's label shows while any of its voxels does
      clouds.forEach(function (c) {
        var on = c.visible && c.shown > 0;
        if (on !== c.labelShown) {
          lay["scene.annotations[" + c.cfg.annotation + "].visible"] = on;
          c.labelShown = on;
        }
      });
      return lay;
    }

    function refresh() {
      if (busy) { dirty = true; return Promise.resolve(); }
      busy = true;
      var data = dataUpdate();
      var lay = labelUpdate(colouredBy !== state.field ? layoutUpdate() : {});
      colouredBy = state.field;
      // a layout change redraws more than a restyle: only when something in it changed
      var p = Object.keys(lay).length ? Plotly.update(gd, data, lay, traceList())
                                      : Plotly.restyle(gd, data, traceList());
      return p.then(function () {
        showCounts();
        busy = false;
        api.updates += 1;
        if (dirty) { dirty = false; return refresh(); }
      });
    }

    function setVisible(k, on) {
      clouds[k].visible = on;
      boxes[k].checked = on;
      var p = Plotly.update(gd, {visible: on}, labelUpdate({}), [clouds[k].cfg.trace]);
      return p.then(function () {
        showCounts();
        api.updates += 1;
      });
    }

    select.addEventListener("change", function () {
      state.field = cfg.fields.map(function (f) { return f.key; }).indexOf(select.value);
      setFieldControls();
      refresh();
    });
    thrRange.addEventListener("input", function () {
      var q = field().quantiles, p = +thrRange.value;
      state.threshold = p === 0 ? 0 : q[Math.max(0, Math.min(q.length - 1, Math.round(p * 2)))];
      thrValue.value = fmt(state.threshold);
      refresh();
    });
    thrValue.addEventListener("change", function () {
      var v = parseFloat(thrValue.value), q = field().quantiles, i = 0;
      state.threshold = isFinite(v) ? v : 0;
      while (i < q.length - 1 && q[i] < state.threshold) i++;
      thrRange.value = String(i / 2);
      refresh();
    });
    axisSel.addEventListener("change", function () {
      state.axis = +axisSel.value;
      setSliceControls();
      refresh();
    });
    modeSel.addEventListener("change", function () { state.mode = modeSel.value; refresh(); });
    posRange.addEventListener("input", function () { state.pos = +posRange.value; refresh(); });

    var api = {state: state, clouds: clouds, gd: gd, updates: 0, firstRenderMs: null,
               shown: function () {
                 return clouds.map(function (c) { return c.visible ? c.shown : 0; });
               },
               drawn: function () {
                 return clouds.map(function (c) { return c.visible ? c.drawn : 0; });
               },
               refresh: refresh, setVisible: setVisible};
    window.ftmViewers = window.ftmViewers || {};
    window.ftmViewers[id] = api;

    setFieldControls();
    setSliceControls();
    performance.mark("ftm-decoded");
    var first = dataUpdate();
    clouds.forEach(function (c, k) {
      var tr = fig.data[c.cfg.trace];
      tr.x = first.x[k]; tr.y = first.y[k]; tr.z = first.z[k]; tr.customdata = first.customdata[k];
      tr.marker.color = first["marker.color"][k];
      c.labelShown = c.shown > 0;
      fig.layout.scene.annotations[c.cfg.annotation].visible = c.labelShown;
    });  // the plane starts hidden, as the figure has it
    Plotly.newPlot(gd, fig.data, fig.layout, {responsive: true, displaylogo: false,
                   toImageButtonOptions: {format: "png", filename: "ftm_view", scale: 2}})
      .then(function () {
        performance.mark("ftm-plotted");
        gd.on("plotly_legendclick", function (ev) {
          var k = cloudOfTrace[ev.curveNumber];
          if (k === undefined) return true;
          setVisible(k, !clouds[k].visible);
          return false;
        });
        gd.on("plotly_legenddoubleclick", function (ev) {
          var k = cloudOfTrace[ev.curveNumber];
          if (k === undefined) return true;
          var only = clouds.every(function (c, j) { return c.visible === (j === k); });
          clouds.forEach(function (c, j) {
            if (c.visible !== (only || j === k)) setVisible(j, only || j === k);
          });
          return false;
        });
        showCounts();
        return nextFrame();
      })
      .then(function () {
        api.firstRenderMs = performance.now();
        root.setAttribute("data-ready", "1");
      });
  }

  function plain(id) {
    var root = document.getElementById(id);
    var fig = JSON.parse(document.getElementById(id + "-data").textContent);
    var config = {responsive: true, displaylogo: false};
    Plotly.newPlot(root, fig.data, fig.layout, config).then(function () {
      root.setAttribute("data-ready", "1");
    });
  }

  window.ftmViewer = {mount: mount, plain: plain};
})();
