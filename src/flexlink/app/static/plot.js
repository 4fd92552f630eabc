// Small SVG plotting for flexlink app: line charts with limit lines, and a pole map.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const k in attrs) e.setAttribute(k, attrs[k]);
  if (parent) parent.appendChild(e);
  return e;
}

// "nice" ticks covering [lo, hi]
function niceTicks(lo, hi, n) {
  if (!(hi > lo)) { hi = lo + 1; lo = lo - 1; }
  const raw = (hi - lo) / Math.max(1, n);
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const f = raw / mag;
  const step = (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
  const start = Math.ceil(lo / step - 1e-9) * step;
  const out = [];
  for (let v = start; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

function fmtTick(v) {
  const a = Math.abs(v);
  if (a === 0) return "0";
  if (a >= 1e4 || a < 1e-3) return v.toExponential(0);
  return String(+v.toPrecision(4));
}

// chart(svg, {series: [{x, y, color, width, dash, label}], hlines: [{y, color, label, dash}],
//              vlines: [{x, color, label}], bands: [{y0, y1, color}], xlabel, ylabel})
function chart(svg, o) {
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  // draw at the displayed width so that text keeps its size
  const cw = svg.getBoundingClientRect().width;
  if (cw > 100 && Math.abs(cw - +svg.getAttribute("width")) > 2) svg.setAttribute("width", Math.round(cw));
  const W = +svg.getAttribute("width"), H = +svg.getAttribute("height");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.setAttribute("xmlns", SVGNS);
  const m = { l: 54, r: 12, t: 8, b: o.xlabel ? 32 : 18 };
  const pw = W - m.l - m.r, ph = H - m.t - m.b;
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const s of o.series) {
    for (let i = 0; i < s.x.length; i++) {
      const x = s.x[i], y = s.y[i];
      if (!isFinite(x) || !isFinite(y)) continue;
      if (x < x0) x0 = x; if (x > x1) x1 = x;
      if (y < y0) y0 = y; if (y > y1) y1 = y;
    }
  }
  if (!isFinite(x0)) { x0 = 0; x1 = 1; y0 = -1; y1 = 1; }
  for (const h of o.hlines || []) { if (isFinite(h.y)) { y0 = Math.min(y0, h.y); y1 = Math.max(y1, h.y); } }
  const pad = (y1 - y0) * 0.06 || 1;
  y0 -= pad; y1 += pad;
  const yt = niceTicks(y0, y1, 5), xt = niceTicks(x0, x1, 8);
  const X = (x) => m.l + (x - x0) / (x1 - x0 || 1) * pw;
  const Y = (y) => m.t + (1 - (y - y0) / (y1 - y0 || 1)) * ph;
  el("rect", { x: 0, y: 0, width: W, height: H, fill: "#fff" }, svg);
  const g = el("g", { "font-size": 10.5, "font-family": "DejaVu Sans, sans-serif", fill: "#667085" }, svg);
  for (const v of yt) {
    if (v < y0 || v > y1) continue;
    el("line", { x1: m.l, x2: m.l + pw, y1: Y(v), y2: Y(v), stroke: "#eef0f3" }, g);
    el("text", { x: m.l - 5, y: Y(v) + 3.5, "text-anchor": "end" }, g).textContent = fmtTick(v);
  }
  for (const v of xt) {
    el("line", { x1: X(v), x2: X(v), y1: m.t, y2: m.t + ph, stroke: "#f3f4f6" }, g);
    el("text", { x: X(v), y: m.t + ph + 12, "text-anchor": "middle" }, g).textContent = fmtTick(v);
  }
  el("rect", { x: m.l, y: m.t, width: pw, height: ph, fill: "none", stroke: "#d0d5dd" }, svg);
  if (o.ylabel) {
    el("text", { x: 12, y: m.t + ph / 2, "text-anchor": "middle", transform: `rotate(-90 12 ${m.t + ph / 2})`,
      "font-size": 11.5, fill: "#1d2430", "font-family": "DejaVu Sans, sans-serif" }, svg).textContent = o.ylabel;
  }
  if (o.xlabel) {
    el("text", { x: m.l + pw / 2, y: H - 4, "text-anchor": "middle", "font-size": 11.5, fill: "#1d2430",
      "font-family": "DejaVu Sans, sans-serif" }, svg).textContent = o.xlabel;
  }
  const clipId = "clip-" + svg.id;
  const defs = el("defs", {}, svg);
  const cp = el("clipPath", { id: clipId }, defs);
  el("rect", { x: m.l, y: m.t, width: pw, height: ph }, cp);
  const body = el("g", { "clip-path": `url(#${clipId})` }, svg);
  for (const b of o.bands || []) {
    const ya = Y(Math.max(b.y0, b.y1)), yb = Y(Math.min(b.y0, b.y1));
    el("rect", { x: m.l, y: ya, width: pw, height: Math.max(0, yb - ya), fill: b.color, opacity: 0.12 }, body);
  }
  for (const h of o.hlines || []) {
    if (!isFinite(h.y)) continue;
    el("line", { x1: m.l, x2: m.l + pw, y1: Y(h.y), y2: Y(h.y), stroke: h.color || "#9a6700",
      "stroke-dasharray": h.dash || "5 3", "stroke-width": 1 }, body);
    if (h.label) {
      el("text", { x: h.left ? m.l + 4 : m.l + pw - 4, y: Y(h.y) + (h.left ? 11 : -3), "text-anchor": h.left ? "start" : "end",
        "font-size": 10, fill: h.color || "#9a6700",
        "font-family": "DejaVu Sans, sans-serif" }, body).textContent = h.label;
    }
  }
  for (const v of o.vlines || []) {
    if (!isFinite(v.x)) continue;
    el("line", { x1: X(v.x), x2: X(v.x), y1: m.t, y2: m.t + ph, stroke: v.color || "#9a6700",
      "stroke-dasharray": v.dash || "5 3" }, body);
    if (v.label) {
      el("text", { x: X(v.x) + 3, y: m.t + 11, "font-size": 10, fill: v.color || "#9a6700",
        "font-family": "DejaVu Sans, sans-serif" }, body).textContent = v.label;
    }
  }
  for (const s of o.series) {
    let d = "";
    let pen = false;
    for (let i = 0; i < s.x.length; i++) {
      const x = s.x[i], y = s.y[i];
      if (!isFinite(x) || !isFinite(y)) { pen = false; continue; }
      d += (pen ? "L" : "M") + X(x).toFixed(1) + " " + Y(y).toFixed(1);
      pen = true;
    }
    el("path", { d, fill: "none", stroke: s.color, "stroke-width": s.width || 1.6,
      "stroke-dasharray": s.dash || "none", "stroke-linejoin": "round", "data-series": s.label || "" }, body);
  }
  svg.dataset.points = String(o.series.reduce((a, s) => a + s.x.length, 0));
}

// polemap(svg, [{re, im}], [{re, im}] pinned)
function polemap(svg, poles, pinned) {
  while (svg.firstChild) svg.removeChild(svg.firstChild);
  const W = +svg.getAttribute("width"), H = +svg.getAttribute("height");
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  svg.setAttribute("xmlns", SVGNS);
  el("rect", { x: 0, y: 0, width: W, height: H, fill: "#fff" }, svg);
  const all = poles.concat(pinned || []);
  // show the slow poles: zoom to the 8 slowest, fast real poles are marked at the left edge
  // zoom on the slow poles (within 25x the slowest non-zero one); faster ones sit at the edge
  const mags = all.map((p) => Math.hypot(p.re, p.im)).filter((v) => v > 1e-9).sort((a, b) => a - b);
  const keep = mags.filter((v) => v <= 25 * (mags[0] || 1));
  const R = Math.max(1, (keep[keep.length - 1] || 1) * 1.25);
  const fast = mags.filter((v) => v > R);
  if (fast.length) {
    el("text", { x: 26, y: 16, "font-size": 10, fill: "#667085", "font-family": "DejaVu Sans, sans-serif" }, svg)
      .textContent = `${fast.length} faster pole(s) off scale (|s| up to ${fmtTick(fast[fast.length - 1])})`;
  }
  const m = 26, pw = W - 2 * m, ph = H - 2 * m;
  const X = (re) => m + pw * (1 + Math.max(-R, Math.min(0.15 * R, re)) / R) / 1.15;
  const Y = (im) => m + ph / 2 - (Math.max(-R, Math.min(R, im)) / R) * (ph / 2);
  const g = el("g", { "font-size": 10, "font-family": "DejaVu Sans, sans-serif", fill: "#667085" }, svg);
  el("line", { x1: m, x2: W - m, y1: Y(0), y2: Y(0), stroke: "#d0d5dd" }, g);
  el("line", { x1: X(0), x2: X(0), y1: m, y2: H - m, stroke: "#d0d5dd" }, g);
  el("text", { x: W - m, y: Y(0) - 4, "text-anchor": "end" }, g).textContent = "Re";
  el("text", { x: X(0) + 4, y: m + 2 }, g).textContent = "Im";
  el("text", { x: m, y: H - 8 }, g).textContent = `−${fmtTick(R)}`;
  el("text", { x: X(0) + 4, y: H - m + 12 }, g).textContent = `±${fmtTick(R)}`;
  const draw = (p, color) => {
    if (Math.hypot(p.re, p.im) > R) return;
    const cx = X(p.re), cy = Y(p.im), s = 4;
    el("path", { d: `M${cx - s} ${cy - s}L${cx + s} ${cy + s}M${cx - s} ${cy + s}L${cx + s} ${cy - s}`,
      stroke: color, "stroke-width": 1.8 }, svg);
  };
  for (const p of pinned || []) draw(p, "#d9480f");
  for (const p of poles) draw(p, "#1f6feb");
}

window.flexplot = { chart, polemap, niceTicks };
