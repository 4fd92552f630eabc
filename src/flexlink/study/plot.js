/* flexlink report: zoom and hover on the time-series figures (vendored, no dependency).
 *
 * Every panel <g class="fl-panel" data-zoom="1"> of the inline SVG carries its plot box
 * (data-box, px) and data ranges (data-xlim, data-ylim). Its polylines hold the plotted
 * points in px; this script maps them back to data once, then redraws them for a new x
 * range: drag across a panel to zoom (the y range follows the visible data),
 * double-click to reset; hovering shows the value of every series at the cursor.
 * Without scripts the SVG is complete and static. An animated figure (<svg class="fl-anim">,
 * SMIL: it plays without scripts) pauses and resumes on a click.
 */
(function () {
  "use strict";
  var NS = "http://www.w3.org/2000/svg";

  function nums(s) {
    return s.trim().split(/[\s,]+/).map(Number);
  }

  function niceTicks(lo, hi, n) {
    if (!(hi - lo > 1e-12 * Math.max(Math.abs(lo), Math.abs(hi), 1))) {
      var pad = Math.max(Math.abs(lo) * 0.05, 1e-3);
      lo -= pad;
      hi += pad;
    }
    var raw = (hi - lo) / n, mag = Math.pow(10, Math.floor(Math.log10(raw))), step = mag;
    var ms = [1, 2, 2.5, 5, 10];
    for (var i = 0; i < ms.length; i++) {
      if (raw <= ms[i] * mag * (1 + 1e-9)) { step = ms[i] * mag; break; }
    }
    var a = Math.floor(lo / step + 1e-9) * step, b = Math.ceil(hi / step - 1e-9) * step;
    var ticks = [], k = Math.round((b - a) / step);
    for (var j = 0; j <= k; j++) ticks.push(a + j * step);
    return { lo: a, hi: b, ticks: ticks, step: step };
  }

  function tickLabel(v, step) {
    var dec = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    if (Math.abs(step / Math.pow(10, Math.floor(Math.log10(step))) - 2.5) < 1e-9) dec += 1;
    var s = v.toFixed(dec);
    if (Number(s) === 0) s = (0).toFixed(dec);
    return s.replace("-", "\u2212");
  }

  function el(tag, attrs, parent) {
    var e = document.createElementNS(NS, tag);
    for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v) {
    if (!isFinite(v)) return "\u2013";
    var a = Math.abs(v);
    var s = a >= 1000 || (a > 0 && a < 0.01) ? v.toExponential(3) : v.toFixed(a >= 100 ? 1 : 3);
    return s.replace("-", "\u2212");
  }

  function Panel(g) {
    var b = nums(g.getAttribute("data-box"));
    this.g = g;
    this.box = { x: b[0], y: b[1], w: b[2], h: b[3] };
    this.x0 = nums(g.getAttribute("data-xlim"));
    this.y0 = nums(g.getAttribute("data-ylim"));
    this.xl = this.x0.slice();
    this.yl = this.y0.slice();
    this.xlabel = g.getAttribute("data-xlabel") || "x";
    var self = this;
    this.lines = [];
    g.querySelectorAll("polyline.fl-s, polyline.fl-k, polyline.fl-m").forEach(function (pl) {
      var p = nums(pl.getAttribute("points") || ""), xs = [], ys = [];
      for (var i = 0; i + 1 < p.length; i += 2) {
        xs.push(self.dataX(p[i]));
        ys.push(self.dataY(p[i + 1]));
      }
      self.lines.push({ el: pl, xs: xs, ys: ys, series: pl.classList.contains("fl-s"),
                        label: pl.getAttribute("data-label") || "",
                        color: pl.getAttribute("stroke") || "#000" });
    });
    this.axis = g.querySelector(".fl-axis");
    this.overlay = el("rect", { x: this.box.x, y: this.box.y, width: this.box.w,
                                height: this.box.h, fill: "transparent",
                                "class": "fl-overlay", style: "cursor:crosshair" }, g);
    this.sel = el("rect", { y: this.box.y, height: this.box.h, width: 0,
                            fill: "rgba(11,92,173,0.12)", stroke: "#0b5cad",
                            "pointer-events": "none", visibility: "hidden" }, g);
    this.cross = el("line", { y1: this.box.y, y2: this.box.y + this.box.h, stroke: "#888",
                              "stroke-width": 1, "pointer-events": "none",
                              visibility: "hidden" }, g);
    this.tip = el("g", { "pointer-events": "none", visibility: "hidden",
                         "class": "fl-tip" }, g);
    this.bind();
  }

  Panel.prototype.dataX = function (X) {
    return this.xl[0] + (X - this.box.x) / this.box.w * (this.xl[1] - this.xl[0]);
  };
  Panel.prototype.dataY = function (Y) {
    return this.yl[0] + (this.box.y + this.box.h - Y) / this.box.h * (this.yl[1] - this.yl[0]);
  };
  Panel.prototype.pxX = function (x) {
    return this.box.x + (x - this.xl[0]) / (this.xl[1] - this.xl[0]) * this.box.w;
  };
  Panel.prototype.pxY = function (y) {
    return this.box.y + this.box.h - (y - this.yl[0]) / (this.yl[1] - this.yl[0]) * this.box.h;
  };

  Panel.prototype.redraw = function () {
    var self = this;
    this.lines.forEach(function (l) {
      var pts = [];
      for (var i = 0; i < l.xs.length; i++) {
        pts.push(self.pxX(l.xs[i]).toFixed(1) + "," + self.pxY(l.ys[i]).toFixed(1));
      }
      l.el.setAttribute("points", pts.join(" "));
    });
    while (this.axis.firstChild) this.axis.removeChild(this.axis.firstChild);
    var bx = this.box, bottom = bx.y + bx.h;
    var xt = niceTicks(this.xl[0], this.xl[1], 6), yt = niceTicks(this.yl[0], this.yl[1], 6);
    xt.ticks.forEach(function (v) {
      if (v < self.xl[0] - 1e-12 || v > self.xl[1] + 1e-12) return;
      var X = self.pxX(v);
      el("line", { "class": "fl-grid", x1: X, x2: X, y1: bx.y, y2: bottom }, self.axis);
      el("text", { x: X, y: bottom + 15, "text-anchor": "middle" }, self.axis).textContent =
        tickLabel(v, xt.step);
    });
    yt.ticks.forEach(function (v) {
      if (v < self.yl[0] - 1e-12 || v > self.yl[1] + 1e-12) return;
      var Y = self.pxY(v);
      el("line", { "class": "fl-grid", x1: bx.x, x2: bx.x + bx.w, y1: Y, y2: Y }, self.axis);
      el("text", { x: bx.x - 6, y: Y + 4, "text-anchor": "end" }, self.axis).textContent =
        tickLabel(v, yt.step);
    });
    this.g.setAttribute("data-view", this.xl[0] + " " + this.xl[1]);
  };

  Panel.prototype.zoom = function (a, b) {
    var lo = Infinity, hi = -Infinity;
    this.lines.forEach(function (l) {
      if (!l.series) return;
      for (var i = 0; i < l.xs.length; i++) {
        if (l.xs[i] >= a && l.xs[i] <= b && isFinite(l.ys[i])) {
          if (l.ys[i] < lo) lo = l.ys[i];
          if (l.ys[i] > hi) hi = l.ys[i];
        }
      }
    });
    if (!isFinite(lo)) return;
    var pad = 0.03 * (hi - lo);
    if (!(hi - lo > 1e-12 * Math.max(Math.abs(lo), Math.abs(hi), 1))) {
      pad = Math.max(Math.abs(lo) * 0.05, 1e-3);
    }
    this.xl = [a, b];
    this.yl = [lo - pad, hi + pad];
    this.redraw();
  };

  Panel.prototype.reset = function () {
    this.xl = this.x0.slice();
    this.yl = this.y0.slice();
    this.redraw();
    this.g.removeAttribute("data-view");
  };

  Panel.prototype.hover = function (X) {
    var x = this.dataX(X), self = this, rows = [this.xlabel.split(" (")[0] + " = " + fmt(x)];
    while (this.tip.firstChild) this.tip.removeChild(this.tip.firstChild);
    var dots = [];
    this.lines.forEach(function (l) {
      if (!l.series || !l.xs.length) return;
      var lo = 0, hi = l.xs.length - 1;
      while (hi - lo > 1) {
        var m = (lo + hi) >> 1;
        if (l.xs[m] < x) lo = m; else hi = m;
      }
      var i = Math.abs(l.xs[lo] - x) <= Math.abs(l.xs[hi] - x) ? lo : hi;
      rows.push(l.label + ": " + fmt(l.ys[i]));
      dots.push([self.pxX(l.xs[i]), self.pxY(l.ys[i]), l.color]);
    });
    dots.forEach(function (d) {
      el("circle", { cx: d[0], cy: d[1], r: 3.5, fill: d[2] }, self.tip);
    });
    var w = 14 + 7 * Math.max.apply(null, rows.map(function (r) { return r.length; }));
    var h = 8 + 16 * rows.length;
    var tx = X + 12 + w > this.box.x + this.box.w ? X - 12 - w : X + 12;
    var bg = el("rect", { x: tx, y: this.box.y + 6, width: w, height: h, rx: 3,
                          fill: "rgba(255,255,255,0.93)", stroke: "#999" }, this.tip);
    bg.setAttribute("class", "fl-tipbox");
    rows.forEach(function (r, k) {
      el("text", { x: tx + 7, y: self.box.y + 22 + 16 * k }, self.tip).textContent = r;
    });
    this.cross.setAttribute("x1", X);
    this.cross.setAttribute("x2", X);
    this.cross.setAttribute("visibility", "visible");
    this.tip.setAttribute("visibility", "visible");
  };

  Panel.prototype.bind = function () {
    var self = this, start = null, svg = this.g.ownerSVGElement;
    function px(ev) {
      var pt = svg.createSVGPoint();
      pt.x = ev.clientX;
      pt.y = ev.clientY;
      var p = pt.matrixTransform(svg.getScreenCTM().inverse());
      return Math.min(Math.max(p.x, self.box.x), self.box.x + self.box.w);
    }
    this.overlay.addEventListener("mousedown", function (ev) {
      start = px(ev);
      ev.preventDefault();
    });
    this.overlay.addEventListener("mousemove", function (ev) {
      var X = px(ev);
      if (start !== null) {
        self.sel.setAttribute("x", Math.min(start, X));
        self.sel.setAttribute("width", Math.abs(X - start));
        self.sel.setAttribute("visibility", "visible");
      }
      self.hover(X);
    });
    this.overlay.addEventListener("mouseup", function (ev) {
      var X = px(ev);
      self.sel.setAttribute("visibility", "hidden");
      if (start !== null && Math.abs(X - start) > 4) {
        var a = self.dataX(Math.min(start, X)), b = self.dataX(Math.max(start, X));
        self.zoom(a, b);
      }
      start = null;
    });
    this.overlay.addEventListener("mouseleave", function () {
      start = null;
      self.sel.setAttribute("visibility", "hidden");
      self.cross.setAttribute("visibility", "hidden");
      self.tip.setAttribute("visibility", "hidden");
    });
    this.overlay.addEventListener("dblclick", function () { self.reset(); });
  };

  function init() {
    var panels = document.querySelectorAll("svg.fl-fig g.fl-panel[data-zoom]");
    panels.forEach(function (g) { g.flPanel = new Panel(g); });
    document.querySelectorAll("figure.fl-figure[data-zoom] figcaption").forEach(function (c) {
      var s = document.createElement("span");
      s.className = "fl-hint";
      s.textContent = " Drag across a panel to zoom, double-click to reset; hover for values.";
      c.appendChild(s);
    });
    document.documentElement.setAttribute("data-fl-plots", String(panels.length));
    var anims = document.querySelectorAll("svg.fl-anim");
    anims.forEach(function (svg) {
      svg.setAttribute("data-paused", "false");
      svg.addEventListener("click", function () {
        if (svg.animationsPaused()) svg.unpauseAnimations();
        else svg.pauseAnimations();
        svg.setAttribute("data-paused", String(svg.animationsPaused()));
      });
    });
    // the simulated time of the frame shown, written by the script (the bar shows it too)
    function clock() {
      anims.forEach(function (svg) {
        var dur = Number(svg.getAttribute("data-duration"));
        var tEnd = Number(svg.getAttribute("data-t-end"));
        var t = Math.min(svg.getCurrentTime() % dur, tEnd);
        svg.querySelectorAll("text.fl-anim-time").forEach(function (el) {
          el.textContent = "t = " + t.toFixed(2) + " s";
        });
      });
      window.requestAnimationFrame(clock);
    }
    if (anims.length) window.requestAnimationFrame(clock);
    document.documentElement.setAttribute("data-fl-anims", String(anims.length));
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
