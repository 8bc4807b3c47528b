// @ts-check
// Cormorant operator page: plain ES modules, no build step. Live, it reads the live WebSocket
// (/api/live) and the REST API; at /trials/{id} it replays a recorded trial (./replay.js) with the
// same views. Traces are uPlot (./plots.js), the statechart an SVG of our own (./diagram.js),
// alarms ./alarms.js, hold-to-confirm ./hold.js. The shapes it reads are the bus's
// (./types.gen.js, generated from the messages' JSON Schemas).
import { AlarmView } from "./alarms.js";
import { drawCamera } from "./camera.js";
import { Diagram } from "./diagram.js";
import { holdButton } from "./hold.js";
import { Traces } from "./plots.js";
import { Replay } from "./replay.js";
import { $, announce, api, auth, button, esc, input, n, problem, svg } from "./util.js";

/** @typedef {import("./types.gen.js").StateMsg} StateMsg */
/** @typedef {import("./types.gen.js").Event} Event */
/** @typedef {import("./types.gen.js").Meta} Meta */
/** @typedef {import("./types.gen.js").GearResult} GearResult */
/** @typedef {import("./types.gen.js").MarkerResult} MarkerResult */
/** @typedef {import("./types.gen.js").ClampStatus} ClampStatus */
/** @typedef {import("./types.gen.js").TactileResult} TactileResult */
/** @typedef {import("./types.gen.js").PressureSample} PressureSample */
/** @typedef {import("./types.gen.js").NodesStatus} NodesStatus */
/** @typedef {import("./types.gen.js").RecorderStatus} RecorderStatus */
/** @typedef {import("./types.gen.js").Health} Health */
/** @typedef {import("./types.gen.js").TrialInfo} TrialInfo */
/** @typedef {import("./types.gen.js").TrialMoment} TrialMoment */
/** @typedef {import("./types.gen.js").ChecklistResult} ChecklistResult */

const REPLAY_ID = (location.pathname.match(/^\/trials\/([^/]+)$/) || [])[1];

/**
 * What the page holds (window.cormorant, for people debugging in the console and the tests).
 * @typedef {Object} PageState
 * @property {Meta | null} meta
 * @property {string} role
 * @property {Object<string, number>} lastRx when each stream was last heard (performance.now ms)
 * @property {Array<[number, number[]]>} pressure the live pressure samples: [stamp s, forces N]
 * @property {HTMLImageElement | null} img
 * @property {{width: number} | null} imgInfo
 * @property {MarkerResult | null} marker
 * @property {GearResult | null} gear
 * @property {ClampStatus | null} clamp
 * @property {StateMsg | null} state
 * @property {{t: number, timers: Object<string, number>}} timers when the timers were heard
 * @property {WebSocket | null} ws
 * @property {boolean} wsOpen
 * @property {number} frames
 * @property {number} events
 * @property {string} profile
 * @property {boolean} ready handlers attached (a test driving the page waits for this)
 * @property {Replay | null} replay
 * @property {number} staleS
 * @property {number} offlineS
 */

/** @type {PageState} */
const S = {
  meta: null, role: "viewer", lastRx: {}, pressure: [], img: null, imgInfo: null, marker: null,
  gear: null, clamp: null, state: null, timers: { t: 0, timers: {} }, ws: null, wsOpen: false,
  frames: 0, events: 0, profile: "", ready: false, replay: null, staleS: 2, offlineS: 5,
};
Object.assign(window, { cormorant: S });

const diagram = new Diagram(svg("chart"));
const traces = new Traces($("plots"));
const alarms = new AlarmView(() => S.role === "operator");
// the views and the freshness deadlines, for the console and the tests
Object.assign(window, { cormorantView: { alarms, traces, diagram }, staleAfter });

// ---------------------------------------------------------------- live stream
function connect() {
  if (S.ws) { try { S.ws.close(); } catch (e) { /* closing anyway */ } }
  const proto = location.protocol === "https:" ? "wss://" : "ws://";
  const ws = new WebSocket(proto + location.host + "/api/live");
  S.ws = ws;
  ws.onopen = () => { S.wsOpen = true; setConn(); };
  ws.onclose = (ev) => {
    S.wsOpen = false; setConn(ev.reason);
    if (S.ws === ws) setTimeout(connect, 1500);
  };
  ws.onmessage = (ev) => { S.frames++; handle(JSON.parse(ev.data)); };
}

/** @param {string} [reason] */
function setConn(reason) {
  const c = $("conn");
  c.className = "mark " + (S.wsOpen ? "live" : "offline");
  c.textContent = S.wsOpen ? "live" : ("offline" + (reason ? ": " + reason : ""));
}

/** @param {string} name */
function rx(name) { S.lastRx[name] = performance.now(); }

/** One live frame (see cormorant.dashboard.live). In replay only alarms, health and events count. @param {any} f */
function handle(f) {
  if (f.alarms) alarms.set(f.alarms);
  if (f.health) showLive(f.health);
  if (f.recorder) showRecorder(f.recorder);
  if (REPLAY_ID) return; // the views follow the playhead, not the bus
  if (f.state) { rx("state"); setState(f.state); }
  if (f.event) {
    rx("event"); f.event.forEach((/** @type {Event} */ e) => addEvent(e));
    if (f.event.some((/** @type {Event} */ e) => e.kind === "trial")) setTimeout(loadTrials, 1500);
  }
  if (f.pressure) {
    rx("pressure");
    for (const p of /** @type {PressureSample[]} */ (f.pressure)) {
      S.pressure.push([p.stamp, [...p.forces_n]]);
      traces.push("pressure", p.stamp, [...p.forces_n]);
    }
    trim(S.pressure);
  }
  if (f.tactile) {
    rx("tactile");
    for (const t of /** @type {TactileResult[]} */ (f.tactile)) {
      const b = t.baseline_n ?? null, th = t.threshold || 0;
      traces.push("load", t.stamp, [t.total_n, b, b == null ? null : b * (1 + th), b == null ? null : b * (1 - th)]);
      (t.events || []).forEach((e) => addEvent({ kind: "tactile", name: e.type, stamp: e.t,
        reason: Object.keys(e.detail || {}).length ? JSON.stringify(e.detail) : "" }));
    }
    showTactile(f.tactile[f.tactile.length - 1]);
  }
  if (f.marker) {
    rx("marker"); S.marker = f.marker;
    traces.push("fitness", f.marker.stamp, [f.marker.fitness]);
    $("fitness").textContent = f.marker.fitness.toFixed(3) + (f.marker.detected ? " recognised" : "");
  }
  if (f.gear) { rx("gear"); S.gear = f.gear; }
  if (f.clamp) {
    rx("clamp"); S.clamp = f.clamp; showClamp(f.clamp);
    traces.push("clamp", f.clamp.stamp, [f.clamp.gap_m * 1000, f.clamp.load_n]);
  }
  if (f.nav) {
    rx("nav");
    const p = f.nav.position_m;
    traces.push("nav", f.nav.stamp, [p[0], p[1], p[2], f.nav.yaw_rad]);
  }
  if (f.thrusters) {
    rx("thrusters");
    const c = f.thrusters;
    traces.push("thrusters", c.stamp, [c.surge_mps, c.sway_mps, c.heave_mps, c.yaw_radps]);
  }
  if (f.nodes) { rx("nodes"); showProcesses(f.nodes); }
  if (f.envelope) { rx("envelope"); showEnvelope(f.envelope); }
  if (f.image) {
    rx("image");
    const im = new Image();
    im.onload = () => { S.img = im; S.imgInfo = f.image; camera(); };
    im.src = "data:image/jpeg;base64," + f.image.jpeg_b64;
  }
}

/** Keep the last two minutes of pressure. @param {Array<[number, number[]]>} arr */
function trim(arr) {
  if (!arr.length) return;
  const t0 = arr[arr.length - 1][0] - 120;
  let i = 0;
  while (i < arr.length && arr[i][0] < t0) i++;
  if (i) arr.splice(0, i);
}

// ---------------------------------------------------------------- state, chart, events
/** @param {StateMsg | {active: string[], leaf: string, profile?: string, trial_id?: string | null, timers_s?: Object<string, number>, last_event?: string | null}} st */
function setState(st) {
  const before = S.state ? S.state.leaf : null;
  S.state = /** @type {StateMsg} */ (st);
  if (st.profile && applyProfile(st.profile) && S.meta) loadChart();
  $("leaf").textContent = st.leaf;
  $("active").textContent = st.active.join(" › ");
  $("trial").textContent = st.trial_id ? "trial " + st.trial_id : "";
  S.timers = { t: performance.now(), timers: st.timers_s || {} };
  diagram.setActive(st.active);
  $("next").innerHTML = diagram.nextHtml();
  if (before !== null && before !== st.leaf) {
    announce(`State ${st.leaf}` + (st.last_event ? `, after ${st.last_event}` : "") + `; was ${before}`);
  }
}

/** Show what belongs to the profile being run (the service's state wins over the configuration). @param {string} profile */
function applyProfile(profile) {
  if (S.profile === profile) return false;
  S.profile = profile;
  $("profile").textContent = profile;
  document.querySelectorAll("[data-profile]").forEach((e) => {
    const el = /** @type {HTMLElement} */ (e);
    el.style.display = el.dataset.profile === profile ? "" : "none";
  });
  return true;
}

/** @param {Partial<Event> & {t?: number}} e */
function addEvent(e) {
  S.events++;
  $("nevents").textContent = String(S.events);
  if (e.kind === "transition" && e.source && e.target) {
    diagram.setActive(diagram.active, { source: e.source, target: e.target, event: e.name || "" });
    $("lasttr").textContent = `last transition: ${e.source} → ${e.target} on ${e.name}` + (e.reason ? ` (${e.reason})` : "");
  }
  const li = document.createElement("li");
  li.className = e.kind || "";
  li.dataset.name = e.name || "";
  if (e.t != null) li.dataset.t = String(e.t);
  const when = e.stamp ? new Date(e.stamp * 1000).toLocaleTimeString([], { hour12: false }) : "";
  const move = e.source || e.target ? ` ${esc(e.source || "")} → <b>${esc(e.target || "")}</b>` : "";
  li.innerHTML = `<span class="k">${when} ${esc(e.kind)}</span><b>${esc(e.name)}</b>${move}` +
    (e.reason ? ` — ${esc(e.reason)}` : "");
  const ol = $("events");
  ol.insertBefore(li, ol.firstChild);
  while (ol.children.length > 400) ol.removeChild(/** @type {Node} */ (ol.lastChild));
}

function showTimers() {
  const t = S.timers, gone = (performance.now() - t.t) / 1000;
  $("timers").innerHTML = Object.entries(t.timers).map(([name, left]) =>
    `<li>⏱ ${esc(name)} ${Math.max(0, left - gone).toFixed(1)} s</li>`).join("");
}

// ---------------------------------------------------------------- camera, envelope, clamp
function camera() {
  const live = !REPLAY_ID;
  drawCamera(/** @type {HTMLCanvasElement} */ ($("cam")), {
    img: S.img,
    fullWidth: S.imgInfo ? S.imgInfo.width : 0,
    marker: live && !fresh("marker") ? null : S.marker,
    gear: live && !fresh("gear") ? null : S.gear,
    camera: S.meta ? S.meta.camera : null,
    caption: REPLAY_ID && S.replay ? $("rtime").textContent?.split(" of ")[0] : undefined,
  });
}

/** @param {string} name */
function staleAfter(name) { return ((S.meta && S.meta.stale_after_s) || {})[name] ?? S.staleS; }
/** @param {string} name */
function fresh(name) { const t = S.lastRx[name]; return !!t && performance.now() - t < 1000 * staleAfter(name); }
Object.assign(window, { staleAfter });

/** @param {any} e */
function showEnvelope(e) {
  const go = $("go");
  go.textContent = e.go ? "GO" : "NO-GO";
  go.className = "go " + (e.go ? "ok" : "nogo");
  $("why").textContent = e.why || "";
  const tb = /** @type {HTMLElement} */ (document.querySelector("#env tbody"));
  tb.innerHTML = (e.rows || []).map((/** @type {any} */ r) => {
    const v = typeof r.value === "number" ? fmt(r.value, r.unit) : String(r.value);
    const lim = r.limit != null ? "< " + fmt(r.limit, r.unit) : r.min != null ? "≥ " + r.min : "";
    const ok = r.ok === true ? "ok" : r.ok === false ? "bad" : "";
    return `<tr><td>${esc(r.name)}</td><td class="num ${ok}">${v}</td><td class="num">${lim}</td>` +
      `<td class="${ok}">${r.ok === true ? "✓" : r.ok === false ? "✗" : ""}</td></tr>`;
  }).join("");
}

/** @param {number} v @param {string} unit */
function fmt(v, unit) {
  if (unit === "m") return (v * 1000).toFixed(1) + " mm";
  if (unit === "deg") return v.toFixed(1) + "°";
  return v.toFixed(3);
}

/** @param {ClampStatus} c */
function showClamp(c) {
  $("clampstat").textContent = `gap ${(c.gap_m * 1000).toFixed(1)} mm` +
    (c.target_gap_m != null ? ` → ${(c.target_gap_m * 1000).toFixed(1)} mm` : "") +
    `, load ${(c.load_n ?? 0).toFixed(1)} N${c.moving ? ", moving" : ""}` +
    `${c.limit_open ? ", open limit" : ""}${c.limit_closed ? ", closed limit" : ""}` +
    (c.fault ? `, FAULT ${c.fault}` : "");
}

/** @param {TactileResult} t */
function showTactile(t) {
  $("tactile").textContent = `tactile ${t.state}, total ${t.total_n.toFixed(1)} N, ` +
    `B ${t.baseline_n == null ? "–" : t.baseline_n.toFixed(1)} N, ` +
    `η ${(t.eta || 0).toFixed(3)}, θ ${(t.threshold || 0).toFixed(3)}`;
}

/** @param {any} l */
function showLease(l) {
  if (!l) return;
  $("lease").textContent = l.holder ? `lease: ${l.holder} (${Math.round(l.expires_in_s)} s)` : "lease: free";
}

/** @param {RecorderStatus} r */
function showRecorder(r) {
  const el = $("rec");
  const gib = (r.free_bytes / 1024 ** 3).toFixed(1);
  const on = !!r.trial_id && r.writing !== false;
  el.className = "mark " + (r.disk_low || r.writing === false ? "offline" : on ? "live" : "never");
  el.textContent = (on ? "● REC " + r.trial_id : r.writing === false ? "rec stopped" : "rec idle") + ` · ${gib} GiB free`;
}

// ---------------------------------------------------------------- processes, health, latency
/** @param {NodesStatus} st */
function showProcesses(st) {
  const tb = /** @type {HTMLElement} */ (document.querySelector("#processes tbody"));
  tb.innerHTML = (st.nodes || []).map((p) => {
    const cls = ["failed", "backoff", "stopped"].includes(p.state) ? "bad" : p.restarts ? "warn" : "";
    const st2 = p.state === "backoff" ? "restarting" : p.state;
    return `<tr class="${cls}" data-node="${esc(p.name)}"><td>${esc(p.name)}</td><td>${esc(st2)}</td>` +
      `<td class="num">${p.pid ?? "–"}</td><td class="num">${p.restarts || 0}</td>` +
      `<td>${esc(p.last_exit || "")}</td></tr>`;
  }).join("");
  $("procage").textContent = `supervisor pid ${st.supervisor_pid}`;
}

/** The live health frame: stream ages, the lease, the latencies. @param {any} h */
function showLive(h) {
  showLease(h.lease);
  const lat = h.latency || {};
  const svc = lat.service, d = svc ? svc.decisions : null;
  const rows = [
    `<tr><td>bus round trip</td><td class="num">${n(lat.bus_rtt_ms, 2)} ms` +
      ` (p50 ${n(lat.bus_rtt_p50_ms, 2)}, p99 ${n(lat.bus_rtt_p99_ms, 2)}; ${lat.probes || 0} queries` +
      `${lat.unanswered ? `, ${lat.unanswered} unanswered` : ""})</td></tr>`,
    `<tr><td>service decision</td><td class="num">${d ? `p50 ${n(d.p50_ms, 3)} ms, p99 ${n(d.p99_ms, 3)} ms, max ${n(d.max_ms, 3)} ms over ${d.count}` : "–"}</td></tr>`,
  ];
  for (const [name, s] of Object.entries(h.streams || {})) {
    const st = /** @type {any} */ (s);
    if (st.status === "never") continue;
    const cls = st.status === "live" ? "ok" : st.status === "stale" ? "warn" : "bad";
    rows.push(`<tr><td>${esc(name)} age</td><td class="num ${cls}">${n(st.age_s, 2)} s (stale after ${n(st.stale_after_s, 1)} s)</td></tr>`);
  }
  /** @type {HTMLElement} */ ($("latency").querySelector("tbody")).innerHTML = rows.join("");
}

async function loadHealth() {
  const r = await api("/api/health");
  if (!r.ok) return;
  /** @type {Health} */
  const h = r.data, rows = [];
  const cls = (/** @type {string} */ st) => (["alive", "live"].includes(st) ? "ok" : ["unknown", "never"].includes(st) ? "" : "bad");
  for (const [d, v] of Object.entries(h.drivers)) {
    const why = v.token === null ? " (no liveliness token)" : "";
    rows.push(`<tr><td>driver ${esc(d)}</td><td class="${cls(v.status)}">${v.status}${why}</td></tr>`);
  }
  for (const [name, v] of Object.entries(h.nodes)) rows.push(`<tr><td>node ${esc(name)}</td><td class="${v.alive ? "ok" : ""}">${v.alive ? "alive" : "absent"}</td></tr>`);
  const rej = Object.values(h.bus.rejections).reduce((a, b) => a + b.count, 0);
  rows.push(`<tr><td>bus</td><td>${h.bus.peers.length} peers, ${h.bus.routers.length} routers, ${rej} rejected messages</td></tr>`);
  const rs = h.recorder.status;
  rows.push(`<tr><td>recorder</td><td>${h.recorder.alive ? "alive" : "absent"}, ${h.recorder.trials ?? "?"} trials` +
    (rs ? `, ${(rs.free_bytes / 1024 ** 3).toFixed(1)} GiB free${rs.disk_low ? " (nearly full)" : ""}` : "") + "</td></tr>");
  /** @type {HTMLElement} */ ($("health").querySelector("tbody")).innerHTML = rows.join("");
  if (h.processes && !REPLAY_ID) showProcesses({ stamp: 0, supervisor_pid: h.processes.supervisor_pid, nodes: h.processes.nodes });
  showLease(h.lease);
}

// ---------------------------------------------------------------- staleness marks
function marks() {
  const now = performance.now();
  document.querySelectorAll(".mark[data-stream]").forEach((e) => {
    const m = /** @type {HTMLElement} */ (e);
    const stream = m.dataset.stream || "";
    if (REPLAY_ID) { m.className = "mark never"; m.textContent = stream + ": recorded"; return; }
    const t = S.lastRx[stream];
    let st = "never", txt = stream + ": no data";
    if (t) {
      const age = (now - t) / 1000, stale = staleAfter(stream);
      st = age >= Math.max(S.offlineS, stale) ? "offline" : age >= stale ? "stale" : "live";
      txt = stream + (st === "live" ? "" : ` ${st} ${age.toFixed(age < 10 ? 1 : 0)} s`);
    }
    m.className = "mark " + st; m.textContent = txt;
  });
}

// ---------------------------------------------------------------- commands
/** @param {string} cmd */
async function command(cmd) {
  let r;
  if (["open", "close", "stop"].includes(cmd)) {
    /** @type {{action: string, target_gap_m?: number}} */
    const body = { action: cmd };
    const gap = input("gap").value;
    if (cmd === "close" && gap !== "") body.target_gap_m = Number(gap);
    r = await api("/api/clamp", { method: "POST", body });
  } else {
    r = await api("/api/" + cmd, { method: "POST" });
  }
  const out = $("cmdresult");
  const why = r.ok ? (r.data && r.data.reason) || "" : problem(r);
  out.textContent = r.ok ? `${cmd}: accepted${why ? " — " + why : ""} (state ${r.data.state})`
    : `${cmd}: ${r.status} ${why}`;
  out.className = r.ok ? "" : "bad";
  return r;
}
Object.assign(window, { cormorantCommand: command });

/** @param {string} role */
function setRole(role) {
  S.role = role;
  $("role").textContent = role;
  const canCommand = role === "operator" && !!S.meta && S.meta.control;
  document.querySelectorAll("button.hold, #takelease, #estop").forEach((b) => { /** @type {HTMLButtonElement} */ (b).disabled = !canCommand; });
  $("estop").title = canCommand ? "emergency stop (any operator, any time)" : "sign in as an operator to stop";
  alarms.render();
  if (S.replay) S.replay.showBookmarks();
}

async function login() {
  auth.token = input("token").value.trim() || auth.token;
  auth.name = input("opname").value.trim() || "operator";
  sessionStorage.setItem("cormorant.name", auth.name);
  if (!auth.token) return;
  const r = await api("/api/login", { method: "POST", body: { token: auth.token } });
  if (!r.ok) { $("cmdresult").textContent = "sign in: " + problem(r); auth.token = ""; setRole("viewer"); return; }
  sessionStorage.setItem("cormorant.token", auth.token);
  input("token").value = "";
  await loadMeta();
  setRole(r.data.role);
  connect(); loadTrials(); loadChart(); loadAlarms();
  if (REPLAY_ID && !S.replay) startReplay();
}

// ---------------------------------------------------------------- checklist
async function runChecklist() {
  const body = { planned_trials: Number(input("cktrials").value) || undefined, clamp: input("ckclamp").checked };
  const r = await api("/api/checklist", { method: "POST", body });
  if (!r.ok) { $("ckstate").textContent = problem(r); return; }
  showChecklist(r.data);
  const poll = setInterval(async () => {
    const g = await api("/api/checklist");
    if (!g.ok) return;
    showChecklist(g.data);
    if (!g.data.running) {
      clearInterval(poll);
      announce(g.data.ok ? "checklist passed" : "checklist failed");
    }
  }, 1000);
}

/** @param {ChecklistResult} c */
function showChecklist(c) {
  $("ckstate").textContent = c.running ? "running…" : c.ok ? "passed" : "FAILED";
  $("ckstate").className = "small " + (c.running ? "muted" : c.ok ? "ok" : "bad");
  $("checks").innerHTML = (c.checks || []).map((k) => {
    const mark = k.ok === true ? "✓" : k.ok === false ? "✗" : "–";
    const cls = k.ok === true ? "ok" : k.ok === false ? "bad" : "muted";
    return `<li data-check="${esc(k.name)}"><span class="${cls}">${mark} ${esc(k.name)}</span> ${esc(k.detail)}</li>`;
  }).join("");
}

// ---------------------------------------------------------------- trials, chart, alarms
async function loadTrials() {
  const r = await api("/api/trials");
  if (!r.ok) return;
  const tb = /** @type {HTMLElement} */ (document.querySelector("#trials tbody"));
  tb.innerHTML = /** @type {TrialInfo[]} */ (r.data).map((t) => {
    const id = t.id, tm = t.timings || {};
    const num = (/** @type {unknown} */ v) => (v == null ? "–" : Number(v).toFixed(1));
    const marks = (t.bookmarks || []).length;
    return `<tr data-trial="${esc(id)}"><td>${esc(id)}<div class="small muted">${esc(t.scenario || "")}</div></td>` +
      `<td>${esc(t.outcome || "")}</td><td class="num">${num(tm.clamp_time_s)}</td><td class="num">${num(tm.release_time_s)}</td>` +
      `<td class="num">${marks || ""}${t.selftest ? (t.selftest.ok ? " ✓ checklist" : " ✗ checklist") : ""}</td>` +
      `<td><a href="/trials/${encodeURIComponent(id)}">replay</a> · ` +
      `<a href="/api/trials/${encodeURIComponent(id)}/log" download>MCAP</a></td></tr>`;
  }).join("");
}

async function loadChart() {
  const prof = S.state && S.state.profile ? S.state.profile : S.meta && S.meta.profile;
  const r = await api("/api/chart" + (prof ? "?profile=" + prof : ""));
  if (r.ok && r.data) {
    diagram.setChart(r.data);
    if (S.state) diagram.setActive(S.state.active);
    $("next").innerHTML = diagram.nextHtml();
  }
}

async function loadAlarms() {
  const r = await api("/api/alarms");
  if (r.ok) alarms.set(r.data);
}

// ---------------------------------------------------------------- replay
/** @param {TrialMoment} m */
function showMoment(m) {
  if (m.state) setState({ ...m.state, profile: S.profile || undefined });
  const tl = S.replay ? S.replay.tl : null;
  if (tl) { // the last transition taken before the playhead
    const last = tl.events.filter((e) => e.kind === "transition" && e.t <= m.t && e.source && e.target).pop();
    diagram.setActive(diagram.active, last ? { source: last.source || "", target: last.target || "", event: last.name } : null);
    $("lasttr").textContent = last ? `last transition: ${last.source} → ${last.target} on ${last.name}` : "";
  }
  S.gear = m.gear || null;
  S.marker = m.marker || null;
  if (m.clamp) showClamp(m.clamp);
  if (m.tactile) showTactile(m.tactile);
  if (m.marker) $("fitness").textContent = m.marker.fitness.toFixed(3) + (m.marker.detected ? " recognised" : "");
  if (m.envelope) showEnvelope(m.envelope);
  if (m.image) {
    const im = new Image(), info = m.image;
    im.onload = () => { S.img = im; S.imgInfo = info; camera(); };
    im.src = "data:image/jpeg;base64," + m.image.jpeg_b64;
  } else {
    S.img = null; camera();
  }
  // events up to the playhead, the newest one marked
  const items = [...document.querySelectorAll("#events li")];
  let marked = false;
  for (const li of items) {
    const e = /** @type {HTMLElement} */ (li);
    const t = Number(e.dataset.t);
    e.classList.toggle("future", t > m.t);
    const now = !marked && t <= m.t;
    e.classList.toggle("now", now);
    if (now) marked = true;
  }
}

async function startReplay() {
  const id = decodeURIComponent(REPLAY_ID || "");
  document.body.classList.add("replay");
  $("mode").hidden = false;
  $("replaybar").hidden = false;
  document.title = `Replay ${id} — Cormorant dashboard`;
  // health, latency and alarms stay the live station's: said so, not shown as the trial's
  $("healthnow").textContent = "live: the station now, not the recorded trial";
  alarms.baseTitle = document.title;
  const rp = new Replay(id, {
    onTimeline: (tl) => {
      if (tl.profile) applyProfile(tl.profile);
      traces.setRecorded(tl.traces);
      $("events").innerHTML = "";
      S.events = 0;
      tl.events.forEach((e) => addEvent(e));
      loadChart();
    },
    onSeek: (t) => { traces.playhead = t; traces.redraw(); },
    onMoment: showMoment,
    canEdit: () => S.role === "operator",
  });
  S.replay = rp;
  if (!(await rp.load())) return;
  // the replay's 3D view is this viewer's own (its session's scene)
  showScene(`/viser-replay/${encodeURIComponent(rp.session)}/`);
}

// ---------------------------------------------------------------- start
async function loadMeta() {
  const m = await api("/api/meta"); // 401 until signed in when viewing needs a token
  if (m.ok) {
    S.meta = m.data;
    $("dock").textContent = m.data.dock;
    applyProfile(m.data.profile);
  } else if (!S.meta) {
    S.meta = /** @type {Meta} */ (/** @type {unknown} */ ({ stale_s: 2, offline_s: 5, control: false, stale_after_s: {} }));
  }
  const meta = /** @type {Meta} */ (S.meta);
  S.staleS = meta.stale_s; S.offlineS = meta.offline_s;
}

/** @param {string} src */
function showScene(src) {
  const w = $("scenewrap"), b = button("showscene");
  b.dataset.src = src;
  if (w.firstChild) w.innerHTML = `<iframe src="${src}" title="3D scene"></iframe>`;
}

function themeButton() {
  const b = button("theme");
  const show = () => { b.textContent = document.documentElement.dataset.theme === "light" ? "dark theme" : "light theme"; };
  show();
  b.addEventListener("click", () => {
    const t = document.documentElement.dataset.theme === "light" ? "dark" : "light";
    document.documentElement.dataset.theme = t;
    localStorage.setItem("cormorant.theme", t);
    show();
    traces.restyle();
  });
}

async function main() {
  await loadMeta();
  input("opname").value = auth.name;
  themeButton();
  document.querySelectorAll("button.hold[data-cmd]").forEach((b) => {
    const btn = /** @type {HTMLButtonElement} */ (b);
    holdButton(btn, () => command(btn.dataset.cmd || ""));
  });
  holdButton(button("ckrun"), runChecklist);
  button("estop").addEventListener("click", () => command("estop"));
  button("login").addEventListener("click", login);
  input("token").addEventListener("keydown", (e) => { if (e.key === "Enter") login(); });
  button("refresh").addEventListener("click", loadTrials);
  button("takelease").addEventListener("click", async () => {
    const r = await api("/api/lease", { method: "POST", body: { force: false } });
    $("cmdresult").textContent = r.ok ? "lease taken" : "lease: " + problem(r);
  });
  const win = /** @type {HTMLSelectElement} */ ($("window"));
  win.addEventListener("change", () => { traces.windowS = Number(win.value); traces.redraw(); });
  const pause = button("pause");
  traces.onPause = (p) => { pause.textContent = p ? "resume" : "pause"; pause.setAttribute("aria-pressed", String(p)); };
  pause.addEventListener("click", () => { if (traces.paused) traces.unzoom(); else traces.setPaused(true); });
  button("showscene").addEventListener("click", () => {
    const w = $("scenewrap"), b = button("showscene");
    if (w.firstChild) { w.innerHTML = ""; b.textContent = "show"; b.setAttribute("aria-expanded", "false"); return; }
    w.innerHTML = `<iframe src="${b.dataset.src || "/viser/"}" title="3D scene"></iframe>`;
    b.textContent = "hide"; b.setAttribute("aria-expanded", "true");
  });
  new ResizeObserver(() => diagram.draw()).observe($("p-chart"));
  setRole("viewer");
  if (auth.token) {
    const r = await api("/api/whoami");
    if (r.ok) setRole(r.data.role);
  }
  connect();
  loadTrials(); loadHealth(); loadChart(); loadAlarms();
  if (REPLAY_ID) await startReplay();
  setInterval(loadHealth, 2000);
  setInterval(loadTrials, 10000);
  setInterval(marks, 500);
  setInterval(showTimers, 200);
  setInterval(() => { if (!REPLAY_ID) { traces.redraw(); camera(); } }, 100);
  S.ready = true;
}
main();
