// @ts-check
// The alarm board on the page (ISA-18.2 states: unacknowledged, acknowledged, cleared):
// an unacknowledged alarm raises the red role="alert" banner, puts the count in the page's
// title, sounds a tone every few seconds (muted by the header's button, remembered) and, when
// the operator allowed it, shows a browser notification (only in a secure context: localhost
// or HTTPS). An operator acknowledges from the banner or the list; who and when is written to
// the event log and the trial by the dashboard.
import { $, api, announce, button, esc, problem } from "./util.js";

/** @typedef {import("./types.gen.js").Alarm} Alarm */

const BEEP_EVERY_MS = 4000;

export class AlarmView {
  /** @param {() => boolean} canAck whether the page's user may acknowledge (an operator) */
  constructor(canAck) {
    this.canAck = canAck;
    /** @type {Alarm[]} */
    this.alarms = [];
    /** @type {Set<string>} alarms already notified and announced (raised at) */
    this.told = new Set();
    this.muted = localStorage.getItem("cormorant.mute") === "1";
    this.baseTitle = document.title;
    this.beeps = 0;
    /** @type {AudioContext | null} */
    this.audio = null;
    this.lastBeep = 0;
    const mute = button("mute");
    const showMute = () => {
      mute.textContent = this.muted ? "sound off" : "sound on";
      mute.setAttribute("aria-pressed", String(this.muted));
    };
    showMute();
    mute.addEventListener("click", () => {
      this.muted = !this.muted;
      localStorage.setItem("cormorant.mute", this.muted ? "1" : "0");
      showMute();
    });
    const notify = button("notify");
    if (!window.isSecureContext || !("Notification" in window)) {
      notify.disabled = true;
      notify.title = "browser notifications need a secure context (localhost or HTTPS)";
    } else {
      notify.textContent = Notification.permission === "granted" ? "notifications on" : "notifications";
      notify.addEventListener("click", async () => {
        const p = await Notification.requestPermission();
        notify.textContent = p === "granted" ? "notifications on" : "notifications";
      });
    }
    // a browser plays sound only after a user gesture: open the audio then
    const unlock = () => {
      if (!this.audio) {
        try { this.audio = new AudioContext(); } catch (e) { this.audio = null; }
      }
      if (this.audio && this.audio.state === "suspended") this.audio.resume();
    };
    for (const ev of ["pointerdown", "keydown"]) document.addEventListener(ev, unlock, { capture: true });
    setInterval(() => this.sound(), 500);
  }

  /** The board as the dashboard sent it (live stream or GET /api/alarms). @param {Alarm[]} alarms */
  set(alarms) {
    this.alarms = alarms;
    const unack = alarms.filter((a) => a.state !== "acknowledged");
    for (const a of unack) {
      const key = `${a.id}@${a.raised_at}`;
      if (this.told.has(key)) continue;
      this.told.add(key);
      if (a.active) {
        announce(`Alarm: ${a.title}. ${a.detail || ""}`);
        this.notify(a);
      }
    }
    this.render();
  }

  render() {
    const unack = this.alarms.filter((a) => a.state !== "acknowledged");
    const bar = $("alarmbar");
    bar.hidden = unack.length === 0;
    const ack = this.canAck();
    bar.innerHTML = unack.map((a) => `<div class="a" data-alarm="${esc(a.id)}">` +
      `<b>${a.state === "cleared" ? "CLEARED" : "ALARM"}: ${esc(a.title)}</b>` +
      `<span>${esc(a.detail || "")}</span>` +
      (ack ? `<button data-ack="${esc(a.id)}">acknowledge</button>`
        : `<span class="small">sign in as an operator to acknowledge</span>`) + "</div>").join("");
    const n = unack.length;
    document.title = n ? `⚠ ${n} alarm${n > 1 ? "s" : ""} — ${this.baseTitle}` : this.baseTitle;
    $("nalarms").textContent = `${this.alarms.length} (${n} to acknowledge)`;
    $("alarms").innerHTML = this.alarms.length ? this.alarms.map((a) => `<li data-alarm="${esc(a.id)}">` +
      `<span class="chip ${a.state}">${a.state}</span><b>${esc(a.title)}</b>` +
      `<span class="muted small">${esc(a.priority)}</span><span class="small">${esc(a.detail || "")}</span>` +
      (a.acknowledged_by ? `<span class="small muted">acknowledged by ${esc(a.acknowledged_by)}</span>` : "") +
      (ack && a.state !== "acknowledged" ? `<button class="small" data-ack="${esc(a.id)}">acknowledge</button>` : "") +
      "</li>").join("") : `<li class="muted">no alarm</li>`;
    document.querySelectorAll("[data-ack]").forEach((b) => {
      b.addEventListener("click", () => this.ack(/** @type {HTMLElement} */ (b).dataset.ack || ""));
    });
  }

  /** @param {string} id */
  async ack(id) {
    const r = await api(`/api/alarms/${encodeURIComponent(id)}/ack`, { method: "POST", body: {} });
    if (r.ok) announce(`${r.data.title}: acknowledged`);
    else $("cmdresult").textContent = `acknowledge: ${problem(r)}`;
    const board = await api("/api/alarms");
    if (board.ok) this.set(board.data);
  }

  /** @param {Alarm} a */
  notify(a) {
    if (!window.isSecureContext || !("Notification" in window)) return;
    if (Notification.permission !== "granted") return;
    try {
      new Notification(`Cormorant: ${a.title}`, { body: a.detail || "", tag: a.id, requireInteraction: a.priority === "critical" });
    } catch (e) { /* a browser that only notifies from a service worker */ }
  }

  /** A short tone every few seconds while an active alarm is unacknowledged. */
  sound() {
    const due = this.alarms.some((a) => a.state === "unacknowledged" && a.active);
    if (!due || this.muted) return;
    const now = performance.now();
    if (now - this.lastBeep < BEEP_EVERY_MS) return;
    this.lastBeep = now;
    this.beeps++;
    const ctx = this.audio;
    if (!ctx || ctx.state !== "running") return;
    const o = ctx.createOscillator(), g = ctx.createGain();
    o.frequency.value = 880;
    g.gain.setValueAtTime(0.0001, ctx.currentTime);
    g.gain.exponentialRampToValueAtTime(0.3, ctx.currentTime + 0.02);
    g.gain.exponentialRampToValueAtTime(0.0001, ctx.currentTime + 0.35);
    o.connect(g).connect(ctx.destination);
    o.start();
    o.stop(ctx.currentTime + 0.4);
  }
}
