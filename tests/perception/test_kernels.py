"""Perception's shared compiled kernels (the stereo layer's windowed correlation), against a
numpy evaluation of the same formula written here."""

from __future__ import annotations

import numpy as np
from cormorant.perception import kernels


def _zncc_brute(left, right, support, vi, ui, k0, half, reach, min_share, max_std) -> np.ndarray:
    """One pixel's correlation curve, window by window with numpy."""
    H, W = left.shape
    out = np.full(2 * reach + 1, np.nan)
    if vi - half < 0 or vi + half >= H or ui - half < 0 or ui + half >= W:
        return out
    rows, cols = slice(vi - half, vi + half + 1), slice(ui - half, ui + half + 1)
    sup = support[rows, cols]
    if sup.sum() < min_share * sup.size:
        return out
    a = left[rows, cols][sup].astype(np.float64)
    if a.var() <= 1e-6 or a.var() > max_std**2:
        return out
    for j in range(2 * reach + 1):
        k = k0 + j - reach
        if ui - half - k < 0 or ui + half - k >= W:
            continue
        b = right[rows, ui - half - k : ui + half + 1 - k][sup].astype(np.float64)
        if b.var() <= 1e-6:
            continue
        out[j] = ((a * b).mean() - a.mean() * b.mean()) / np.sqrt(a.var() * b.var())
    return out


def test_zncc_curve_matches_a_numpy_evaluation() -> None:
    rng = np.random.default_rng(11)
    H, W, shift = 24, 40, 5
    left = rng.normal(0.5, 0.1, (H, W)).astype(np.float32)
    right = np.roll(left, -shift, axis=1) + rng.normal(0.0, 0.01, (H, W)).astype(np.float32)
    support = rng.random((H, W)) < 0.8
    left[2:6, 30:36] = 0.5  # a window without contrast: NaN
    v = np.ascontiguousarray(rng.integers(0, H, 60), np.intp)
    u = np.ascontiguousarray(rng.integers(0, W, 60), np.intp)
    k0 = np.full(60, shift, np.intp)
    curve = kernels.zncc_curve(left, right, support, v, u, k0, 2, 2, 0.5, 1.0)
    assert curve.shape == (60, 5)
    for i in range(60):
        want = _zncc_brute(left, right, support, v[i], u[i], shift, 2, 2, 0.5, 1.0)
        np.testing.assert_allclose(curve[i], want, rtol=1e-6, atol=1e-6, equal_nan=True)
    inside = np.isfinite(curve[:, 2])
    assert inside.sum() > 20  # the test compares real curves, not only NaN
    assert np.all(np.nanargmax(curve[inside], axis=1) == 2)  # the true shift wins


def test_every_shared_kernel_releases_the_gil_and_warms_up() -> None:
    """The stereo re-match runs beside a node's bus threads; its one type is compiled at start."""
    kernels.warm_up()
    for name, k in kernels.kernels().items():
        assert k.targetoptions.get("nogil") is True, name
        assert len(k.signatures) == 1, (name, k.signatures)
