"""Compiled inner loops of the gear reconstruction: the robust cylinder fits and the outlier test.

Why compiled. A tracked frame runs about six small fits (a few hundred points, up to 15 damped
Gauss-Newton steps each) and an outlier test over ~6000 points; written with numpy, their cost
was the per-call overhead of ~30 array operations a step, not arithmetic, and it held a tracked
frame at about one 33 ms frame period. These loops run each point once per step, in machine
code (numba, compiled on first use and cached on disk: in ``NUMBA_CACHE_DIR`` when it is set,
else in ``__pycache__`` beside this file, else in the user's cache directory; where none is
writable, as under a read-only systemd unit without its cache directory, each process compiles
anew).

The models, Jacobians, weights and stopping rules are those documented in :mod:`gear`
(:func:`gear.fit_cylinder`, :func:`gear._joint_gn`, :func:`gear.grid_sor`), which call these.
Sums are accumulated point by point, so results agree with a numpy evaluation of the same
formulas to rounding, not bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from cormorant.jit import cache_report as _cache_report
from cormorant.jit import jit as _jit
from cormorant.perception import kernels as shared_kernels


@_jit
def robust_weights(ab: np.ndarray, huber: bool) -> np.ndarray:
    """Huber's weights of absolute residuals ``ab``, or Tukey's biweight; scale from the MAD,
    held at >= 0.3 mm."""
    sc = max(1.4826 * np.median(ab), 3e-4)
    out = np.empty_like(ab)
    if huber:
        k = 1.345 * sc
        for i in range(ab.size):
            out[i] = k / max(ab[i], k)
    else:
        c = 4.685 * sc
        for i in range(ab.size):
            x = ab[i] / c
            y = max(1.0 - x * x, 0.0)
            out[i] = y * y
    return out


@_jit
def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a small dense A (Gaussian elimination, partial pivoting)."""
    n = b.size
    M = A.copy()
    x = b.copy()
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if p != k:
            for j in range(n):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            x[k], x[p] = x[p], x[k]
        piv = M[k, k]
        for i in range(k + 1, n):
            f = M[i, k] / piv
            if f != 0.0:
                for j in range(k, n):
                    M[i, j] -= f * M[k, j]
                x[i] -= f * x[k]
    for k in range(n - 1, -1, -1):
        s = x[k]
        for j in range(k + 1, n):
            s -= M[k, j] * x[j]
        x[k] = s / M[k, k]
    return x


@_jit
def _add_point(A: np.ndarray, g: np.ndarray, J: np.ndarray, w: float, r: float) -> None:
    """One point's share of the weighted normal equations: A += w J J^T (upper triangle only,
    see :func:`_damped_step`), g += w J r."""
    m = J.size
    for p in range(m):
        wp = w * J[p]
        g[p] += wp * r
        for q in range(p, m):
            A[p, q] += wp * J[q]


@_jit
def _damped_step(A: np.ndarray, g: np.ndarray, lam: float) -> np.ndarray:
    """The Levenberg-Marquardt step of normal equations whose upper triangle is ``A``:
    (A + lam (diag(A) + 1e-12)) x = -g. The damping scales with each diagonal element; the
    1e-12 keeps a column of zeros (a radius held fixed) solvable."""
    m = g.size
    Al = A.copy()
    for p in range(m):
        for q in range(p):
            Al[p, q] = A[q, p]
        Al[p, p] = A[p, p] + lam * (A[p, p] + 1e-12)
    return _solve(Al, -g)


@_jit
def _weighted_sq(w: np.ndarray, r: np.ndarray) -> float:
    """sum w r^2."""
    total = 0.0
    for i in range(r.size):
        total += w[i] * r[i] * r[i]
    return total


@_jit
def _unit(x: np.ndarray) -> np.ndarray:
    return x / math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])


@_jit
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


@_jit
def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to n and to each other (as ``gear._basis``)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(_cross(n, ref))
    return e1, _unit(_cross(n, e1))


@_jit
def _cylinder_resid(P, a, u, rad, r, t, n) -> None:
    """Residual (distance to the axis minus ``rad``), coordinate along the axis and unit offset
    from the axis of every point, into ``r``, ``t``, ``n``."""
    for i in range(P.shape[0]):
        d0, d1, d2 = P[i, 0] - a[0], P[i, 1] - a[1], P[i, 2] - a[2]
        ti = d0 * u[0] + d1 * u[1] + d2 * u[2]
        d0, d1, d2 = d0 - ti * u[0], d1 - ti * u[1], d2 - ti * u[2]
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        r[i] = dist - rad
        t[i] = ti
        inv = 1.0 / max(dist, 1e-12)
        n[i, 0], n[i, 1], n[i, 2] = d0 * inv, d1 * inv, d2 * inv


@_jit
def cylinder_gn(P, a0, u0, r0, rmin, rmax, iters, tol):
    """The damped robust Gauss-Newton of :func:`gear.fit_cylinder`: (axis point, unit
    direction, radius, residuals, coordinates along the axis)."""
    N = P.shape[0]
    a = a0.copy()
    u = _unit(u0)
    rad = min(max(r0, rmin), rmax)
    lam = 1e-3
    r, t, n = np.empty(N), np.empty(N), np.empty((N, 3))
    rn, tn, nn = np.empty(N), np.empty(N), np.empty((N, 3))
    _cylinder_resid(P, a, u, rad, r, t, n)
    A = np.empty((5, 5))
    g = np.empty(5)
    Jr = np.empty(5)
    for it in range(iters):
        wt = robust_weights(np.abs(r), it < 3)
        e1, e2 = _basis(u)
        A[:] = 0.0
        g[:] = 0.0
        for i in range(N):
            j0 = -(n[i, 0] * e1[0] + n[i, 1] * e1[1] + n[i, 2] * e1[2])
            j1 = -(n[i, 0] * e2[0] + n[i, 1] * e2[1] + n[i, 2] * e2[2])
            Jr[0], Jr[1], Jr[2], Jr[3], Jr[4] = j0, j1, j0 * t[i], j1 * t[i], -1.0
            _add_point(A, g, Jr, wt[i], r[i])
        cost = _weighted_sq(wt, r)
        accepted = False
        step = np.zeros(5)
        for _ in range(6):
            step = _damped_step(A, g, lam)
            an = a + step[0] * e1 + step[1] * e2
            un = _unit(u + step[2] * e1 + step[3] * e2)
            rad_n = min(max(rad + step[4], rmin), rmax)
            _cylinder_resid(P, an, un, rad_n, rn, tn, nn)
            if _weighted_sq(wt, rn) < cost:
                a, u, rad = an, un, rad_n
                r, rn = rn, r
                t, tn = tn, t
                n, nn = nn, n
                lam = max(lam / 3.0, 1e-7)
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            break
        s2 = step[0] ** 2 + step[1] ** 2 + step[2] ** 2 + step[3] ** 2
        if it >= 3 and math.sqrt(s2) < tol:
            break
    return a, u, rad, r, t


@_jit
def _joint_resid(P, half, c, u, v, s, rad, r, tt, hs, n) -> None:
    """Residual, coordinate along u, signed half spacing and unit offset from its own skid's
    axis (through c + sign s/2 v) of every point, into ``r``, ``tt``, ``hs``, ``n``."""
    for i in range(P.shape[0]):
        h = half[i] * s
        d0 = P[i, 0] - c[0] - h * v[0]
        d1 = P[i, 1] - c[1] - h * v[1]
        d2 = P[i, 2] - c[2] - h * v[2]
        ti = d0 * u[0] + d1 * u[1] + d2 * u[2]
        d0, d1, d2 = d0 - ti * u[0], d1 - ti * u[1], d2 - ti * u[2]
        dist = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        r[i] = dist - rad
        tt[i] = ti
        hs[i] = h
        inv = 1.0 / max(dist, 1e-12)
        n[i, 0], n[i, 1], n[i, 2] = d0 * inv, d1 * inv, d2 * inv


@_jit
def _rotated(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """x turned by the rotation vector w (Rodrigues: x cos + (k x x) sin + k (k.x)(1 - cos))."""
    th = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if th < 1e-12:
        return x.copy()
    k = w / th
    c, s = math.cos(th), math.sin(th)
    kx = _cross(k, x)
    kd = (k[0] * x[0] + k[1] * x[1] + k[2] * x[2]) * (1.0 - c)
    return x * c + kx * s + k * kd


@_jit
def joint_gn(P, sign, c0, u0, v0, s0, r0, rlo, rhi, iters, tol):
    """The damped robust Levenberg-Marquardt of :func:`gear._joint_gn`: (centre, skid
    direction, unit vector across, spacing, radius, residuals)."""
    N = P.shape[0]
    c, u, v = c0.copy(), u0.copy(), v0.copy()
    s = s0
    rad = min(max(r0, rlo), rhi)
    half = 0.5 * sign
    r, tt, hs, n = np.empty(N), np.empty(N), np.empty(N), np.empty((N, 3))
    rn, tn, hn, nn = np.empty(N), np.empty(N), np.empty(N), np.empty((N, 3))
    _joint_resid(P, half, c, u, v, s, rad, r, tt, hs, n)
    lam = 1e-3
    A = np.empty((7, 7))
    g = np.empty(7)
    Jr = np.empty(7)
    for it in range(iters):
        wt = robust_weights(np.abs(r), it < 3)
        w_ax = _cross(u, v)
        # a radius held at the top of its range (or fixed) cannot follow a step (see gear)
        j6 = 0.0 if rad >= rhi - 1e-12 else -1.0
        A[:] = 0.0
        g[:] = 0.0
        for i in range(N):
            n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
            j0 = -(n0 * v[0] + n1 * v[1] + n2 * v[2])
            Jr[0] = j0
            Jr[1] = -(n0 * w_ax[0] + n1 * w_ax[1] + n2 * w_ax[2])
            # d r / d w = sign s/2 (n x v) + t (n x u)
            h, ti = hs[i], tt[i]
            Jr[2] = h * (n1 * v[2] - n2 * v[1]) + ti * (n1 * u[2] - n2 * u[1])
            Jr[3] = h * (n2 * v[0] - n0 * v[2]) + ti * (n2 * u[0] - n0 * u[2])
            Jr[4] = h * (n0 * v[1] - n1 * v[0]) + ti * (n0 * u[1] - n1 * u[0])
            Jr[5] = j0 * half[i]
            Jr[6] = j6
            _add_point(A, g, Jr, wt[i], r[i])
        cost = _weighted_sq(wt, r)
        accepted = False
        step = np.zeros(7)
        for _ in range(6):
            step = _damped_step(A, g, lam)
            cn = c + step[0] * v + step[1] * w_ax
            un, vn = _rotated(step[2:5], u), _rotated(step[2:5], v)
            sn = s + step[5]
            rad_n = min(max(rad + step[6], rlo), rhi)
            _joint_resid(P, half, cn, un, vn, sn, rad_n, rn, tn, hn, nn)
            if _weighted_sq(wt, rn) < cost:
                c, u, v, s, rad = cn, un, vn, sn, rad_n
                r, rn = rn, r
                tt, tn = tn, tt
                hs, hn = hn, hs
                n, nn = nn, n
                lam = max(lam / 3.0, 1e-7)
                accepted = True
                break
            lam *= 4.0
        if not accepted:
            break
        if math.sqrt(np.sum(step * step)) < max(1e-7, tol if it >= 3 else 0.0):
            break
    return c, u, v, s, rad, r


@_jit
def angle_hist(q, th, bin_m):
    """Offset histograms of in-plane points ``q`` (N, 2) across every direction ``th``
    (radians): (len(th), nb) counts of ``q . (-sin th, cos th)`` in bins of ``bin_m`` from
    the least offset over all directions, and that offset. For :func:`fit._angle_hist`: with
    numpy it took three (directions x points) temporaries, the fit's largest cost on frames
    full of clutter."""
    n = q.shape[0]
    na = th.size
    lo = np.inf
    hi = -np.inf
    for a in range(na):
        s, c = -math.sin(th[a]), math.cos(th[a])
        for i in range(n):
            r = q[i, 0] * s + q[i, 1] * c
            lo = min(lo, r)
            hi = max(hi, r)
    nb = int(math.ceil((hi - lo) / bin_m)) + 1
    hist = np.zeros((na, nb))
    for a in range(na):
        s, c = -math.sin(th[a]), math.cos(th[a])
        for i in range(n):
            k = int((q[i, 0] * s + q[i, 1] * c - lo) / bin_m)
            hist[a, min(max(k, 0), nb - 1)] += 1.0
    return hist, lo


@_jit
def grid_mean_distance(xyz, v, u, radius_px, k):
    """For each pixel (v[i], u[i]) of the (H, W, 3) point image ``xyz``: the mean distance to
    its ``k`` nearest finite neighbours in the (2 radius + 1)^2 window around it (inf when it
    has none), and how many were averaged."""
    H, W = xyz.shape[0], xyz.shape[1]
    m = v.size
    mean_d = np.empty(m)
    cnt = np.zeros(m, np.int64)
    size = (2 * radius_px + 1) ** 2 - 1
    near = np.empty(size)
    for i in range(m):
        vi, ui = v[i], u[i]
        p0, p1, p2 = xyz[vi, ui, 0], xyz[vi, ui, 1], xyz[vi, ui, 2]
        c = 0
        for dy in range(-radius_px, radius_px + 1):
            y = vi + dy
            if y < 0 or y >= H:
                continue
            for dx in range(-radius_px, radius_px + 1):
                x = ui + dx
                if (dy == 0 and dx == 0) or x < 0 or x >= W:
                    continue
                e0, e1, e2 = xyz[y, x, 0] - p0, xyz[y, x, 1] - p1, xyz[y, x, 2] - p2
                dd = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                if math.isfinite(dd):
                    near[c] = dd
                    c += 1
        if c > k:
            near[:c].sort()
            c = k
        if c == 0:
            mean_d[i] = np.inf
        else:
            total = 0.0
            for j in range(c):
                total += near[j]
            mean_d[i] = total / c
        cnt[i] = c
    return mean_d, cnt


_warm = False


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel for the types the pipeline passes,
    so that the first frame's time is the frame's, not the compiler's (a few seconds once per
    installation, ~0.2 s per process after that). Idempotent."""
    global _warm
    if _warm:
        return
    P = np.array([[0.01, 0.0, 0.5], [0.0, 0.01, 0.5], [-0.01, 0.0, 0.5], [0.0, -0.01, 0.5]])
    a, u, w = np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    cylinder_gn(P, a, u, 0.01, 0.003, 0.015, 1, 1e-5)
    joint_gn(P, np.array([-1.0, -1.0, 1.0, 1.0]), a, u, w, 0.1, 0.01, 0.003, 0.015, 1, 1e-5)
    angle_hist(P[:, :2].copy(), np.array([0.0, 1.0]), 0.002)
    xyz = np.zeros((3, 3, 3), np.float32)
    idx = np.array([1], np.intp)
    grid_mean_distance(xyz, idx, idx, 1, 8)
    shared_kernels.warm_up()  # stereo's re-match, which the pipeline runs on every frame
    _warm = True


def kernels() -> dict[str, object]:
    """The compiled entry points the pipeline calls (the others are compiled into them)."""
    return {
        "cylinder_gn": cylinder_gn,
        "joint_gn": joint_gn,
        "angle_hist": angle_hist,
        "grid_mean_distance": grid_mean_distance,
    }


def cache_report() -> dict[str, object]:
    """After :func:`warm_up`: which kernels were loaded from the on-disk cache and which were
    compiled in this process (``cormorant warmup`` prints it; a station's restarted perception
    node must show no compile)."""
    return _cache_report(kernels())
