// @ts-check
// Small helpers of the page: elements, escaping, formatting, and the REST API with the
// operator's token. Errors come as RFC 9457 problem documents (application/problem+json):
// `detail` is written for the operator, `title` says the kind when there is no detail.

/** @param {string} id @returns {HTMLElement} */
export function $(id) {
  const e = document.getElementById(id);
  if (!e) throw new Error(`no element #${id}`);
  return e;
}

/** @param {string} id @returns {HTMLInputElement} */
export const input = (id) => /** @type {HTMLInputElement} */ ($(id));

/** @param {string} id @returns {HTMLButtonElement} */
export const button = (id) => /** @type {HTMLButtonElement} */ ($(id));

/** @param {string} id @returns {SVGSVGElement} */
export const svg = (id) => /** @type {SVGSVGElement} */ (/** @type {unknown} */ ($(id)));

/** @param {unknown} s @returns {string} */
export function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) =>
    ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c] || c);
}

/** Seconds as "12:03:04" (local time of day). @param {number} s */
export function clock(s) {
  return new Date(s * 1000).toLocaleTimeString([], { hour12: false });
}

/** @param {number | null | undefined} v @param {number} [digits] */
export function n(v, digits = 1) {
  return v == null || !Number.isFinite(v) ? "–" : Number(v).toFixed(digits);
}

/** Who is using the page: the token (tab's session storage) and the operator's name. */
export const auth = {
  token: sessionStorage.getItem("cormorant.token") || "",
  name: sessionStorage.getItem("cormorant.name") || "operator",
};

/** @param {boolean} json */
function headers(json) {
  /** @type {Record<string, string>} */
  const h = {};
  if (auth.token) h["Authorization"] = "Bearer " + auth.token;
  if (auth.name) h["X-Operator"] = auth.name;
  if (json) h["Content-Type"] = "application/json";
  return h;
}

/**
 * @typedef {Object} Answer
 * @property {boolean} ok
 * @property {number} status
 * @property {any} data
 */

/**
 * One REST call; never throws (a network failure is status 0).
 * @param {string} path
 * @param {{method?: string, body?: unknown}} [opts]
 * @returns {Promise<Answer>}
 */
export async function api(path, opts = {}) {
  try {
    const r = await fetch(path, {
      method: opts.method || "GET",
      headers: headers(opts.body !== undefined),
      body: opts.body !== undefined ? JSON.stringify(opts.body) : undefined,
      credentials: "same-origin",
    });
    let data = null;
    try { data = await r.json(); } catch (e) { data = null; }
    return { ok: r.ok, status: r.status, data };
  } catch (e) {
    return { ok: false, status: 0, data: { detail: "the dashboard cannot be reached" } };
  }
}

/** The operator's words of a failed answer. @param {Answer} r */
export function problem(r) {
  const p = r.data || {};
  return p.detail || p.title || String(r.status);
}

/** Say something to assistive technology (the page's polite live region). @param {string} text */
export function announce(text) {
  const el = $("announce");
  el.textContent = "";
  // a change of the text is what a screen reader announces: set it on the next frame
  requestAnimationFrame(() => { el.textContent = text; });
}
