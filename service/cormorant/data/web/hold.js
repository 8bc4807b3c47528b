// @ts-check
// Hold-to-confirm: a command button acts only after it is held for HOLD_MS, with the pointer or
// with Enter or Space held while it has the focus; letting go early, or sliding the pointer off
// the button, sends nothing. The bar
// inside the button fills while it is held.
import { announce } from "./util.js";

export const HOLD_MS = 1000;
const KEYS = new Set(["Enter", " ", "Spacebar"]);

/**
 * @param {HTMLButtonElement} b
 * @param {() => void} confirm called once the hold is complete
 */
export function holdButton(b, confirm) {
  const fill = document.createElement("span");
  fill.className = "fill";
  fill.setAttribute("aria-hidden", "true");
  b.appendChild(fill);
  /** @type {number | null} */
  let timer = null;
  let t0 = 0, raf = 0;
  const label = () => (b.textContent || "").trim();
  const cancel = (/** @type {boolean} */ early) => {
    if (timer === null) return;
    clearTimeout(timer);
    cancelAnimationFrame(raf);
    timer = null;
    fill.style.width = "0";
    b.classList.remove("holding");
    if (early) announce(`${label()}: let go early, nothing sent`);
  };
  const anim = () => {
    fill.style.width = Math.min(100, (performance.now() - t0) / (HOLD_MS / 100)) + "%";
    raf = requestAnimationFrame(anim);
  };
  const begin = () => {
    if (b.disabled || timer !== null) return;
    t0 = performance.now();
    b.classList.add("holding");
    anim();
    timer = window.setTimeout(() => {
      cancel(false);
      announce(`${label()}: confirmed`);
      confirm();
    }, HOLD_MS);
  };
  // The pointer is captured while held, so the page moving under a still pointer (a list
  // growing above the button) does not count as leaving it; sliding off the button does.
  b.addEventListener("pointerdown", (ev) => {
    ev.preventDefault();
    try { b.setPointerCapture(ev.pointerId); } catch (e) { /* a pointer already gone */ }
    begin();
  });
  b.addEventListener("pointermove", (ev) => {
    if (timer === null) return;
    const r = b.getBoundingClientRect();
    const off = ev.clientX < r.left || ev.clientX > r.right || ev.clientY < r.top || ev.clientY > r.bottom;
    if (off) cancel(true);
  });
  for (const name of ["pointerup", "pointercancel", "lostpointercapture"]) {
    b.addEventListener(name, () => cancel(true));
  }
  b.addEventListener("keydown", (ev) => {
    if (!KEYS.has(ev.key)) return;
    ev.preventDefault(); // no click: the hold is the confirmation
    if (!ev.repeat) begin();
  });
  b.addEventListener("keyup", (ev) => { if (KEYS.has(ev.key)) { ev.preventDefault(); cancel(true); } });
  b.addEventListener("blur", () => cancel(true));
  b.addEventListener("click", (ev) => ev.preventDefault());
}
