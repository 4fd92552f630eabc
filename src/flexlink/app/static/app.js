// flexlink app: the page. Every computation goes through the JSON API (docs/app.md).
"use strict";

const $ = (s) => document.querySelector(s);
const CLIENT = Math.random().toString(36).slice(2) + Date.now().toString(36);
const METRICS_SPEC = ["settling_time", "overshoot_pct", "steady_state_error_pct", "max_deflection_deg", "peak_voltage"];
const SPEC_UNITS = { settling_time: "s", overshoot_pct: "%", steady_state_error_pct: "%", max_deflection_deg: "deg", peak_voltage: "V" };
const THESIS = { lumped: { Q: "diag(150,1,1,3)", R: "1" } };
// the arm (docs/arm.md): defaults of the page's joint targets and the set its LQR runs with
const ARM_TARGETS = [30, -20, 15, -10];
const ARM_SET = { N: 2, zeta: 0.02 };
const JOINT_COLORS = ["#1f6feb", "#8250df", "#1a7f37", "#bf3989"];
const COLORS = { cur: "#1f6feb", pin: "#d9480f", exp: "#1d2430", model: "#1f6feb" };

const S = {
  models: [], kinds: null, model: null, seq: 0, ctrl: null, job: null,
  last: null, lastBody: null, pinned: null, pinnedBody: null, anim: null,
  stats: { requests: 0, lastInputAt: 0, lastRenderAt: 0, lastRoundTripMs: 0, lastComputeMs: 0, renders: 0 },
};
window.flexlinkState = S;

// ------------------------------------------------------------------ helpers
function fmt(v, d = 4) {
  if (v === null || v === undefined) return "–";
  if (typeof v !== "number") return String(v);
  if (!isFinite(v)) return v > 0 ? "∞" : v < 0 ? "−∞" : "NaN";
  if (v !== 0 && (Math.abs(v) >= 1e5 || Math.abs(v) < 1e-3)) return v.toExponential(Math.min(2, d - 1));
  return String(+v.toPrecision(d));
}
function status(text, busy) { const s = $("#status"); s.textContent = text; s.classList.toggle("busy", !!busy); }
function showError(msg) { const e = $("#error"); e.hidden = !msg; e.textContent = msg || ""; }
function download(name, blob) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob); a.download = name;
  document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 2000);
}
async function api(path, body, opts = {}) {
  const headers = { "Content-Type": "application/json" };
  if (opts.seq !== undefined) { headers["X-Flexlink-Client"] = CLIENT; headers["X-Flexlink-Seq"] = String(opts.seq); }
  if (opts.job) headers["X-Flexlink-Job"] = opts.job;
  const r = await fetch(path, { method: body === undefined ? "GET" : "POST", headers,
    body: body === undefined ? undefined : JSON.stringify(body), signal: opts.signal });
  const ct = r.headers.get("content-type") || "";
  const data = ct.includes("json") ? await r.json() : await r.text();
  if (!r.ok) { const err = new Error((data && data.error) || `HTTP ${r.status}`); err.status = r.status; throw err; }
  return { data, computeMs: +(r.headers.get("x-flexlink-compute-ms") || 0) };
}

// ------------------------------------------------------------------ the form
function logSlider(input, value, lo, hi) {
  // a slider over log10 of a positive value, one decade either side unless limited
  let v = Math.abs(+value) > 0 ? Math.abs(+value) : 1;
  let a = Math.log10(v) - 1, b = Math.log10(v) + 1;
  if (lo !== null && lo !== undefined && lo > 0) a = Math.max(a, Math.log10(lo));
  if (hi !== null && hi !== undefined && hi > 0) b = Math.min(b, Math.log10(hi));
  input.type = "range"; input.min = a; input.max = b; input.step = (b - a) / 200; input.value = Math.log10(v);
}

// the arm: one target_theta_k input per joint (n_links of the parameter form)
function renderJointTargets() {
  const box = $("#joint-targets"), isArm = S.model && S.model.name === "arm";
  box.hidden = !isArm; $("#target-deg-label").style.display = isArm ? "none" : "";
  if (!isArm) { box.innerHTML = ""; return; }
  const nl = document.querySelector("#params [data-param=n_links]");
  const n = Math.max(1, Math.min(8, Math.round(+(nl ? nl.value : 2)) || 2));
  const old = {};
  box.querySelectorAll("input[data-joint]").forEach((e) => { old[e.name] = e.value; });
  box.innerHTML = "";
  for (let k = 1; k <= n; k++) {
    const l = document.createElement("label"); l.textContent = `target_theta_${k} (deg) `;
    const i = document.createElement("input"); i.type = "number"; i.step = "any";
    i.name = `target_theta_${k}`; i.dataset.joint = `theta_${k}`;
    i.value = old[i.name] !== undefined ? old[i.name] : ARM_TARGETS[(k - 1) % ARM_TARGETS.length];
    l.appendChild(i); box.appendChild(l);
  }
}

function renderParams() {
  const box = $("#params"); box.innerHTML = "";
  const m = S.model;
  $("#model-desc").textContent = m.description;
  for (const p of m.parameters) {
    const row = document.createElement("div");
    row.className = "param" + (p.kind === "choice" ? " choice" : "");
    row.title = `${p.meaning || ""}\nunit: ${p.unit || "–"}; range ${p.range}; default ${p.default}`;
    const name = document.createElement("div");
    name.className = "pname";
    name.innerHTML = `${p.name}<span class="unit">${p.unit || "&nbsp;"}</span>`;
    row.appendChild(name);
    if (p.kind === "choice") {
      const sel = document.createElement("select");
      sel.name = "set:" + p.name; sel.dataset.param = p.name; sel.dataset.default = p.default;
      for (const c of p.choices) { const o = document.createElement("option"); o.value = o.textContent = c; sel.appendChild(o); }
      sel.value = p.default;
      row.appendChild(sel);
    } else {
      const num = document.createElement("input");
      num.type = "number"; num.step = p.kind === "integer" ? "1" : "any";
      num.name = "set:" + p.name; num.dataset.param = p.name; num.dataset.default = p.default;
      num.value = p.default;
      if (p.low !== null && p.low !== undefined) num.min = p.low;
      if (p.high !== null && p.high !== undefined) num.max = p.high;
      const sl = document.createElement("input");
      sl.setAttribute("aria-label", p.name + " slider"); sl.dataset.slider = p.name;
      if (p.kind === "integer") {
        sl.type = "range"; sl.min = Math.max(1, p.low || 1); sl.max = Math.min(p.high || 200, 200); sl.step = 1; sl.value = p.default;
      } else if (+p.default > 0) {
        logSlider(sl, p.default, p.low, p.high);
      } else {
        sl.type = "range"; sl.min = 0; sl.max = p.high && p.high < 10 ? p.high : 1; sl.step = "any"; sl.value = p.default;
        sl.dataset.linear = "1";
      }
      sl.addEventListener("input", () => {
        const v = p.kind === "integer" ? Math.round(+sl.value) : sl.dataset.linear ? +sl.value : Math.pow(10, +sl.value);
        num.value = p.kind === "integer" ? v : +v.toPrecision(4);
        changed();
      });
      num.addEventListener("input", () => {
        const v = +num.value;
        if (isFinite(v)) sl.value = p.kind === "integer" || sl.dataset.linear ? v : Math.log10(Math.max(v, 1e-300));
      });
      row.appendChild(sl); row.appendChild(num);
    }
    box.appendChild(row);
  }
}

function optionInput(o) {
  const wrap = document.createElement("label");
  wrap.className = "opt"; wrap.title = o.help || "";
  let inp;
  if (o.type === "switch") {
    inp = document.createElement("input"); inp.type = "checkbox"; inp.checked = !!o.default;
    wrap.appendChild(inp); wrap.appendChild(document.createTextNode(" " + o.name));
  } else if (o.type === "choice") {
    inp = document.createElement("select");
    const none = document.createElement("option"); none.value = ""; none.textContent = "(none)"; inp.appendChild(none);
    for (const c of o.choices) { const e = document.createElement("option"); e.value = e.textContent = c; inp.appendChild(e); }
    inp.value = o.default === null || o.default === undefined ? "" : o.default;
    wrap.appendChild(document.createTextNode(o.name)); wrap.appendChild(inp);
  } else {
    inp = document.createElement("input");
    inp.type = o.type === "number" || o.type === "integer" ? "number" : "text";
    if (inp.type === "number") inp.step = o.type === "integer" ? "1" : "any";
    if (o.default !== null && o.default !== undefined && !Array.isArray(o.default)) inp.value = o.default;
    inp.placeholder = (o.help || "").slice(0, 40);
    wrap.appendChild(document.createTextNode(o.name)); wrap.appendChild(inp);
  }
  inp.name = o.name; inp.dataset.opt = o.type;
  return wrap;
}

function renderKind() {
  const kind = $("#kind").value;
  const box = $("#kind-options"); box.innerHTML = "";
  const k = S.kinds.kinds.find((x) => x.kind === kind);
  if (k && k.takes_value) {
    const o = optionInput({ name: kind, type: "text", help: k.help, default: kind === "place" ? "-10,-8+23j,-8-23j,-900" : "" });
    box.appendChild(o);
  }
  for (const o of S.kinds.options) {
    if (!(o.kinds || []).includes(kind)) continue;
    if (S.model.name === "arm" && o.name === "Q") continue; // the arm's LQR: Q = I, R = r I (docs/arm.md)
    const w = optionInput(o);
    if (o.name === "Q" || o.name === "R") {
      const t = THESIS[S.model.name];
      w.querySelector("input").value = t ? t[o.name] : "";
      w.querySelector("input").placeholder = o.name === "Q" ? "identity, or diag(q1,...,qn)" : "1";
    }
    box.appendChild(w);
    if (o.name === "R") {
      const sl = document.createElement("input"); sl.setAttribute("aria-label", "R slider"); sl.dataset.rslider = "1";
      sl.title = "R on a log scale (1e-4 to 1e4)";
      logSlider(sl, w.querySelector("input").value || 1); sl.min = -4; sl.max = 4; sl.step = 0.02;
      sl.addEventListener("input", () => { $("input[name=R]").value = +Math.pow(10, +sl.value).toPrecision(4); changed(); });
      box.appendChild(sl);
    }
  }
  if (kind === "lqr" && S.model.name !== "arm") { const q = document.createElement("div"); q.id = "qsliders"; box.appendChild(q); }
  syncQSliders();
}

function parseDiag(text) {
  const m = /^\s*diag\(([^()]*)\)\s*$/.exec(text || "");
  if (!m) return null;
  const v = m[1].split(",").map((s) => +s.trim());
  return v.every((x) => isFinite(x) && x >= 0) ? v : null;
}

function syncQSliders() {
  const box = $("#qsliders");
  if (!box) return;
  const states = S.last && S.last.step.states ? S.last.step.states : null;
  const qin = $("input[name=Q]");
  if (!states || !qin) { box.innerHTML = ""; return; }
  let q = parseDiag(qin.value);
  if (!qin.value.trim()) q = states.map(() => 1);
  if (!q || q.length !== states.length) {
    box.innerHTML = `<p class="desc">sliders need Q = diag(…) with ${states.length} entries</p>`;
    return;
  }
  if (box.dataset.n === String(states.length) && box.dataset.model === S.model.name) {
    box.querySelectorAll("input").forEach((sl, i) => {
      if (document.activeElement !== sl) sl.value = Math.log10(Math.max(q[i], 1e-6));
      sl.nextElementSibling.textContent = fmt(q[i], 3);
    });
    return;
  }
  box.innerHTML = ""; box.dataset.n = String(states.length); box.dataset.model = S.model.name;
  states.forEach((s, i) => {
    const row = document.createElement("div"); row.className = "qrow";
    const lab = document.createElement("span"); lab.textContent = "q " + s; lab.title = s;
    const sl = document.createElement("input"); sl.type = "range"; sl.min = -4; sl.max = 5; sl.step = 0.02;
    sl.value = Math.log10(Math.max(q[i], 1e-6)); sl.dataset.q = i; sl.setAttribute("aria-label", "Q weight of " + s);
    const out = document.createElement("output"); out.textContent = fmt(q[i], 3);
    sl.addEventListener("input", () => {
      const cur = parseDiag(qin.value) || states.map(() => 1);
      cur[i] = +Math.pow(10, +sl.value).toPrecision(3);
      if (+sl.value <= -4) cur[i] = 0;
      qin.value = `diag(${cur.join(",")})`; out.textContent = fmt(cur[i], 3);
      changed();
    });
    row.appendChild(lab); row.appendChild(sl); row.appendChild(out); box.appendChild(row);
  });
}

function renderCommon() {
  const box = $("#common-options"); box.innerHTML = "";
  for (const o of S.kinds.options) {
    if ((o.kinds && o.kinds.length) || o.name === "spec" || o.name === "map_gains") continue;
    box.appendChild(optionInput(o));
  }
}

function renderSpecs() {
  const box = $("#specs"); box.innerHTML = "";
  for (const [k, v] of Object.entries(S.specDefaults)) {
    const l = document.createElement("label");
    l.textContent = `${k} (${SPEC_UNITS[k] || ""})`;
    const i = document.createElement("input"); i.type = "number"; i.step = "any"; i.min = 0;
    i.name = "spec:" + k; i.value = v; l.appendChild(i); box.appendChild(l);
  }
}

// the JSON body of `flexlink step`'s options from the form
function body() {
  const b = { model: $("#model").value, kind: $("#kind").value };
  const set = {};
  document.querySelectorAll("#params [data-param]").forEach((e) => {
    const p = e.dataset.param;
    const changedVal = e.value !== "" && String(e.value) !== String(e.dataset.default) && +e.value !== +e.dataset.default;
    e.closest(".param").classList.toggle("changed", changedVal);
    if (changedVal) set[p] = e.tagName === "SELECT" ? e.value : e.value;
  });
  if (Object.keys(set).length) b.set = set;
  document.querySelectorAll("#kind-options [name], #common-options [name]").forEach((e) => {
    if (e.type === "checkbox") { if (e.checked) b[e.name] = true; return; }
    if (e.value === "") return;
    b[e.name] = e.dataset.opt === "number" || e.dataset.opt === "integer" ? +e.value : e.value;
  });
  const isArm = b.model === "arm";
  for (const n of ["target_deg", "t_end", "vmax", "delay", "sample_rate", "dt"]) {
    if (isArm && n === "target_deg") continue;
    const v = document.querySelector(`input[name=${n}]`).value;
    if (v !== "") b[n] = +v;
  }
  if (isArm) {
    // one target per joint: the step options' repeatable `target` (theta_k=ANGLE)
    b.target = [];
    document.querySelectorAll("#joint-targets input[data-joint]").forEach((e) => {
      if (e.value !== "") b.target.push(`${e.dataset.joint}=${+e.value}deg`);
    });
  }
  const spec = {};
  document.querySelectorAll("#specs input").forEach((e) => {
    const k = e.name.slice(5);
    if (e.value !== "" && +e.value !== S.specDefaults[k]) spec[k] = +e.value;
  });
  if (Object.keys(spec).length) b.spec = spec;
  return b;
}

// ------------------------------------------------------------------ computing
// kinds the server computes in a worker process (seconds): progress and cancel shown
const SLOW_KINDS = ["auto", "mpc", "hinf", "h2", "smc"];
function slowKind(b) { return SLOW_KINDS.includes(b.kind) || b.auto === true; }
let debounceTimer = null;
function changed() {
  S.stats.lastInputAt = performance.now();
  clearTimeout(debounceTimer);
  debounceTimer = setTimeout(compute, slowKind(body()) ? 400 : 30);
}

async function compute() {
  const b = body();
  if (S.ctrl) S.ctrl.abort(); // a newer request cancels the running one
  if (S.job) { fetch(`/api/cancel/${S.job}`, { method: "POST" }).catch(() => {}); }
  const ctrl = new AbortController(); S.ctrl = ctrl;
  const seq = ++S.seq;
  const isAuto = slowKind(b);
  const job = isAuto ? `${CLIENT}-${seq}` : null;
  S.job = job;
  const t0 = performance.now();
  status(isAuto ? `${b.kind} design…` : "computing…", true);
  if (isAuto) startProgress(job, ctrl);
  try {
    const { data, computeMs } = await api("/api/run", b, { seq, signal: ctrl.signal, job });
    if (seq !== S.seq) return;
    S.last = data; S.lastBody = b;
    render();
    const rt = performance.now() - t0;
    S.stats.lastRoundTripMs = rt; S.stats.lastComputeMs = computeMs; S.stats.requests++;
    S.stats.lastRenderAt = performance.now();
    showError("");
    status(`${data.model.name}, ${data.model.n_states} states · server ${computeMs.toFixed(0)} ms · round trip ${rt.toFixed(0)} ms`);
  } catch (e) {
    if (e.name === "AbortError" || e.status === 409 || seq !== S.seq) return;
    showError(e.message);
    status("error");
  } finally {
    if (seq === S.seq) { stopProgress(); S.ctrl = null; S.job = null; }
  }
}

let progressTimer = null;
function startProgress(job, ctrl) {
  $("#progress-box").hidden = false; $("#progress").value = 0; $("#progress-text").textContent = "starting";
  clearInterval(progressTimer);
  progressTimer = setInterval(async () => {
    try {
      const { data } = await api(`/api/progress/${job}`);
      $("#progress").value = data.progress;
      $("#progress-text").textContent = `${Math.round(100 * data.progress)} % · ${data.elapsed.toFixed(1)} s`;
    } catch (e) { /* not started yet */ }
  }, 250);
  $("#cancel").onclick = () => {
    fetch(`/api/cancel/${job}`, { method: "POST" }).catch(() => {});
    ctrl.abort(); stopProgress(); status("design cancelled");
  };
}
function stopProgress() { clearInterval(progressTimer); $("#progress-box").hidden = true; }

// ------------------------------------------------------------------ rendering
function specLimits() {
  const lim = Object.assign({}, S.specDefaults);
  const b = S.lastBody || {};
  Object.assign(lim, b.spec || {});
  return lim;
}

function render() {
  const d = S.last; if (!d) return;
  renderCurves();
  renderSpecTable();
  renderPoles();
  setupAnimation();
  syncQSliders();
  S.stats.renders++;
  document.body.dataset.renders = String(S.stats.renders);
}

function renderArmCurves() {
  const d = S.last, c = d.curves, a = c.arm, p = S.pinned && S.pinned.curves && S.pinned.curves.arm ? S.pinned.curves : null;
  const lim = specLimits(), th = [], al = [], uu = [], hl = [], leg = [];
  const unit = (d.step.inputs[a.u_names[0]] || {}).unit || "";
  for (let k = 1; k <= a.n; k++) {
    const col = JOINT_COLORS[(k - 1) % JOINT_COLORS.length], lab = `joint ${k}`;
    if (p && p.arm[`theta_${k}`]) {
      th.push({ x: p.t, y: p.arm[`theta_${k}`], color: COLORS.pin, dash: "6 3", label: `pinned ${k}` });
      al.push({ x: p.t, y: p.arm[`alpha_${k}`], color: COLORS.pin, dash: "6 3", label: `pinned ${k}` });
    }
    th.push({ x: c.t, y: a[`theta_${k}`], color: col, label: lab });
    al.push({ x: c.t, y: a[`alpha_${k}`], color: col, label: lab });
    const un = a.u_names[k - 1]; if (un) uu.push({ x: c.t, y: a[un], color: col, label: un });
    const tg = c.targets_deg[`theta_${k}`];
    if (tg !== undefined) hl.push({ y: tg, color: col, label: `θ${k} target ${fmt(tg)}°`, left: true });
    leg.push(`<span><i style="border-color:${col}"></i>θ${k}, α${k}, ${un || "u" + k}</span>`);
  }
  const st = lim.settling_time;
  flexplot.chart($("#plot-theta"), { series: th, ylabel: "θ_k (deg)", hlines: hl, vlines: st ? [{ x: st, label: `settling ≤ ${fmt(st)} s` }] : [] });
  const md = lim.max_deflection_deg;
  flexplot.chart($("#plot-alpha"), { series: al, ylabel: "α_k (deg)", hlines: md ? [{ y: md, label: `±${fmt(md)}°` }, { y: -md }] : [] });
  flexplot.chart($("#plot-V"), { series: uu, ylabel: `u_k (${unit})`, xlabel: "time (s)" });
  $("#legend").innerHTML = leg.join("") + (p ? `<span><i class="dash" style="border-color:${COLORS.pin}"></i>pinned</span>` : "") +
    `<span><i class="dash" style="border-color:#9a6700"></i>Table 5.1 limits</span>`;
}

function renderCurves() {
  if (S.last.curves.arm) return renderArmCurves();
  const d = S.last, c = d.curves, p = S.pinned && S.pinned.curves;
  const lim = specLimits();
  const tgt = c.target_deg, sgn = Math.sign(tgt) || 1;
  const th = [{ x: c.t, y: c.theta_deg, color: COLORS.cur, label: "current" }];
  const al = [{ x: c.t, y: c.alpha_deg, color: COLORS.cur, label: "current" }];
  const vv = [{ x: c.t, y: c.V, color: COLORS.cur, label: "current" }];
  if (p) {
    th.unshift({ x: p.t, y: p.theta_deg, color: COLORS.pin, dash: "6 3", label: "pinned" });
    al.unshift({ x: p.t, y: p.alpha_deg, color: COLORS.pin, dash: "6 3", label: "pinned" });
    vv.unshift({ x: p.t, y: p.V, color: COLORS.pin, dash: "6 3", label: "pinned" });
  }
  const st = lim.settling_time;
  flexplot.chart($("#plot-theta"), {
    series: th, ylabel: "θ (deg)",
    bands: [{ y0: tgt * 0.98, y1: tgt * 1.02, color: "#1a7f37" }],
    hlines: [
      { y: tgt, color: "#667085", label: `target ${fmt(tgt)}°`, left: true },
      { y: tgt * (1 + sgn * (lim.overshoot_pct || 0) / 100), color: "#9a6700", label: `overshoot ${fmt(lim.overshoot_pct)} %` },
    ],
    vlines: st ? [{ x: st, label: `settling ≤ ${fmt(st)} s` }] : [],
  });
  const md = lim.max_deflection_deg;
  flexplot.chart($("#plot-alpha"), {
    series: al, ylabel: "α (deg)",
    hlines: md ? [{ y: md, label: `±${fmt(md)}°` }, { y: -md }] : [],
  });
  const pv = lim.peak_voltage;
  flexplot.chart($("#plot-V"), {
    series: vv, ylabel: "V (V)", xlabel: "time (s)",
    hlines: pv ? [{ y: pv, label: `±${fmt(pv)} V` }, { y: -pv }] : [],
  });
  $("#legend").innerHTML = `<span><i style="border-color:${COLORS.cur}"></i>current</span>` +
    (p ? `<span><i class="dash" style="border-color:${COLORS.pin}"></i>pinned</span>` : "") +
    `<span><i class="dash" style="border-color:#9a6700"></i>Table 5.1 limits</span>` +
    `<span style="color:#1a7f37">▮ 2 % settling band</span>`;
}

// the arm: Table 5.1 per joint (outputs[theta_k].specs) and per link / input
function renderArmSpecTable() {
  const s = S.last.step, pin = S.pinned && S.pinned.step && S.pinned.step.outputs ? S.pinned.step : null;
  const tb = $("#spec-table tbody"); tb.innerHTML = "";
  $("#spec-table").classList.toggle("has-pin", !!pin);
  for (const [jn, o] of Object.entries(s.outputs)) {
    const h = document.createElement("tr");
    h.innerHTML = `<td colspan="5"><b>${jn} → ${fmt(o.target_deg)}°</b> <small>(${o.input_unit})</small></td><td class="pinned-col"></td>`;
    tb.appendChild(h);
    for (const [k, row] of Object.entries(o.specs.table)) {
      const tr = document.createElement("tr");
      const prow = pin && pin.outputs[jn] && pin.outputs[jn].specs.table[k];
      tr.innerHTML = `<td>${k}</td><td data-metric="${k}" data-joint="${jn}" data-value="${o[k]}">${fmt(row.value, 4)}<small> ${row.unit}</small></td>` +
        `<td data-limit="${k}" data-joint="${jn}" data-value="${row.limit}">${fmt(row.limit)}</td>` +
        `<td data-margin="${k}" data-joint="${jn}" data-value="${row.margin}">${fmt(100 * row.margin, 3)} %</td>` +
        `<td class="${row.passed ? "pass" : "fail"}" data-passed="${k}" data-joint="${jn}">${row.passed ? "pass" : "FAIL"}</td>` +
        `<td class="pinned-col">${prow ? fmt(prow.value) + (prow.passed ? " ✓" : " ✗") : ""}</td>`;
      tb.appendChild(tr);
    }
  }
  const sum = $("#spec-summary");
  sum.textContent = (s.passed ? "all specs met" : "specs NOT met") + (s.message ? ` — ${s.message}` : "");
  sum.className = s.passed ? "pass" : "fail";
  sum.dataset.passed = String(s.passed);
  const mt = $("#metric-table tbody"); mt.innerHTML = "";
  const row = (k, html) => { const tr = document.createElement("tr"); tr.innerHTML = `<td>${k}</td><td>${html}</td>`; mt.appendChild(tr); };
  row("simulation", `${s.simulation}, ${s.kind}, t_end ${fmt(s.t_end)} s`);
  for (const [jn, o] of Object.entries(s.outputs)) {
    for (const k of ["rise_time", "peak_time", "final_value", "control_energy", "residual_vibration_deg"]) {
      if (k in o) row(`${jn}.${k}`, `<span data-metric="${k}" data-joint="${jn}" data-value="${o[k]}">${fmt(o[k])}</span>`);
    }
  }
  for (const [ln, l] of Object.entries(s.links)) {
    row(`${ln} max deflection`, `<span data-link="${ln}" data-value="${l.max_deflection_deg}">${fmt(l.max_deflection_deg)}°</span> (limit ${fmt(l.limit_deg)}) ` +
      (l.passed === null ? "" : l.passed ? "✓" : "✗"));
  }
  for (const [un, u] of Object.entries(s.inputs)) {
    row(`${un} peak`, `<span data-input="${un}" data-value="${u.peak}">${fmt(u.peak)}</span> ${u.unit}` + (u.limit === null ? "" : ` (limit ${fmt(u.limit)})`));
  }
}

function renderSpecTable() {
  if (S.last.step.outputs && S.last.curves && S.last.curves.arm) return renderArmSpecTable();
  const s = S.last.step, pin = S.pinned && S.pinned.step;
  const tb = $("#spec-table tbody"); tb.innerHTML = "";
  $("#spec-table").classList.toggle("has-pin", !!pin);
  for (const [k, row] of Object.entries(s.specs.table)) {
    const tr = document.createElement("tr");
    const prow = pin && pin.specs.table[k];
    tr.innerHTML = `<td>${k}</td><td data-metric="${k}" data-value="${s[k]}">${fmt(row.value, 4)}<small> ${row.unit}</small></td>` +
      `<td data-limit="${k}" data-value="${row.limit}">${fmt(row.limit)}</td>` +
      `<td data-margin="${k}" data-value="${row.margin}">${fmt(100 * row.margin, 3)} %</td>` +
      `<td class="${row.passed ? "pass" : "fail"}" data-passed="${k}">${row.passed ? "pass" : "FAIL"}</td>` +
      `<td class="pinned-col">${prow ? fmt(prow.value) + (prow.passed ? " ✓" : " ✗") : ""}</td>`;
    tb.appendChild(tr);
  }
  const sum = $("#spec-summary");
  sum.textContent = s.specs.passed ? `all specs met (min margin ${fmt(100 * s.specs.min_margin, 3)} %)`
    : `specs NOT met (min margin ${fmt(100 * s.specs.min_margin, 3)} %)`;
  sum.className = s.specs.passed ? "pass" : "fail";
  sum.dataset.passed = String(s.specs.passed);
  const mt = $("#metric-table tbody"); mt.innerHTML = "";
  const row = (k, v, metric) => {
    const tr = document.createElement("tr");
    const attr = metric ? ` data-metric="${k}" data-value="${v}"` : "";
    tr.innerHTML = `<td>${k}</td><td${attr}>${fmt(v)}</td>`;
    mt.appendChild(tr);
  };
  for (const [k, v] of Object.entries(s)) {
    if (k in s.specs.table || ["specs", "K", "states", "flags"].includes(k)) continue;
    if (v !== null && typeof v === "object" && !Array.isArray(v)) {
      // a controller's own report (e.g. the PID's gains): one row per scalar entry
      for (const [k2, v2] of Object.entries(v)) if (v2 === null || typeof v2 !== "object") row(`${k}.${k2}`, v2, false);
    } else if (!Array.isArray(v)) row(k, v, true);
  }
  if (s.flags && s.flags.length) {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>flags</td><td data-metric="flags">${s.flags.join(", ")}</td>`;
    mt.appendChild(tr);
  }
}

function renderPoles() {
  const d = S.last;
  const poles = (d.closed_loop_poles || []).map(([re, im]) => ({ re, im }));
  const pinned = S.pinned && S.pinned.closed_loop_poles ? S.pinned.closed_loop_poles.map(([re, im]) => ({ re, im })) : [];
  flexplot.polemap($("#plot-poles"), poles, pinned);
  const tb = $("#mode-table tbody"); tb.innerHTML = "";
  const add = (title, list, cls) => {
    const tr = document.createElement("tr"); tr.innerHTML = `<td colspan="4"><b>${title}</b></td>`; tb.appendChild(tr);
    for (const m of list.slice(0, 12)) {
      const r = document.createElement("tr"); if (cls) r.className = cls;
      r.innerHTML = `<td>${m.eigenvalue[1] ? "pair" : "real"}</td><td data-mode="${m.omega_n}">${fmt(m.omega_n)}</td>` +
        `<td>${fmt(m.omega_n / 2 / Math.PI)}</td><td>${fmt(m.zeta, 3)}</td>`;
      tb.appendChild(r);
    }
    if (list.length > 12) { const r = document.createElement("tr"); r.innerHTML = `<td colspan="4">… ${list.length - 12} more</td>`; tb.appendChild(r); }
  };
  if (d.closed_loop_modes) add("closed loop", d.closed_loop_modes);
  add("open loop (model)", d.modes || []);
}

// ------------------------------------------------------------------ the link animation
// The link is drawn from the hub at angle θ(t); its deflection is the first clamped-free
// mode shape φ(ξ) scaled so that the tip lies at angle α(t) from the hub line (docs/app.md).
function modeShape(xi) {
  const b = 1.8751040687, s = (Math.cosh(b) + Math.cos(b)) / (Math.sinh(b) + Math.sin(b));
  const f = (x) => Math.cosh(b * x) - Math.cos(b * x) - s * (Math.sinh(b * x) - Math.sin(b * x));
  return f(xi) / f(1);
}
const SHAPE = Array.from({ length: 21 }, (_, i) => modeShape(i / 20));

// The arm: links in series. Link k leaves the previous link's deflected tip along its tip
// tangent, turned by the joint angle theta_k; it bends in the cubic of a tip-loaded
// cantilever, w(xi) = w_tip (3 xi^2 - xi^3) / 2, so its tip slope is 1.5 w_tip / L_k
// (w_tip_k from the simulation, else L_k tan(alpha_k)).
function drawArm(i) {
  const d = S.last, c = d.curves, a = c.arm, cv = $("#link"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height, ex = +$("#exaggerate").value || 1;
  const Ls = a.L.length ? a.L : Array(a.n).fill(0.42), sumL = Ls.reduce((x, y) => x + y, 0) || 1;
  const cx = W * 0.25, cy = H * 0.55, sc = Math.min(W * 0.7, H * 0.5) / sumL;
  g.clearRect(0, 0, W, H);
  const chain = (arm, k0, color, width, rigidTargets) => {
    let x = cx, y = cy, phi = 0; const pts = [];
    for (let k = 1; k <= arm.n; k++) {
      const L = Ls[k - 1] * sc;
      const th = (rigidTargets ? rigidTargets[`theta_${k}`] : arm[`theta_${k}`][k0]) * Math.PI / 180;
      let w = 0;
      if (!rigidTargets) {
        const wt = arm[`w_tip_${k}`];
        w = ex * (wt ? wt[k0] * sc : L * Math.tan(arm[`alpha_${k}`][k0] * Math.PI / 180));
      }
      const base = phi + th;
      g.strokeStyle = color; g.lineWidth = width; g.beginPath(); g.moveTo(x, y);
      for (let j = 1; j <= 20; j++) {
        const xi = j / 20, lx = L * xi, ly = w * (3 * xi * xi - xi * xi * xi) / 2;
        g.lineTo(x + lx * Math.cos(base) - ly * Math.sin(base), y - (lx * Math.sin(base) + ly * Math.cos(base)));
      }
      g.stroke();
      pts.push([x, y, base]);
      const tx = x + L * Math.cos(base) - w * Math.sin(base), ty = y - (L * Math.sin(base) + w * Math.cos(base));
      x = tx; y = ty; phi = base + Math.atan(1.5 * w / L);
    }
    return pts;
  };
  g.setLineDash([3, 3]); chain(a, 0, "#98a2b3", 1, c.targets_deg); g.setLineDash([]);
  const p = S.pinned && S.pinned.curves && S.pinned.curves.arm ? S.pinned.curves : null;
  if (p) chain(p.arm, Math.min(p.t.length - 1, nearest(p.t, c.t[i])), "rgba(217,72,15,.55)", 3);
  const pts = chain(a, i, COLORS.cur, 4);
  pts.forEach(([x, y, base], k) => {
    g.fillStyle = "#12243a"; g.beginPath(); g.arc(x, y, k ? 6 : 9, 0, 2 * Math.PI); g.fill();
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath(); g.moveTo(x, y); g.lineTo(x + 6 * Math.cos(base), y - 6 * Math.sin(base)); g.stroke();
  });
  cv.dataset.links = String(pts.length);
  g.fillStyle = "#1d2430"; g.font = "11px DejaVu Sans, sans-serif";
  const txt = []; for (let k = 1; k <= a.n; k++) txt.push(`θ${k} ${fmt(a[`theta_${k}`][i], 3)}° α${k} ${fmt(a[`alpha_${k}`][i], 3)}°`);
  txt.forEach((t, k) => g.fillText(t, 8, 14 + 13 * k));
  $("#anim-time").textContent = `t = ${c.t[i].toFixed(3)} s`;
}

function drawLink(i) {
  const d = S.last; if (!d) return;
  if (d.curves.arm) return drawArm(i);
  $("#link").dataset.links = "1";
  const c = d.curves, cv = $("#link"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height, cx = 40, cy = H - 30, Lpx = Math.min(W - 60, H - 50);
  const ex = +$("#exaggerate").value || 1;
  g.clearRect(0, 0, W, H);
  g.strokeStyle = "#d0d5dd"; g.setLineDash([3, 3]); g.lineWidth = 1;
  const tgt = c.target_deg * Math.PI / 180;
  g.beginPath(); g.moveTo(cx, cy); g.lineTo(cx + Lpx * Math.cos(tgt), cy - Lpx * Math.sin(tgt)); g.stroke();
  g.setLineDash([]);
  const link = (curves, k, color, width) => {
    const th = curves.theta_deg[k] * Math.PI / 180, al = ex * curves.alpha_deg[k] * Math.PI / 180;
    const w = Lpx * Math.tan(al);
    g.strokeStyle = color; g.lineWidth = width; g.beginPath();
    for (let j = 0; j <= 20; j++) {
      const xi = j / 20, x = Lpx * xi, y = w * SHAPE[j];
      const px = cx + x * Math.cos(th) - y * Math.sin(th), py = cy - (x * Math.sin(th) + y * Math.cos(th));
      if (j === 0) g.moveTo(px, py); else g.lineTo(px, py);
    }
    g.stroke();
    return th;
  };
  if (S.pinned && S.pinned.curves) {
    const p = S.pinned.curves; const k = Math.min(p.t.length - 1, nearest(p.t, c.t[i]));
    link(p, k, "rgba(217,72,15,.55)", 3);
  }
  const th = link(c, i, COLORS.cur, 4);
  g.fillStyle = "#12243a"; g.beginPath(); g.arc(cx, cy, 9, 0, 2 * Math.PI); g.fill();
  g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath(); g.moveTo(cx, cy); g.lineTo(cx + 8 * Math.cos(th), cy - 8 * Math.sin(th)); g.stroke();
  g.fillStyle = "#1d2430"; g.font = "11px DejaVu Sans, sans-serif";
  g.fillText(`θ ${fmt(c.theta_deg[i], 3)}°   α ${fmt(c.alpha_deg[i], 3)}°   V ${fmt(c.V[i], 3)}`, 8, 14);
  $("#anim-time").textContent = `t = ${c.t[i].toFixed(3)} s`;
}
function nearest(t, x) { let lo = 0, hi = t.length - 1; while (hi - lo > 1) { const m = (lo + hi) >> 1; if (t[m] < x) lo = m; else hi = m; } return hi; }

function setupAnimation() {
  const c = S.last.curves, sl = $("#anim-t");
  sl.max = c.t.length - 1;
  if (!S.anim) sl.value = c.t.length - 1;
  drawLink(Math.min(+sl.value, c.t.length - 1));
}
function play() {
  if (S.anim) { cancelAnimationFrame(S.anim); S.anim = null; $("#play").textContent = "play"; return; }
  const c = S.last.curves; const t0 = performance.now(); const T = c.t[c.t.length - 1];
  $("#play").textContent = "pause";
  const frame = () => {
    const tt = (performance.now() - t0) / 1000;
    const i = nearest(c.t, Math.min(tt, T));
    $("#anim-t").value = i; drawLink(i);
    if (tt < T) S.anim = requestAnimationFrame(frame); else { S.anim = null; $("#play").textContent = "play"; }
  };
  S.anim = requestAnimationFrame(frame);
}

// ------------------------------------------------------------------ pin, export, logs
function pin() {
  if (!S.last) return;
  S.pinned = S.last; S.pinnedBody = S.lastBody;
  $("#unpin").disabled = false; render();
}
function unpin() { S.pinned = null; S.pinnedBody = null; $("#unpin").disabled = true; render(); }

async function exportDesign() {
  try {
    // design's options are step's without the simulation ones (see `flexlink design --help`)
    const b = Object.assign({}, S.lastBody || body());
    for (const k of ["dt", "delay", "vmax", "sample_rate", "voltage"]) delete b[k];
    const { data } = await api("/api/design", b);
    download(`design-${(S.lastBody || body()).model}.json`, new Blob([JSON.stringify(data, null, 1)], { type: "application/json" }));
  } catch (e) { showError(e.message); }
}
async function exportCsv() {
  try {
    const { data } = await api("/api/step.csv", S.lastBody || body());
    download(`step-${(S.lastBody || body()).model}.csv`, new Blob([data], { type: "text/csv" }));
  } catch (e) { showError(e.message); }
}
function figureSvg() {
  const plots = ["#plot-theta", "#plot-alpha", "#plot-V"].map((s) => $(s));
  const W = Math.max(...plots.map((p) => +p.getAttribute("width")));
  let y = 0, inner = "";
  for (const p of plots) {
    inner += `<g transform="translate(0 ${y})">${p.innerHTML}</g>`;
    y += +p.getAttribute("height");
  }
  return `<svg xmlns="http://www.w3.org/2000/svg" width="${W}" height="${y}" viewBox="0 0 ${W} ${y}">${inner}</svg>`;
}
function exportSvg() { download("flexlink-step.svg", new Blob([figureSvg()], { type: "image/svg+xml" })); }
function exportPng() {
  const svg = figureSvg(), img = new Image();
  const url = URL.createObjectURL(new Blob([svg], { type: "image/svg+xml" }));
  img.onload = () => {
    const cv = document.createElement("canvas"); cv.width = img.width * 2; cv.height = img.height * 2;
    const g = cv.getContext("2d"); g.scale(2, 2); g.drawImage(img, 0, 0);
    URL.revokeObjectURL(url);
    cv.toBlob((b) => download("flexlink-step.png", b), "image/png");
  };
  img.src = url;
}

function readFile(f) {
  return new Promise((res, rej) => {
    const r = new FileReader();
    r.onload = () => res(r.result); r.onerror = () => rej(r.error);
    r.readAsDataURL(f);
  });
}
async function logRequest(which) {
  const files = Array.from($("#log-file").files || []);
  const logf = files.find((f) => !f.name.toLowerCase().endsWith(".json"));
  const metaf = files.find((f) => f.name.toLowerCase().endsWith(".json"));
  if (!logf) { showError("choose a log file (.parquet, .csv or .mat) first"); return; }
  status(`${which}: reading ${logf.name}…`, true);
  try {
    const url = await readFile(logf);
    const log = { name: logf.name, data: String(url).split(",", 2)[1] || "" };
    if (metaf) log.meta = JSON.parse(await metaf.text());
    let b;
    if (which === "compare") {
      const cur = S.lastBody || body();
      b = { log, model: cur.model };
      if (cur.set) b.set = cur.set;
      const replay = $("#replay").value;
      if (replay === "log") b.closed_loop = true;
      if (replay === "form") {
        b.kind = cur.kind;
        for (const k of ["Q", "R", "place", "integral", "q_integral", "feedforward", "shaping", "seed", "margin"]) if (k in cur) b[k] = cur[k];
      }
      if ($("#log-target").value !== "") b.target = +$("#log-target").value;
    } else b = { log };
    const { data } = await api(`/api/${which}`, b);
    showLog(which, logf.name, data);
    showError(""); status(`${which} of ${logf.name} done`);
  } catch (e) { showError(`${which}: ${e.message}`); status("error"); }
}

function showLog(which, name, data) {
  $("#log-panel").hidden = false;
  const tbl = $("#log-table");
  if (which === "identify") {
    $("#log-title").textContent = `identify: ${name} (${data.kind})`;
    tbl.innerHTML = "<table><tbody>" + Object.entries(data).filter(([, v]) => typeof v !== "object" || v === null)
      .map(([k, v]) => `<tr><td>${k}</td><td data-identify="${k}">${fmt(v)}</td></tr>`).join("") + "</tbody></table>";
    $("#plot-log-theta").innerHTML = ""; $("#plot-log-alpha").innerHTML = "";
    return;
  }
  const c = data.compare, tr = data.traces;
  $("#log-title").textContent = `compare: ${name} through ${c.model} (${c.mode})`;
  const me = c.metrics.experiment, mm = c.metrics.model;
  tbl.innerHTML = `<p>NRMSE fit: θ <b data-fit="theta_nrmse_pct" data-value="${c.fit.theta_nrmse_pct}">${fmt(c.fit.theta_nrmse_pct, 3)} %</b>, ` +
    `α <b data-fit="alpha_nrmse_pct" data-value="${c.fit.alpha_nrmse_pct}">${fmt(c.fit.alpha_nrmse_pct, 3)} %</b></p>` +
    "<table><thead><tr><th>metric</th><th>experiment</th><th>model</th></tr></thead><tbody>" +
    Object.keys(me).map((k) => `<tr><td>${k}</td><td>${fmt(me[k])}</td><td>${fmt(mm[k])}</td></tr>`).join("") + "</tbody></table>";
  flexplot.chart($("#plot-log-theta"), { ylabel: "θ (deg)", series: [
    { x: tr.t, y: tr.experiment.theta_deg, color: COLORS.exp, label: "experiment" },
    { x: tr.t, y: tr.model.theta_deg, color: COLORS.model, dash: "6 3", label: "model" }] });
  flexplot.chart($("#plot-log-alpha"), { ylabel: "α (deg)", xlabel: "time (s) · black: log, blue dashed: model", series: [
    { x: tr.t, y: tr.experiment.alpha_deg, color: COLORS.exp, label: "experiment" },
    { x: tr.t, y: tr.model.alpha_deg, color: COLORS.model, dash: "6 3", label: "model" }] });
}

// ------------------------------------------------------------------ start
function selectModel(name) {
  S.model = S.models.find((m) => m.name === name);
  renderParams(); renderKind();
  if (name === "arm") {
    // N = 2, zeta = 0.02 (docs/arm.md): the default set's discrete LQR does not solve
    for (const [k, v] of Object.entries(ARM_SET)) {
      const e = document.querySelector(`#params [data-param=${k}]`); if (e) e.value = v;
    }
    if ($("#kind").value !== "lqr" && $("#kind").value !== "pid") $("#kind").value = "lqr";
    renderKind();
  }
  renderJointTargets();
}

async function init() {
  try {
    const [{ data: models }, { data: kinds }] = await Promise.all([api("/api/models"), api("/api/kinds")]);
    S.models = models.models; S.kinds = kinds; S.specDefaults = kinds.spec_defaults;
  } catch (e) { showError("cannot reach the flexlink server: " + e.message); return; }
  const ms = $("#model");
  const groups = {};
  for (const m of S.models) {
    const src = m.source || "bundled";
    if (!groups[src]) {
      groups[src] = document.createElement("optgroup");
      groups[src].label = src === "bundled" ? "flexible-link models" : "example model files";
      ms.appendChild(groups[src]);
    }
    const o = document.createElement("option"); o.value = o.textContent = m.name; groups[src].appendChild(o);
  }
  const ks = $("#kind");
  for (const k of S.kinds.kinds) { const o = document.createElement("option"); o.value = o.textContent = k.kind; ks.appendChild(o); }
  ms.value = "lumped"; ks.value = "lqr";
  selectModel("lumped"); renderCommon(); renderSpecs();
  ms.addEventListener("change", () => { selectModel(ms.value); changed(); });
  ks.addEventListener("change", () => { renderKind(); changed(); });
  $("#form").addEventListener("submit", (e) => e.preventDefault());
  $("#form").addEventListener("input", (e) => { if (!e.target.dataset.slider && !e.target.dataset.q && !e.target.dataset.rslider && e.target.type !== "file" && !e.target.closest("#log-box")) changed(); });
  $("#form").addEventListener("change", (e) => { if (e.target.tagName === "SELECT" && e.target.id !== "model" && e.target.id !== "kind" && !e.target.closest("#log-box")) changed(); });
  $("#reset-params").onclick = () => { renderParams(); changed(); };
  $("#params").addEventListener("input", (e) => { if (e.target.dataset.param === "n_links") renderJointTargets(); });
  $("#pin").onclick = pin; $("#unpin").onclick = unpin;
  $("#export-design").onclick = exportDesign; $("#export-csv").onclick = exportCsv;
  $("#export-svg").onclick = exportSvg; $("#export-png").onclick = exportPng;
  $("#do-compare").onclick = () => logRequest("compare"); $("#do-identify").onclick = () => logRequest("identify");
  $("#play").onclick = play;
  $("#anim-t").addEventListener("input", () => drawLink(+$("#anim-t").value));
  $("#exaggerate").addEventListener("input", () => drawLink(+$("#anim-t").value));
  let resizeTimer = null;
  window.addEventListener("resize", () => { clearTimeout(resizeTimer); resizeTimer = setTimeout(render, 150); });
  document.body.dataset.ready = "1";
  compute();
}
document.addEventListener("DOMContentLoaded", init);
