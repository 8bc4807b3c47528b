// Cormorant operator page: plain JS, no build step. Reads the live WebSocket (/api/live) and the
// REST API; draws traces and overlays on canvases and the statechart as SVG.
"use strict";

const WINDOW_S = 30;          // pressure / fitness trace window, seconds
const GAP_S = 0.5;            // samples further apart than this are not joined by a line
const COLORS = ["#4aa3ff", "#f0a030", "#3cb371", "#d05ce3"];
const S = {
  meta: null, token: sessionStorage.getItem("cormorant.token") || "",
  name: sessionStorage.getItem("cormorant.name") || "operator", role: "viewer",
  lastRx: {}, pressure: [], tactile: [], fitness: [], img: null, imgInfo: null,
  marker: null, gear: null, clamp: null, envelope: null, state: null, chart: null,
  seenStates: new Map(), ws: null, wsOpen: false, frames: 0, events: 0,
};
window.cormorant = S;  // for people debugging in the console (and the browser test)

const $ = (id) => document.getElementById(id);

function headers(json) {
  const h = {};
  if (S.token) h["Authorization"] = "Bearer " + S.token;
  if (S.name) h["X-Operator"] = S.name;
  if (json) h["Content-Type"] = "application/json";
  return h;
}

async function api(path, opts = {}) {
  const r = await fetch(path, {
    method: opts.method || "GET", headers: headers(opts.body !== undefined),
    body: opts.body !== undefined ? JSON.stringify(opts.body) : undefined,
    credentials: "same-origin",
  });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  return { ok: r.ok, status: r.status, data };
}

// Errors come as RFC 9457 problem documents (application/problem+json): `detail` is written for
// the operator, `title` says the kind when there is no detail, `type` tells kinds apart.
function problem(r) {
  const p = r.data || {};
  return p.detail || p.title || String(r.status);
}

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

function setConn(reason) {
  const c = $("conn");
  c.className = "mark " + (S.wsOpen ? "live" : "offline");
  c.textContent = S.wsOpen ? "live" : ("offline" + (reason ? ": " + reason : ""));
}

function rx(name) { S.lastRx[name] = performance.now(); }

function handle(f) {
  if (f.state) { rx("state"); setState(f.state); }
  if (f.event) {
    rx("event"); f.event.forEach(addEvent);
    if (f.event.some((e) => e.kind === "trial")) setTimeout(loadTrials, 1500);  // index updated
  }
  // operator commands as received (f.operator) are in the record; the log shows the service's
  // own Event for each, which carries its decision
  if (f.operator) S.operatorCmds = (S.operatorCmds || 0) + f.operator.length;
  if (f.pressure) {
    rx("pressure");
    for (const p of f.pressure) S.pressure.push([p.stamp, p.forces_n]);
    trim(S.pressure);
  }
  if (f.tactile) {
    rx("tactile");
    for (const t of f.tactile) {
      S.tactile.push([t.stamp, t.total_n, t.baseline_n, t.threshold, t.state]);
      (t.events || []).forEach((e) => addEvent({ kind: "tactile", name: e.type, stamp: e.t,
        reason: Object.keys(e.detail || {}).length ? JSON.stringify(e.detail) : "" }));
    }
    trim(S.tactile);
    const last = f.tactile[f.tactile.length - 1];
    $("tactile").textContent = `${last.state}, total ${last.total_n.toFixed(1)} N, ` +
      `B ${last.baseline_n == null ? "–" : last.baseline_n.toFixed(1)} N, ` +
      `eta ${last.eta.toFixed(3)}, theta ${last.threshold.toFixed(3)}`;
  }
  if (f.marker) {
    rx("marker"); S.marker = f.marker;
    S.fitness.push([f.marker.stamp, f.marker.fitness]); trim(S.fitness);
    $("fitness").textContent = f.marker.fitness.toFixed(3) + (f.marker.detected ? " recognised" : "");
  }
  if (f.gear) { rx("gear"); S.gear = f.gear; }
  if (f.clamp) { rx("clamp"); S.clamp = f.clamp; showClamp(); }
  if (f.nav) rx("nav");
  if (f.nodes) { rx("nodes"); showProcesses(f.nodes); }
  if (f.envelope) { rx("envelope"); S.envelope = f.envelope; showEnvelope(); }
  if (f.image) {
    rx("image");
    const im = new Image();
    im.onload = () => { S.img = im; S.imgInfo = f.image; drawCamera(); };
    im.src = "data:image/jpeg;base64," + f.image.jpeg_b64;
  }
  if (f.health) showLease(f.health.lease);
}

function trim(arr) {
  if (!arr.length) return;
  const t0 = arr[arr.length - 1][0] - WINDOW_S;
  let i = 0;
  while (i < arr.length && arr[i][0] < t0) i++;
  if (i) arr.splice(0, i);
}

// ---------------------------------------------------------------- state, chart, events
function setState(st) {
  S.state = st;
  if (applyProfile(st.profile) && S.meta) { S.chart = null; loadChart(); }
  $("leaf").textContent = st.leaf;
  $("active").textContent = st.active.join(" › ");
  $("trial").textContent = st.trial_id ? "trial " + st.trial_id : "";
  let grew = false;
  st.active.forEach((name, i) => {
    if (!S.seenStates.has(name)) { S.seenStates.set(name, i ? st.active[i - 1] : null); grew = true; }
  });
  if (!S.chart && grew) drawChart(fallbackChart());
  lightChart();
}

// show what belongs to the profile being run (the service's state wins over the configuration)
function applyProfile(profile) {
  if (S.profile === profile) return false;
  S.profile = profile;
  $("profile").textContent = profile;
  document.querySelectorAll("[data-profile]").forEach((e) => {
    e.style.display = e.dataset.profile === profile ? "" : "none";
  });
  return true;
}

function addEvent(e) {
  S.events++;
  const li = document.createElement("li");
  li.className = e.kind || "";
  li.dataset.kind = e.kind || "";
  li.dataset.name = e.name || "";
  const t = e.stamp != null ? clock(e.stamp) : "";
  $("nevents").textContent = String(S.events);
  const move = e.target ? ` ${esc(e.source || "")} → <b>${esc(e.target)}</b>`
    : e.source ? ` <span class="muted">in ${esc(e.source)}</span>` : "";
  li.innerHTML = `<span class="k">${t} ${esc(e.kind || "")}</span>${esc(e.name || "")}${move}` +
    (e.reason ? ` <span class="muted">— ${esc(e.reason)}</span>` : "");
  const ol = $("events");
  ol.insertBefore(li, ol.firstChild);
  while (ol.children.length > 300) ol.removeChild(ol.lastChild);
}

// stamps are seconds: wall time (UTC) when they look like epoch seconds, else seconds as they are
function clock(stamp) {
  const v = Number(stamp);
  if (v > 1e9) return new Date(v * 1000).toISOString().slice(11, 23);
  return v.toFixed(2) + " s";
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

// Normalise whatever describe() returns into {states: [{name, parent}], transitions: [{source, target, event}]}
function normaliseChart(d) {
  const out = { states: [], transitions: [] };
  let states = d.states || [];
  if (!Array.isArray(states)) states = Object.entries(states).map(([k, v]) => ({ name: k, ...v }));
  for (const s of states) {
    out.states.push({ name: s.name || s.id, parent: s.parent || null });
    for (const c of s.children || []) {
      const cn = typeof c === "string" ? c : c.name;
      if (!states.some((x) => (x.name || x.id) === cn)) out.states.push({ name: cn, parent: s.name || s.id });
    }
  }
  for (const t of d.transitions || []) {
    out.transitions.push({ source: t.source || t.from, target: t.target || t.to, event: t.event || "",
      guard: t.guard || "" });
  }
  return out;
}

function fallbackChart() {
  return { states: [...S.seenStates.entries()].map(([name, parent]) => ({ name, parent })),
    transitions: [] };
}

function drawChart(ch) {
  const svg = $("chart");
  const W = svg.clientWidth || 520;
  const kids = new Map();
  ch.states.forEach((s) => { const p = s.parent || ""; if (!kids.has(p)) kids.set(p, []); kids.get(p).push(s.name); });
  // roots: children of "" ; a single root container is unwrapped (its children become columns)
  let roots = kids.get("") || [];
  let prefix = [];
  while (roots.length === 1 && (kids.get(roots[0]) || []).length) { prefix.push(roots[0]); roots = kids.get(roots[0]); }
  const cols = Math.min(Math.max(roots.length, 1), 4);
  const colW = (W - 10) / cols;
  const boxes = {};
  let html = '<defs><marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="6" ' +
    'markerHeight="6" orient="auto"><path d="M0,0L10,5L0,10z" fill="#50606f"/></marker></defs>';
  let y0 = 4, rowH = 0, maxY = 0;
  prefix.forEach((p, i) => { boxes[p] = { x: 2, y: 2, w: W - 4, h: 0 }; });
  roots.forEach((r, i) => {
    const col = i % cols;
    if (col === 0 && i) { y0 += rowH + 14; rowH = 0; }
    const ch2 = flatKids(kids, r);
    const h = 26 + ch2.length * 22;
    const x = 5 + col * colW;
    boxes[r] = { x, y: y0, w: colW - 10, h };
    html += `<rect class="st" data-state="${esc(r)}" x="${x}" y="${y0}" width="${colW - 10}" height="${h}" rx="6"/>` +
      `<text x="${x + 6}" y="${y0 + 15}">${esc(r)}</text>`;
    ch2.forEach(([c, depth], j) => {
      const cy = y0 + 22 + j * 22;
      const cx = x + 6 + depth * 8;
      boxes[c] = { x: cx, y: cy, w: colW - 22 - depth * 8, h: 18 };
      html += `<rect class="st" data-state="${esc(c)}" x="${cx}" y="${cy}" width="${colW - 22 - depth * 8}" height="18" rx="4"/>` +
        `<text x="${cx + 5}" y="${cy + 13}">${esc(c)}</text>`;
    });
    rowH = Math.max(rowH, h);
    maxY = Math.max(maxY, y0 + h);
  });
  svg.setAttribute("height", String(maxY + 8));
  svg.innerHTML = html;
  S.chartBoxes = boxes;
  lightChart();
}

function flatKids(kids, name, depth = 0, out = []) {
  for (const c of kids.get(name) || []) { out.push([c, depth]); flatKids(kids, c, depth + 1, out); }
  return out;
}

function lightChart() {
  if (!S.state) return;
  const on = new Set(S.state.active);
  if (S.chart) {  // the transitions the active configuration can take, innermost first
    const order = S.state.active.slice().reverse();
    const next = S.chart.transitions.filter((t) => on.has(t.source) && t.target)
      .sort((a, b) => order.indexOf(a.source) - order.indexOf(b.source));
    $("next").innerHTML = next.slice(0, 12).map((t) => `<li><b>${esc(t.event || "(auto)")}</b>` +
      `${t.guard ? ` [${esc(t.guard)}]` : ""} → ${esc(t.target)} <span class="muted">(${esc(t.source)})</span></li>`).join("");
  }
  document.querySelectorAll("#chart rect.st").forEach((r) => {
    const n = r.getAttribute("data-state");
    r.classList.toggle("on", on.has(n));
    r.classList.toggle("leafon", n === S.state.leaf);
  });
}

// ---------------------------------------------------------------- camera
function drawCamera() {
  const cv = $("cam"), g = cv.getContext("2d");
  if (!S.img) {
    g.fillStyle = "#000"; g.fillRect(0, 0, cv.width, cv.height);
    g.fillStyle = "#8595a6"; g.font = "14px sans-serif"; g.fillText("no image yet", 12, 24);
    return;
  }
  if (cv.width !== S.img.width || cv.height !== S.img.height) { cv.width = S.img.width; cv.height = S.img.height; }
  g.drawImage(S.img, 0, 0);
  const full = S.imgInfo ? S.imgInfo.width : cv.width;
  const k = cv.width / full;          // image pixels -> canvas pixels
  const m = S.marker;
  if (m && m.projected_left_px && m.projected_left_px.length && fresh("marker")) {
    g.lineWidth = 2;
    g.strokeStyle = m.detected ? "#3cff8a" : "#ff6a5a";
    for (const [u, v, r] of m.projected_left_px) {
      g.beginPath(); g.arc(u * k, v * k, Math.max(2, r * k), 0, 2 * Math.PI); g.stroke();
    }
    g.fillStyle = g.strokeStyle; g.font = "12px sans-serif";
    g.fillText(`RM-GA ${m.fitness.toFixed(2)}`, 6, 16);
  }
  const gr = S.gear, cam = S.meta && S.meta.camera;
  if (gr && gr.detected && gr.center_m && gr.direction && cam && fresh("gear")) {
    const kc = cv.width / cam.width;
    const R = cam.raw_R_rect || [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    const proj = (q) => {
      const p = [0, 1, 2].map((i) => R[i][0] * q[0] + R[i][1] * q[1] + R[i][2] * q[2]);
      return [(cam.fx * p[0] / p[2] + cam.cx) * kc, (cam.fy * p[1] / p[2] + cam.cy) * kc];
    };
    const c = gr.center_m, d = norm(gr.direction);
    let a = norm(cross(d, c)); if (!a) a = [1, 0, 0];
    const s = (gr.spacing_m || 0) / 2, L = 0.15;
    g.strokeStyle = gr.feasible === false ? "#ff6a5a" : "#ffc400"; g.lineWidth = 3;
    for (const side of [-1, 1]) {
      const m0 = add(c, mul(a, side * s));
      const p0 = proj(add(m0, mul(d, -L))), p1 = proj(add(m0, mul(d, L)));
      g.beginPath(); g.moveTo(p0[0], p0[1]); g.lineTo(p1[0], p1[1]); g.stroke();
    }
    const pc = proj(c);
    g.beginPath(); g.arc(pc[0], pc[1], 4, 0, 2 * Math.PI); g.fillStyle = g.strokeStyle; g.fill();
    g.font = "12px sans-serif";
    g.fillText(`gear ${gr.points} pts, rmse ${gr.fit_rmse_m != null ? (gr.fit_rmse_m * 1000).toFixed(1) + " mm" : "–"}`, 6, cv.height - 8);
  }
}
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
function norm(a) { const n = Math.hypot(a[0], a[1], a[2]); return n > 1e-9 ? mul(a, 1 / n) : null; }
function staleAfter(name) { return (S.meta.stale_after_s || {})[name] ?? S.staleS; }  // seconds
function fresh(name) { const t = S.lastRx[name]; return t && performance.now() - t < 1000 * staleAfter(name); }

// ---------------------------------------------------------------- traces
function axes(g, W, H, ymin, ymax, label) {
  g.fillStyle = "#0b1118"; g.fillRect(0, 0, W, H);
  g.strokeStyle = "#22303d"; g.lineWidth = 1; g.fillStyle = "#6c7c8c"; g.font = "10px sans-serif";
  for (let i = 0; i <= 4; i++) {
    const y = H - 12 - (H - 20) * i / 4;
    g.beginPath(); g.moveTo(30, y); g.lineTo(W, y); g.stroke();
    g.fillText((ymin + (ymax - ymin) * i / 4).toFixed(ymax - ymin < 5 ? 1 : 0), 2, y + 3);
  }
  g.fillText(label, W - 80, 10);
  return (t, tEnd) => 30 + (W - 32) * (1 - (tEnd - t) / WINDOW_S);
}

function yscale(H, ymin, ymax) { return (v) => H - 12 - (H - 20) * (v - ymin) / ((ymax - ymin) || 1); }

function drawPressure() {
  const cv = $("pres"), g = cv.getContext("2d"), W = cv.width, H = cv.height;
  const P = S.pressure;
  let hi = 1;
  for (const [, f] of P) for (const v of f) hi = Math.max(hi, v);
  hi *= 1.1;
  const tEnd = P.length ? P[P.length - 1][0] : 0;
  const X = axes(g, W, H, 0, hi, "sensors, N"), Y = yscale(H, 0, hi);
  for (let ch = 0; ch < 4; ch++) {
    g.strokeStyle = COLORS[ch]; g.lineWidth = 1.2; g.beginPath();
    let prev = null;
    for (const [t, f] of P) {
      const x = X(t, tEnd), y = Y(f[ch]);
      prev !== null && t - prev < GAP_S ? g.lineTo(x, y) : g.moveTo(x, y);  // no line across a gap
      prev = t;
    }
    g.stroke();
  }
  const cv2 = $("load"), g2 = cv2.getContext("2d"), W2 = cv2.width, H2 = cv2.height;
  const T = S.tactile;
  let hi2 = 1;
  for (const [, tot, b, th] of T) hi2 = Math.max(hi2, tot, b != null ? b * (1 + th) : 0);
  hi2 *= 1.1;
  const tEnd2 = T.length ? T[T.length - 1][0] : tEnd;
  const X2 = axes(g2, W2, H2, 0, hi2, "aggregate, N"), Y2 = yscale(H2, 0, hi2);
  // threshold band B(1 +- theta)
  g2.fillStyle = "rgba(255, 212, 0, 0.18)";
  for (let i = 1; i < T.length; i++) {
    const [t0, , b0, th0] = T[i - 1], [t1] = T[i];
    if (b0 == null) continue;
    const x0 = X2(t0, tEnd2), x1 = X2(t1, tEnd2);
    g2.fillRect(x0, Y2(b0 * (1 + th0)), Math.max(1, x1 - x0), Y2(b0 * (1 - th0)) - Y2(b0 * (1 + th0)));
  }
  line(g2, T, 2, "#ffd400", X2, Y2, tEnd2);
  line(g2, T, 1, "#e8e8e8", X2, Y2, tEnd2);
}

function line(g, arr, idx, color, X, Y, tEnd) {
  g.strokeStyle = color; g.lineWidth = 1.4; g.beginPath();
  let pen = false, prev = null;
  for (const row of arr) {
    const v = row[idx];
    if (v == null) { pen = false; continue; }
    const x = X(row[0], tEnd), y = Y(v);
    pen && row[0] - prev < GAP_S ? g.lineTo(x, y) : g.moveTo(x, y);
    pen = true; prev = row[0];
  }
  g.stroke();
}

function drawFitness() {
  const cv = $("fit"), g = cv.getContext("2d"), W = cv.width, H = cv.height;
  const F = S.fitness, tEnd = F.length ? F[F.length - 1][0] : 0;
  const X = axes(g, W, H, 0, 1, "fitness"), Y = yscale(H, 0, 1);
  g.strokeStyle = "#e3a21a"; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(30, Y(0.3)); g.lineTo(W, Y(0.3)); g.stroke();
  g.setLineDash([]);
  line(g, F, 1, "#3cff8a", X, Y, tEnd);
}

// ---------------------------------------------------------------- envelope, clamp, lease
function showEnvelope() {
  const e = S.envelope;
  const go = $("go");
  go.textContent = e.go ? "GO" : "NO-GO";
  go.className = "go " + (e.go ? "ok" : "nogo");
  $("why").textContent = e.why || "";
  const tb = document.querySelector("#env tbody");
  tb.innerHTML = (e.rows || []).map((r) => {
    const v = typeof r.value === "number" ? fmt(r.value, r.unit) : String(r.value);
    const lim = r.limit != null ? "< " + fmt(r.limit, r.unit) : r.min != null ? "≥ " + r.min : "";
    const ok = r.ok === true ? "ok" : r.ok === false ? "bad" : "";
    return `<tr><td>${esc(r.name)}</td><td class="num ${ok}">${v}</td><td class="num">${lim}</td>` +
      `<td class="${ok}">${r.ok === true ? "✓" : r.ok === false ? "✗" : ""}</td></tr>`;
  }).join("");
}

function fmt(v, unit) {
  if (unit === "m") return (v * 1000).toFixed(1) + " mm";
  if (unit === "deg") return v.toFixed(1) + "°";
  return v.toFixed(3);
}

function showClamp() {
  const c = S.clamp;
  $("clampstat").textContent = `gap ${(c.gap_m * 1000).toFixed(1)} mm` +
    (c.target_gap_m != null ? ` → ${(c.target_gap_m * 1000).toFixed(1)} mm` : "") +
    `, load ${c.load_n.toFixed(1)} N${c.moving ? ", moving" : ""}` +
    `${c.limit_open ? ", open limit" : ""}${c.limit_closed ? ", closed limit" : ""}` +
    (c.fault ? `, FAULT ${c.fault}` : "");
}

function showLease(l) {
  if (!l) return;
  $("lease").textContent = l.holder ? `lease: ${l.holder} (${Math.round(l.expires_in_s)} s)` : "lease: free";
}

// ---------------------------------------------------------------- staleness marks
function marks() {
  const now = performance.now();
  document.querySelectorAll(".mark[data-stream]").forEach((m) => {
    const t = S.lastRx[m.dataset.stream];
    let st = "never", txt = m.dataset.stream + ": no data";
    if (t) {
      const age = (now - t) / 1000, stale = staleAfter(m.dataset.stream);
      st = age >= Math.max(S.offlineS, stale) ? "offline" : age >= stale ? "stale" : "live";
      txt = m.dataset.stream + (st === "live" ? "" : ` ${st} ${age.toFixed(age < 10 ? 1 : 0)} s`);
    }
    m.className = "mark " + st; m.textContent = txt;
  });
}

// ---------------------------------------------------------------- commands
async function command(cmd) {
  let r;
  if (["open", "close", "stop"].includes(cmd)) {
    const body = { action: cmd };
    const gap = $("gap").value;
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
window.cormorantCommand = command;

function holdButton(b) {
  const fill = document.createElement("span"); fill.className = "fill"; b.appendChild(fill);
  let timer = null, t0 = 0, raf = 0;
  const cancel = () => { clearTimeout(timer); cancelAnimationFrame(raf); timer = null; fill.style.width = "0"; };
  const anim = () => { fill.style.width = Math.min(100, (performance.now() - t0) / 10) + "%"; raf = requestAnimationFrame(anim); };
  b.addEventListener("pointerdown", (ev) => {
    if (b.disabled) return;
    ev.preventDefault(); t0 = performance.now(); anim();
    timer = setTimeout(() => { cancel(); command(b.dataset.cmd); }, 1000);
  });
  ["pointerup", "pointerleave", "pointercancel"].forEach((n) => b.addEventListener(n, cancel));
}

function setRole(role) {
  S.role = role;
  $("role").textContent = role;
  const canCommand = role === "operator" && S.meta && S.meta.control;
  document.querySelectorAll("button.hold, #takelease, #estop").forEach((b) => { b.disabled = !canCommand; });
  $("estop").title = canCommand ? "emergency stop (any operator, any time)" : "sign in as an operator to stop";
}

async function login() {
  S.token = $("token").value.trim() || S.token;
  S.name = $("opname").value.trim() || "operator";
  sessionStorage.setItem("cormorant.name", S.name);
  if (!S.token) return;
  const r = await api("/api/login", { method: "POST", body: { token: S.token } });
  if (!r.ok) { $("cmdresult").textContent = "sign in: " + problem(r); S.token = ""; setRole("viewer"); return; }
  sessionStorage.setItem("cormorant.token", S.token);
  $("token").value = "";
  await loadMeta();
  setRole(r.data.role);
  connect(); loadTrials(); loadChart();
}

// ---------------------------------------------------------------- trials, health, chart
async function loadTrials() {
  const r = await api("/api/trials");
  if (!r.ok) return;
  const tb = document.querySelector("#trials tbody");
  tb.innerHTML = r.data.map((t) => {
    const id = t.id || t.trial_id, tm = t.timings || {};
    const n = (v) => (v == null ? "–" : Number(v).toFixed(1));
    return `<tr><td>${esc(id)}</td><td>${esc(t.scenario || "")}</td><td>${esc(t.outcome || "")}</td>` +
      `<td class="num">${n(tm.clamp_time_s)}</td><td class="num">${n(tm.release_time_s)}</td>` +
      `<td><a href="/api/trials/${encodeURIComponent(id)}/log" download>MCAP</a></td></tr>`;
  }).join("");
}

// The station's processes as the supervisor says them (cormorant/{dock}/nodes): a node that died
// and was restarted shows its new pid and one more restart; a node waiting to be restarted shows
// "restarting".
function showProcesses(st) {
  const tb = document.querySelector("#processes tbody");
  tb.innerHTML = (st.nodes || []).map((p) => {
    const cls = ["failed", "backoff", "stopped"].includes(p.state) ? "bad" : p.restarts ? "warn" : "";
    const state = p.state === "backoff" ? "restarting" : p.state;
    return `<tr class="${cls}" data-node="${esc(p.name)}"><td>${esc(p.name)}</td><td>${esc(state)}</td>` +
      `<td class="num">${p.pid ?? "–"}</td><td class="num">${p.restarts || 0}</td>` +
      `<td>${esc(p.last_exit || "")}</td></tr>`;
  }).join("");
  $("procage").textContent = `supervisor pid ${st.supervisor_pid}`;
}

async function loadHealth() {
  const r = await api("/api/health");
  if (!r.ok) return;
  const h = r.data, rows = [];
  const cls = (st) => (["alive", "live"].includes(st) ? "ok" : ["unknown", "never"].includes(st) ? "" : "bad");
  for (const [d, v] of Object.entries(h.drivers)) {
    const why = v.token === null ? " (no liveliness token)" : "";
    rows.push(`<tr><td>driver ${esc(d)}</td><td class="${cls(v.status)}">${v.status}${why}</td></tr>`);
  }
  for (const [n, v] of Object.entries(h.nodes)) rows.push(`<tr><td>node ${esc(n)}</td><td class="${v.alive ? "ok" : ""}">${v.alive ? "alive" : "absent"}</td></tr>`);
  const rej = Object.values(h.bus.rejections).reduce((a, b) => a + b.count, 0);
  rows.push(`<tr><td>bus</td><td>${h.bus.peers.length} peers, ${h.bus.routers.length} routers, ${rej} rejected messages</td></tr>`);
  rows.push(`<tr><td>recorder</td><td>${h.recorder.alive ? "alive" : "absent"}, ${h.recorder.trials ?? "?"} trials</td></tr>`);
  document.querySelector("#health tbody").innerHTML = rows.join("");
  if (h.processes) showProcesses(h.processes);
  showLease(h.lease);
}

async function loadChart() {
  const prof = S.state ? S.state.profile : S.meta && S.meta.profile;
  const r = await api("/api/chart" + (prof ? "?profile=" + prof : ""));
  if (r.ok && r.data) { S.chart = normaliseChart(r.data); drawChart(S.chart); }
}

// ---------------------------------------------------------------- start
async function loadMeta() {
  const m = await api("/api/meta");  // 401 until signed in when viewing needs a token
  if (m.ok) {
    S.meta = m.data;
    $("dock").textContent = m.data.dock;
    applyProfile(m.data.profile);
  } else if (!S.meta) {
    S.meta = { stale_s: 2, offline_s: 5, control: false };
  }
  S.staleS = S.meta.stale_s; S.offlineS = S.meta.offline_s;
}

async function main() {
  await loadMeta();
  $("opname").value = S.name;
  document.querySelectorAll("button.hold").forEach(holdButton);
  $("estop").addEventListener("click", () => command("estop"));
  $("login").addEventListener("click", login);
  $("token").addEventListener("keydown", (e) => { if (e.key === "Enter") login(); });
  $("refresh").addEventListener("click", loadTrials);
  $("takelease").addEventListener("click", async () => {
    const r = await api("/api/lease", { method: "POST", body: { force: false } });
    $("cmdresult").textContent = r.ok ? "lease taken" : "lease: " + problem(r);
  });
  $("showscene").addEventListener("click", () => {
    const w = $("scenewrap");
    if (w.firstChild) { w.innerHTML = ""; $("showscene").textContent = "show"; return; }
    w.innerHTML = '<iframe src="/viser/" title="3D scene"></iframe>'; $("showscene").textContent = "hide";
  });
  setRole("viewer");
  if (S.token) {
    const r = await api("/api/whoami");
    if (r.ok) setRole(r.data.role);
  }
  connect();
  loadTrials(); loadHealth(); loadChart();
  setInterval(loadHealth, 2000);
  setInterval(loadTrials, 10000);
  setInterval(marks, 500);
  S.ready = true;  // handlers attached (a test driving the page waits for this)
  setInterval(() => { drawPressure(); drawFitness(); drawCamera(); }, 100);
}
main();
