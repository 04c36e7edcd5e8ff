// furprt report: sortable table, image comparison (A/B toggle, exposure, synced zoom and pan).
// Self-contained: no network, no libraries.
(function () {
  "use strict";
  function srgb(x) { return x <= 0.0031308 ? 12.92 * x : 1.055 * Math.pow(x, 1 / 2.4) - 0.055; }
  function b64floats(s) {
    const bin = atob(s), buf = new ArrayBuffer(bin.length), u8 = new Uint8Array(buf);
    for (let i = 0; i < bin.length; i++) u8[i] = bin.charCodeAt(i);
    return new Float32Array(buf);
  }
  // ---------------------------------------------------------------- sortable tables
  document.querySelectorAll("table.sortable").forEach(function (tbl) {
    tbl.querySelectorAll("th").forEach(function (th, col) {
      th.addEventListener("click", function () {
        const body = tbl.tBodies[0], rows = Array.from(body.rows);
        const asc = th.dataset.order !== "asc";
        tbl.querySelectorAll("th").forEach(t => delete t.dataset.order);
        th.dataset.order = asc ? "asc" : "desc";
        rows.sort(function (a, b) {
          const x = a.cells[col].dataset.v ?? a.cells[col].textContent, y = b.cells[col].dataset.v ?? b.cells[col].textContent;
          const nx = parseFloat(x), ny = parseFloat(y);
          const c = (!isNaN(nx) && !isNaN(ny)) ? nx - ny : String(x).localeCompare(String(y));
          return asc ? c : -c;
        });
        rows.forEach(r => body.appendChild(r));
      });
    });
  });
  // ---------------------------------------------------------------- image comparison
  const data = JSON.parse(document.getElementById("image-data").textContent);
  const groups = document.querySelectorAll(".compare");
  let exposure = 0;
  const view = { scale: 1, x: 0, y: 0 };
  function drawFloat(canvas, img) {
    const w = img.w, h = img.h, px = b64floats(img.data), ctx = canvas.getContext("2d");
    canvas.width = w; canvas.height = h;
    const out = ctx.createImageData(w, h), k = Math.pow(2, exposure);
    for (let i = 0; i < w * h; i++) {
      for (let c = 0; c < 3; c++) out.data[4 * i + c] = Math.max(0, Math.min(255, 255 * srgb(Math.max(0, px[3 * i + c] * k * img.norm))));
      out.data[4 * i + 3] = 255;
    }
    ctx.putImageData(out, 0, 0);
  }
  function drawAll() {
    groups.forEach(function (g) {
      const d = data[g.dataset.key];
      g.querySelectorAll("canvas[data-img]").forEach(function (cv) {
        const which = cv.dataset.img === "ab" ? (g.dataset.showing || "gt") : cv.dataset.img;
        drawFloat(cv, d[which]);
      });
      const lab = g.querySelector(".ab-label");
      if (lab) lab.textContent = (g.dataset.showing || "gt") === "gt" ? (g.dataset.labelA || "A: ground truth")
                                                                     : (g.dataset.labelB || "B: PRT");
    });
    applyView();
  }
  function applyView() {
    document.querySelectorAll(".zoomable").forEach(function (el) {
      el.style.transform = "translate(" + view.x + "px," + view.y + "px) scale(" + view.scale + ")";
    });
  }
  function toggle() {
    groups.forEach(function (g) { g.dataset.showing = (g.dataset.showing || "gt") === "gt" ? "prt" : "gt"; });
    drawAll();
  }
  window.furprtToggle = toggle;
  document.addEventListener("keydown", function (e) {
    if (e.key === "t" || e.key === "T" || e.key === " ") { e.preventDefault(); toggle(); }
    if (e.key === "+") { view.scale *= 1.25; applyView(); }
    if (e.key === "-") { view.scale /= 1.25; applyView(); }
    if (e.key === "0") { view.scale = 1; view.x = 0; view.y = 0; applyView(); }
  });
  document.querySelectorAll(".ab-button").forEach(b => b.addEventListener("click", toggle));
  const slider = document.getElementById("exposure");
  if (slider) slider.addEventListener("input", function () {
    exposure = parseFloat(slider.value); document.getElementById("exposure-value").textContent = exposure.toFixed(1); drawAll();
  });
  document.querySelectorAll(".viewport").forEach(function (vp) {
    vp.addEventListener("wheel", function (e) { e.preventDefault(); view.scale *= e.deltaY < 0 ? 1.1 : 1 / 1.1; applyView(); }, { passive: false });
    let drag = null;
    vp.addEventListener("mousedown", e => { drag = [e.clientX - view.x, e.clientY - view.y]; });
    window.addEventListener("mouseup", () => { drag = null; });
    window.addEventListener("mousemove", e => { if (drag) { view.x = e.clientX - drag[0]; view.y = e.clientY - drag[1]; applyView(); } });
  });
  drawAll();
  document.body.dataset.ready = "1";
})();
