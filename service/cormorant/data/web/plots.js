// @ts-check
// The page's traces, drawn by uPlot (vendored in web/vendor, MIT): sharp at any pixel ratio,
// hover values in each legend, zoom by dragging across a plot (double-click zooms out), a chosen
// window, pause. Live, each trace keeps the last MAX_S seconds of what the stream brought;
// in replay, the whole trial's traces are shown around the playhead, which is drawn as a line.
import uPlot from "./vendor/uPlot.esm.js";

const MAX_S = 120;     // the longest window an operator can choose, seconds
const GAP_S = 0.5;     // samples further apart than this are not joined by a line
const SYNC = uPlot.sync("cormorant");

/**
 * @typedef {Object} SeriesDef
 * @property {string} label
 * @property {string} color
 * @property {string} [scale]
 * @property {number} [dash]
 * @property {number} [digits]
 *
 * @typedef {Object} TraceDef
 * @property {string} id
 * @property {string} title
 * @property {SeriesDef[]} series
 * @property {number} height
 * @property {"uaav" | "auv"} [profile]
 * @property {[number, number]} [band] series indexes (1-based) of a band's upper and lower edge
 * @property {Object<string, string>} [axes] scale -> axis label
 */

/** @type {TraceDef[]} */
export const TRACES = [
  { id: "pressure", title: "pressure sensors, N", height: 150, series: [
    { label: "1 front-left", color: "#2f86d6" }, { label: "2 front-right", color: "#e07b00" },
    { label: "3 rear-left", color: "#1e9e5a" }, { label: "4 rear-right", color: "#b04fcf" }] },
  { id: "load", title: "aggregate load, baseline B and band B(1±θ), N", height: 130, band: [3, 4],
    profile: "uaav", series: [
      { label: "total", color: "fg" }, { label: "baseline B", color: "#b8860b" },
      { label: "B(1+θ)", color: "#b8860b", dash: 4 }, { label: "B(1−θ)", color: "#b8860b", dash: 4 }] },
  { id: "clamp", title: "clamp gap, mm, and jaw load, N", height: 120, axes: { mm: "mm", n: "N" },
    series: [
      { label: "gap mm", color: "#2f86d6", scale: "mm" }, { label: "load N", color: "#e07b00", scale: "n" }] },
  { id: "nav", title: "navigation: position, m, and yaw, rad", height: 120, series: [
    { label: "x", color: "#2f86d6", digits: 3 }, { label: "y", color: "#e07b00", digits: 3 },
    { label: "z", color: "#1e9e5a", digits: 3 }, { label: "yaw", color: "#b04fcf", digits: 3 }] },
  { id: "thrusters", title: "thruster command: surge, sway, heave m/s, yaw rad/s", height: 120, series: [
    { label: "surge", color: "#2f86d6", digits: 3 }, { label: "sway", color: "#e07b00", digits: 3 },
    { label: "heave", color: "#1e9e5a", digits: 3 }, { label: "yaw", color: "#b04fcf", digits: 3 }] },
  { id: "fitness", title: "RM-GA fitness (0.3 = recognised)", height: 110, profile: "auv", series: [
    { label: "fitness", color: "#1e9e5a", digits: 3 }] },
];

/** @param {string} name */
function cssVar(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

class Trace {
  /** @param {TraceDef} def @param {HTMLElement} host @param {Traces} owner */
  constructor(def, host, owner) {
    this.def = def;
    this.owner = owner;
    /** @type {number[][]} columns: t, then one per series */
    this.cols = [[], ...def.series.map(() => [])];
    this.el = document.createElement("div");
    this.el.className = "plot";
    this.el.dataset.trace = def.id;
    if (def.profile) this.el.dataset.profile = def.profile;
    const title = document.createElement("div");
    title.className = "ptitle";
    title.textContent = def.title;
    this.el.appendChild(title);
    this.box = document.createElement("div");
    this.el.appendChild(this.box);
    host.appendChild(this.el);
    /** @type {uPlot | null} */
    this.plot = null;
  }

  build() {
    if (this.plot) this.plot.destroy();
    const d = this.def, fg = cssVar("--fg"), grid = cssVar("--plot-grid"), axis = cssVar("--plot-axis");
    const owner = this.owner;
    /** @type {uPlot.Series[]} */
    const series = [{ label: "time" }];
    for (const s of d.series) {
      series.push({
        label: s.label, stroke: s.color === "fg" ? fg : s.color, width: 1.4,
        scale: s.scale || "y", dash: s.dash ? [s.dash, s.dash] : undefined, spanGaps: false,
        value: (_u, v) => (v == null ? "–" : v.toFixed(s.digits ?? 2)),
      });
    }
    const scaleNames = [...new Set(d.series.map((s) => s.scale || "y"))];
    /** @type {uPlot.Axis[]} */
    const axes = [{ stroke: axis, grid: { stroke: grid, width: 1 }, ticks: { stroke: grid } }];
    scaleNames.forEach((sc, i) => axes.push({
      scale: sc, stroke: axis, side: i ? 1 : 3, grid: { show: i === 0, stroke: grid, width: 1 },
      ticks: { stroke: grid }, size: 48, label: d.axes ? d.axes[sc] : undefined,
    }));
    /** @type {uPlot.Options} */
    const opts = {
      width: Math.max(200, this.box.clientWidth || 400), height: d.height,
      series, axes,
      scales: { x: { time: true } },
      cursor: { sync: { key: SYNC.key }, drag: { x: true, y: false, setScale: true } },
      legend: { live: true },
      bands: d.band ? [{ series: d.band, fill: "rgba(184, 134, 11, 0.18)" }] : undefined,
      hooks: {
        setSelect: [(u) => { if (u.select.width > 4) owner.zoomed(u); }],
        draw: [(u) => owner.drawPlayhead(u)],
      },
    };
    this.plot = new uPlot(opts, /** @type {uPlot.AlignedData} */ (this.data()), this.box);
    this.plot.over.addEventListener("dblclick", () => owner.unzoom());
  }

  /** The columns with a null row where the samples are further apart than GAP_S. */
  data() {
    const [t, ...ys] = this.cols;
    /** @type {(number | null)[][]} */
    const out = [[], ...ys.map(() => [])];
    for (let i = 0; i < t.length; i++) {
      if (i && t[i] - t[i - 1] > GAP_S) {
        out[0].push((t[i] + t[i - 1]) / 2);
        ys.forEach((_, k) => out[k + 1].push(null));
      }
      out[0].push(t[i]);
      ys.forEach((col, k) => out[k + 1].push(col[i]));
    }
    return out;
  }

  /** @param {number} t @param {(number | null)[]} values */
  push(t, values) {
    const c = this.cols;
    if (c[0].length && t < c[0][c[0].length - 1]) return; // out of order: dropped
    c[0].push(t);
    values.forEach((v, i) => c[i + 1].push(/** @type {number} */ (v)));
    if (c[0].length > 50 && c[0][0] < t - MAX_S - 5) {
      const cut = c[0].findIndex((x) => x >= t - MAX_S);
      for (const col of c) col.splice(0, cut);
    }
  }

  /** @param {number} lo @param {number} hi */
  show(lo, hi) {
    if (!this.plot) return;
    this.plot.batch(() => {
      const p = /** @type {uPlot} */ (this.plot);
      p.setData(/** @type {uPlot.AlignedData} */ (this.data()), false);
      p.setScale("x", { min: lo, max: hi });
    });
  }

  resize() {
    if (this.plot) this.plot.setSize({ width: Math.max(200, this.box.clientWidth), height: this.def.height });
  }
}

export class Traces {
  /** @param {HTMLElement} host */
  constructor(host) {
    /** @type {Map<string, Trace>} */
    this.traces = new Map();
    for (const d of TRACES) this.traces.set(d.id, new Trace(d, host, this));
    this.windowS = 30;
    this.paused = false;
    /** @type {number | null} the replay's playhead, seconds */
    this.playhead = null;
    /** @type {((paused: boolean) => void) | null} */
    this.onPause = null;
    this._zoom = /** @type {[number, number] | null} */ (null);
    this._zooming = false;
    for (const t of this.traces.values()) t.build();
    new ResizeObserver(() => { for (const t of this.traces.values()) t.resize(); }).observe(host);
  }

  /** Rebuild with the theme's colours. */
  restyle() { for (const t of this.traces.values()) t.build(); this.redraw(); }

  /** @param {string} id */
  get(id) { return /** @type {Trace} */ (this.traces.get(id)); }

  /** @param {string} id @param {number} t @param {(number | null)[]} values */
  push(id, t, values) { this.get(id).push(t, values); }

  /**
   * Replace every trace with a recorded trial's (``traces`` of /api/trials/{id}/timeline).
   * @param {Object<string, Object<string, (number | null)[]>>} traces
   */
  setRecorded(traces) {
    /** @type {Object<string, string[]>} */
    const keys = {
      pressure: ["p1", "p2", "p3", "p4"], clamp: ["gap_m", "load_n"], nav: ["x", "y", "z", "yaw"],
      thrusters: ["surge", "sway", "heave", "yaw"], fitness: ["fitness"],
    };
    for (const [id, tr] of this.traces) {
      const src = traces[id] || { t: [] };
      const t = /** @type {number[]} */ (src.t || []);
      if (id === "load") {
        const b = src.baseline || [], th = src.threshold || [];
        tr.cols = [t, /** @type {number[]} */ (src.total || []), /** @type {number[]} */ (b),
          /** @type {number[]} */ (b.map((v, i) => (v == null ? null : v * (1 + (th[i] || 0))))),
          /** @type {number[]} */ (b.map((v, i) => (v == null ? null : v * (1 - (th[i] || 0)))))];
      } else {
        const cols = (keys[id] || []).map((k) => /** @type {number[]} */ (src[k] || []));
        if (id === "clamp") cols[0] = cols[0].map((v) => v * 1000);
        tr.cols = [t, ...cols];
      }
    }
  }

  /** The user dragged across a plot: the same span on every plot, and the traces pause. @param {uPlot} u */
  zoomed(u) {
    // the plots are synced, so each one's select fires after the dragged one's: only the first
    // (the dragged plot) counts; the others' select is read on a scale this call has changed
    if (this._zooming) return;
    this._zooming = true;
    queueMicrotask(() => { this._zooming = false; });
    const lo = u.posToVal(u.select.left, "x"), hi = u.posToVal(u.select.left + u.select.width, "x");
    this._zoom = /** @type {[number, number]} */ ([lo, hi]);
    u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    this.setPaused(true);
    this.redraw();
  }

  unzoom() { this._zoom = null; this.setPaused(false); this.redraw(); }

  /** @param {boolean} p */
  setPaused(p) {
    if (this.paused === p) return;
    this.paused = p;
    if (!p) this._zoom = null;
    if (this.onPause) this.onPause(p);
  }

  /** @param {uPlot} u */
  drawPlayhead(u) {
    if (this.playhead == null) return;
    const x = u.valToPos(this.playhead, "x", true);
    if (!Number.isFinite(x)) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = cssVar("--warn");
    ctx.lineWidth = 2 * uPlot.pxRatio;
    ctx.beginPath();
    ctx.moveTo(x, u.bbox.top);
    ctx.lineTo(x, u.bbox.top + u.bbox.height);
    ctx.stroke();
    ctx.restore();
  }

  /** Draw the window: ending now (live), or around the playhead (replay), or the zoom. */
  redraw() {
    let lo, hi;
    if (this._zoom) {
      [lo, hi] = this._zoom;
    } else if (this.playhead != null) {
      lo = this.playhead - this.windowS / 2;
      hi = this.playhead + this.windowS / 2;
    } else {
      if (this.paused) return;
      let end = 0;
      for (const t of this.traces.values()) {
        const c = t.cols[0];
        if (c.length) end = Math.max(end, c[c.length - 1]);
      }
      if (!end) end = Date.now() / 1000;
      lo = end - this.windowS;
      hi = end;
    }
    for (const t of this.traces.values()) {
      if (t.el.style.display !== "none") t.show(lo, hi);
    }
  }
}
