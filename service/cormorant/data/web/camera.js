// @ts-check
// The left camera image with what the pipelines found drawn over it: the RM-GA model's three
// spheres where it fits (green when recognised), or the gear's two skid axes and centre (amber;
// red when the clamp is not feasible). Live and replay draw the same way.

/** @typedef {import("./types.gen.js").GearResult} GearResult */
/** @typedef {import("./types.gen.js").MarkerResult} MarkerResult */
/** @typedef {import("./types.gen.js").CameraModel} CameraModel */

/** @typedef {[number, number, number]} V3 */
/** @param {V3} a @param {V3} b @returns {V3} */
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
/** @param {V3} a @param {V3} b @returns {V3} */
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
/** @param {V3} a @param {number} s @returns {V3} */
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
/** @param {V3} a @returns {V3 | null} */
function norm(a) { const n = Math.hypot(a[0], a[1], a[2]); return n > 1e-9 ? mul(a, 1 / n) : null; }

/**
 * @typedef {Object} CameraView
 * @property {HTMLImageElement | null} img
 * @property {number} fullWidth the image's width before the dashboard scaled it, pixels
 * @property {MarkerResult | null} marker shown only when fresh (or recorded)
 * @property {GearResult | null} gear
 * @property {CameraModel | null} camera
 * @property {string} [caption]
 */

/** @param {HTMLCanvasElement} cv @param {CameraView} v */
export function drawCamera(cv, v) {
  const g = /** @type {CanvasRenderingContext2D} */ (cv.getContext("2d"));
  if (!v.img) {
    g.fillStyle = "#000"; g.fillRect(0, 0, cv.width, cv.height);
    g.fillStyle = "#c0ccd8"; g.font = "16px sans-serif"; g.fillText("no image yet", 12, 26);
    return;
  }
  if (cv.width !== v.img.width || cv.height !== v.img.height) { cv.width = v.img.width; cv.height = v.img.height; }
  g.drawImage(v.img, 0, 0);
  const k = cv.width / (v.fullWidth || cv.width); // image pixels -> canvas pixels
  const m = v.marker;
  if (m && m.projected_left_px && m.projected_left_px.length) {
    g.lineWidth = 2;
    g.strokeStyle = m.detected ? "#3cff8a" : "#ff6a5a";
    for (const [u, w, r] of m.projected_left_px) {
      g.beginPath(); g.arc(u * k, w * k, Math.max(2, r * k), 0, 2 * Math.PI); g.stroke();
    }
    g.fillStyle = g.strokeStyle; g.font = "13px sans-serif";
    g.fillText(`RM-GA ${m.fitness.toFixed(2)}`, 6, 16);
  }
  const gr = v.gear, cam = v.camera;
  if (gr && gr.detected && gr.center_m && gr.direction && cam) {
    const kc = cv.width / cam.width;
    const R = cam.raw_R_rect || [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    /** @param {V3} q */
    const proj = (q) => {
      const p = [0, 1, 2].map((i) => R[i][0] * q[0] + R[i][1] * q[1] + R[i][2] * q[2]);
      return [(cam.fx * p[0] / p[2] + cam.cx) * kc, (cam.fy * p[1] / p[2] + cam.cy) * kc];
    };
    const c = gr.center_m, d = norm(gr.direction);
    if (!d) return;
    const a = norm(cross(d, c)) || /** @type {V3} */ ([1, 0, 0]);
    const s = (gr.spacing_m || 0) / 2, L = 0.15;
    g.strokeStyle = gr.feasible === false ? "#ff6a5a" : "#ffc400"; g.lineWidth = 3;
    for (const side of [-1, 1]) {
      const m0 = add(c, mul(a, side * s));
      const p0 = proj(add(m0, mul(d, -L))), p1 = proj(add(m0, mul(d, L)));
      g.beginPath(); g.moveTo(p0[0], p0[1]); g.lineTo(p1[0], p1[1]); g.stroke();
    }
    const pc = proj(c);
    g.beginPath(); g.arc(pc[0], pc[1], 4, 0, 2 * Math.PI); g.fillStyle = g.strokeStyle; g.fill();
    g.font = "13px sans-serif";
    const rmse = gr.fit_rmse_m != null ? (gr.fit_rmse_m * 1000).toFixed(1) + " mm" : "–";
    g.fillText(`gear ${gr.points} pts, rmse ${rmse}`, 6, cv.height - 8);
  }
  if (v.caption) {
    g.font = "13px sans-serif";
    g.fillStyle = "rgba(0,0,0,.6)"; g.fillRect(cv.width - 150, 0, 150, 20);
    g.fillStyle = "#fff"; g.fillText(v.caption, cv.width - 144, 14);
  }
}
