// @ts-check
// Replay of a recorded trial at /trials/{id}: one playhead moves every view together (camera,
// traces, state lane, events, envelope, clamp and this viewer's own 3D scene). Play at 0.5x to
// 4x, jump to the next event, bookmark a moment with a note (kept in the trial index, listed
// with the trial, and written into the MCAP copy a download serves). The dashboard reads the
// file through its index for each moment (GET /api/trials/{id}/at).
import { $, api, announce, button, clock, esc, input, problem, svg as svgEl } from "./util.js";

/** @typedef {import("./types.gen.js").TrialTimelineAnswer} TrialTimelineAnswer */
/** @typedef {import("./types.gen.js").TrialMoment} TrialMoment */
/** @typedef {import("./types.gen.js").Bookmark} Bookmark */

const PALETTE = ["#9ecbff", "#ffcf8a", "#a6e3b8", "#e2b6f0", "#ffb3ad", "#b9e4f0", "#f2e29b", "#c9c9ff"];
const TICK_MS = 100;

/** @param {string} s */
function colourOf(s) {
  let h = 0;
  for (const c of s) h = (h * 31 + c.charCodeAt(0)) >>> 0;
  return PALETTE[h % PALETTE.length];
}

export class Replay {
  /**
   * @param {string} trialId
   * @param {{onMoment: (m: TrialMoment) => void, onTimeline: (tl: TrialTimelineAnswer) => void,
   *   onSeek: (t: number) => void, canEdit: () => boolean}} hooks
   */
  constructor(trialId, hooks) {
    this.id = trialId;
    this.hooks = hooks;
    /** @type {TrialTimelineAnswer | null} */
    this.tl = null;
    this.t = 0;
    this.speed = 1;
    /** @type {number | null} */
    this.timer = null;
    this.session = (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2) + Date.now());
    this.inflight = false;
    /** @type {number | null} */
    this.pending = null;
    /** @type {TrialMoment | null} */
    this.moment = null;
    this.moments = 0;
    /** The clock the playhead advances on, in milliseconds: the page's own, or one a test
     * (or a future synchronised replay) sets, so the positions reached depend on the time that
     * passed on that clock and the speed, not on how often the timer fired. @type {() => number} */
    this.now = () => performance.now();
    /** the clock's reading when the playhead last advanced @type {number} */
    this.last = 0;
  }

  async load() {
    const r = await api(`/api/trials/${encodeURIComponent(this.id)}/timeline`);
    if (!r.ok) {
      $("rtime").textContent = `trial ${this.id}: ${problem(r)}`;
      return false;
    }
    /** @type {TrialTimelineAnswer} */
    const tl = r.data;
    this.tl = tl;
    const s = input("scrub");
    s.min = String(tl.start_s);
    s.max = String(tl.end_s);
    s.step = "0.1";
    s.addEventListener("input", () => this.seek(Number(s.value), false));
    button("play").addEventListener("click", () => (this.timer === null ? this.play() : this.pause()));
    const sp = /** @type {HTMLSelectElement} */ ($("speed"));
    sp.addEventListener("change", () => this.setSpeed(Number(sp.value)));
    button("nextev").addEventListener("click", () => this.nextEvent());
    button("bmadd").addEventListener("click", () => this.addBookmark());
    const link = /** @type {HTMLAnchorElement} */ ($("rlog"));
    link.href = `/api/trials/${encodeURIComponent(this.id)}/log`;
    $("lane").addEventListener("click", (ev) => {
      const svg = svgEl("lane");
      const box = svg.getBoundingClientRect();
      const f = (ev.clientX - box.left) / box.width;
      this.seek(tl.start_s + f * (tl.end_s - tl.start_s));
    });
    new ResizeObserver(() => this.drawLane()).observe($("lane"));
    this.hooks.onTimeline(tl);
    this.showBookmarks();
    this.seek(tl.start_s);
    return true;
  }

  /** Move the playhead; every view follows. @param {number} t @param {boolean} [setSlider] */
  seek(t, setSlider = true) {
    const tl = this.tl;
    if (!tl) return;
    this.t = Math.min(Math.max(t, tl.start_s), tl.end_s);
    const s = input("scrub");
    if (setSlider) s.value = String(this.t);
    const rel = this.t - tl.start_s, total = tl.end_s - tl.start_s;
    const text = `t+${rel.toFixed(1)} s of ${total.toFixed(1)} s (${clock(this.t)})`;
    $("rtime").textContent = text;
    s.setAttribute("aria-valuetext", text);
    this.drawLane();
    this.hooks.onSeek(this.t);
    this.fetchMoment(this.t);
  }

  /** One moment in flight at a time; the newest asked for is fetched next. @param {number} t */
  async fetchMoment(t) {
    if (this.inflight) { this.pending = t; return; }
    this.inflight = true;
    try {
      const q = `t=${t.toFixed(3)}&session=${encodeURIComponent(this.session)}`;
      const r = await api(`/api/trials/${encodeURIComponent(this.id)}/at?${q}`);
      if (r.ok) {
        this.moment = r.data;
        this.moments++;
        this.hooks.onMoment(r.data);
      }
    } finally {
      this.inflight = false;
      if (this.pending !== null) {
        const next = this.pending;
        this.pending = null;
        this.fetchMoment(next);
      }
    }
  }

  play() {
    const tl = this.tl;
    if (!tl) return;
    if (this.timer !== null) return;
    if (this.t >= tl.end_s) this.seek(tl.start_s);
    button("play").textContent = "❚❚ pause";
    button("play").setAttribute("aria-label", "pause");
    this.last = this.now();
    this.timer = window.setInterval(() => this.tick(), TICK_MS);
    announce(`playing at ${this.speed}×`);
  }

  /** Advance the playhead by the clock's time since the last advance, times the speed. */
  tick() {
    const tl = this.tl;
    if (!tl || this.timer === null) return;
    this.advance();
    if (this.t >= tl.end_s) this.pause();
  }

  /** The playhead moved on by the clock's time since the last advance, while playing. */
  advance() {
    if (this.timer === null) return;
    const now = this.now();
    const dt = ((now - this.last) / 1000) * this.speed;
    this.last = now;
    if (dt > 0) this.seek(this.t + dt);
  }

  /** A new speed from now on: the time played so far counts at the old one. @param {number} x */
  setSpeed(x) {
    this.advance();
    this.speed = x;
    if (this.timer !== null) announce(`playing at ${x}×`);
  }

  pause() {
    this.advance(); // the time since the last tick counts
    if (this.timer !== null) clearInterval(this.timer);
    this.timer = null;
    button("play").textContent = "▶ play";
    button("play").setAttribute("aria-label", "play");
  }

  nextEvent() {
    const tl = this.tl;
    if (!tl) return;
    const ev = tl.events.find((e) => e.t > this.t + 0.05);
    if (ev) {
      this.seek(ev.t);
      announce(`event ${ev.name}: ${ev.reason || ""}`);
    }
  }

  drawLane() {
    const tl = this.tl;
    const svg = svgEl("lane");
    if (!tl) return;
    const W = svg.clientWidth || 600, H = 34, span = (tl.end_s - tl.start_s) || 1;
    const x = (/** @type {number} */ t) => ((t - tl.start_s) / span) * W;
    const parts = [];
    tl.lane.forEach((e, i) => {
      const end = i + 1 < tl.lane.length ? tl.lane[i + 1].t : tl.end_s;
      const x0 = x(e.t), w = Math.max(1, x(end) - x0);
      parts.push(`<rect x="${x0.toFixed(1)}" y="0" width="${w.toFixed(1)}" height="22" fill="${colourOf(e.leaf)}">` +
        `<title>${esc(e.leaf)} from t+${(e.t - tl.start_s).toFixed(1)} s</title></rect>`);
      if (w > e.leaf.length * 6 + 4) parts.push(`<text x="${(x0 + 3).toFixed(1)}" y="15">${esc(e.leaf)}</text>`);
    });
    for (const e of tl.events) {
      const xe = x(e.t).toFixed(1);
      parts.push(`<line x1="${xe}" x2="${xe}" y1="22" y2="30" stroke="var(--muted)"><title>${esc(e.name)}</title></line>`);
    }
    for (const b of tl.bookmarks) {
      const xb = x(b.t).toFixed(1);
      parts.push(`<path d="M${xb},22 l5,6 h-10 z" fill="var(--accent)"><title>${esc(b.note)}</title></path>`);
    }
    const xp = x(this.t).toFixed(1);
    parts.push(`<line x1="${xp}" x2="${xp}" y1="0" y2="${H}" stroke="var(--warn)" stroke-width="3"/>`);
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    svg.innerHTML = parts.join("");
  }

  showBookmarks() {
    const tl = this.tl;
    if (!tl) return;
    button("bmadd").disabled = !this.hooks.canEdit();
    const edit = this.hooks.canEdit();
    $("bookmarks").innerHTML = tl.bookmarks.map((b) => `<li><button data-seek="${b.t}" class="small">` +
      `t+${(b.t - tl.start_s).toFixed(1)} s: ${esc(b.note || "(no note)")} — ${esc(b.author)}</button>` +
      (edit ? ` <button class="small" data-unmark="${b.id}" aria-label="remove the bookmark">×</button>` : "") +
      "</li>").join("");
    document.querySelectorAll("#bookmarks [data-seek]").forEach((e) => e.addEventListener("click",
      () => this.seek(Number(/** @type {HTMLElement} */ (e).dataset.seek))));
    document.querySelectorAll("#bookmarks [data-unmark]").forEach((e) => e.addEventListener("click",
      () => this.removeBookmark(Number(/** @type {HTMLElement} */ (e).dataset.unmark))));
    this.drawLane();
  }

  async addBookmark() {
    const note = input("bmnote").value.trim();
    const r = await api(`/api/trials/${encodeURIComponent(this.id)}/bookmarks`,
      { method: "POST", body: { t: Number(this.t.toFixed(3)), note } });
    if (!r.ok) { $("rtime").textContent = `bookmark: ${problem(r)}`; return; }
    input("bmnote").value = "";
    await this.reloadBookmarks();
    announce(`bookmark at t+${(this.t - (this.tl ? this.tl.start_s : 0)).toFixed(1)} s`);
  }

  /** @param {number} id */
  async removeBookmark(id) {
    await api(`/api/trials/${encodeURIComponent(this.id)}/bookmarks/${id}`, { method: "DELETE" });
    await this.reloadBookmarks();
  }

  async reloadBookmarks() {
    const r = await api(`/api/trials/${encodeURIComponent(this.id)}/bookmarks`);
    if (r.ok && this.tl) { this.tl.bookmarks = r.data; this.showBookmarks(); }
  }
}
