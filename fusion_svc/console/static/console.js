// fusion-svc console: the live view (SSE from /api/stream) and the operator's buttons.
// Every field may be absent (a pipe not there yet, a process not running): the page shows
// "not available" and carries on. The buttons only POST to /api/action/<name>; the server
// runs the CLI command and returns what it printed.
"use strict";

const $ = (id) => document.getElementById(id);
const COLS = {
  xbox360: ["t", "d", "std"], kinect_v2: ["t", "d", "std"],
  cmd: ["t", "ref", "est", "u", "std"], act: ["t", "inlet", "outlet"],
  world: ["t", "depth", "inlet", "outlet"],
};
const S = {};                    // series name → {col: [..]}
let settings = { history_s: 60, tolerance_mm: null, rate_hz: 20 };
let live = true, dirty = false, lastEvent = 0;
// what the browser test (and a curious operator, in the devtools) can read
const fsvc = window.fsvc = { updates: 0, hellos: 0, permit: null, last: {}, actions: [],
  rateHz: 0, samples: {}, tmax: {} };
const stamps = [];

function reset() { for (const k in COLS) { S[k] = {}; for (const c of COLS[k]) S[k][c] = []; } }
reset();

const GAP_S = 1.0;  // a series silent this long is drawn with a gap, not a straight line
function append(name, cols) {
  const s = S[name]; if (!s || !cols || !cols.length) return;
  const t = cols[0];
  for (let i = 0; i < t.length; i++) {
    const last = s.t.length ? s.t[s.t.length - 1] : -Infinity;
    if (t[i] <= last) continue;  // already had it (the hello and the first update overlap)
    if (t[i] - last > GAP_S && Number.isFinite(last))
      COLS[name].forEach((c, j) => s[c].push(j === 0 ? last + 0.001 : null));
    COLS[name].forEach((c, j) => s[c].push(cols[j][i]));
  }
}
// every column: an explicit null (a gap) also blanks the alignment artifacts next to it
const EXPAND = (tables) => tables.map((t) => t.map(() => 2));

function trim(now) {
  const cut = now - settings.history_s;
  for (const k in S) {
    const s = S[k]; let n = 0;
    while (n < s.t.length && s.t[n] < cut) n++;
    if (n) for (const c in s) s[c].splice(0, n);
  }
}

const fmt = (v, d = 1) => (v === null || v === undefined || Number.isNaN(v)) ? "–" : Number(v).toFixed(d);
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

// ---------------------------------------------------------------- charts
function mkChart(el, series, bands, h) {
  return new uPlot({
    width: el.clientWidth || 800, height: h, series, bands,
    scales: { x: { time: true } }, legend: { live: true },
    cursor: { sync: { key: "fsvc", setSeries: false }, drag: { x: true, y: false } },
    hooks: { setSelect: [(u) => { if (u.select.width > 0) live = false; }] },
    axes: [{}, { size: 60 }],
  }, null, el);
}

const depthChart = mkChart($("depth-chart"), [
  {},
  { label: "Xbox 360", stroke: "#1f77b4", width: 1 },
  { label: "Kinect v2", stroke: "#ff7f0e", width: 1 },
  { label: "fused", stroke: "#111", width: 2 },
  { label: "fused +2σ", stroke: "rgba(0,0,0,0.25)", width: 1 },
  { label: "fused −2σ", stroke: "rgba(0,0,0,0.25)", width: 1 },
  { label: "reference", stroke: "#2ca02c", width: 2, dash: [6, 4] },
  { label: "tol +", stroke: "rgba(44,160,44,0.35)", width: 1 },
  { label: "tol −", stroke: "rgba(44,160,44,0.35)", width: 1 },
  { label: "true (sim)", stroke: "#9467bd", width: 1.5 },
], [{ series: [4, 5], fill: "rgba(0,0,0,0.08)" }, { series: [7, 8], fill: "rgba(44,160,44,0.10)" }], 300);

const valveChart = mkChart($("valve-chart"), [
  {},
  { label: "commanded u", stroke: "#111", width: 2 },
  { label: "applied inlet", stroke: "#d62728", width: 1 },
  { label: "applied −outlet", stroke: "#17becf", width: 1 },
], [], 170);

window.addEventListener("resize", () => {
  for (const [c, el] of [[depthChart, $("depth-chart")], [valveChart, $("valve-chart")]])
    c.setSize({ width: el.clientWidth, height: c.height });
});
for (const c of [depthChart, valveChart])
  c.over.addEventListener("dblclick", () => { live = true; dirty = true; });
$("live").onclick = () => { live = true; dirty = true; };

function depthData() {
  const c = S.cmd, tol = settings.tolerance_mm;
  const hi = c.est.map((e, i) => c.std[i] == null ? null : e + 2 * c.std[i]);
  const lo = c.est.map((e, i) => c.std[i] == null ? null : e - 2 * c.std[i]);
  const rhi = c.ref.map((r) => tol == null ? null : r + tol);
  const rlo = c.ref.map((r) => tol == null ? null : r - tol);
  const tables = [
    [S.xbox360.t, S.xbox360.d], [S.kinect_v2.t, S.kinect_v2.d],
    [c.t, c.est, hi, lo, c.ref, rhi, rlo], [S.world.t, S.world.depth],
  ];
  return uPlot.join(tables, EXPAND(tables));
}

function valveData() {
  const useAct = S.act.t.length > 0, a = useAct ? S.act : S.world;
  $("applied-src").textContent = useAct ? "applied: actuator pipe"
    : (S.world.t.length ? "applied: sim world (actuator pipe not available)" : "applied: not available");
  const tables = [[S.cmd.t, S.cmd.u], [a.t, a.inlet, a.outlet.map((v) => v == null ? null : -v)]];
  return uPlot.join(tables, EXPAND(tables));
}

function redraw() {
  if (!dirty) return;
  dirty = false;
  const now = Date.now() / 1000;
  for (const [chart, data] of [[depthChart, depthData()], [valveChart, valveData()]]) {
    if (live) {
      chart.batch(() => {
        chart.setData(data, false);
        chart.setScale("x", { min: now - settings.history_s, max: now });
      });
    } else chart.setData(data, false);
  }
}
(function frame() { redraw(); requestAnimationFrame(frame); })();

// ---------------------------------------------------------------- the rest of the page
function showPermit(p) {
  fsvc.permit = p;
  const box = $("permit");
  if (!p || p.permit === null || p.permit === undefined) {
    box.className = "permit na"; $("permit-word").textContent = "BEAM: NOT AVAILABLE";
    $("permit-reason").textContent = (p && p.reason) || "no beam or command frames";
    return;
  }
  box.className = "permit " + (p.permit ? "ok" : "hold");
  $("permit-word").textContent = p.permit ? "BEAM PERMIT" : "BEAM HOLD";
  const src = p.source === "beam" ? "beam pipe" : "central's command (beam pipe not available)";
  $("permit-reason").textContent = (p.permit ? "" : (p.reason || "held") + " · ") + "from " + src;
}

function showProcs(rows) {
  const body = $("procs").tBodies[0];
  body.innerHTML = "";
  for (const [name, r] of Object.entries(rows || {})) {
    const tr = document.createElement("tr");
    if (/absent|dead|stale|fault/.test(r.state)) tr.className = "bad";
    tr.innerHTML = [name, r.pid ?? "–", r.state, fmt(r.fps), fmt(r.cpu_percent), fmt(r.rss_mb),
      fmt(r.uptime_s, 0), r.restarts ?? "–", r.dropped ?? "–", r.refused ?? "–"]
      .map((v) => `<td>${esc(v)}</td>`).join("");
    body.appendChild(tr);
  }
}

function showTaps(taps) {
  if (!taps) return;
  $("taps").textContent = "taps: " + Object.entries(taps)
    .map(([k, v]) => `${k} ${v === "absent" ? "not available" : v}`).join(" · ");
}

function showEvents(evs) {
  const ol = $("events");
  for (const e of evs || []) {
    if (e.n <= lastEvent) continue;
    lastEvent = e.n;
    const li = document.createElement("li");
    li.className = e.level;
    li.textContent = `${new Date(e.t * 1000).toLocaleTimeString()}  ${e.text}`;
    ol.prepend(li);
  }
  while (ol.children.length > 200) ol.lastChild.remove();
}

function showActuator(a) {
  $("actuator").textContent = a ? `${a.state}: inlet ${fmt(a.inlet_mA)} mA, outlet ` +
    `${fmt(a.outlet_mA)} mA applied${a.reason ? " · " + a.reason : ""}` : "not available (no actuator pipe)";
}

function readout() {
  const c = S.cmd, n = c.t.length - 1;
  const last = (s, k) => s[k].length ? s[k][s[k].length - 1] : null;
  fsvc.last = { ref: n >= 0 ? c.ref[n] : null, est: n >= 0 ? c.est[n] : null,
    u: n >= 0 ? c.u[n] : null, std: n >= 0 ? c.std[n] : null, xbox360: last(S.xbox360, "d"),
    kinect_v2: last(S.kinect_v2, "d"), true: last(S.world, "depth"),
    inlet: last(S.act.t.length ? S.act : S.world, "inlet"),
    outlet: last(S.act.t.length ? S.act : S.world, "outlet") };
  for (const k in S) { fsvc.samples[k] = S[k].t.length; fsvc.tmax[k] = last(S[k], "t"); }
  const L = fsvc.last;
  $("readout").textContent = `ref ${fmt(L.ref, 2)} · fused ${fmt(L.est, 2)} ± ${fmt(L.std == null ? null : 2 * L.std, 2)} (2σ)` +
    ` · xbox ${fmt(L.xbox360, 1)} · v2 ${fmt(L.kinect_v2, 1)} · true ${fmt(L.true, 2)} mm` +
    ` · u ${fmt(L.u, 1)} mA · tolerance ±${fmt(settings.tolerance_mm, 1)} mm`;
}

function update(m, hello) {
  if (hello) { reset(); settings = Object.assign(settings, m.settings || {}); fsvc.hellos++; }
  for (const k in (m.s || {})) append(k, m.s[k]);
  trim(m.t);
  showPermit(m.permit);
  if (m.procs) showProcs(m.procs);
  if ("estop" in m) { $("estop-flag").hidden = !m.estop; fsvc.estop = m.estop; }
  if (m.taps) showTaps(m.taps);
  showEvents(m.events);
  showActuator(m.actuator);
  $("mode").textContent = m.mode ? "mode " + m.mode : "mode: not available";
  readout();
  fsvc.updates++;
  const now = performance.now(); stamps.push(now);
  while (stamps.length && stamps[0] < now - 5000) stamps.shift();
  fsvc.rateHz = stamps.length > 1 ? 1000 * (stamps.length - 1) / (now - stamps[0]) : 0;
  $("rate").textContent = `${fmt(fsvc.rateHz, 1)} updates/s`;
  dirty = true;
}

function connect() {
  const es = new EventSource("/api/stream");
  es.addEventListener("hello", (e) => { $("conn").className = "conn up"; $("conn").textContent = "live"; update(JSON.parse(e.data), true); });
  es.onmessage = (e) => update(JSON.parse(e.data), false);
  es.onerror = () => { $("conn").className = "conn down"; $("conn").textContent = "reconnecting…"; };
}
connect();

// ---------------------------------------------------------------- actions
const tokenBox = $("token");
const fromHash = /(?:^#|&)token=([^&]+)/.exec(location.hash);
if (fromHash) { sessionStorage.setItem("fsvc_token", decodeURIComponent(fromHash[1])); history.replaceState(null, "", location.pathname); }
tokenBox.value = sessionStorage.getItem("fsvc_token") || "";
tokenBox.onchange = () => sessionStorage.setItem("fsvc_token", tokenBox.value.trim());

function confirmFirst(text) {
  return new Promise((resolve) => {
    $("confirm-text").textContent = text;
    $("confirm").hidden = false;
    const done = (v) => { $("confirm").hidden = true; resolve(v); };
    $("confirm-ok").onclick = () => done(true);
    $("confirm-cancel").onclick = () => done(false);
  });
}

function logAction(name, ok, text, detail) {
  const li = document.createElement("li");
  li.className = ok ? "" : "warn";
  li.textContent = `${new Date().toLocaleTimeString()} ${name}: ${text}`;
  if (detail) { const pre = document.createElement("pre"); pre.textContent = detail; li.appendChild(pre); }
  $("action-log").prepend(li);
}

async function act(name, body, confirmText) {
  if (confirmText && !(await confirmFirst(confirmText))) { logAction(name, true, "cancelled"); return; }
  const token = tokenBox.value.trim();
  const headers = { "Content-Type": "application/json" };
  if (token) headers["Authorization"] = "Bearer " + token;
  let rec;
  try {
    const r = await fetch("/api/action/" + name, { method: "POST", headers, body: JSON.stringify(body || {}) });
    const j = await r.json().catch(() => ({}));
    rec = { name, http: r.status, ok: !!j.ok, rc: j.rc, error: j.error || null, stdout: j.stdout || "", stderr: j.stderr || "" };
    if (r.status !== 200) logAction(name, false, `refused (${r.status}): ${j.error || r.statusText}`);
    else logAction(name, j.ok, `${j.command} → exit ${j.rc}`, (j.stdout + "\n" + j.stderr).trim().slice(-600));
  } catch (err) {
    rec = { name, http: 0, ok: false, error: String(err) };
    logAction(name, false, "not sent: " + err);
  }
  fsvc.actions.push(rec);
}

$("sp-go").onclick = () => {
  const v = parseFloat($("sp-abs").value);
  if (!Number.isFinite(v)) { logAction("setpoint", false, "enter a set-point in mm first"); return; }
  act("setpoint", { mm: v }, `Move the set-point to ${v} mm? The patient will move.`);
};
for (const b of document.querySelectorAll("button.by")) {
  b.onclick = () => {
    const by = parseFloat(b.dataset.by);
    act("setpoint", { by }, `Move the set-point by ${by > 0 ? "+" : ""}${by} mm ` +
      `(${by > 0 ? "lowers" : "raises"} the head)? The patient will move.`);
  };
}
$("hold").onclick = () => act("hold", {});
$("estop").onclick = () => act("estop", {});
$("vent").onclick = () => act("vent", {}, "Vent the bladder? The head will sink.");
$("clear").onclick = () => act("clear", {}, "Clear the e-stop? Control resumes and may move the patient.");
