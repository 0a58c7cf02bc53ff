// flexid live page: plain JavaScript, no build step. Reads the /v1 API (with the bearer
// token when the service has one) and the axis's Server-Sent Events, read through fetch so
// that the token travels in a header (EventSource cannot send one).
"use strict";

const state = {
  token: sessionStorage.getItem("flexid-token") || "",
  axis: null,
  sse: null,
  series: null,
  charts: {},
  truthMap: new Map(), // position bin [mm] -> truth fn [Hz] (simulated axes)
  mapDoc: null,
  versions: [],
  status: new Map(), // axis id -> {samples, active, status}: the newest word, for table and badge
  backfilled: 0, // points the backfill drew
};

// What a test (or a curious operator) can read: how many points each chart has.
function seriesOf(name, which) { return (state.series && state.series[name + ":" + which]) || []; }
window.flexid = {
  points: (name, which = "ekf") => seriesOf(name, which).filter((v) => v != null).length,
  // The time of the first point `which` draws on chart `name` (null: none).
  firstT: (name, which = "ekf") => {
    const i = seriesOf(name, which).findIndex((v) => v != null);
    return i < 0 ? null : state.series.t[i];
  },
  backfilled: () => state.backfilled,
  // The legend entries a chart shows ("fn_hz", …, "map").
  legend: (name) => [...state.charts[name].root.querySelectorAll(".u-legend .u-series")]
    .filter((el) => getComputedStyle(el).display !== "none")
    .map((el) => el.textContent.trim()),
  version: () => Number(document.getElementById("obs-version").textContent) || 0,
  axis: () => state.axis,
  explainSensitivity: (doc, simulated) => explainSensitivity(doc, simulated),
};

const PARAMS = {
  fn_hz: { label: "natural frequency fn [Hz]", std: (d) => d.std.wn_rad_s / (2 * Math.PI) },
  xi: { label: "damping ratio ξ [-]", std: (d) => d.std.xi },
  m1_kg: { label: "slide mass M1 [kg]", std: (d) => d.std.m1_kg },
  mu: { label: "mass ratio μ = M2/M1 [-]", std: (d) => d.std.mu },
};
const COLORS = { ekf: "#1f77b4", rls: "#d62728", truth: "#222" };
const KEEP = 1800; // points per chart (30 min at one a second)

function $(id) { return document.getElementById(id); }

async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  if (state.token) headers["Authorization"] = "Bearer " + state.token;
  const r = await fetch(path, Object.assign({}, opts, { headers }));
  if (r.status === 401) {
    askToken(state.token ? "the token was refused" : "");
    throw new Error("unauthorized");
  }
  return r;
}

async function json(path, opts) {
  const r = await api(path, opts);
  const body = await r.json();
  if (!r.ok) throw new Error(body.detail || r.statusText);
  return body;
}

function askToken(message) {
  $("app").hidden = true;
  $("token-box").hidden = false;
  $("token-error").textContent = message;
  $("conn").textContent = "token needed";
}

$("token-use").onclick = () => {
  state.token = $("token").value.trim();
  sessionStorage.setItem("flexid-token", state.token);
  start();
};
$("token").addEventListener("keydown", (e) => { if (e.key === "Enter") $("token-use").click(); });

// ---- axes list -------------------------------------------------------------------------

// The status of an axis as the table and the badge show it: the newest of what the axes
// list and the parameters events said (by samples applied), in the API's own words.
function noteStatus(id, samples, active, status) {
  const old = state.status.get(id);
  if (!old || samples >= old.samples) state.status.set(id, { samples, active, status });
  return state.status.get(id);
}

function showStatus(id) {
  const s = state.status.get(id);
  if (!s) return;
  const row = document.querySelector(`#axes tbody tr[data-axis="${CSS.escape(id)}"]`);
  if (row) {
    row.children[1].textContent = s.status || "–";
    row.children[2].textContent = s.active || "–";
  }
  if (id === state.axis) $("axis-status").textContent = s.active ? `${s.active}: ${s.status}` : "";
}

async function refreshAxes() {
  const doc = await json("/v1/axes");
  $("token-box").hidden = true;
  $("app").hidden = false;
  $("conn").textContent = "connected · " + new Date().toLocaleTimeString();
  const body = $("axes").querySelector("tbody");
  body.innerHTML = "";
  for (const a of doc.axes) {
    const tr = document.createElement("tr");
    tr.className = a.id === state.axis ? "selected" : "";
    tr.dataset.axis = a.id;
    const health = (a.health || []).map((h) => h.issue).join(", ") || "ok";
    for (const v of [a.id, a.status || "–", a.active || "–", a.samples, a.simulated ? "yes" : "no", health]) {
      const td = document.createElement("td");
      td.textContent = v;
      tr.appendChild(td);
    }
    tr.onclick = () => select(a.id);
    body.appendChild(tr);
    noteStatus(a.id, a.samples, a.active, a.status);
    showStatus(a.id);
  }
  if (!state.axis && doc.axes.length) select(doc.axes[0].id);
}

$("start-sim").onclick = async () => {
  const scenario = $("scenario").value;
  const id = "sim-" + scenario + "-" + Date.now().toString(36);
  $("start-msg").textContent = "starting…";
  try {
    await json("/v1/axes", {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ id, sample_period_s: 1e-4 }),
    });
    await json(`/v1/axes/${id}/simulate`, {
      method: "POST",
      headers: { "Content-Type": "application/json" },
      body: JSON.stringify({ scenario, speed: Number($("speed").value) || 1, loop: true }),
    });
    $("start-msg").textContent = `axis ${id} streaming (simulated)`;
    await refreshAxes();
    select(id);
  } catch (e) {
    $("start-msg").textContent = "could not start: " + e.message;
  }
};

// ---- one axis --------------------------------------------------------------------------

function select(id) {
  if (state.axis === id) return;
  state.axis = id;
  if (state.sse) state.sse.abort();
  state.series = { t: [] };
  for (const p in PARAMS) {
    for (const k of ["ekf", "ekf_lo", "ekf_hi", "rls", "rls_lo", "rls_hi", "truth"]) state.series[p + ":" + k] = [];
  }
  state.truthMap = new Map();
  state.mapDoc = null;
  state.backfilled = 0;
  $("axis-id").textContent = id;
  $("axis-panel").hidden = false;
  buildCharts();
  backfill(id).finally(() => listen(id));
  refreshAxisDetails();
  refreshSensitivity();
}

function chartWidth(el) { return Math.max(320, el.clientWidth - 10); }

function buildCharts() {
  for (const c of Object.values(state.charts)) c.destroy();
  state.charts = {};
  for (const [name, p] of Object.entries(PARAMS)) {
    const el = $("chart-" + name);
    el.innerHTML = "";
    const band = (stroke) => ({ stroke, width: 0, points: { show: false } });
    state.charts[name] = new uPlot({
      title: p.label,
      legend: { live: false },
      width: chartWidth(el),
      height: 220,
      scales: { x: { time: false } },
      axes: [{ label: "time t [s]" }, { label: p.label.split(" ").slice(-1)[0], size: 60 }],
      series: [
        { label: "t [s]" },
        { label: "EKF (band: ±2σ)", stroke: COLORS.ekf, width: 2 },
        Object.assign({ label: "EKF −2σ" }, band(COLORS.ekf)),
        Object.assign({ label: "EKF +2σ" }, band(COLORS.ekf)),
        { label: "RLS (band: ±2σ)", stroke: COLORS.rls, width: 2 },
        Object.assign({ label: "RLS −2σ" }, band(COLORS.rls)),
        Object.assign({ label: "RLS +2σ" }, band(COLORS.rls)),
        { label: "truth (simulated)", stroke: COLORS.truth, width: 1, dash: [6, 4] },
      ],
      bands: [
        { series: [3, 2], fill: "rgba(31,119,180,0.15)" },
        { series: [6, 5], fill: "rgba(214,39,40,0.15)" },
      ],
    }, chartData(name), el);
    syncLegend(state.charts[name], chartData(name));
  }
  const el = $("chart-map");
  el.innerHTML = "";
  state.charts.map = new uPlot({
    title: "resonance map: fn against slide position",
    legend: { live: false },
    width: chartWidth(el),
    height: 280,
    scales: { x: { time: false } },
    axes: [{ label: "slide position [mm]" }, { label: "fn [Hz]", size: 60 }],
    series: [
      { label: "position [mm]" },
      { label: "learned bin mean (band: ±2σ)", stroke: COLORS.ekf, width: 2, spanGaps: true, points: { show: true, size: 5 } },
      { label: "−2σ", stroke: COLORS.ekf, width: 0, spanGaps: true, points: { show: false } },
      { label: "+2σ", stroke: COLORS.ekf, width: 0, spanGaps: true, points: { show: false } },
      { label: "truth (simulated)", stroke: COLORS.truth, width: 0, points: { show: true, size: 4, fill: COLORS.truth } },
    ],
    bands: [{ series: [3, 2], fill: "rgba(31,119,180,0.15)" }],
  }, [[], [], [], [], []], el);
  syncLegend(state.charts.map, [[], [], [], [], []]);
}

// Legend entries only for what a chart draws: the ±2σ bounds draw the bands (their entries
// would only repeat the colour), and a series without a single point (no RLS on this axis,
// no truth on a measured one) has none.
function syncLegend(chart, data) {
  const rows = [...chart.root.querySelectorAll(".u-legend .u-series")];
  const offset = rows.length - chart.series.length; // 0: the x series has a row too
  chart.series.forEach((s, i) => {
    const row = rows[i + offset];
    if (i === 0 || !row) return;
    const bound = /[−+]2σ$/.test(s.label);
    const empty = !(data[i] || []).some((v) => v != null);
    row.style.display = bound || empty ? "none" : "";
  });
}

function setChart(name, data) {
  state.charts[name].setData(data);
  syncLegend(state.charts[name], data);
}

function chartData(name) {
  const s = state.series;
  return [s.t, ...["ekf", "ekf_lo", "ekf_hi", "rls", "rls_lo", "rls_hi", "truth"].map((k) => s[name + ":" + k])];
}

// What the axis said before the page opened: every identifier's estimate and, on a
// simulated axis, the simulator's truth, once per second of sample time (the page's own
// history, GET /v1/axes/{id}/history), so that nothing starts empty.
async function backfill(id) {
  try {
    const doc = await json(`/v1/axes/${encodeURIComponent(id)}/history`);
    if (id !== state.axis) return;
    const points = doc.points.slice(-KEEP); // oldest first
    for (const h of points) {
      addParameters(h, false);
      if (h.truth && h.u_m != null) state.truthMap.set(Math.round(h.u_m * 1000), h.truth.fn_hz);
    }
    state.backfilled = points.length;
    if (points.some((h) => h.truth)) $("sim-note").hidden = false;
    redraw();
    drawMap(state.mapDoc || []);
  } catch (e) { /* the live events fill the charts anyway */ }
}

function redraw() {
  for (const name in PARAMS) setChart(name, chartData(name));
}

function addParameters(doc, live = true) {
  if (doc.t == null) return;
  const s = state.series;
  // A live event at or before the last point drawn (the backfill's) adds nothing new.
  if (s.t.length && doc.t <= s.t[s.t.length - 1]) {
    if (live) showLive(doc);
    return;
  }
  s.t.push(doc.t);
  for (const [name, p] of Object.entries(PARAMS)) {
    for (const id of ["ekf", "rls"]) {
      const d = doc[id];
      const v = d ? d[name] : null;
      const sd = d ? p.std(d) : null;
      s[name + ":" + id].push(v);
      s[name + ":" + id + "_lo"].push(v == null ? null : v - 2 * sd);
      s[name + ":" + id + "_hi"].push(v == null ? null : v + 2 * sd);
    }
    s[name + ":truth"].push(doc.truth ? doc.truth[name] : null);
  }
  if (s.t.length > KEEP) for (const k in s) s[k].shift();
  if (!live) return;
  redraw();
  if (doc.truth && doc.u_m != null) {
    state.truthMap.set(Math.round(doc.u_m * 1000), doc.truth.fn_hz);
  }
  showLive(doc);
}

// What a parameters event says besides the charts: status, health, observer.
function showLive(doc) {
  noteStatus(doc.axis || state.axis, doc.samples, doc.active, doc.active ? (doc[doc.active] || {}).status : null);
  showStatus(doc.axis || state.axis);
  $("sim-note").hidden = !doc.truth;
  showHealth(doc.health || []);
  const o = doc.observer;
  if (o) {
    $("obs-version").textContent = o.version;
    $("obs-swaps").textContent = o.swaps;
    $("obs-fn").textContent = o.fn_hz.toFixed(2);
  }
}

function showHealth(health) {
  const el = $("health");
  el.innerHTML = "";
  for (const h of health) {
    const d = document.createElement("div");
    d.className = "issue";
    d.textContent = "⚠ " + h.detail;
    el.appendChild(d);
  }
}

async function listen(id) {
  const ctrl = new AbortController();
  state.sse = ctrl;
  for (;;) {
    try {
      const r = await api(`/v1/axes/${id}/events`, { signal: ctrl.signal });
      const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
      let buf = "";
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buf += value;
        let i;
        while ((i = buf.indexOf("\n\n")) >= 0) {
          handleEvent(buf.slice(0, i));
          buf = buf.slice(i + 2);
        }
      }
    } catch (e) {
      if (ctrl.signal.aborted || e.message === "unauthorized") return;
    }
    await new Promise((ok) => setTimeout(ok, 1000)); // reconnect
    if (ctrl.signal.aborted) return;
  }
}

function handleEvent(block) {
  let kind = "message", data = "";
  for (const line of block.split("\n")) {
    if (line.startsWith("event:")) kind = line.slice(6).trim();
    else if (line.startsWith("data:")) data += line.slice(5).trim();
  }
  if (!data) return;
  const doc = JSON.parse(data);
  if (kind === "parameters") addParameters(doc);
  if (kind === "swap" || kind === "alarm") refreshAxisDetails();
}

async function refreshAxisDetails() {
  const id = state.axis;
  if (!id) return;
  try {
    const [obs, drift] = await Promise.all([json(`/v1/axes/${id}/observer`), json(`/v1/axes/${id}/drift`)]);
    if (id !== state.axis) return;
    $("obs-version").textContent = obs.version;
    $("obs-swaps").textContent = obs.swaps;
    $("obs-fn").textContent = obs.parameters.fn_hz.toFixed(2);
    const tb = $("swaps").querySelector("tbody");
    tb.innerHTML = "";
    for (const s of obs.swap_log.slice(0, 8)) {
      const p = s.parameters;
      const tr = document.createElement("tr");
      for (const v of [s.t.toFixed(2), s.version, p.fn_hz.toFixed(2), p.xi.toFixed(4), p.m1_kg.toFixed(2), p.mu.toFixed(3)]) {
        const td = document.createElement("td");
        td.textContent = v;
        tr.appendChild(td);
      }
      tb.appendChild(tr);
    }
    const ul = $("alarms");
    ul.innerHTML = drift.alarms.length ? "" : '<li class="none">none</li>';
    for (const a of drift.alarms.slice(-10).reverse()) {
      const li = document.createElement("li");
      li.textContent = `t = ${a.t.toFixed(2)} s: ${a.parameter} changed at ${(a.position_m * 1000).toFixed(0)} mm, ` +
        `expected ${a.expected.toFixed(3)}, observed ${a.observed.toFixed(3)} (z = ${a.z.toFixed(1)})`;
      ul.appendChild(li);
    }
    drawMap(drift.map);
  } catch (e) { /* shown by the connection line */ }
}

function drawMap(map) {
  state.mapDoc = map;
  const learned = new Map(map.map((b) => [Math.round(b.position_m * 1000), b]));
  const xs = [...new Set([...learned.keys(), ...state.truthMap.keys()])].sort((a, b) => a - b);
  const f = (b, k) => (b ? (b.wn_rad_s + k * 2 * b.wn_std_rad_s) / (2 * Math.PI) : null);
  setChart("map", [
    xs,
    xs.map((x) => f(learned.get(x), 0)),
    xs.map((x) => f(learned.get(x), -1)),
    xs.map((x) => f(learned.get(x), 1)),
    xs.map((x) => (state.truthMap.has(x) ? state.truthMap.get(x) : null)),
  ]);
}

const PARAM_WORDS = { wn: "wn", xi: "ξ", m1: "M1", m2: "M2" };
// How the table scales each parameter (the observer's docs/model.md §4).
const SCALED = { wn: "", xi: "", m1: " (M2 kept)", m2: " (M1 kept)" };
const pct = (e) => `${e > 0 ? "+" : "−"}${Math.abs(e * 100).toFixed(0)} %`;
// Ratios within this of 1 are no sign of anything (the window's noise).
const RATIO_TOL = 0.05;

// The figure-5 table in words: which parameter looks off, by how much, in which direction
// (with the TCP reference), or how far each error moves the TCP estimate (without it).
function explainSensitivity(doc, simulated) {
  const lines = [];
  const source = simulated ? "the simulator's TCP position (simulated, not measured)" : "the TCP reference the stream carries";
  if (doc.kind === "ratio") {
    lines.push(`Measured over the last ${doc.samples} samples against ${source}. Each cell is the observer's TCP error ` +
      "(std) with the identified parameters divided by its error with that one parameter changed by the column's amount: " +
      "below 1 the change makes the TCP estimate worse, so the identified value is the better one; above 1 the change " +
      "makes it better, so the identified value looks off in that direction.");
    const off = [];
    let worst = null;
    for (const r of doc.rows) {
      const cells = r.values.map((v, i) => ({ v, e: doc.errors[i] })).filter((c) => c.v != null && isFinite(c.v));
      if (!cells.length) continue;
      const best = cells.reduce((a, b) => (b.v > a.v ? b : a));
      const low = cells.reduce((a, b) => (b.v < a.v ? b : a));
      if (!worst || low.v < worst.v) worst = { p: r.parameter, ...low };
      if (best.v > 1 + RATIO_TOL) off.push({ p: r.parameter, ...best, edge: Math.abs(best.e) >= Math.max(...cells.map((c) => Math.abs(c.e))) });
    }
    off.sort((a, b) => b.v - a.v);
    for (const o of off) {
      const name = PARAM_WORDS[o.p] || o.p;
      lines.push(`${name} looks off: with ${name} ${pct(o.e)}${SCALED[o.p] || ""} the TCP error falls to ` +
        `${(100 / o.v).toFixed(0)} % of that with the identified value (ratio ${o.v.toFixed(2)}), so the identified ${name} ` +
        `is probably too ${o.e > 0 ? "low" : "high"}, ` +
        (o.edge ? `by ${Math.abs(o.e * 100).toFixed(0)} % or more (the largest change tried).` : `by about ${Math.abs(o.e * 100).toFixed(0)} %.`));
    }
    if (!off.length) {
      lines.push("No parameter looks off: no change tried makes the TCP estimate better by more than " +
        `${(RATIO_TOL * 100).toFixed(0)} % (every ratio is at most ${(1 + RATIO_TOL).toFixed(2)}).`);
    }
    if (worst && worst.v < 1) {
      const name = PARAM_WORDS[worst.p] || worst.p;
      lines.push(`The TCP estimate is most sensitive to ${name}: ${name} ${pct(worst.e)} makes its error ` +
        `${(1 / worst.v).toFixed(1)} times larger.`);
    }
  } else {
    lines.push(`No TCP reference in this stream, so the table cannot tell which parameter is off. It shows how far the ` +
      `TCP estimate moves (std over the last ${doc.samples} samples, in µm) when one parameter is changed by the ` +
      "column's amount: how much an error in that parameter would matter.");
    let most = null;
    for (const r of doc.rows) {
      r.values.forEach((v, i) => { if (v != null && (!most || v > most.v)) most = { p: r.parameter, v, e: doc.errors[i] }; });
    }
    if (most) {
      const name = PARAM_WORDS[most.p] || most.p;
      lines.push(`It moves most for ${name} ${pct(most.e)}: ${(most.v * 1e6).toPrecision(3)} µm.`);
    }
  }
  return lines;
}

async function refreshSensitivity() {
  const id = state.axis;
  const table = $("sensitivity");
  try {
    const doc = await json(`/v1/axes/${id}/sensitivity`);
    if (id !== state.axis) return;
    const simulated = !$("sim-note").hidden;
    const lines = explainSensitivity(doc, simulated);
    $("sens-note").textContent = lines[0];
    const ul = $("sens-explain");
    ul.innerHTML = "";
    for (const l of lines.slice(1)) {
      const li = document.createElement("li");
      li.textContent = l;
      ul.appendChild(li);
    }
    const head = "<tr><th>parameter</th>" + doc.errors.map((e) => `<th>${pct(e)}</th>`).join("") + "</tr>";
    const fmt = (v) => (v == null ? "–" : doc.kind === "ratio" ? v.toFixed(3) : (v * 1e6).toPrecision(3));
    const cls = (v) => (doc.kind === "ratio" && v != null && v > 1 + RATIO_TOL ? ' class="better"' : "");
    table.innerHTML = head + doc.rows.map((r) => `<tr><th>${PARAM_WORDS[r.parameter] || r.parameter}</th>` +
      `${r.values.map((v) => `<td${cls(v)}>${fmt(v)}</td>`).join("")}</tr>`).join("");
  } catch (e) {
    $("sens-note").textContent = "not yet: " + e.message;
    $("sens-explain").innerHTML = "";
    table.innerHTML = "";
    setTimeout(() => { if (id === state.axis) refreshSensitivity(); }, 3000);
  }
}
$("sens-refresh").onclick = refreshSensitivity;

window.addEventListener("resize", () => {
  for (const [name, c] of Object.entries(state.charts)) c.setSize({ width: chartWidth($("chart-" + name)), height: c.height });
});

let timers = [];
function start() {
  timers.forEach(clearInterval);
  refreshAxes().then(() => {
    timers = [
      setInterval(() => refreshAxes().catch(() => {}), 2000),
      setInterval(refreshAxisDetails, 2000),
      setInterval(refreshSensitivity, 15000),
    ];
  }).catch((e) => { if (e.message !== "unauthorized") $("conn").textContent = "no connection: " + e.message; });
}
start();
