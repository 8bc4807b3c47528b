// @ts-check
// The statechart as a diagram, drawn as SVG from GET /api/chart (the same description the
// service runs): nested states as boxes (a compound state frames its children), every
// transition between two states as an arrow labelled with its events, the active configuration
// lit, the innermost state filled, the arrows that can be taken from here marked, and the last
// transition taken drawn over them in the warning colour. Internal transitions (no target) are
// listed under "transitions from here", not drawn.
import { esc } from "./util.js";

/** @typedef {import("./types.gen.js").Chart} Chart */
/** @typedef {import("./types.gen.js").ChartState} ChartState */

const NS = "http://www.w3.org/2000/svg";
const LEAF_H = 26, PAD = 8, HEAD = 16, GAP = 16, CHAR_W = 7.2;

/**
 * @typedef {Object} Box
 * @property {string} name
 * @property {number} x
 * @property {number} y
 * @property {number} w
 * @property {number} h
 * @property {boolean} compound
 */

/**
 * Boxes of a state and its children: children side by side at even depths below the root when
 * ``wide``, stacked otherwise (a narrow screen gets a tall diagram it can read).
 * @param {Map<string, ChartState>} states @param {string} name @param {number} depth
 * @param {boolean} wide @param {Box[]} out
 * @returns {{w: number, h: number, place: (x: number, y: number) => void}}
 */
function layout(states, name, depth, wide, out) {
  const st = states.get(name);
  const kids = st ? st.children : [];
  if (!kids.length) {
    const w = Math.max(70, name.length * CHAR_W + 16);
    return {
      w, h: LEAF_H,
      place: (x, y) => { out.push({ name, x, y, w, h: LEAF_H, compound: false }); },
    };
  }
  const parts = kids.map((k) => layout(states, k, depth + 1, wide, out));
  const row = wide && depth % 2 === 1;
  const inner = row
    ? { w: parts.reduce((a, p) => a + p.w, 0) + GAP * (parts.length - 1), h: Math.max(...parts.map((p) => p.h)) }
    : { w: Math.max(...parts.map((p) => p.w)), h: parts.reduce((a, p) => a + p.h, 0) + GAP * (parts.length - 1) };
  const top = depth === 0 ? 0 : HEAD;
  const pad = depth === 0 ? 0 : PAD;
  const w = Math.max(inner.w + 2 * pad, name.length * CHAR_W + 16);
  const h = inner.h + top + pad;
  return {
    w, h,
    place: (x, y) => {
      if (depth > 0) out.push({ name, x, y, w, h, compound: true });
      let cx = x + pad, cy = y + top;
      for (const p of parts) {
        p.place(cx, cy);
        if (row) cx += p.w + GAP; else cy += p.h + GAP;
      }
    },
  };
}

/** @param {string} tag @param {Object<string, string | number>} attrs */
function el(tag, attrs) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  return e;
}

export class Diagram {
  /** @param {SVGSVGElement} svg */
  constructor(svg) {
    this.svg = svg;
    /** @type {Chart | null} */
    this.chart = null;
    /** @type {Map<string, Box>} */
    this.boxes = new Map();
    /** @type {string[]} */
    this.active = [];
    /** @type {{source: string, target: string, event: string} | null} */
    this.last = null;
    this.wide = true;
  }

  /** @param {Chart} chart */
  setChart(chart) { this.chart = chart; this.draw(); }

  draw() {
    const svg = this.svg, chart = this.chart;
    if (!chart) return;
    this.wide = (svg.parentElement ? svg.parentElement.clientWidth : 800) >= 640;
    const states = new Map(chart.states.map((s) => [s.name, s]));
    /** @type {Box[]} */
    const boxes = [];
    const root = layout(states, chart.root, 0, this.wide, boxes);
    root.place(4, 4);
    this.boxes = new Map(boxes.map((b) => [b.name, b]));
    const W = root.w + 8, H = root.h + 8;
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    svg.setAttribute("height", String(Math.round(H * Math.min(1, (svg.clientWidth || W) / W))));
    svg.innerHTML = "";
    const defs = el("defs", {});
    for (const id of ["arrow", "arrowlast"]) {
      const m = el("marker", { id, viewBox: "0 0 10 10", refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: "auto-start-reverse" });
      m.appendChild(el("path", { d: "M0,0 L10,5 L0,10 z" }));
      defs.appendChild(m);
    }
    svg.appendChild(defs);
    // compound frames first, leaves over them
    for (const b of [...boxes].sort((a, c) => Number(c.compound) - Number(a.compound))) {
      const g = el("g", { "data-state": b.name });
      const r = el("rect", { x: b.x, y: b.y, width: b.w, height: b.h, rx: 5, class: "st" + (b.compound ? " compound" : ""), "data-state": b.name });
      g.appendChild(r);
      const t = el("text", { x: b.x + 6, y: b.compound ? b.y + 12 : b.y + b.h / 2 + 4 });
      t.textContent = b.name;
      g.appendChild(t);
      svg.appendChild(g);
    }
    // one arrow per (source, target) pair, labelled with its events
    /** @type {Map<string, {source: string, target: string, events: Set<string>, guards: string[]}>} */
    const pairs = new Map();
    for (const tr of chart.transitions) {
      if (!tr.target || tr.target === tr.source) continue;
      const k = tr.source + ">" + tr.target;
      const p = pairs.get(k) || { source: tr.source, target: tr.target, events: new Set(), guards: [] };
      p.events.add(tr.event || "(auto)");
      if (tr.guard) p.guards.push(`${tr.event || ""} [${tr.guard}]`);
      pairs.set(k, p);
    }
    const layer = el("g", { class: "transitions" });
    for (const p of pairs.values()) {
      const a = this.boxes.get(p.source), b = this.boxes.get(p.target);
      if (!a || !b) continue;
      const arc = this.arc(a, b);
      const path = el("path", { d: arc.d, class: "tr" });
      path.dataset.source = p.source;
      path.dataset.target = p.target;
      const title = el("title", {});
      title.textContent = `${p.source} → ${p.target}: ${[...p.events].join(", ")}` +
        (p.guards.length ? "\n" + p.guards.join("\n") : "");
      path.appendChild(title);
      layer.appendChild(path);
      const label = el("text", { x: arc.lx.toFixed(1), y: (arc.ly - 2).toFixed(1), class: "tl", "text-anchor": "middle" });
      const ev = [...p.events];
      label.textContent = ev.length > 2 ? `${ev.slice(0, 2).join(", ")} +${ev.length - 2}` : ev.join(", ");
      layer.appendChild(label);
    }
    svg.appendChild(layer);
    svg.appendChild(el("g", { class: "lastlayer" }));
    this.light();
    // the arcs bulge out of the states' frame: fit the drawing, whatever it holds
    const bb = /** @type {SVGGraphicsElement} */ (/** @type {unknown} */ (svg)).getBBox();
    const x0 = Math.min(0, bb.x - 4), y0 = Math.min(0, bb.y - 4);
    const vw = Math.max(W, bb.x + bb.width + 4) - x0, vh = Math.max(H, bb.y + bb.height + 4) - y0;
    svg.setAttribute("viewBox", `${x0.toFixed(0)} ${y0.toFixed(0)} ${vw.toFixed(0)} ${vh.toFixed(0)}`);
    const shown = svg.clientWidth || vw;
    svg.setAttribute("height", String(Math.round(vh * Math.min(1.4, shown / vw))));
  }

  /**
   * An arc from box a to box b, as in an arc diagram: between boxes side by side it leaves the
   * top of a and lands on the top of b, bulging up (left to right) or down (right to left); between
   * boxes one above the other it bulges to the right (downwards) or the left (upwards), so the
   * two directions of a pair never lie on each other. Returns the path and where its label goes.
   * @param {Box} a @param {Box} b @param {number} [lift] extra bulge, pixels
   * @returns {{d: string, lx: number, ly: number}}
   */
  arc(a, b, lift = 0) {
    const ax = a.x + a.w / 2, ay = a.y + a.h / 2, bx = b.x + b.w / 2, by = b.y + b.h / 2;
    const horizontal = Math.abs(bx - ax) >= Math.abs(by - ay);
    let sx, sy, ex, ey, cx, cy;
    if (horizontal) {
      const up = bx > ax ? -1 : 1; // forward above, backward below
      sx = ax + (bx > ax ? a.w / 4 : -a.w / 4); ex = bx - (bx > ax ? b.w / 4 : -b.w / 4);
      sy = up < 0 ? a.y : a.y + a.h; ey = up < 0 ? b.y : b.y + b.h;
      const bulge = 14 + 0.22 * Math.abs(ex - sx) + lift;
      cx = (sx + ex) / 2; cy = (up < 0 ? Math.min(sy, ey) : Math.max(sy, ey)) + up * bulge;
    } else {
      const right = by > ay ? 1 : -1; // downward on the right, upward on the left
      sy = ay + (by > ay ? a.h / 4 : -a.h / 4); ey = by - (by > ay ? b.h / 4 : -b.h / 4);
      sx = right > 0 ? a.x + a.w : a.x; ex = right > 0 ? b.x + b.w : b.x;
      const bulge = 14 + 0.22 * Math.abs(ey - sy) + lift;
      cy = (sy + ey) / 2; cx = (right > 0 ? Math.max(sx, ex) : Math.min(sx, ex)) + right * bulge;
    }
    const f = (/** @type {number} */ v) => v.toFixed(1);
    // the label sits at the curve's apex (a quadratic Bézier's midpoint)
    const lx = 0.25 * sx + 0.5 * cx + 0.25 * ex, ly = 0.25 * sy + 0.5 * cy + 0.25 * ey;
    return { d: `M${f(sx)},${f(sy)} Q${f(cx)},${f(cy)} ${f(ex)},${f(ey)}`, lx, ly };
  }

  /** @param {string[]} active outermost first @param {{source: string, target: string, event: string} | null} [last] */
  setActive(active, last) {
    this.active = active;
    if (last !== undefined) this.last = last;
    this.light();
  }

  light() {
    const on = new Set(this.active), leaf = this.active[this.active.length - 1];
    this.svg.querySelectorAll("rect.st").forEach((r) => {
      const n = r.getAttribute("data-state") || "";
      r.classList.toggle("on", on.has(n));
      r.classList.toggle("leafon", n === leaf);
    });
    this.svg.querySelectorAll("path.tr").forEach((p) => {
      const path = /** @type {SVGPathElement} */ (p);
      path.classList.toggle("from", on.has(path.dataset.source || ""));
    });
    const layer = this.svg.querySelector("g.lastlayer");
    if (!layer) return;
    layer.innerHTML = "";
    const l = this.last;
    if (!l) return;
    const a = this.boxes.get(l.source), b = this.boxes.get(l.target);
    if (!a || !b || a === b) return;
    const path = el("path", { d: this.arc(a, b, 6).d, class: "tr last" });
    path.setAttribute("data-testid", "last-transition");
    const title = el("title", {});
    title.textContent = `last: ${l.source} → ${l.target} on ${l.event}`;
    path.appendChild(title);
    layer.appendChild(path);
  }

  /** The transitions the active configuration can take, innermost first, as list items. */
  nextHtml() {
    const chart = this.chart;
    if (!chart) return "";
    const on = new Set(this.active), order = this.active.slice().reverse();
    return chart.transitions.filter((t) => on.has(t.source))
      .sort((a, b) => order.indexOf(a.source) - order.indexOf(b.source))
      .slice(0, 24)
      .map((t) => `<li><b>${esc(t.event || "(auto)")}</b>${t.guard ? ` [${esc(t.guard)}]` : ""}` +
        ` → ${esc(t.target || "(internal)")} <span class="muted">(${esc(t.source)})</span></li>`).join("");
  }
}
