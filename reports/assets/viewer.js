// furprt report viewer: every configuration's images, loaded on demand from img/<name>.js
// (half floats, zlib, base64: see furprt/reports/html/images.py). A/B toggle and split, pixel
// readout with standard errors, signed / relative / z / FLIP maps on colour scales shared by
// every configuration, zoom about the cursor synced across panels, exposure and tone maps.
// Self-contained: no network, no libraries (DecompressionStream is the browser's own zlib).
(function () {
  "use strict";
  const root = document.getElementById("viewer");
  if (!root) return;
  const cfg = JSON.parse(document.getElementById("viewer-data").textContent);
  const LUM = [0.2126, 0.7152, 0.0722];
  function VP() { return root.querySelector(".viewport").clientWidth; }
  const luts = {};
  Object.keys(cfg.maps).forEach(function (k) {
    const h = cfg.maps[k], a = new Uint8Array(h.length / 2);
    for (let i = 0; i < a.length; i++) a[i] = parseInt(h.substr(2 * i, 2), 16);
    luts[k] = a;
  });
  // ---------------------------------------------------------------- decoding
  function halfToFloat(h) {
    const s = (h & 0x8000) ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
    if (e === 0) return s * Math.pow(2, -14) * (f / 1024);
    if (e === 31) return f ? NaN : s * Infinity;
    return s * Math.pow(2, e - 15) * (1 + f / 1024);
  }
  async function inflate(b64) {
    const bin = atob(b64), u8 = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
    const stream = new Blob([u8]).stream().pipeThrough(new DecompressionStream("deflate"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }
  async function decode(doc) {
    const n = doc.w * doc.h, raw = await inflate(doc.half), m = raw.length / 2, out = { w: doc.w, h: doc.h };
    doc.channels.forEach(function (c, k) {
      const a = new Float64Array(n);
      for (let i = 0; i < n; i++) a[i] = halfToFloat((raw[k * n + i] << 8) | raw[m + k * n + i]);
      out[c] = a;
    });
    if (doc.bytes) {
      const b = await inflate(doc.bytes);
      doc.bytes_channels.forEach(function (c, k) { out[c] = b.subarray(k * n, (k + 1) * n); });
    }
    return out;
  }
  const pending = {}, images = {};
  window.furprtImage = function (name, doc) {
    decode(doc).then(function (im) { images[name] = im; if (pending[name]) pending[name].forEach(f => f(im)); });
  };
  function image(name) {
    if (images[name]) return Promise.resolve(images[name]);
    return new Promise(function (resolve, reject) {
      if (!pending[name]) {
        pending[name] = [];
        const s = document.createElement("script");
        s.src = cfg.dir + "/" + name + ".js";
        s.onerror = function () { reject(new Error("missing image file " + s.src)); };
        document.head.appendChild(s);
      }
      pending[name].push(resolve);
    });
  }
  // ---------------------------------------------------------------- drawing
  const state = { key: null, t: null, r: null, norm: 1, showing: "ref", exposure: 0, tonemap: "clip", mode: "ab",
                  split: 0.5 };
  const view = { s: 1, x: 0, y: 0 };
  function srgb(x) { x = Math.max(0, Math.min(1, x)); return x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055; }
  function lutColour(lut, t, px, o) {
    const i = Math.max(0, Math.min(255, Math.round(t * 255)));
    px[o] = lut[3 * i]; px[o + 1] = lut[3 * i + 1]; px[o + 2] = lut[3 * i + 2]; px[o + 3] = 255;
  }
  function tone(im, i, px, o) {
    const k = state.norm * Math.pow(2, state.exposure), r = im.R[i] * k, g = im.G[i] * k, b = im.B[i] * k;
    if (state.tonemap === "false") return lutColour(luts.false, LUM[0] * r + LUM[1] * g + LUM[2] * b, px, o);
    let f = 1;
    if (state.tonemap === "reinhard") { const L = LUM[0] * r + LUM[1] * g + LUM[2] * b; f = L > 0 ? 1 / (1 + L) : 1; }
    px[o] = 255 * srgb(r * f); px[o + 1] = 255 * srgb(g * f); px[o + 2] = 255 * srgb(b * f); px[o + 3] = 255;
  }
  function canvasFor(panel) { return root.querySelector('[data-panel="' + panel + '"] canvas.img'); }
  function paint(panel, fn) {
    const cv = canvasFor(panel), t = state.t, ctx = cv.getContext("2d");
    cv.width = t.w; cv.height = t.h;
    const out = ctx.createImageData(t.w, t.h);
    for (let i = 0; i < t.w * t.h; i++) fn(i, out.data, 4 * i);
    ctx.putImageData(out, 0, 0);
  }
  function Y(im, i) { return LUM[0] * im.R[i] + LUM[1] * im.G[i] + LUM[2] * im.B[i]; }
  function values(i) {
    const t = state.t, r = state.r, yt = Y(t, i), yr = Y(r, i), st = t["Y.se"][i], sr = r["Y.se"][i];
    const d = yt - yr, sd = Math.sqrt(st * st + sr * sr);
    return { test: [yt, st], ref: [yr, sr], diff: [d, sd], rel: [yr !== 0 ? d / yr : NaN, yr !== 0 ? sd / Math.abs(yr) : NaN],
             z: [sd > 0 ? d / sd : NaN, sd > 0 ? 1 : NaN], inside: t.mask[i] === 1, flip: t.flip[i] / 255 };
  }
  function drawAB() {
    const t = state.t, r = state.r, cut = Math.round(state.split * t.w);
    paint("ab", function (i, px, o) {
      const x = i % t.w;
      const which = state.mode === "split" ? (x < cut ? t : r) : (state.showing === "test" ? t : r);
      tone(which, i, px, o);
      if (state.mode === "split" && x === cut) { px[o] = 255; px[o + 1] = 255; px[o + 2] = 0; }
    });
    const lab = document.getElementById("v-ab-label");
    const L = cfg.labels || {};
    lab.textContent = state.mode === "split" ? (L.split || "split: PRT (left) | ground truth (right)")
      : (state.showing === "test" ? (L.b || "B: PRT") : (L.a || "A: ground truth (direct)"));
    root.dataset.showing = state.showing;
  }
  function drawMaps() {
    const sc = cfg.scales, grey = [51, 51, 51];
    const maps = {
      signed: v => [luts.signed, 0.5 + 0.5 * v.diff[0] / sc.signed],
      relative: v => [luts.signed, 0.5 + 0.5 * v.rel[0] / sc.relative],
      z: v => [luts.signed, 0.5 + 0.5 * v.z[0] / sc.z],
      flip: v => [luts.sequential, v.flip / sc.flip],
    };
    Object.keys(maps).forEach(function (name) {
      paint(name, function (i, px, o) {
        const v = values(i);
        if (!v.inside) { px[o] = grey[0]; px[o + 1] = grey[1]; px[o + 2] = grey[2]; px[o + 3] = 255; return; }
        const m = maps[name](v), t = isFinite(m[1]) ? m[1] : 0.5;
        lutColour(m[0], t, px, o);
      });
    });
  }
  function drawColourBars() {
    root.querySelectorAll("canvas.cbar").forEach(function (cv) {
      const lut = luts[cv.dataset.lut], ctx = cv.getContext("2d");
      cv.width = 256; cv.height = 1;
      const out = ctx.createImageData(256, 1);
      for (let i = 0; i < 256; i++) lutColour(lut, i / 255, out.data, 4 * i);
      ctx.putImageData(out, 0, 0);
    });
  }
  function drawBase() {
    const cv = canvasFor("base");
    if (!cv) return;
    const lab = document.getElementById("v-base-label");
    if (!state.b) { cv.getContext("2d").clearRect(0, 0, cv.width, cv.height); lab.textContent = "no baseline image"; return; }
    paint("base", function (i, px, o) { tone(state.b, i, px, o); });
    lab.textContent = (cfg.labels || {}).base || "the baseline's B (PRT)";
  }
  function drawAll() { if (!state.t) return; drawAB(); drawBase(); drawMaps(); applyView(); }
  function applyView() {
    root.querySelectorAll(".zoomable").forEach(function (el) {
      el.style.transform = "translate(" + view.x + "px," + view.y + "px) scale(" + view.s + ")";
    });
  }
  // ---------------------------------------------------------------- readout
  function fmt(x) { return isFinite(x) ? x.toPrecision(5) : (isNaN(x) ? "n/a" : String(x)); }
  function readout(px, py) {
    const t = state.t;
    if (!t) return;
    const x = Math.floor(((px - view.x) / view.s) * t.w / VP()), y = Math.floor(((py - view.y) / view.s) * t.h / VP());
    const box = document.getElementById("readout");
    if (x < 0 || y < 0 || x >= t.w || y >= t.h) return;
    const i = y * t.w + x, v = values(i);
    box.dataset.x = x; box.dataset.y = y;
    document.getElementById("ro-where").textContent = "pixel (" + x + ", " + y + ")" +
      (v.inside ? "" : ": outside the object (not in any metric)");
    ["test", "ref", "diff", "rel", "z"].forEach(function (k) {
      const cell = document.getElementById("ro-" + k);
      cell.dataset.v = v[k][0]; cell.dataset.se = v[k][1];
      cell.textContent = fmt(v[k][0]) + " \u00b1 " + fmt(v[k][1]);
    });
  }
  root.querySelectorAll(".viewport").forEach(function (vp) {
    vp.addEventListener("wheel", function (e) {
      e.preventDefault();
      const b = vp.getBoundingClientRect(), px = e.clientX - b.left - vp.clientLeft, py = e.clientY - b.top - vp.clientTop, f = e.deltaY < 0 ? 1.25 : 0.8;
      view.x = px - (px - view.x) * f; view.y = py - (py - view.y) * f; view.s *= f;
      applyView(); readout(px, py);
    }, { passive: false });
    let drag = null;
    vp.addEventListener("mousedown", e => { drag = [e.clientX - view.x, e.clientY - view.y]; e.preventDefault(); });
    window.addEventListener("mouseup", () => { drag = null; });
    vp.addEventListener("mousemove", function (e) {
      const b = vp.getBoundingClientRect();
      if (drag) { view.x = e.clientX - drag[0]; view.y = e.clientY - drag[1]; applyView(); }
      readout(e.clientX - b.left - vp.clientLeft, e.clientY - b.top - vp.clientTop);
    });
  });
  // ---------------------------------------------------------------- controls
  function toggle() { state.showing = state.showing === "ref" ? "test" : "ref"; if (state.t) drawAB(); }
  document.addEventListener("keydown", function (e) {
    if (e.target && e.target.tagName === "INPUT") return;
    if (e.key === "t" || e.key === "T") { e.preventDefault(); toggle(); }
    if (e.key === "0") { view.s = 1; view.x = 0; view.y = 0; applyView(); }
  });
  document.getElementById("v-toggle").addEventListener("click", toggle);
  function bind(id, key, parse, after) {
    const el = document.getElementById(id);
    el.addEventListener("input", function () { state[key] = parse(el.value); if (after) after(); drawAll(); });
  }
  bind("v-exposure", "exposure", parseFloat, () => { document.getElementById("v-exposure-value").textContent = state.exposure.toFixed(1); });
  bind("v-tonemap", "tonemap", String);
  bind("v-mode", "mode", String);
  bind("v-split", "split", parseFloat);
  async function show(key) {
    const e = cfg.index[key], cap = document.getElementById("v-caption");
    root.dataset.ready = "0";
    if (!e) { cap.textContent = "no images for configuration " + key + " (see the missing images above)"; return; }
    try {
      const both = await Promise.all([image(e.test), image(e.ref), e.base ? image(e.base) : Promise.resolve(null)]);
      state.t = both[0]; state.r = both[1]; state.b = both[2]; state.norm = e.norm; state.key = key;
    } catch (err) { cap.textContent = String(err.message); return; }
    cap.innerHTML = "";
    cap.append(cfg.captions[key] || key);
    document.getElementById("v-dl-test").href = cfg.dir + "/" + e.test + ".exr";
    document.getElementById("v-dl-ref").href = cfg.dir + "/" + e.ref + ".exr";
    document.querySelectorAll("tr[data-key]").forEach(tr => tr.classList.toggle("selected", tr.dataset.key === key));
    drawAll();
    root.dataset.key = key; root.dataset.ready = "1";
  }
  window.furprtShow = show;
  document.querySelectorAll("tr[data-key]").forEach(function (tr) {
    tr.addEventListener("click", function (e) { if (e.target.tagName !== "TH") show(tr.dataset.key); });
  });
  document.addEventListener("furprt-show", e => show(e.detail));
  // ---------------------------------------------------------------- charts and slices
  // Every chart point (g.pt) and series line (g.series) carries its configuration's values (data-*): a
  // selector shows only those of its slice (a value a group does not hold does not hide it); the Pareto
  // fronts are recomputed on the points shown.
  function redrawCharts() {
    const want = {};
    document.querySelectorAll("select[data-slice]").forEach(function (s) { if (s.value !== "*") want[s.dataset.slice] = s.value; });
    const match = g => Object.keys(want).every(k => !g.hasAttribute("data-" + k) || g.getAttribute("data-" + k) === want[k]);
    document.querySelectorAll(".chart g.pt, .chart g.series").forEach(g => g.classList.toggle("hidden", !match(g)));
    // a legend entry (g.legend-entry) is hidden when the slice hides every series of its name in its chart
    document.querySelectorAll(".chart").forEach(function (chart) {
      chart.querySelectorAll("g.legend-entry").forEach(function (g) {
        const same = Array.from(chart.querySelectorAll("g.series")).filter(s => s.dataset.who === g.dataset.who);
        g.classList.toggle("hidden", same.length > 0 && same.every(s => s.classList.contains("hidden")));
      });
    });
    let shown = 0;
    document.querySelectorAll(".chart.pareto").forEach(function (chart) {
      const vis = Array.from(chart.querySelectorAll("g.pt:not(.hidden)"));
      const ce = vis.map(g => [parseFloat(g.dataset.cost), parseFloat(g.dataset.err)]);
      vis.forEach(function (g, i) {
        const dom = ce.some((q, j) => j !== i && q[0] <= ce[i][0] && q[1] <= ce[i][1] && (q[0] < ce[i][0] || q[1] < ce[i][1]));
        g.classList.toggle("dominated", dom); g.classList.toggle("front", !dom);
      });
      shown = Math.max(shown, vis.length);
    });
    const c = document.getElementById("slice-count");
    if (c) c.textContent = shown + " configurations shown";
  }
  document.querySelectorAll("select[data-slice]").forEach(s => s.addEventListener("change", redrawCharts));
  document.querySelectorAll(".chart g.pt").forEach(g => g.addEventListener("click", () => show(g.dataset.key)));
  redrawCharts();
  drawColourBars();
  if (cfg.first) show(cfg.first);
})();
