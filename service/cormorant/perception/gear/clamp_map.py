"""The Fig. 4 map of seed 000: the largest clampable landing angle over the offset (x, y).

Three panels drawn with OpenCV only (no plotting dependency): the shovel-chamfer clamper, the flat
one (beta = 0), and where each wins (red: shovel allows more, blue: flat allows more, as in the
paper's figure). The angle shown is the largest |theta| with Phi <= 0 (eq 3, both terms); dashed
lines mark |x| = l, beyond which the flat design wins.
"""

from __future__ import annotations

import cv2
import numpy as np

from cormorant.config import ClampConfig
from cormorant.control.clamp import ClampGeometry, max_clampable_angle

PANEL = 360
MARGIN = 56
MAX_DEG = 60.0


def _panel(deg: np.ndarray, title: str, cfg: ClampConfig, half: float) -> np.ndarray:
    val = np.nan_to_num(deg, nan=0.0)
    img = cv2.applyColorMap(
        np.clip(val / MAX_DEG * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS
    )
    img[np.isnan(deg)] = (60, 60, 60)
    img = cv2.resize(np.flipud(img), (PANEL, PANEL), interpolation=cv2.INTER_NEAREST)
    big = cv2.resize(np.flipud(val), (PANEL, PANEL), interpolation=cv2.INTER_LINEAR)
    for level in (10, 20, 30, 38):
        cs, _ = cv2.findContours(
            (big >= level).astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE
        )
        cv2.drawContours(img, cs, -1, (255, 255, 255) if level != 38 else (0, 0, 255), 1)
    _frame(img, title, cfg, half)
    return img


def _frame(img: np.ndarray, title: str, cfg: ClampConfig, half: float) -> None:
    for sx in (-1, 1):  # |x| = l
        px = int(round((sx * cfg.l_m + half) / (2 * half) * (PANEL - 1)))
        if 0 <= px < PANEL:
            for y0 in range(0, PANEL, 10):
                cv2.line(img, (px, y0), (px, min(PANEL - 1, y0 + 5)), (255, 255, 255), 1)
    cv2.putText(img, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)


def _axes(canvas: np.ndarray, x0: int, y0: int, half: float) -> None:
    ticks = np.linspace(-half, half, 5)
    for t in ticks:
        p = int(round((t + half) / (2 * half) * (PANEL - 1)))
        label = f"{t * 1000:.0f}"
        cv2.putText(
            canvas,
            label,
            (x0 + p - 14, y0 + PANEL + 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
        )
        cv2.putText(
            canvas,
            label,
            (x0 - 40, y0 + PANEL - 1 - p + 4),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (0, 0, 0),
            1,
        )
    cv2.putText(
        canvas,
        "x mm (clamp axis)",
        (x0 + PANEL // 2 - 60, y0 + PANEL + 34),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 0, 0),
        1,
    )
    cv2.putText(canvas, "y mm", (x0 - 44, y0 - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)


def draw_clamp_map(cfg: ClampConfig, half_range_m: float = 0.25, n: int = 241) -> np.ndarray:
    """BGR image of the three panels with axes and a colour bar."""
    shovel = ClampGeometry.from_config(cfg)
    flat = ClampGeometry.from_config(cfg, flat=True)
    xs = np.linspace(-half_range_m, half_range_m, n)
    X, Y = np.meshgrid(xs, xs)
    a_s = np.degrees(max_clampable_angle(shovel, X, Y))
    a_f = np.degrees(max_clampable_angle(flat, X, Y))
    p1 = _panel(a_s, f"shovel beta={cfg.beta_deg:g} deg", cfg, half_range_m)
    p2 = _panel(a_f, "flat beta=0", cfg, half_range_m)
    s0, f0 = np.nan_to_num(a_s, nan=0.0), np.nan_to_num(a_f, nan=0.0)
    diff = np.full((n, n, 3), 255, np.uint8)
    diff[s0 > f0 + 1e-6] = (60, 60, 220)  # red: shovel allows more
    diff[f0 > s0 + 1e-6] = (220, 90, 40)  # blue: flat allows more
    diff[(s0 == 0) & (f0 == 0)] = (170, 170, 170)
    p3 = cv2.resize(np.flipud(diff), (PANEL, PANEL), interpolation=cv2.INTER_NEAREST)
    _frame(p3, "red: shovel wins, blue: flat wins", cfg, half_range_m)
    W = 3 * (PANEL + MARGIN) + MARGIN + 70
    H = PANEL + 2 * MARGIN + 20
    canvas = np.full((H, W, 3), 255, np.uint8)
    for i, p in enumerate((p1, p2, p3)):
        x0 = MARGIN + i * (PANEL + MARGIN)
        canvas[MARGIN : MARGIN + PANEL, x0 : x0 + PANEL] = p
        _axes(canvas, x0, MARGIN, half_range_m)
    # colour bar
    bx = 3 * (PANEL + MARGIN) + 10
    bar = cv2.applyColorMap(
        np.linspace(255, 0, PANEL).astype(np.uint8)[:, None], cv2.COLORMAP_VIRIDIS
    )
    canvas[MARGIN : MARGIN + PANEL, bx : bx + 18] = np.repeat(bar, 18, axis=1)
    for deg in (0, 20, 40, 60):
        yy = MARGIN + int(round((1 - deg / MAX_DEG) * (PANEL - 1)))
        cv2.putText(
            canvas, f"{deg}", (bx + 22, yy + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1
        )
    cv2.putText(canvas, "deg", (bx, MARGIN - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    title = (
        f"max clampable landing angle (eqs 1-4): d_eff={cfg.d_eff_m * 1000:.0f} mm, "
        f"l={cfg.l_m * 1000:.0f} mm, w={cfg.w_m * 1000:.0f} mm; contours 10/20/30 deg, red 38 deg; "
        "dashed |x| = l"
    )
    cv2.putText(canvas, title, (MARGIN, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    return canvas
