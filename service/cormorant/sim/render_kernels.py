"""Compiled inner loop of the stereo renderer: a capsule's rays, hit and shaded pixel by pixel.

Why compiled. The skids are capsules, cast at 30 Hz in both cameras. Written with numpy, a cast
was some forty whole-rectangle temporaries (the quadratic, both caps, the surface point, its
texture angle and the shading), and it held the stereo twin's process at about a whole core on
a 2-core station, so the twin fell behind its 30 Hz. Here each ray of the rectangle is
intersected once and only hit rays are shaded. The formulas are those of
:meth:`cormorant.sim.render.StereoRenderer._capsule_hits` (which calls this), in float64, so
images agree with the numpy evaluation to a grey level's rounding, not bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from cormorant.jit import jit


@jit
def capsule_draw(
    rx: np.ndarray,
    ry: np.ndarray,
    rz: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    radius: float,
    e1: np.ndarray,
    e2: np.ndarray,
    detail: np.ndarray,
    texel: float,
    contrast: float,
    colour_bgr: np.ndarray,
    out: np.ndarray,
    rng: np.ndarray,
    attenuate: bool,
    c: np.ndarray,
    veil: np.ndarray,
    to_u8: bool,
) -> int:
    """Draw a capsule from ``a`` to ``b`` (camera frame, m) into one rectangle of the image.

    ``rx``, ``ry``, ``rz``: the rectangle's unit rays; ``out`` its pixels (uint8 or float32
    BGR) and ``rng`` its range buffer (m), both written where the capsule is hit in front of
    what is there. ``e1``, ``e2``: unit vectors across the axis, fixed in the scene, from which
    the texture angle is measured. With ``attenuate``, the colour passes through the water
    model ``I = J e^(-c d) + A (1 - e^(-c d))`` (``c``, ``veil`` = A per channel); ``to_u8``:
    ``out`` is 8-bit (rounded, clipped). Returns the number of pixels written."""
    h, w = rx.shape
    ba0, ba1, ba2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    oa0, oa1, oa2 = -a[0], -a[1], -a[2]
    baba = ba0 * ba0 + ba1 * ba1 + ba2 * ba2
    baoa = ba0 * oa0 + ba1 * oa1 + ba2 * oa2
    oaoa = oa0 * oa0 + oa1 * oa1 + oa2 * oa2
    r2 = radius * radius
    qc = baba * oaoa - baoa * baoa - r2 * baba
    length = math.sqrt(baba)
    n0, n1 = detail.shape
    written = 0
    for i in range(h):
        for j in range(w):
            dx, dy, dz = float(rx[i, j]), float(ry[i, j]), float(rz[i, j])
            bard = dx * ba0 + dy * ba1 + dz * ba2
            rdoa = dx * oa0 + dy * oa1 + dz * oa2
            qa = baba - bard * bard
            qb = baba * rdoa - baoa * bard
            disc = qb * qb - qa * qc
            if disc < 0.0:
                continue
            t = -1.0
            tb = (-qb - math.sqrt(disc)) / qa if qa != 0.0 else -1.0
            y = baoa + tb * bard
            if 0.0 < y < baba:
                t = tb
            else:  # a hemispherical cap
                if y <= 0.0:
                    c0, c1, c2 = a[0], a[1], a[2]
                else:
                    c0, c1, c2 = b[0], b[1], b[2]
                b2 = -(dx * c0 + dy * c1 + dz * c2)
                h2 = b2 * b2 - (c0 * c0 + c1 * c1 + c2 * c2 - r2)
                if h2 > 0.0:
                    t = -b2 - math.sqrt(h2)
            if t <= 0.0 or t >= rng[i, j]:
                continue
            px, py, pz = dx * t, dy * t, dz * t
            yy = ((px - a[0]) * ba0 + (py - a[1]) * ba1 + (pz - a[2]) * ba2) / baba
            yy = min(max(yy, 0.0), 1.0)
            nx = (px - (a[0] + yy * ba0)) / radius
            ny = (py - (a[1] + yy * ba1)) / radius
            nz = (pz - (a[2] + yy * ba2)) / radius
            phi = math.atan2(
                nx * e2[0] + ny * e2[1] + nz * e2[2], nx * e1[0] + ny * e1[1] + nz * e1[2]
            )
            ti = int(math.floor(yy * length / texel)) % n0
            tj = int(math.floor((phi + math.pi) * radius / texel)) % n1
            shade = 0.35 + 0.65 * abs(nx * dx + ny * dy + nz * dz)
            lum = (1.0 - contrast + contrast * detail[ti, tj]) * shade
            for k in range(3):
                v = lum * colour_bgr[k]
                if attenuate:
                    tr = math.exp(-t * c[k])
                    v = veil[k] + (v - veil[k]) * tr
                if to_u8:
                    out[i, j, k] = min(max(v + 0.5, 0.0), 255.0)
                else:
                    out[i, j, k] = v
            rng[i, j] = t
            written += 1
    return written


_warm = False


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the kernel for the types the renderer passes,
    so that no frame of a trial waits for the compiler. Idempotent."""
    global _warm
    if _warm:
        return
    rays = np.zeros((3, 4, 4), np.float32)
    rays[2] = 1.0
    rx, ry, rz = (r[1:3, 1:3] for r in rays)  # a rectangle of the image: a strided view
    v = np.array([0.0, 0.0, 1.0])
    detail = np.zeros((4, 4), np.float32)
    rgb = np.ones(3, np.float32)
    for dtype in (np.uint8, np.float32):  # into the 8-bit image, and into a cached background
        out = np.zeros((4, 4, 3), dtype)[1:3, 1:3]
        rng = np.full((4, 4), np.inf, np.float32)[1:3, 1:3]
        capsule_draw(
            rx,
            ry,
            rz,
            v,
            v + 0.1,
            0.01,
            v,
            v,
            detail,
            1e-3,
            0.5,
            np.ones(3),
            out,
            rng,
            True,
            rgb,
            rgb,
            dtype is np.uint8,
        )
    _warm = True


def kernels() -> dict[str, object]:
    """The compiled entry points (``cormorant warmup`` reports on them)."""
    return {"capsule_draw": capsule_draw}
