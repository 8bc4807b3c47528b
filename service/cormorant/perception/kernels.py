"""Compiled inner loops that perception's shared layer runs for every pipeline: the windowed
correlation of stereo's disparity re-match.

Why here and not in a pipeline. :func:`cormorant.perception.stereo.refine_disparity` is part of
the shared stereo layer, which every pipeline may call; its kernel lives at the same level so
that the shared layer imports no pipeline subpackage. Compiled as every hot loop of the package
is (:mod:`cormorant.jit`: numba, ``nogil``, cached on disk), and listed by ``cormorant warmup``
beside the gear fits and the renderer.
"""

from __future__ import annotations

import math

import numpy as np

from cormorant.jit import cache_report as _cache_report
from cormorant.jit import jit as _jit


@_jit
def zncc_curve(left, right, support, v, u, k0, half, reach, min_share, max_std):
    """Zero-mean normalised cross-correlation of the (2 half + 1)^2 window around each left
    pixel (v[i], u[i]) with the right window ``k0[i] + j`` columns to its left, for
    j = -reach..reach: (N, 2 reach + 1), NaN where a window leaves an image, has no contrast or
    holds too little support. Only the window's pixels where ``support`` (a bool image of the
    left one's size) is set take part, in both images at the same offsets, and at least
    ``min_share`` of the window must be such; a left window whose grey levels vary by more
    than ``max_std`` (standard deviation) is not matched either (NaN). ``left`` and ``right``
    are float32 grey images of one size (a rectified pair). For
    :func:`cormorant.perception.stereo.refine_disparity`."""
    H, W = left.shape
    m = v.size
    nj = 2 * reach + 1
    out = np.full((m, nj), np.nan)
    side = 2 * half + 1
    need = min_share * side * side
    dys = np.empty(side * side, np.int64)
    dxs = np.empty(side * side, np.int64)
    for i in range(m):
        vi, ui = v[i], u[i]
        if vi - half < 0 or vi + half >= H or ui - half < 0 or ui + half >= W:
            continue
        c = 0
        sl = 0.0
        sll = 0.0
        for dy in range(-half, half + 1):
            for dx in range(-half, half + 1):
                if support[vi + dy, ui + dx]:
                    x = left[vi + dy, ui + dx]
                    sl += x
                    sll += x * x
                    dys[c] = dy
                    dxs[c] = dx
                    c += 1
        if c < need:
            continue
        n = float(c)
        ml = sl / n
        vl = sll / n - ml * ml
        if vl <= 1e-6 or vl > max_std * max_std:
            continue
        for j in range(nj):
            k = k0[i] + j - reach
            if ui - half - k < 0 or ui + half - k >= W:
                continue
            sr = 0.0
            srr = 0.0
            slr = 0.0
            for q in range(c):
                x = left[vi + dys[q], ui + dxs[q]]
                y = right[vi + dys[q], ui + dxs[q] - k]
                sr += y
                srr += y * y
                slr += x * y
            mr = sr / n
            vr = srr / n - mr * mr
            if vr <= 1e-6:
                continue
            out[i, j] = (slr / n - ml * mr) / math.sqrt(vl * vr)
    return out


_warm = False


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel here for the types the stereo layer
    passes, so that the first frame's time is the frame's, not the compiler's. Idempotent."""
    global _warm
    if _warm:
        return
    idx = np.array([1], np.intp)
    img = np.zeros((3, 3), np.float32)
    zncc_curve(img, img, np.ones((3, 3), np.bool_), idx, idx, idx, 1, 1, 0.5, 1.0)
    _warm = True


def kernels() -> dict[str, object]:
    """The compiled entry points (``cormorant warmup`` reports on them)."""
    return {"zncc_curve": zncc_curve}


def cache_report() -> dict[str, object]:
    """After :func:`warm_up`: which kernels were loaded from the on-disk cache and which were
    compiled in this process."""
    return _cache_report(kernels())
