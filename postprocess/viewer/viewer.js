/* The run viewer (./run.sh view; postprocess/viewer.py inlines this file and the data).
 *
 * The payload (script#evac-data, JSON): geometry (the scene's floor plan, m) and runs, each
 * with its sample times and packed frames x evacuees arrays (base64 of little-endian
 * Int16 positions about (cx, cy) in units of q m, -32768 = not inside; Uint8 speed in
 * units of speed_q m/s; Uint8 target exit index, 255 = none; Uint16 contact force, N).
 *
 * Contract for checks: one element per run with class "status" reading
 * "t = T s · K of N out", in command-line order; the first has id "status", the k-th
 * (k >= 2) id "status-k". The time slider is input#time. window.evacViewer exposes the
 * drawn state (state(), exitProbe()) and counters (stats) for tests and benchmarks.
 */
(function () {
  "use strict";
  var DATA = JSON.parse(document.getElementById("evac-data").textContent);
  var G = DATA.geometry;
  var RUN_COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2"];
  var CLOSED = "#e00000", WALL = "#3a3a3a", FLOOR = "#f4f1ea", AREA_EDGE = "#8c8c8c";
  var NO_TARGET = "#b0b0b0", ABSENT = -32768, NB = 24;   // NB: colour bins of a continuous scale
  var FIELD_UNITS = {density: "1/m\u00b2", speed: "m/s", pressure: "1/s\u00b2", contact_per_area: "N/m\u00b2"};
  var FIELD_NAMES = {density: "density", speed: "speed", pressure: "crowd pressure",
                     contact_per_area: "contact force per area"};
  var VIRIDIS = ["#440154", "#482878", "#3e4989", "#31688e", "#26828e", "#1f9e89", "#35b779",
                 "#6ece58", "#b5de2b", "#fde725"];
  var HEAT = ["#f6d55c", "#f9a940", "#f47c2c", "#e4502a", "#c42a25", "#930f22", "#5c0a1e"];
  var MAGMA = ["#000004", "#1c1044", "#4f127b", "#812581", "#b5367a", "#e55064", "#fb8761",
               "#fec287", "#fcfdbf"];

  // ---------------------------------------------------------------- data
  function decode(d) {
    var bin = atob(d.b64), n = bin.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    var T = {int16: Int16Array, uint8: Uint8Array, uint16: Uint16Array, float32: Float32Array,
             float64: Float64Array}[d.dtype];
    return new T(bytes.buffer);
  }
  function upperBound(arr, v) {   // number of entries <= v in a sorted array
    var lo = 0, hi = arr.length;
    while (lo < hi) { var m = (lo + hi) >> 1; if (arr[m] <= v) lo = m + 1; else hi = m; }
    return lo;
  }
  var runs = DATA.runs.map(function (r, i) {
    var a = {}, k;
    for (k in r.arrays) a[k] = decode(r.arrays[k]);
    var F = r.times.length, N = r.arrays.x.shape[1];
    var tExit = a.t_exit || null;
    return {i: i, meta: r, F: F, N: N, a: a, tExit: tExit, colour: RUN_COLOURS[i % RUN_COLOURS.length],
            bins: new Uint8Array(N), px: new Float32Array(N), py: new Float32Array(N),
            shown: new Uint8Array(N), armFrame: -1, armCounts: {}};
  });
  var T_END = DATA.t_end;
  var exitIndex = {};
  G.exits.forEach(function (e, k) { exitIndex[e.name] = k; });

  // ---------------------------------------------------------------- state
  var S = {t: 0, playing: false, speed: 1, colour: "target", layout: "side", field: "",
           dirty: true, last: null};
  var stats = {renders: 0, ticks: 0, parts: {positions: 0, discs: 0, floor: 0, text: 0}};   // parts: ms in all
  var $ = function (id) { return document.getElementById(id); };
  var slider = $("time");
  slider.max = String(T_END);

  function closedAt(r, t) {
    var out = [];
    G.exits.forEach(function (e) {
      (r.meta.closed[e.name] || []).forEach(function (iv) {
        if (t + 1e-9 >= iv[0] && (iv[1] === null || t < iv[1])) out.push(e.name);
      });
    });
    return out;
  }
  function outBy(r, t) { return upperBound(r.meta.exit_times, t + 1e-9); }
  function frameAt(r, t) {   // [k, alpha]: last sample at or before t, and the way to the next
    var ts = r.meta.times, k = Math.max(0, upperBound(ts, t + 1e-9) - 1);
    if (k >= ts.length - 1 || t <= ts[0]) return [k, 0];
    return [k, Math.min(1, Math.max(0, (t - ts[k]) / (ts[k + 1] - ts[k])))];
  }

  // ---------------------------------------------------------------- colours
  function hexRgb(h) { return [parseInt(h.substr(1, 2), 16), parseInt(h.substr(3, 2), 16), parseInt(h.substr(5, 2), 16)]; }
  function ramp(stops, u) {
    u = Math.min(1, Math.max(0, u));
    var x = u * (stops.length - 1), j = Math.min(stops.length - 2, Math.floor(x)), f = x - j;
    var a = hexRgb(stops[j]), b = hexRgb(stops[j + 1]);
    return "rgb(" + [0, 1, 2].map(function (c) { return Math.round(a[c] + f * (b[c] - a[c])); }).join(",") + ")";
  }
  var SPEED_COLOURS = [], FORCE_COLOURS = [];
  for (var b = 0; b < NB; b++) {
    SPEED_COLOURS.push(ramp(VIRIDIS, b / (NB - 1)));
    FORCE_COLOURS.push(ramp(HEAT, b / (NB - 1)));
  }
  function palette(mode) {   // colour of each bin; the last bin: no value
    if (mode === "target") return G.exits.map(function (e) { return e.colour; }).concat([NO_TARGET]);
    return (mode === "speed" ? SPEED_COLOURS : FORCE_COLOURS).concat([NO_TARGET]);
  }
  var speedMax = Math.max.apply(null, DATA.runs.map(function (r) { return r.speed_max; }));
  var forceRuns = DATA.runs.filter(function (r) { return r.force_max !== undefined && r.force_max !== null; });
  var forceMax = forceRuns.length ? Math.max.apply(null, forceRuns.map(function (r) { return r.force_max; })) : 0;

  // ---------------------------------------------------------------- panels
  var panels = [];
  function makePanel(title, runList) {
    var div = document.createElement("div");
    div.className = "panel";
    var h = document.createElement("h3");
    h.textContent = title;
    var c = document.createElement("canvas");
    c.className = "floor";
    div.appendChild(h);
    div.appendChild(c);
    $("panels").appendChild(div);
    var p = {div: div, canvas: c, ctx: c.getContext("2d"), runs: runList, bg: null, s: 1, dpr: 1,
             base: null, baseKey: null, frame: null, frameBuf: null};
    c.dataset.runs = runList.map(function (r) { return r.i; }).join(",");
    panels.push(p);
    return p;
  }
  function buildPanels() {
    $("panels").innerHTML = "";
    panels = [];
    if (S.layout === "overlay" && runs.length > 1) {
      makePanel("overlaid: " + runs.map(function (r, i) { return (i === 0 ? "discs " : "rings ") + r.meta.label; })
        .join(" | "), runs);
    } else {
      runs.forEach(function (r) { makePanel(r.meta.label, [r]); });
    }
    $("panels").className = panels.length > 1 ? "two" : "";
    sizePanels();
  }
  function sizePanels() {
    var g = G.view;
    panels.forEach(function (p) {
      var w = Math.max(240, p.div.clientWidth - 14);
      var pad = 14 / (w / (g[1] - g[0]));      // room for the exit numbers: about 14 px, in m
      var v = p.view = [g[0] - pad, g[1] + pad, g[2] - pad, g[3] + pad];
      var maxH = Math.max(240, 0.78 * (window.innerHeight || 800));   // a tall plan fits the window
      var s = Math.min(w / (v[1] - v[0]), maxH / (v[3] - v[2]));
      w = Math.round(s * (v[1] - v[0]));
      p.canvas.style.width = w + "px";
      var h = Math.max(60, Math.round(s * (v[3] - v[2])));
      var dpr = window.devicePixelRatio || 1;
      p.s = s; p.dpr = dpr; p.w = w; p.h = h;
      p.canvas.width = Math.round(w * dpr);
      p.canvas.height = Math.round(h * dpr);
      p.canvas.style.height = h + "px";
      p.bg = staticLayer(p);
      p.base = null; p.baseKey = null;
    });
    S.dirty = true;
  }
  function worldTransform(ctx, p) {   // metres, y up
    var k = p.s * p.dpr, v = p.view;
    ctx.setTransform(k, 0, 0, -k, -v[0] * k, v[3] * k);
  }
  function toPixel(p, x, y) {
    var k = p.s * p.dpr, v = p.view;
    return [(x - v[0]) * k, (v[3] - y) * k];
  }
  function ringPath(ctx, rings) {
    rings.forEach(function (ring) {
      ctx.moveTo(ring[0][0], ring[0][1]);
      for (var i = 1; i < ring.length; i++) ctx.lineTo(ring[i][0], ring[i][1]);
      ctx.closePath();
    });
  }
  function staticLayer(p) {   // floor, walls, obstacles, sign areas, exit numbers
    var c = document.createElement("canvas");
    c.width = p.canvas.width; c.height = p.canvas.height;
    var ctx = c.getContext("2d"), px = 1 / (p.s * p.dpr);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, c.width, c.height);
    worldTransform(ctx, p);
    ctx.beginPath(); ringPath(ctx, G.floor); ctx.fillStyle = FLOOR; ctx.fill("evenodd");
    ctx.beginPath(); G.walls.forEach(function (w) { ringPath(ctx, [w]); }); ctx.fillStyle = WALL; ctx.fill("nonzero");
    ctx.beginPath(); G.obstacles.forEach(function (o) { ringPath(ctx, [o]); }); ctx.fill("nonzero");
    ctx.setLineDash([3 * px, 3 * px]); ctx.lineWidth = px; ctx.strokeStyle = AREA_EDGE;
    G.signs.forEach(function (s) { ctx.beginPath(); ringPath(ctx, s.area); ctx.stroke(); });
    ctx.setLineDash([]);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    var rad = Math.max(6, Math.min(10, 0.45 * p.s)) * p.dpr;
    ctx.font = "bold " + Math.round(rad * 1.1) + "px sans-serif";
    ctx.textAlign = "center"; ctx.textBaseline = "middle";
    G.exits.forEach(function (e) {
      var d = G.wall_thickness + rad / (p.s * p.dpr) + 0.15;
      var q = toPixel(p, e.x + e.normal[0] * d, e.y + e.normal[1] * d);
      ctx.beginPath(); ctx.arc(q[0], q[1], rad, 0, 2 * Math.PI);
      ctx.fillStyle = e.colour; ctx.fill(); ctx.lineWidth = p.dpr; ctx.strokeStyle = "#000"; ctx.stroke();
      ctx.fillStyle = "#fff"; ctx.fillText(e.name.length > 3 ? e.name.substr(0, 3) : e.name, q[0], q[1] + 0.5);
    });
    return c;
  }
  function fieldLayer(p, name) {   // the crowd field's maximum per cell, first run that has it
    var r = p.runs.filter(function (r) { return r.meta.fields && r.meta.fields.fields[name]; })[0];
    if (!r) return null;
    var f = r.meta.fields, vals = f.fields[name], hi = fieldMax(name);
    var c = document.createElement("canvas");
    c.width = p.canvas.width; c.height = p.canvas.height;
    var ctx = c.getContext("2d");
    worldTransform(ctx, p);
    ctx.beginPath(); ringPath(ctx, G.floor); ctx.clip("evenodd");   // cells cut to the walkable floor
    ctx.globalAlpha = 0.75;
    var h = f.cell / 2;
    for (var i = 0; i < vals.length; i++) {
      if (vals[i] === null) continue;
      ctx.fillStyle = ramp(MAGMA, hi > 0 ? vals[i] / hi : 0);
      ctx.fillRect(f.x[i] - h, f.y[i] - h, f.cell, f.cell);
    }
    return c;
  }
  function fieldMax(name) {
    var hi = 0;
    runs.forEach(function (r) {
      var f = r.meta.fields;
      if (f && f.fields[name]) f.fields[name].forEach(function (v) { if (v !== null && v > hi) hi = v; });
    });
    return hi;
  }

  // ---------------------------------------------------------------- drawing
  function positions(r, t) {   // fills r.px, r.py, r.shown, r.bins at time t; returns frame k
    var fa = frameAt(r, t), k = fa[0], al = fa[1], N = r.N, a = r.a, q = r.meta.q;
    var cx = r.meta.cx, cy = r.meta.cy, o = k * N, o2 = (k + 1 < r.F ? k + 1 : k) * N;
    var mode = S.colour, nEx = G.exits.length;
    var hasF = !!a.force, sq = r.meta.speed_q;
    for (var j = 0; j < N; j++) {
      var xi = a.x[o + j];
      if (xi === ABSENT || (r.tExit && t + 1e-9 >= r.tExit[j])) { r.shown[j] = 0; continue; }
      var yi = a.y[o + j], x2 = a.x[o2 + j];
      if (al > 0 && x2 !== ABSENT) {
        r.px[j] = cx + q * (xi + al * (x2 - xi));
        r.py[j] = cy + q * (yi + al * (a.y[o2 + j] - yi));
      } else {
        r.px[j] = cx + q * xi;
        r.py[j] = cy + q * yi;
      }
      r.shown[j] = 1;
      var bin;
      if (mode === "target") {
        var tg = a.target[o + j];
        bin = tg < nEx ? tg : nEx;
      } else if (mode === "speed") {
        bin = Math.min(NB - 1, Math.round((a.speed[o + j] * sq / speedMax) * (NB - 1)));
      } else {
        bin = hasF && forceMax > 0 ? Math.min(NB - 1, Math.round(a.force[o + j] / forceMax * (NB - 1))) : NB;
      }
      r.bins[j] = bin;
    }
    return k;
  }
  // Discs are written straight into the frame's pixels (anti-aliased by coverage): for
  // thousands of discs a few pixels wide this is several times cheaper than canvas arcs.
  var rgbCache = {};
  function rgbOf(c) {
    if (rgbCache[c]) return rgbCache[c];
    var m = /^rgb\((\d+),(\d+),(\d+)\)$/.exec(c);
    return (rgbCache[c] = m ? [+m[1], +m[2], +m[3]] : hexRgb(c));
  }
  function baseImage(p) {   // the static layer (and the crowd field's) as pixels, per field choice
    if (p.baseKey === S.field && p.base) return p.base;
    var c = document.createElement("canvas");
    c.width = p.canvas.width; c.height = p.canvas.height;
    var ctx = c.getContext("2d");
    ctx.drawImage(p.bg, 0, 0);
    if (S.field) { var f = fieldLayer(p, S.field); if (f) ctx.drawImage(f, 0, 0); }
    p.base = new Uint32Array(ctx.getImageData(0, 0, c.width, c.height).data.buffer.slice(0));
    p.frame = p.ctx.createImageData(c.width, c.height);
    p.frameBuf = new Uint32Array(p.frame.data.buffer);
    p.baseKey = S.field;
    return p.base;
  }
  function rasterDiscs(p, r, ring) {
    var pal = palette(S.colour).map(rgbOf), k = p.s * p.dpr, v = p.view, W = p.canvas.width, H = p.canvas.height;
    var R = r.meta.radius * k, buf = p.frameBuf, outline = !ring && R >= 2.5, ow = Math.max(0.8, 0.07 * R);
    var rw = Math.max(1.6, 0.28 * R), ol = [32, 32, 32];
    for (var j = 0; j < r.N; j++) {
      if (!r.shown[j]) continue;
      var cx = (r.px[j] - v[0]) * k, cy = (v[3] - r.py[j]) * k, col = pal[r.bins[j]];
      var x0 = Math.max(0, Math.floor(cx - R - 1)), x1 = Math.min(W - 1, Math.ceil(cx + R + 1));
      var y0 = Math.max(0, Math.floor(cy - R - 1)), y1 = Math.min(H - 1, Math.ceil(cy + R + 1));
      for (var y = y0; y <= y1; y++) {
        var dy = y + 0.5 - cy, row = y * W;
        for (var x = x0; x <= x1; x++) {
          var dx = x + 0.5 - cx, d = Math.sqrt(dx * dx + dy * dy), cov = R + 0.5 - d;
          if (cov <= 0) continue;
          if (cov > 1) cov = 1;
          var c = col;
          if (ring) {
            var inner = d - (R - rw) + 0.5;
            if (inner <= 0) continue;
            if (inner < 1) cov *= inner;
          } else if (outline && d > R - ow) c = ol;
          var i = row + x, o = buf[i], or = o & 255, og = (o >>> 8) & 255, ob = (o >>> 16) & 255;
          buf[i] = 0xff000000 | ((ob + (c[2] - ob) * cov) << 16) | ((og + (c[1] - og) * cov) << 8) |
                   (or + (c[0] - or) * cov);
        }
      }
    }
  }
  function probePoint(e, closed) {   // where an exit's drawn state is read: a quarter along its opening
    var h = 0.5 * G.wall_thickness, tx = -e.normal[1], ty = e.normal[0];
    return [e.x + e.normal[0] * h + tx * 0.25 * e.width, e.y + e.normal[1] * h + ty * 0.25 * e.width];
  }
  function drawExits(ctx, p, closed) {
    var px = 1 / (p.s * p.dpr), wt = G.wall_thickness;
    G.exits.forEach(function (e) {
      var tx = -e.normal[1], ty = e.normal[0], h = 0.5 * e.width;
      var mx = e.x + e.normal[0] * 0.5 * wt, my = e.y + e.normal[1] * 0.5 * wt;
      if (closed.indexOf(e.name) >= 0) {
        ctx.beginPath(); ringPath(ctx, [e.box]);
        ctx.fillStyle = CLOSED; ctx.fill();
        ctx.lineWidth = Math.max(1.2 * px, 0.12 * wt); ctx.strokeStyle = CLOSED; ctx.stroke();
        var c = Math.min(0.35 * e.width, Math.max(0.5 * wt, 5 * px));
        ctx.beginPath();
        ctx.moveTo(mx - c * (tx + e.normal[0]) * 0.5, my - c * (ty + e.normal[1]) * 0.5);
        ctx.lineTo(mx + c * (tx + e.normal[0]) * 0.5, my + c * (ty + e.normal[1]) * 0.5);
        ctx.moveTo(mx - c * (tx - e.normal[0]) * 0.5, my - c * (ty - e.normal[1]) * 0.5);
        ctx.lineTo(mx + c * (tx - e.normal[0]) * 0.5, my + c * (ty - e.normal[1]) * 0.5);
        ctx.lineWidth = Math.max(2 * px, 0.08 * e.width); ctx.strokeStyle = "#fff"; ctx.stroke();
      } else {
        ctx.beginPath();
        ctx.moveTo(mx - tx * h, my - ty * h); ctx.lineTo(mx + tx * h, my + ty * h);
        ctx.lineWidth = Math.max(4 * px, 0.8 * wt); ctx.strokeStyle = e.colour; ctx.lineCap = "butt"; ctx.stroke();
      }
    });
  }
  function drawBlocks(ctx, p, r, t) {
    var px = 1 / (p.s * p.dpr);
    r.meta.blocks.forEach(function (b) {
      if (t + 1e-9 < b.avoid) return;
      var placed = b.block !== null && t + 1e-9 >= b.block, x0 = b.rect[0], x1 = b.rect[1], y0 = b.rect[2], y1 = b.rect[3];
      ctx.save();
      ctx.beginPath(); ctx.rect(x0, y0, x1 - x0, y1 - y0);
      ctx.fillStyle = placed ? "#9a9a9a" : "#d8d8d8"; ctx.fill();
      ctx.clip();
      ctx.beginPath();
      var st = 8 * px;
      for (var u = x0 - (y1 - y0); u < x1; u += st) { ctx.moveTo(u, y0); ctx.lineTo(u + (y1 - y0), y1); }
      ctx.lineWidth = px; ctx.strokeStyle = "#404040"; ctx.stroke();
      ctx.restore();
      ctx.beginPath(); ctx.rect(x0, y0, x1 - x0, y1 - y0);
      ctx.setLineDash(placed ? [] : [4 * px, 3 * px]);
      ctx.lineWidth = 1.5 * px; ctx.strokeStyle = "#404040"; ctx.stroke(); ctx.setLineDash([]);
    });
  }
  function signState(r, name, t) {   // the sign's last display change at or before t
    var log = r.meta.signs[name];
    if (!log) return null;
    var k = upperBound(log.map(function (e) { return e.t; }), t + 1e-9) - 1;
    return k >= 0 ? log[k] : null;
  }
  function drawSigns(ctx, p, r, t) {
    var px = 1 / (p.s * p.dpr);
    G.signs.forEach(function (s) {
      var st = signState(r, s.name, t), disp = st ? st.display : null;
      var bx = s.area[0].map(function (v) { return v[0]; }), by = s.area[0].map(function (v) { return v[1]; });
      var half = 0.5 * Math.min(Math.max.apply(null, bx) - Math.min.apply(null, bx),
                                Math.max.apply(null, by) - Math.min.apply(null, by));
      var L = 0.92 * half + 0.4, k = Math.max(1, L / 4);
      s.routes.forEach(function (rt) {
        var dx = rt.centre[0] - s.anchor[0], dy = rt.centre[1] - s.anchor[1], n = Math.hypot(dx, dy) || 1;
        var ux = dx / n, uy = dy / n, vx = -uy, vy = ux;
        var sx = s.anchor[0] + ux * 0.15, sy = s.anchor[1] + uy * 0.15;
        var sw = 0.16 * k, hw = 0.43 * k, hl = 0.55 * k, ex = sx + ux * L, ey = sy + uy * L;
        var nx = ex - ux * hl, ny = ey - uy * hl;
        ctx.beginPath();
        ctx.moveTo(sx + vx * sw, sy + vy * sw); ctx.lineTo(nx + vx * sw, ny + vy * sw);
        ctx.lineTo(nx + vx * hw, ny + vy * hw); ctx.lineTo(ex, ey); ctx.lineTo(nx - vx * hw, ny - vy * hw);
        ctx.lineTo(nx - vx * sw, ny - vy * sw); ctx.lineTo(sx - vx * sw, sy - vy * sw); ctx.closePath();
        var shown = disp !== null && (disp === "both" || disp === rt.exit);
        ctx.lineWidth = 1.2 * px;
        if (shown) {
          ctx.globalAlpha = 0.85; ctx.fillStyle = G.exits[exitIndex[rt.exit]] ? G.exits[exitIndex[rt.exit]].colour : "#000";
          ctx.fill(); ctx.globalAlpha = 1; ctx.strokeStyle = "#000"; ctx.stroke();
        } else {
          ctx.setLineDash([2 * px, 2 * px]); ctx.strokeStyle = "#555"; ctx.stroke(); ctx.setLineDash([]);
        }
      });
    });
  }
  function render() {
    var t = S.t, c0 = performance.now();
    runs.forEach(function (r) { r.k = positions(r, t); r.closed = closedAt(r, t); });
    var c1 = performance.now(), c2 = 0;
    panels.forEach(function (p) {
      var ctx = p.ctx;
      var d0 = performance.now();
      var base = baseImage(p);
      p.frameBuf.set(base);
      p.runs.forEach(function (r, i) { rasterDiscs(p, r, i > 0); });
      ctx.putImageData(p.frame, 0, 0);
      c2 += performance.now() - d0;
      worldTransform(ctx, p);
      var lead = p.runs[0];
      drawBlocks(ctx, p, lead, t);
      drawExits(ctx, p, lead.closed);
      drawSigns(ctx, p, lead, t);
      p.canvas.dataset.closedExits = lead.closed.join(",");
      p.canvas.dataset.t = t.toFixed(3);
    });
    var c3 = performance.now();
    updateText(t);
    drawChart(t);
    var c4 = performance.now(), P = stats.parts;
    P.positions += c1 - c0; P.discs += c2; P.floor += c3 - c1 - c2; P.text += c4 - c3;
    stats.renders++;
  }

  // ---------------------------------------------------------------- text
  var statusEls = [];
  function buildStatuses() {
    runs.forEach(function (r, i) {
      var row = document.createElement("div");
      row.className = "run-status";
      var sw = document.createElement("span");
      sw.className = "swatch"; sw.style.background = r.colour;
      var st = document.createElement("span");
      st.className = "status"; st.id = i === 0 ? "status" : "status-" + (i + 1);
      var lab = document.createElement("span");
      lab.className = "run-label"; lab.textContent = r.meta.label;
      row.appendChild(sw); row.appendChild(st); row.appendChild(lab);
      $("run-statuses").appendChild(row);
      statusEls.push(st);
    });
  }
  function armCounts(r) {   // evacuees whose centre is in each route's arm (docs/model.md §7 in_arm)
    if (r.armFrame === r.k) return r.armCounts;
    var out = {};
    G.signs.forEach(function (s) {
      s.routes.forEach(function (rt) {
        var ring = rt.arm[0], n = 0;
        var xs = ring.map(function (v) { return v[0]; }), ys = ring.map(function (v) { return v[1]; });
        var x0 = Math.min.apply(null, xs), x1 = Math.max.apply(null, xs);
        var y0 = Math.min.apply(null, ys), y1 = Math.max.apply(null, ys);
        for (var j = 0; j < r.N; j++) {
          if (!r.shown[j]) continue;
          var x = r.px[j], y = r.py[j];
          if (x < x0 || x > x1 || y < y0 || y > y1) continue;
          var inside = false;
          for (var a = 0, b = ring.length - 1; a < ring.length; b = a++) {
            if ((ring[a][1] > y) !== (ring[b][1] > y) &&
                x < (ring[b][0] - ring[a][0]) * (y - ring[a][1]) / (ring[b][1] - ring[a][1]) + ring[a][0]) inside = !inside;
          }
          if (inside) n++;
        }
        out[s.name + "\u0000" + rt.exit] = n;
      });
    });
    r.armFrame = r.k; r.armCounts = out;
    return out;
  }
  var signCells = null;   // [run][sign] -> {display, since, now, seen} cells, built once
  function buildSignTable() {
    var box = $("signs");
    box.innerHTML = "";
    signCells = runs.map(function (r) {
      if (runs.length > 1) {
        var h = document.createElement("div");
        h.className = "sign-run";
        h.innerHTML = '<span class="swatch" style="background:' + r.colour + '"></span> ' + esc(r.meta.label);
        box.appendChild(h);
      }
      var tb = document.createElement("table");
      tb.className = "signs";
      tb.innerHTML = "<tr><th>sign</th><th>display</th><th>since</th><th>in arm now</th><th>counts at switch</th></tr>";
      box.appendChild(tb);
      return G.signs.map(function (s) {
        var tr = tb.insertRow(-1), cells = {};
        tr.insertCell(-1).textContent = s.name;
        ["display", "since", "now", "seen"].forEach(function (k) { cells[k] = tr.insertCell(-1); });
        return cells;
      });
    });
  }
  function setText(el, text) { if (el.textContent !== text) el.textContent = text; }
  var lastSignKey = "";
  function updateText(t) {
    runs.forEach(function (r, i) {
      setText(statusEls[i], "t = " + t.toFixed(1) + " s \u00b7 " + outBy(r, t) + " of " + r.meta.n + " out");
    });
    if (!G.signs.length) return;
    var key = runs.map(function (r) { return r.k + ":" + (signKey(r, t)); }).join("|");
    if (key === lastSignKey) return;
    lastSignKey = key;
    if (!signCells) buildSignTable();
    runs.forEach(function (r, i) {
      var arms = armCounts(r);
      G.signs.forEach(function (s, j) {
        var st = signState(r, s.name, t), c = signCells[i][j];
        setText(c.display, st ? (st.display === "both" ? "both" : "only " + st.display) : "none");
        setText(c.since, st ? st.t.toFixed(1) + " s" : "");
        setText(c.now, s.routes.map(function (rt) { return rt.exit + ": " + arms[s.name + "\u0000" + rt.exit]; }).join(", "));
        setText(c.seen, st ? Object.keys(st.counts).map(function (e) { return e + ": " + st.counts[e]; }).join(", ") : "");
      });
    });
  }
  function signKey(r, t) {
    return G.signs.map(function (s) { var st = signState(r, s.name, t); return st ? st.t : -1; }).join(",");
  }
  function esc(s) {
    return String(s).replace(/[&<>"]/g, function (c) { return {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"}[c]; });
  }

  // ---------------------------------------------------------------- chart
  var chart = $("chart"), chartBg = null, CH = {l: 44, r: 10, t: 10, b: 30};
  function chartGeometry() {
    var dpr = window.devicePixelRatio || 1, w = Math.max(260, chart.clientWidth || 420), h = Math.round(w * 0.45);
    chart.width = Math.round(w * dpr); chart.height = Math.round(h * dpr); chart.style.height = h + "px";
    var nMax = Math.max.apply(null, runs.map(function (r) { return r.meta.n; }));
    var c = document.createElement("canvas");
    c.width = chart.width; c.height = chart.height;
    var ctx = c.getContext("2d");
    ctx.scale(dpr, dpr);
    var W = w - CH.l - CH.r, H = h - CH.t - CH.b;
    chartBg = {c: c, w: w, h: h, W: W, H: H, dpr: dpr, nMax: nMax};
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
    ctx.strokeStyle = "#ccc"; ctx.lineWidth = 1; ctx.font = "11px sans-serif"; ctx.fillStyle = "#444";
    ctx.textAlign = "right"; ctx.textBaseline = "middle";
    [0, 0.25, 0.5, 0.75, 1].forEach(function (f) {
      var y = CH.t + H * (1 - f);
      ctx.beginPath(); ctx.moveTo(CH.l, y); ctx.lineTo(CH.l + W, y); ctx.stroke();
      ctx.fillText(String(Math.round(f * nMax)), CH.l - 4, y);
    });
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    var step = niceStep(T_END / 6);
    for (var tt = 0; tt <= T_END + 1e-9; tt += step) {
      var x = CH.l + W * tt / T_END;
      ctx.beginPath(); ctx.moveTo(x, CH.t); ctx.lineTo(x, CH.t + H); ctx.stroke();
      ctx.fillText(String(Math.round(tt * 10) / 10), x, CH.t + H + 3);
    }
    ctx.fillText("t (s)", CH.l + W / 2, CH.t + H + 15);
    runs.forEach(function (r) {
      var et = r.meta.exit_times;
      ctx.beginPath(); ctx.moveTo(CH.l, CH.t + H);
      for (var j = 0; j < et.length; j++) {
        var x = CH.l + W * et[j] / T_END;
        ctx.lineTo(x, CH.t + H * (1 - j / nMax)); ctx.lineTo(x, CH.t + H * (1 - (j + 1) / nMax));
      }
      ctx.lineTo(CH.l + W, CH.t + H * (1 - et.length / nMax));
      ctx.strokeStyle = r.colour; ctx.lineWidth = 1.8; ctx.stroke();
    });
  }
  function niceStep(x) {
    var p = Math.pow(10, Math.floor(Math.log10(Math.max(x, 1e-9)))), m = x / p;
    return p * (m <= 1 ? 1 : m <= 2 ? 2 : m <= 5 ? 5 : 10);
  }
  function drawChart(t) {
    if (!chartBg) chartGeometry();
    var ctx = chart.getContext("2d"), B = chartBg;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(B.c, 0, 0);
    ctx.scale(B.dpr, B.dpr);
    var x = CH.l + B.W * Math.min(1, t / T_END);
    ctx.beginPath(); ctx.moveTo(x, CH.t); ctx.lineTo(x, CH.t + B.H);
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke();
    runs.forEach(function (r) {
      var k = outBy(r, t), y = CH.t + B.H * (1 - k / B.nMax);
      ctx.beginPath(); ctx.arc(x, y, 3.5, 0, 2 * Math.PI); ctx.fillStyle = r.colour; ctx.fill();
    });
  }

  // ---------------------------------------------------------------- legend
  function gradient(stops, lo, hi, unit) {
    var c = document.createElement("canvas");
    c.width = 220; c.height = 26;
    var ctx = c.getContext("2d");
    for (var i = 0; i < 200; i++) { ctx.fillStyle = ramp(stops, i / 199); ctx.fillRect(10 + i, 0, 1, 12); }
    ctx.fillStyle = "#333"; ctx.font = "11px sans-serif"; ctx.textBaseline = "top";
    ctx.textAlign = "left"; ctx.fillText(fmt(lo), 6, 14);
    ctx.textAlign = "right"; ctx.fillText("\u2265 " + fmt(hi) + " " + unit, 214, 14);
    return c;
  }
  function fmt(v) { return Math.abs(v) >= 100 ? String(Math.round(v)) : String(Math.round(v * 100) / 100); }
  function swatchRow(colour, text, ring) {
    return '<span class="legend-row"><span class="swatch" style="' + (ring ? "background:#fff;border:2px solid " + colour :
      "background:" + colour) + '"></span>' + esc(text) + "</span>";
  }
  function buildLegend() {
    var L = $("legend"), html = "";
    if (S.colour === "target") {
      html += '<div class="legend-title">Evacuees by target exit</div>';
      G.exits.forEach(function (e) { html += swatchRow(e.colour, e.label); });
      html += swatchRow(NO_TARGET, "no target yet");
    } else if (S.colour === "speed") {
      html += '<div class="legend-title">Evacuees by speed</div><div id="grad"></div>';
    } else {
      html += '<div class="legend-title">Evacuees by contact force (contacts.csv f_contact)</div><div id="grad"></div>';
      var none = runs.filter(function (r) { return !r.a.force; });
      if (none.length) html += '<div class="legend-note">grey: no contacts.csv in ' +
        esc(none.map(function (r) { return r.meta.label; }).join(", ")) + " (simulate with --forces 0.5)</div>";
    }
    html += '<div class="legend-note">discs to scale (radius ' + runs[0].meta.radius + ' m); ' +
      swatchRow(CLOSED, "exit closed") +
      (runs.some(function (r) { return r.meta.blocks.length; }) ?
        swatchRow("#9a9a9a", "block (pale, dashed: wall body pending)") : "") + "</div>";
    if (S.layout === "overlay" && runs.length > 1) {
      html += '<div class="legend-note">overlaid: ' + runs.map(function (r, i) { return (i === 0 ? "filled discs: " : "rings: ") + esc(r.meta.label); }).join("; ") + "</div>";
    }
    if (S.field) html += '<div class="legend-title" style="margin-top:6px">Crowd field: ' + FIELD_NAMES[S.field] +
      ' (maximum per cell over the run, crowd_fields.csv)</div><div id="fgrad"></div>';
    L.innerHTML = html;
    if ($("grad")) $("grad").appendChild(S.colour === "speed" ? gradient(VIRIDIS, 0, speedMax, "m/s") : gradient(HEAT, 0, forceMax, "N"));
    if ($("fgrad")) $("fgrad").appendChild(gradient(MAGMA, 0, fieldMax(S.field), FIELD_UNITS[S.field] || ""));
  }

  // ---------------------------------------------------------------- controls
  function setTime(t) {
    S.t = Math.min(T_END, Math.max(0, +t));
    slider.value = String(S.t);
    S.dirty = true;
  }
  function setPlaying(on) {
    S.playing = !!on;
    if (S.playing && S.t >= T_END - 1e-9) setTime(0);
    S.last = null;
    $("play").innerHTML = S.playing ? "&#10074;&#10074; pause" : "&#9654; play";
  }
  slider.addEventListener("input", function () { setTime(slider.value); });
  $("play").addEventListener("click", function () { setPlaying(!S.playing); });
  $("speed").addEventListener("change", function () { S.speed = +$("speed").value; });
  $("colour").addEventListener("change", function () { S.colour = $("colour").value; buildLegend(); S.dirty = true; });
  $("layout").addEventListener("change", function () { S.layout = $("layout").value; buildPanels(); buildLegend(); });
  $("field").addEventListener("change", function () { S.field = $("field").value; buildLegend(); S.dirty = true; });
  document.addEventListener("keydown", function (ev) {
    if (ev.code === "Space" && ev.target.tagName !== "SELECT" && ev.target.tagName !== "BUTTON") {
      ev.preventDefault(); setPlaying(!S.playing);
    }
  });
  window.addEventListener("resize", function () { sizePanels(); chartBg = null; });
  if (runs.length < 2) $("layout-box").style.display = "none";
  if (!forceRuns.length) $("colour").querySelector('option[value="force"]').disabled = true;
  var fieldNames = [];
  runs.forEach(function (r) {
    if (r.meta.fields) Object.keys(r.meta.fields.fields).forEach(function (f) { if (fieldNames.indexOf(f) < 0) fieldNames.push(f); });
  });
  if (!fieldNames.length) $("fields-box").style.display = "none";
  if (!G.signs.length) $("signs-title").style.display = "none";
  fieldNames.forEach(function (f) {
    var o = document.createElement("option");
    o.value = f; o.textContent = FIELD_NAMES[f] || f;
    $("field").appendChild(o);
  });
  $("footnote").textContent = "Scene " + G.scene + "; " + runs.length + " run(s) on one clock, 0 to " +
    T_END.toFixed(2) + " s. Made by ./run.sh view from " + runs.map(function (r) { return r.meta.dir; }).join(", ") +
    ". Positions between trajectory samples are interpolated.";

  function tick(now) {
    stats.ticks++;
    if (S.playing) {
      if (S.last !== null) {
        var t = S.t + (now - S.last) / 1000 * S.speed;
        if (t >= T_END) { t = T_END; setPlaying(false); }
        setTime(t);
      }
      S.last = now;
    }
    if (S.dirty) { S.dirty = false; render(); }
    requestAnimationFrame(tick);
  }

  // ---------------------------------------------------------------- hooks for tests
  window.evacViewer = {
    stats: stats,
    setTime: function (t) { setTime(t); S.dirty = false; render(); },
    time: function () { return S.t; },
    tEnd: T_END,
    play: function (speed) { if (speed) { S.speed = speed; } setPlaying(true); },
    pause: function () { setPlaying(false); },
    playing: function () { return S.playing; },
    setColour: function (m) { $("colour").value = m; S.colour = m; buildLegend(); S.dirty = true; },
    setLayout: function (m) { $("layout").value = m; S.layout = m; buildPanels(); buildLegend(); },
    setField: function (f) { $("field").value = f; S.field = f; buildLegend(); S.dirty = true; },
    state: function () {
      return {t: S.t, runs: runs.map(function (r) {
        return {label: r.meta.label, out: outBy(r, S.t), n: r.meta.n, closed: closedAt(r, S.t),
                inside: Array.prototype.reduce.call(r.shown, function (a, b) { return a + b; }, 0)};
      })};
    },
    exitProbe: function (panel, name) {   // drawn state of an exit and the RGBA of a pixel of its opening
      var p = panels[panel], e = G.exits[exitIndex[name]];
      var q = toPixel(p, probePoint(e)[0], probePoint(e)[1]);
      var d = p.ctx.getImageData(Math.round(q[0]), Math.round(q[1]), 1, 1).data;
      return {closed: (p.canvas.dataset.closedExits || "").split(",").indexOf(name) >= 0,
              pixel: [q[0], q[1]], rgba: [d[0], d[1], d[2], d[3]], colour: e.colour, closedColour: CLOSED};
    }
  };

  buildStatuses();
  buildPanels();
  buildLegend();
  render();
  requestAnimationFrame(tick);
})();
