"""Procedural textures, seeded: rich and non-repeating so that stereo matching finds disparity.

Every texture comes from a ``numpy.random.Generator`` so a world built from the same seed has the
same surfaces. Colour textures are BGR uint8; detail textures are float32 in [0, 1].
"""

from __future__ import annotations

import cv2
import numpy as np


def value_noise(
    rng: np.random.Generator, h: int, w: int, scales: tuple[int, ...] = (4, 12, 40, 120, 400)
) -> np.ndarray:
    """Multi-octave value noise in [0, 1], (h, w) float32. ``scales`` are lattice sizes."""
    acc = np.zeros((h, w), np.float32)
    total = 0.0
    for i, s in enumerate(scales):
        gh, gw = max(2, int(s * h / max(h, w))), max(2, s)
        grid = rng.random((gh, gw), dtype=np.float32)
        layer = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        amp = 1.0 / (1.0 + 0.35 * i)
        acc += amp * layer
        total += amp
    acc /= total
    lo, hi = np.percentile(acc, (1, 99))
    return np.clip((acc - lo) / max(hi - lo, 1e-6), 0.0, 1.0).astype(np.float32)


def detail_texture(rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """A square detail texture in [0, 1] for objects (skids, jaws, boxes), float32."""
    base = value_noise(rng, n, n, (3, 9, 27, 81, n))
    speck = rng.random((n, n), dtype=np.float32)
    return np.clip(0.75 * base + 0.25 * speck, 0.0, 1.0)


def platform_texture(rng: np.random.Generator, h: int, w: int, texel_m: float) -> np.ndarray:
    """The platform deck: grey-blue composite with grain, scuffs, bolt heads and a QR tag."""
    n = value_noise(rng, h, w)
    fine = value_noise(rng, h, w, (w // 3, w))
    lum = 0.45 + 0.35 * n + 0.25 * (fine - 0.5)
    img = np.empty((h, w, 3), np.float32)
    img[..., 0] = 150 * lum + 20
    img[..., 1] = 140 * lum + 15
    img[..., 2] = 125 * lum + 10
    # scuffs and scratches: random light and dark strokes
    for _ in range(int(w * h * texel_m**2 * 400) + 40):
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        ang = rng.uniform(0, np.pi)
        ln = rng.uniform(5, 60)
        x1, y1 = int(x0 + ln * np.cos(ang)), int(y0 + ln * np.sin(ang))
        c = float(rng.choice([40.0, 215.0]))
        cv2.line(img, (int(x0), int(y0)), (x1, y1), (c, c, c * 0.95), 1, cv2.LINE_AA)
    # bolt heads on a loose grid, jittered
    pitch = int(0.07 / texel_m)
    for yy in range(pitch // 2, h, pitch):
        for xx in range(pitch // 2, w, pitch):
            if rng.random() < 0.5:
                cx = int(xx + rng.integers(-pitch // 4, pitch // 4 + 1))
                cy = int(yy + rng.integers(-pitch // 4, pitch // 4 + 1))
                r = max(2, int(0.004 / texel_m))
                cv2.circle(img, (cx, cy), r, (60, 60, 58), -1, cv2.LINE_AA)
                cv2.circle(img, (cx, cy), max(1, r // 2), (190, 190, 185), -1, cv2.LINE_AA)
    # a QR-like tag near the front edge (seed 000 has one for initial guidance)
    cells = 21
    cell = max(2, int(0.004 / texel_m))
    bits = rng.random((cells, cells)) < 0.5
    tag = np.where(bits, 25.0, 230.0).astype(np.float32)
    tag = cv2.resize(tag, (cells * cell, cells * cell), interpolation=cv2.INTER_NEAREST)
    ty, tx = int(h * 0.78), int(w * 0.70)
    th, tw = tag.shape
    if ty + th < h and tx + tw < w:
        img[ty : ty + th, tx : tx + tw] = tag[..., None]
    return np.clip(img, 0, 255).astype(np.uint8)


def sand_texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Seabed sand and gravel, BGR uint8."""
    n = value_noise(rng, h, w, (6, 20, 60, 200, w))
    img = np.empty((h, w, 3), np.float32)
    img[..., 0] = 70 + 70 * n
    img[..., 1] = 95 + 80 * n
    img[..., 2] = 110 + 90 * n
    pebbles = rng.random((h, w)) < 0.004
    img[pebbles] *= 0.4
    return np.clip(img, 0, 255).astype(np.uint8)


def panel_texture(
    rng: np.random.Generator,
    h: int,
    w: int,
    texel_m: float,
    holes_px: list[tuple[int, int]] | None = None,
    hole_radius_m: float = 0.03,
) -> np.ndarray:
    """A station face panel (painted steel with fouling) and its docking holes, BGR uint8."""
    n = value_noise(rng, h, w)
    fine = value_noise(rng, h, w, (w // 4, w))
    lum = 0.35 + 0.45 * n + 0.3 * (fine - 0.5)
    img = np.empty((h, w, 3), np.float32)
    img[..., 0] = 110 * lum + 30
    img[..., 1] = 120 * lum + 30
    img[..., 2] = 100 * lum + 25
    for cx, cy in holes_px or []:
        r = int(hole_radius_m / texel_m)
        cv2.circle(img, (cx, cy), r + max(2, int(0.008 / texel_m)), (150, 160, 160), -1)
        cv2.circle(img, (cx, cy), r, (12, 12, 12), -1, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)
