// rivetplan's page: reads only the service's HTTP API (same origin) and draws with plotly.js,
// which the service serves from the installed plotly package. No build step, no network.
"use strict";

const $ = (id) => document.getElementById(id);
// Okabe-Ito: a palette that colour-blind readers tell apart; every class also has its own symbol
const CLASS_STYLE = {
  suitable: { color: "#009E73", symbol: "circle" },
  marginal: { color: "#E69F00", symbol: "diamond" },
  unsuitable: { color: "#D55E00", symbol: "square" },
  unreachable: { color: "#7F7F7F", symbol: "x" },
};
const CLASSES = Object.keys(CLASS_STYLE);
const JOINT_COLOURS = ["#0072B2", "#E69F00", "#CC79A7"];
const PHASE_COLOURS = { move: "#56B4E9", settle: "#F0E442", rivet: "#D55E00" };
const DISPLAY = { m: [1e3, "mm"], rad: [1e3, "mrad"], Hz: [1, "Hz"] };
const SERIES_POINTS = 2000;
const ARM_FRAMES = 600;
const POLL_MS = 300;
const PLOT_CONFIG = { responsive: true, displaylogo: false };

const state = {
  service: null, robot: null, mapInfo: null, mapGrid: [], pattern: null, patternName: "",
  plan: null, arm: null, series: null, timings: {}, busy: false,
};
window.rivetplan = state; // for the browser tests and the console

class ApiError extends Error {
  constructor(status, error) {
    super(error && error.message ? error.message : `HTTP ${status}`);
    this.status = status;
    this.error = error || { code: "http_error", message: `HTTP ${status}`, details: [] };
  }
}

async function api(method, path, body, contentType) {
  const headers = {};
  if (body !== undefined) headers["Content-Type"] = contentType || "application/json";
  const key = $("api-key").value.trim();
  if (method !== "GET" && key) headers.Authorization = `Bearer ${key}`;
  const resp = await fetch(path, {
    method, headers,
    body: body === undefined ? undefined : (contentType ? body : JSON.stringify(body)),
  });
  const text = await resp.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = null; }
  if (!resp.ok) throw new ApiError(resp.status, data && data.error);
  return { status: resp.status, data, location: resp.headers.get("Location") };
}

// -- errors next to the field they name ---------------------------------------------------------
function clearErrors() {
  document.querySelectorAll(".field-error").forEach((e) => { e.textContent = ""; });
  document.querySelectorAll(".invalid").forEach((e) => e.classList.remove("invalid"));
}

function targetOf(field) {
  const f = String(field || "");
  if (f.startsWith("gun.")) return document.querySelector(`[data-for="${f}"]`) ? f : "pattern";
  if (f.startsWith("options.timing")) return "options.timing";
  if (f === "Authorization") return "api-key";
  if (f === "rate_hz") return "rate_hz";
  if (/^(holes|frame|csv|body|pattern|unit|Content-Type)/.test(f) || f === "") return "pattern";
  return "plan";
}

function showError(target, message) {
  const box = document.querySelector(`[data-for="${target}"]`) || $("plan-error");
  box.textContent = (box.textContent ? box.textContent + "\n" : "") + message;
  const input = target === "pattern" ? $("drop-zone")
    : target.startsWith("gun.") ? $(`gun-${target.slice(4)}`)
      : target === "options.timing" ? $("timing") : target === "api-key" ? $("api-key") : null;
  if (input) input.classList.add("invalid");
}

function showApiError(err, fallback) {
  if (!(err instanceof ApiError)) { showError(fallback, String(err)); return; }
  const e = err.error;
  if (err.status === 401) { $("key-row").hidden = false; showError("api-key", e.message); return; }
  if (err.status === 413) { showError("pattern", `too large: ${e.message}`); return; }
  const details = (e.details || []).filter((d) => d && typeof d === "object");
  if (!details.length || !details.some((d) => d.field)) {
    showError(fallback, e.message);
    return;
  }
  let shown = 0;
  for (const d of details.slice(0, 8)) {
    if (!d.field) continue;
    const msg = d.message ? `${d.field}: ${d.message}` : e.message;
    showError(targetOf(d.field), msg);
    shown += 1;
    if (!d.message) break; // the core names one field per error: its message is the whole story
  }
  if (details.length > 8) showError(fallback, `… and ${details.length - 8} more`);
  if (!shown) showError(fallback, e.message);
}

// -- start-up ----------------------------------------------------------------------------------
async function init() {
  state.timings.start = performance.now();
  try {
    const [svc, robot, examples, mapInfo] = await Promise.all([
      api("GET", "/v1/service"), api("GET", "/v1/robot"), api("GET", "/v1/examples"),
      api("GET", "/v1/maps/default"),
    ]);
    state.service = svc.data; state.robot = robot.data; state.mapInfo = mapInfo.data;
    $("key-row").hidden = !state.service.auth_required;
    $("service-status").textContent = `service v${state.service.version}, ${state.robot.name}` +
      (state.service.auth_required ? " (POSTs need the API key)" : "");
    for (const t of state.service.timings) $("timing").add(new Option(t, t));
    setGunFields(state.service.gun_defaults);
    for (const ex of examples.data.examples) {
      $("example").add(new Option(`${ex.name} (${ex.n_holes} holes)`, ex.name));
    }
    for (const [name, f] of Object.entries(state.mapInfo.fields)) {
      $("map-quantity").add(new Option(f.label, name));
    }
    await drawMap();
    await refreshHistory();
  } catch (err) {
    $("service-status").textContent = "the service did not answer";
    showApiError(err, "plan");
  }
  wireEvents();
  state.timings.ready = performance.now();
  document.body.dataset.ready = "1";
}

function wireEvents() {
  $("pattern-file").addEventListener("change", (ev) => {
    if (ev.target.files.length) readPatternFile(ev.target.files[0]);
  });
  const zone = $("drop-zone");
  zone.addEventListener("dragover", (ev) => { ev.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (ev) => {
    ev.preventDefault(); zone.classList.remove("over");
    if (ev.dataTransfer.files.length) readPatternFile(ev.dataTransfer.files[0]);
  });
  $("example").addEventListener("change", async (ev) => {
    if (!ev.target.value) return;
    clearErrors();
    try {
      const r = await api("GET", `/v1/examples/${encodeURIComponent(ev.target.value)}`);
      await usePattern(r.data, ev.target.value);
    } catch (err) { showApiError(err, "pattern"); }
  });
  $("plan-button").addEventListener("click", () => planIt());
  $("dl-format").addEventListener("change", updateDownload);
  $("dl-rate").addEventListener("input", updateDownload);
  $("history-refresh").addEventListener("click", () => refreshHistory());
  $("arm-slider").addEventListener("input", () => drawArmFrame(Number($("arm-slider").value)));
  $("arm-play").addEventListener("click", togglePlay);
  $("map-slider").addEventListener("input", () => drawMap());
  $("map-quantity").addEventListener("change", () => drawMap());
}

// -- input -------------------------------------------------------------------------------------
function setGunFields(gun) {
  const defaults = state.service ? state.service.gun_defaults : {};
  for (const input of document.querySelectorAll("[data-gun]")) {
    const k = input.dataset.gun;
    const v = gun && gun[k] !== undefined ? gun[k] : defaults[k];
    input.value = v === undefined || v === null ? "" : v;
  }
}

function gunFromFields() {
  const base = (state.pattern && state.pattern.gun) || {};
  const gun = { ...base };
  for (const input of document.querySelectorAll("[data-gun]")) {
    if (input.value.trim() === "") continue;
    gun[input.dataset.gun] = Number(input.value);
  }
  return gun;
}

async function readPatternFile(file) {
  clearErrors();
  const text = await file.text();
  const isCsv = /\.(csv|txt)$/i.test(file.name) || !text.trimStart().startsWith("{");
  try {
    if (isCsv) {
      const unit = $("csv-unit").value;
      const r = await api("POST", `/v1/patterns/csv?unit=${unit}`, text, "text/csv");
      await usePattern(r.data, file.name);
    } else {
      let obj;
      try { obj = JSON.parse(text); } catch (e) {
        showError("pattern", `${file.name} is not JSON: ${e.message}`);
        return;
      }
      await usePattern(obj, file.name);
    }
  } catch (err) { showApiError(err, "pattern"); }
}

async function usePattern(obj, name) {
  // the service judges the pattern at once (POST /v1/suitability): a bad file shows its error now
  state.pattern = null;
  $("plan-button").disabled = true;
  $("pattern-info").textContent = `checking ${name}…`;
  if (!obj || typeof obj !== "object" || Array.isArray(obj)) {
    $("pattern-info").textContent = "";
    showError("pattern", `${name}: a pattern is a JSON object with "holes"`);
    return;
  }
  const body = { holes: obj.holes };
  if (obj.frame !== undefined) body.frame = obj.frame;
  if (obj.gun !== undefined) body.gun = obj.gun;
  try {
    const r = await api("POST", "/v1/suitability", body);
    const counts = {};
    for (const h of r.data.holes) counts[h.class] = (counts[h.class] || 0) + 1;
    state.pattern = obj; state.patternName = name;
    setGunFields(obj.gun);
    $("pattern-info").textContent = `${name}: ${r.data.holes.length} holes (` +
      CLASSES.filter((c) => counts[c]).map((c) => `${counts[c]} ${c}`).join(", ") + ")";
    $("plan-button").disabled = false;
  } catch (err) {
    $("pattern-info").textContent = "";
    showApiError(err, "pattern");
  }
}

function planRequest() {
  const req = { ...state.pattern };
  req.gun = gunFromFields();
  req.options = { ...(state.pattern.options || {}), timing: $("timing").value };
  return req;
}

async function planIt() {
  if (!state.pattern || state.busy) return;
  clearErrors();
  state.busy = true;
  $("plan-button").disabled = true;
  state.timings.planStart = performance.now();
  delete state.timings.firstDraw;
  try {
    const r = await api("POST", "/v1/plans", planRequest());
    let plan = r.data;
    if (plan.status === "running") plan = await follow(plan.id);
    if (plan.status === "failed") {
      showApiError(new ApiError(422, plan.error), "plan");
    } else {
      await showPlan(plan);
    }
  } catch (err) {
    showApiError(err, "plan");
  } finally {
    state.busy = false;
    $("plan-button").disabled = !state.pattern;
    refreshHistory();
  }
}

async function follow(id) {
  // a background plan (202): the bar follows `progress` until done or failed
  $("progress-row").hidden = false;
  state.progressSeen = [];
  for (;;) {
    const r = await api("GET", `/v1/plans/${id}`);
    const p = r.data;
    state.progressSeen.push([p.status, p.progress]);
    $("progress").value = p.progress;
    $("progress-label").textContent = `${p.status} ${(100 * p.progress).toFixed(0)} %`;
    document.body.dataset.progress = p.status;
    if (p.status !== "running") return p;
    await new Promise((res) => setTimeout(res, POLL_MS));
  }
}

// -- a plan ------------------------------------------------------------------------------------
async function showPlan(plan) {
  state.plan = plan;
  state.series = null; state.arm = null;
  document.body.dataset.planDrawn = "";
  $("progress-row").hidden = false;
  $("progress").value = plan.progress;
  $("progress-label").textContent = `${plan.status} ${(100 * plan.progress).toFixed(0)} %`;
  document.body.dataset.progress = plan.status;
  if (plan.status !== "done") {
    $("summary").textContent = plan.status === "failed"
      ? `plan ${plan.id} failed: ${plan.error ? plan.error.message : "?"}` : `plan ${plan.id} is running`;
    return;
  }
  await drawPanel(plan);
  if (state.timings.planStart !== undefined && state.timings.firstDraw === undefined) {
    state.timings.firstDraw = performance.now();
  }
  document.body.dataset.planDrawn = plan.id;
  drawSummary(plan);
  drawTimeline(plan);
  updateDownload();
  markHistory();
  // the arm and the map do not wait for the channels' series (the longer fetch)
  const armDone = api("GET", `/v1/plans/${plan.id}/arm?frames=${ARM_FRAMES}`).then(async (r) => {
    if (state.plan !== plan) return;
    state.arm = r.data;
    await drawArm(plan, r.data);
    state.timings.armDrawn = performance.now();
    centreMapOn(plan);
    await drawMap();
    state.timings.mapDrawn = performance.now();
  });
  const seriesDone = api("GET", `/v1/plans/${plan.id}/series?points=${SERIES_POINTS}`).then(async (r) => {
    if (state.plan !== plan) return;
    state.timings.seriesFetched = performance.now();
    state.series = r.data;
    await drawChannels(r.data, null);
    state.timings.channelsDrawn = performance.now();
  });
  await Promise.all([armDone, seriesDone]);
  if (state.plan !== plan) return;
  state.timings.allDrawn = performance.now();
  document.body.dataset.viewsDrawn = plan.id;
}

function fmt(x, digits = 3) { return x === null || x === undefined ? "—" : Number(x).toFixed(digits); }
function mm(x) { return x === null || x === undefined ? "—" : (x * 1e3).toFixed(3); }

function holeText(h) {
  const lines = [`<b>${h.id}</b> (${h.class})`];
  if (h.branch !== undefined) {
    lines.push(`branch ${h.branch || "—"}`);
    lines.push(`peak tip deflection ${mm(h.peak_tip_deflection_m)} mm`);
    if (h.natural_frequencies_hz) {
      lines.push(`natural frequencies ${h.natural_frequencies_hz.map((f) => f.toFixed(1)).join(", ")} Hz`);
    }
    if (h.residual_tip_m !== undefined) {
      lines.push(`residual on arrival ${mm(h.residual_tip_m)} mm; fires at ${fmt(h.fire_s, 2)} s`);
    }
  }
  if (h.reason) lines.push(`reason: ${h.reason}`);
  return lines.join("<br>");
}

function panelAxes(positions) {
  // the two panel-frame axes the holes spread most along
  const spread = [0, 1, 2].map((k) => {
    const v = positions.map((p) => p[k]);
    return Math.max(...v) - Math.min(...v);
  });
  const order = [0, 1, 2].sort((a, b) => spread[b] - spread[a]).slice(0, 2).sort();
  return order;
}

async function drawPanel(plan) {
  const where = {};
  for (const h of plan.request.holes) where[h.id] = h.position;
  const [ax, ay] = panelAxes(plan.request.holes.map((h) => h.position));
  const names = "xyz";
  const traces = [];
  const planned = plan.holes;
  const rejected = plan.rejected;
  const order = plan.order.filter((id) => where[id]);
  const size = plan.request.holes.length > 500 ? 6 : 8;
  for (const cls of CLASSES) {
    const st = CLASS_STYLE[cls];
    const ok = planned.filter((h) => h.class === cls);
    const bad = rejected.filter((h) => h.class === cls);
    if (ok.length) {
      traces.push({
        name: cls, type: "scatter", mode: "markers", meta: { kind: "holes", cls, rejected: false },
        x: ok.map((h) => where[h.id][ax]), y: ok.map((h) => where[h.id][ay]),
        customdata: ok.map((h) => h.id), hovertext: ok.map(holeText), hoverinfo: "text",
        marker: { color: st.color, symbol: st.symbol, size, line: { color: "#333", width: 0.5 } },
      });
    }
    if (bad.length) {
      traces.push({
        name: `${cls} (rejected)`, type: "scatter", mode: "markers",
        meta: { kind: "holes", cls, rejected: true },
        x: bad.map((h) => where[h.id][ax]), y: bad.map((h) => where[h.id][ay]),
        customdata: bad.map((h) => h.id), hovertext: bad.map(holeText), hoverinfo: "text",
        marker: { color: st.color, symbol: `${st.symbol}-open`, size: size + 1,
          line: { color: st.color, width: 1.5 } },
      });
    }
  }
  traces.push({  // above the markers: a dense grid hides it otherwise
    name: "order", type: "scatter", mode: "lines", hoverinfo: "skip",
    x: order.map((id) => where[id][ax]), y: order.map((id) => where[id][ay]),
    line: { color: "#444", width: 1 }, meta: { kind: "order" },
  });
  if (order.length) {
    traces.push({
      name: "start (first hole)", type: "scatter", mode: "markers+text", meta: { kind: "start" },
      x: [where[order[0]][ax]], y: [where[order[0]][ay]], text: ["start"],
      textposition: "top center", hoverinfo: "skip",
      marker: { symbol: "star", size: 16, color: "#000" },
    });
  }
  const s = plan.summary;
  const layout = {
    title: { text: `${plan.summary.n_planned} holes planned, ${plan.summary.n_rejected} rejected, ` +
      `cycle ${s.cycle_time_s.toFixed(1)} s`, font: { size: 13 } },
    xaxis: { title: { text: `${names[ax]} (panel frame) [m]` }, scaleanchor: "y", zeroline: false,
      constrain: "domain" },
    yaxis: { title: { text: `${names[ay]} (panel frame) [m]` }, zeroline: false, constrain: "domain" },
    legend: { orientation: "v" }, margin: { t: 40, l: 60, r: 10, b: 50 }, hovermode: "closest",
  };
  const gd = $("panel-plot");
  await Plotly.newPlot(gd, traces, layout, PLOT_CONFIG);
  gd.removeAllListeners && gd.removeAllListeners("plotly_click");
  gd.on("plotly_click", (ev) => {
    const pt = ev.points && ev.points[0];
    if (pt && pt.customdata) jumpTo(pt.customdata);
  });
}

function drawSummary(plan) {
  const s = plan.summary;
  const lim = plan.request.limits;
  const settling = s.cycle_time_s - s.motion_time_s - s.riveting_time_s;
  const rows = [
    ["plan", `${plan.id} (${plan.created}), timing ${plan.request.options.timing}`],
    ["holes", `planned ${s.n_planned} of ${s.n_holes} (${s.n_rejected} rejected)`],
    ["cycle time", `${s.cycle_time_s.toFixed(2)} s: moving ${s.motion_time_s.toFixed(2)} s, ` +
      `riveting ${s.riveting_time_s.toFixed(2)} s, settling ${settling.toFixed(2)} s`],
    ["worst vibration", `peak tip deflection ${mm(s.max_tip_deflection_m)} mm while riveting, ` +
      `residual ${mm(s.max_residual_vibration_m)} mm on arrival`],
    ["worst rigid torque", s.max_abs_rigid_torque_nm.map((v, j) =>
      `j${j + 1} ${v.toFixed(1)}/${lim.torque[j].toFixed(0)} N·m`).join(", ")],
    ["worst total torque", s.max_abs_torque_nm.map((v, j) => `j${j + 1} ${v.toFixed(1)} N·m`).join(", ")],
    ["solved in", `${s.solve_time_s.toFixed(2)} s`],
  ];
  const table = document.createElement("table");
  for (const [k, v] of rows) {
    const tr = table.insertRow();
    tr.insertCell().textContent = k;
    tr.insertCell().textContent = v;
  }
  $("summary").replaceChildren(table);
  $("summary").classList.remove("muted");
}

function drawTimeline(plan) {
  const s = plan.summary;
  const settling = s.cycle_time_s - s.motion_time_s - s.riveting_time_s;
  $("time-totals").textContent = `cycle ${s.cycle_time_s.toFixed(2)} s = moving ` +
    `${s.motion_time_s.toFixed(2)} s + settling ${settling.toFixed(2)} s + riveting ` +
    `${s.riveting_time_s.toFixed(2)} s`;
  const ids = plan.holes.map((h) => h.id);
  const move = plan.holes.map((h, k) => h.arrival_s - (k ? plan.holes[k - 1].departure_s : 0));
  const settle = plan.holes.map((h) => h.fire_s - h.arrival_s);
  const rivet = plan.holes.map((h) => h.departure_s - h.fire_s);
  const x = plan.holes.map((h, k) => k + 1);
  const bar = (name, y) => ({
    name, type: "bar", x, y, customdata: ids, marker: { color: PHASE_COLOURS[name] },
    hovertemplate: `%{customdata}: ${name} %{y:.3f} s<extra></extra>`,
  });
  Plotly.newPlot($("timeline-plot"), [bar("move", move), bar("settle", settle), bar("rivet", rivet)], {
    barmode: "stack", bargap: 0.1, margin: { t: 10, l: 60, r: 10, b: 40 },
    xaxis: { title: { text: "hole, in the planned order" } }, yaxis: { title: { text: "time [s]" } },
    legend: { orientation: "h", y: 1.15 },
  }, PLOT_CONFIG);
}

// -- channels ----------------------------------------------------------------------------------
const CHANNEL_PLOTS = [
  { id: "plot-q", key: "q", title: "joint angles", unit: "deg", scale: 180 / Math.PI, limits: "joints" },
  { id: "plot-tau_rigid", key: "tau_rigid", title: "τ without impact, M q̈ + H + G", unit: "N·m", scale: 1, limits: "torque" },
  { id: "plot-tau_gravity", key: "tau_gravity", title: "gravity torque G", unit: "N·m", scale: 1, limits: "torque" },
  { id: "plot-tau_impact", key: "tau_impact", title: "impact torque Jᵀ e F", unit: "N·m", scale: 1, limits: null },
  { id: "plot-tau_total", key: "tau_total", title: "total torque", unit: "N·m", scale: 1, limits: "torque" },
  { id: "plot-deflection", key: "deflection", title: "joint deflection", unit: "mrad", scale: 1e3, limits: null },
];
let zoomTimer = null;
let drawingChannels = false;

function limitLines(kind, plan) {
  // dashed horizontal lines at each joint's limit, in the joint's colour
  let lo = [], hi = [];
  if (kind === "torque") { hi = plan.request.limits.torque; lo = hi.map((v) => -v); }
  if (kind === "joints") {
    lo = state.robot.joint_min_rad.map((v) => v * 180 / Math.PI);
    hi = state.robot.joint_max_rad.map((v) => v * 180 / Math.PI);
  }
  const shapes = [];
  for (let j = 0; j < hi.length; j++) {
    for (const v of [lo[j], hi[j]]) {
      shapes.push({ type: "line", xref: "paper", x0: 0, x1: 1, y0: v, y1: v,
        line: { color: JOINT_COLOURS[j], width: 1, dash: "dash" } });
    }
  }
  return shapes;
}

async function drawChannels(series, range) {
  const plan = state.plan;
  drawingChannels = true;
  const spans = rivetSpans(plan, range);
  const note = series.reduced
    ? `min/max envelope of ${series.t.length} rows from the plan sampled at ${series.rate_hz.toFixed(0)} Hz`
    : `every sample at ${series.rate_hz.toFixed(0)} Hz`;
  $("channels-note").textContent = `${note}; shaded: at a hole (settling, then riveting); dashed: limits`;
  const xaxis = { title: { text: "time [s]" }, range: range || [series.t_start_s, series.t_end_s] };
  for (const cp of CHANNEL_PLOTS) {
    const traces = [0, 1, 2].map((j) => ({
      name: `j${j + 1}`, type: "scatter", mode: "lines", x: series.t,
      y: series[cp.key].map((row) => row[j] * cp.scale),
      line: { color: JOINT_COLOURS[j], width: 1 },
    }));
    const shapes = spans.concat(cp.limits ? limitLines(cp.limits, plan) : []);
    await Plotly.react($(cp.id), traces, {
      title: { text: cp.title, font: { size: 12 } }, margin: { t: 28, l: 60, r: 10, b: 36 },
      xaxis: { ...xaxis }, yaxis: { title: { text: `[${cp.unit}]` } }, shapes,
      legend: { orientation: "h", x: 0, xanchor: "left", y: 1.2, yanchor: "bottom" },
    }, PLOT_CONFIG);
  }
  const tip = series.tip_deflection_m.map((v) => v * 1e3);
  const o = plan.request.options;
  await Plotly.react($("plot-tip"), [
    { name: "tip |J δ|", type: "scatter", mode: "lines", x: series.t, y: tip, line: { color: "#000", width: 1 } },
  ], {
    title: { text: "tip deflection", font: { size: 12 } }, margin: { t: 28, l: 60, r: 10, b: 36 },
    xaxis: { ...xaxis }, yaxis: { title: { text: "[mm]" } },
    shapes: spans.concat([
      { type: "line", xref: "paper", x0: 0, x1: 1, y0: o.max_tip_deflection_m * 1e3, y1: o.max_tip_deflection_m * 1e3,
        line: { color: "#D55E00", dash: "dash", width: 1 } },
      { type: "line", xref: "paper", x0: 0, x1: 1, y0: o.settle_tolerance_m * 1e3, y1: o.settle_tolerance_m * 1e3,
        line: { color: "#009E73", dash: "dot", width: 1 } }]),
    annotations: [
      { xref: "paper", x: 1, y: o.max_tip_deflection_m * 1e3, text: "unsuitable above", showarrow: false, xanchor: "right", yanchor: "bottom", font: { size: 10 } },
      { xref: "paper", x: 0, y: o.settle_tolerance_m * 1e3, text: "fires below", showarrow: false, xanchor: "left", yanchor: "bottom", font: { size: 10 } }],
  }, PLOT_CONFIG);
  drawingChannels = false;
  for (const id of CHANNEL_PLOTS.map((c) => c.id).concat(["plot-tip"])) {
    const gd = $(id);
    if (!gd.dataset.wired) {
      gd.dataset.wired = "1";
      gd.on("plotly_relayout", (ev) => onZoom(ev));
    }
  }
}

function rivetSpans(plan, range) {
  // shaded dwells (at most 400 drawn: beyond that the plot zooms in first)
  const a = range ? range[0] : 0;
  const b = range ? range[1] : Infinity;
  const inside = plan.holes.filter((h) => h.departure_s >= a && h.arrival_s <= b);
  if (inside.length > 400) return [];
  return inside.map((h) => ({ type: "rect", xref: "x", yref: "paper", x0: h.arrival_s, x1: h.departure_s,
    y0: 0, y1: 1, fillcolor: "#999", opacity: 0.15, line: { width: 0 }, layer: "below" }));
}

function onZoom(ev) {
  if (drawingChannels || !state.plan) return;
  let range = null;
  if (ev["xaxis.range[0]"] !== undefined) range = [ev["xaxis.range[0]"], ev["xaxis.range[1]"]];
  else if (ev["xaxis.range"]) range = ev["xaxis.range"];
  else if (!ev["xaxis.autorange"]) return;
  clearTimeout(zoomTimer);
  zoomTimer = setTimeout(() => zoomTo(range), 200);
}

async function zoomTo(range) {
  // the zoomed window, fetched again at full detail (bounded rows)
  const plan = state.plan;
  let q = `points=${SERIES_POINTS}`;
  if (range) q += `&t_start=${Math.max(0, range[0])}&t_end=${Math.max(range[0], range[1])}`;
  try {
    const r = await api("GET", `/v1/plans/${plan.id}/series?${q}`);
    if (state.plan !== plan) return;
    state.series = r.data;
    await drawChannels(r.data, range);
    document.body.dataset.zoom = range ? `${range[0]},${range[1]}` : "all";
  } catch (err) { showApiError(err, "plan"); }
}

function jumpTo(id) {
  const h = state.plan && state.plan.holes.find((x) => x.id === id);
  if (!h) return;
  const pad = 0.25 * (h.departure_s - h.arrival_s) + 0.05;
  zoomTo([Math.max(0, h.arrival_s - pad), h.departure_s + pad]);
  if (state.arm) {
    const k = Math.round((h.fire_s / state.arm.duration_s) * (state.arm.t.length - 1));
    $("arm-slider").value = k;
    drawArmFrame(k);
  }
  $("plot-q").scrollIntoView({ behavior: "smooth", block: "start" });
}

// -- the arm -----------------------------------------------------------------------------------
let playTimer = null;

async function drawArm(plan, arm) {
  const classOf = {};
  for (const h of plan.holes) classOf[h.id] = h.class;
  for (const h of plan.rejected) classOf[h.id] = h.class;
  const traces = [];
  for (const cls of CLASSES) {
    const idx = arm.hole_ids.map((id, i) => (classOf[id] === cls ? i : -1)).filter((i) => i >= 0);
    if (!idx.length) continue;
    traces.push({
      name: cls, type: "scatter3d", mode: "markers",
      x: idx.map((i) => arm.hole_positions_m[i][0]), y: idx.map((i) => arm.hole_positions_m[i][1]),
      z: idx.map((i) => arm.hole_positions_m[i][2]), text: idx.map((i) => arm.hole_ids[i]),
      hoverinfo: "text", marker: { size: 2.5, color: CLASS_STYLE[cls].color },
    });
  }
  traces.push({
    name: "tool path", type: "scatter3d", mode: "lines", hoverinfo: "skip",
    x: arm.points_m.map((p) => p[3][0]), y: arm.points_m.map((p) => p[3][1]),
    z: arm.points_m.map((p) => p[3][2]), line: { color: "#56B4E9", width: 2 },
  });
  traces.push(armTrace(arm, 0));
  $("arm-slider").max = arm.t.length - 1;
  $("arm-slider").value = 0;
  await Plotly.newPlot($("arm-plot"), traces, {
    margin: { t: 10, l: 0, r: 0, b: 0 }, legend: { x: 0, y: 1 },
    scene: { aspectmode: "data", xaxis: { title: { text: "x [m]" } }, yaxis: { title: { text: "y [m]" } },
      zaxis: { title: { text: "z [m]" } }, camera: { eye: { x: 1.6, y: -1.6, z: 0.9 } } },
  }, PLOT_CONFIG);
  $("arm-time").textContent = `t = 0.00 s of ${arm.duration_s.toFixed(1)} s`;
}

function armTrace(arm, k) {
  const pts = [[0, 0, 0]].concat(arm.points_m[k]);
  return {
    name: "arm", type: "scatter3d", mode: "lines+markers", hoverinfo: "skip",
    x: pts.map((p) => p[0]), y: pts.map((p) => p[1]), z: pts.map((p) => p[2]),
    line: { color: "#243447", width: 8 }, marker: { size: 4, color: "#243447" },
  };
}

function drawArmFrame(k) {
  const arm = state.arm;
  if (!arm) return;
  const gd = $("arm-plot");
  const i = gd.data.findIndex((t) => t.name === "arm");
  const tr = armTrace(arm, k);
  Plotly.restyle(gd, { x: [tr.x], y: [tr.y], z: [tr.z] }, [i]);
  $("arm-time").textContent = `t = ${arm.t[k].toFixed(2)} s of ${arm.duration_s.toFixed(1)} s`;
}

function togglePlay() {
  if (playTimer) { clearInterval(playTimer); playTimer = null; $("arm-play").textContent = "▶ play"; return; }
  if (!state.arm) return;
  $("arm-play").textContent = "❚❚ pause";
  playTimer = setInterval(() => {
    const s = $("arm-slider");
    const k = (Number(s.value) + 1) % state.arm.t.length;
    s.value = k;
    drawArmFrame(k);
  }, 40);
}

// -- the map -----------------------------------------------------------------------------------
function wrap360(deg) { return ((deg % 360) + 360) % 360; }

function centreMapOn(plan) {
  if (!state.mapGrid.length || !plan.holes.length) return;
  const q1 = plan.holes.map((h) => wrap360(h.q[0] * 180 / Math.PI)).sort((a, b) => a - b);
  const median = q1[Math.floor(q1.length / 2)];
  let best = 0;
  state.mapGrid.forEach((g, i) => {
    const d = Math.abs(((g - median + 540) % 360) - 180);
    const db = Math.abs(((state.mapGrid[best] - median + 540) % 360) - 180);
    if (d < db) best = i;
  });
  $("map-slider").value = best;
}

async function drawMap() {
  const quantity = $("map-quantity").value || "peak_tip_deflection";
  const k = Number($("map-slider").value);
  const theta1 = state.mapGrid.length ? state.mapGrid[k] : 90;
  let sl;
  try {
    sl = (await api("GET", `/v1/maps/default/slice?theta1_deg=${theta1}&quantity=${quantity}`)).data;
  } catch (err) { showApiError(err, "plan"); return; }
  if (!state.mapGrid.length) {
    state.mapGrid = sl.theta1_grid_deg;
    $("map-slider").max = sl.theta1_grid_deg.length - 1;
    const i = sl.theta1_grid_deg.findIndex((g) => Math.abs(g - theta1) < 1e-9);
    $("map-slider").value = i >= 0 ? i : 0;
  }
  $("map-theta1").textContent = `θ1 = ${sl.theta1_deg.toFixed(0)}°`;
  const [factor, unit] = DISPLAY[sl.unit] || [1, sl.unit];
  const heat = {
    name: sl.label, type: "heatmap", x: sl.theta2_deg, y: sl.theta3_deg,
    z: sl.values.map((row) => row.map((v) => v * factor)), colorscale: "Viridis",
    colorbar: { title: { text: `${sl.label} [${unit}]`, side: "right" } },
    hovertemplate: `θ2 %{x}°, θ3 %{y}°: %{z:.3g} ${unit}<extra></extra>`,
  };
  if (sl.unit !== "Hz") { heat.zmin = 0; heat.zmax = sl.percentile_99 * factor; }
  const traces = [heat];
  const plan = state.plan;
  let note = "no plan";
  if (plan && plan.status === "done") {
    const step = state.mapGrid.length > 1 ? Math.abs(state.mapGrid[1] - state.mapGrid[0]) : 10;
    const near = plan.holes.filter((h) => {
      const d = Math.abs(((wrap360(h.q[0] * 180 / Math.PI) - sl.theta1_deg + 540) % 360) - 180);
      return d <= step / 2 + 1e-9;
    });
    note = `${near.length} of ${plan.holes.length} planned holes within ±${step / 2}° of θ1`;
    traces.push({
      name: "holes of the plan", type: "scatter", mode: "markers",
      x: near.map((h) => wrap360(h.q[1] * 180 / Math.PI)), y: near.map((h) => wrap360(h.q[2] * 180 / Math.PI)),
      text: near.map((h) => `${h.id} (${h.class}, ${h.branch})`), hoverinfo: "text",
      marker: { color: near.map((h) => CLASS_STYLE[h.class].color), size: 7, line: { color: "#fff", width: 1 } },
    });
  }
  const h2 = sl.theta2_deg.length > 1 ? (sl.theta2_deg[1] - sl.theta2_deg[0]) / 2 : 5;
  const h3 = sl.theta3_deg.length > 1 ? (sl.theta3_deg[1] - sl.theta3_deg[0]) / 2 : 5;
  await Plotly.react($("map-plot"), traces, {
    title: { text: `${sl.label} at θ1 = ${sl.theta1_deg.toFixed(0)}° (${note})`, font: { size: 12 } },
    xaxis: { title: { text: "θ2 [deg]" }, range: [-h2, 360 - h2], dtick: 60, constrain: "domain" },
    yaxis: { title: { text: "θ3 [deg]" }, range: [-h3, 360 - h3], dtick: 60, scaleanchor: "x",
      constrain: "domain" },
    margin: { t: 36, l: 60, r: 10, b: 50 }, showlegend: false,
  }, PLOT_CONFIG);
}

// -- downloads and history ---------------------------------------------------------------------
function updateDownload() {
  const link = $("download");
  document.querySelector('[data-for="rate_hz"]').textContent = "";
  $("dl-rate").classList.remove("invalid");
  const rate = Number($("dl-rate").value);
  if (!state.plan || state.plan.status !== "done") { link.classList.add("disabled"); link.removeAttribute("href"); return; }
  if (!(rate >= 10 && rate <= 1000)) {
    showError("rate_hz", "the rate must be 10 to 1000 Hz");
    $("dl-rate").classList.add("invalid");
    link.classList.add("disabled"); link.removeAttribute("href");
    return;
  }
  link.href = `/v1/plans/${state.plan.id}/trajectory?format=${$("dl-format").value}&rate_hz=${rate}`;
  link.classList.remove("disabled");
}

async function refreshHistory() {
  let r;
  try { r = await api("GET", "/v1/plans?limit=50"); } catch (err) { return; }
  const list = $("history");
  list.replaceChildren();
  for (const p of r.data.plans) {
    const li = document.createElement("li");
    li.dataset.id = p.id;
    const s = p.summary;
    li.textContent = `${p.created.slice(0, 19).replace("T", " ")} ${p.status}` +
      (s ? `: ${s.n_planned}/${s.n_holes} holes, ${s.cycle_time_s.toFixed(1)} s` : "");
    li.addEventListener("click", () => reopen(p.id));
    list.appendChild(li);
  }
  markHistory();
}

function markHistory() {
  for (const li of $("history").children) {
    li.classList.toggle("current", !!state.plan && li.dataset.id === state.plan.id);
  }
}

async function reopen(id) {
  clearErrors();
  try {
    let plan = (await api("GET", `/v1/plans/${id}`)).data;
    if (plan.status === "running") plan = await follow(id);
    await showPlan(plan);
  } catch (err) { showApiError(err, "plan"); }
}

window.addEventListener("DOMContentLoaded", init);
