"""Landing-gear reconstruction (seed 000 Sec. II.C after eq 8): denoise, then fit the gear model.

Input: the camera-frame points of the fused mask (eq 8) and the platform plane. Output: the gear
as two parallel skids of equal radius, symmetric about the centre, or a rejection saying why.

1. Statistical outlier removal on the pixel grid: a point's neighbours are the masked pixels of a
   3 x 3 window (depth discontinuities are exactly where they disagree); a point whose mean
   distance to its ``k`` nearest such neighbours exceeds the mean + ``std`` sigma of all points
   is dropped.
2. Skid lines: points standing on the platform are seen from above as two parallel strips. A
   Hough vote over the in-plane direction finds directions where the points' offsets across it
   pile up in two strips whose separation is in the spacing prior.
3. Per skid, a cylinder fit (axis, radius) by robust Gauss-Newton; per candidate pair the priors
   are checked (radius range, equal radii, parallel axes, spacing range, both skids resting above
   the plane, the two skids level along their length = symmetric), then the joint model is fitted:
   one direction u, centre c, spacing s, radius r, axes c +- s/2 v. Its residual is the point's
   distance to its axis minus r; the centre along u is the middle of the skids' extent.

Physical definitions (shared with the simulator): centre = midpoint between the two skid axes at
the skid-axis height, direction = unit vector along the skids, spacing = distance between axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cormorant.config import GearConfig
from cormorant.perception.masks.depth import Plane


@dataclass
class GearFit:
    detected: bool
    center_m: np.ndarray | None = None
    direction: np.ndarray | None = None
    spacing_m: float | None = None
    radius_m: float | None = None
    fit_rmse_m: float | None = None
    points: int = 0
    length_m: float | None = None
    rejected: str | None = None
    inliers: np.ndarray | None = None  # (n, 3) points the final fit used
    details: dict = field(default_factory=dict)


FIT_POINTS = 1000  # per skid, for the iterative fits


# -- 1. statistical outlier removal -------------------------------------------------------------
def grid_sor(
    xyz: np.ndarray,
    mask: np.ndarray,
    k: int = 8,
    std: float = 2.0,
    radius_px: int = 1,
    max_points: int | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Keep-mask (same shape as ``mask``) after statistical outlier removal on the pixel grid.

    ``xyz`` is an (H, W, 3) image of camera-frame points (NaN where there is none). With
    ``max_points``, only that many masked pixels (a seeded random choice) are tested and kept;
    their neighbours still come from the full grid.
    """
    v, u = np.nonzero(mask)
    if v.size == 0:
        return mask.copy()
    if max_points is not None and v.size > max_points:
        pick = np.sort((rng or np.random.default_rng(0)).choice(v.size, max_points, False))
        v, u = v[pick], u[pick]
    H, W = mask.shape
    P = xyz[v, u]
    r = radius_px
    offs = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if (dy, dx) != (0, 0)]
    D = np.full((v.size, len(offs)), np.inf, dtype=np.float32)
    for j, (dy, dx) in enumerate(offs):
        vv = np.clip(v + dy, 0, H - 1)
        uu = np.clip(u + dx, 0, W - 1)
        d = np.linalg.norm(xyz[vv, uu] - P, axis=1)
        inside = (v + dy >= 0) & (v + dy < H) & (u + dx >= 0) & (u + dx < W)
        D[:, j] = np.where(inside & np.isfinite(d), d, np.inf)
    kk = min(k, len(offs))
    nearest = D if kk == len(offs) else np.partition(D, kk - 1, axis=1)[:, :kk]
    finite = np.isfinite(nearest)
    cnt = finite.sum(axis=1)
    total = np.where(finite, nearest, 0).sum(axis=1)
    mean_d = np.where(cnt > 0, total / np.maximum(cnt, 1), np.inf)
    ok = cnt >= max(2, kk // 2)
    if ok.sum() < 3:
        return np.zeros_like(mask)
    mu, sd = float(mean_d[ok].mean()), float(mean_d[ok].std())
    keep_pts = ok & (mean_d <= mu + std * sd)
    out = np.zeros_like(mask)
    out[v[keep_pts], u[keep_pts]] = True
    return out


# -- geometry helpers ---------------------------------------------------------------------------
def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    return e1, e2


def _rodrigues(w: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(w))
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * Kx @ Kx


def axis_distance(P: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Distance of points (N, 3) to the line through ``a`` along unit ``u``."""
    d = P - a
    t = d @ u
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - t * t, 0.0))


def _robust_gn(
    fun, x0: np.ndarray, iters: int = 12, eps: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt with Huber weights (scale from the MAD) and a numeric Jacobian."""
    x = x0.astype(np.float64).copy()
    lam = 1e-3
    r = fun(x)
    for _ in range(iters):
        s = 1.4826 * float(np.median(np.abs(r))) + 1e-5
        c = 1.345 * s
        a = np.abs(r)
        w = np.where(a <= c, 1.0, c / np.maximum(a, 1e-12))
        J = np.empty((r.size, x.size))
        for j in range(x.size):
            dx = np.zeros_like(x)
            dx[j] = eps
            J[:, j] = (fun(x + dx) - r) / eps
        JW = J * w[:, None]
        A = JW.T @ J
        g = JW.T @ r
        cost = float((w * r * r).sum())
        for _ in range(6):
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), -g)
            xn = x + step
            rn = fun(xn)
            if float((w * rn * rn).sum()) < cost:
                x, r, lam = xn, rn, max(lam / 3.0, 1e-7)
                break
            lam *= 4.0
        else:
            break
        if np.linalg.norm(step) < 1e-7:
            break
    return x, r


@dataclass
class Skid:
    point: np.ndarray  # a point on the axis
    u: np.ndarray  # unit axis direction
    radius: float
    rmse: float
    t_lo: float  # extent along u (relative to point)
    t_hi: float
    pts: np.ndarray  # the points the fit used
    all_pts: np.ndarray | None = None  # every point of the strip (extents, final inliers)

    @property
    def mid(self) -> np.ndarray:
        return self.point + self.u * 0.5 * (self.t_lo + self.t_hi)

    @property
    def length(self) -> float:
        return self.t_hi - self.t_lo


def _extent(t: np.ndarray) -> tuple[float, float]:
    lo, hi = np.quantile(t, [0.005, 0.995])
    return float(lo), float(hi)


def fit_cylinder(
    P: np.ndarray, a0: np.ndarray, u0: np.ndarray, r0: float, rmin: float, rmax: float
) -> Skid:
    """One skid: axis through ~a0 along ~u0, radius ~r0 (clamped to the prior's range)."""
    u0 = u0 / np.linalg.norm(u0)
    e1, e2 = _basis(u0)

    def model(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        a = a0 + x[0] * e1 + x[1] * e2
        u = u0 + x[2] * e1 + x[3] * e2
        u /= np.linalg.norm(u)
        return a, u, float(np.clip(x[4], rmin, rmax))

    def res(x: np.ndarray) -> np.ndarray:
        a, u, r = model(x)
        return axis_distance(P, a, u) - r

    x, r = _robust_gn(res, np.array([0.0, 0.0, 0.0, 0.0, r0]))
    a, u, rad = model(x)
    t = (P - a) @ u
    lo, hi = _extent(t)
    inl = np.abs(r) < max(3.0 * 1.4826 * float(np.median(np.abs(r))), 1e-3)
    rmse = float(np.sqrt(np.mean(r[inl] ** 2))) if inl.any() else float("inf")
    return Skid(a, u, rad, rmse, lo, hi, P)


# -- 2. skid lines by a Hough vote in the platform plane ----------------------------------------
@dataclass(frozen=True)
class Strip:
    """A strip of points across a direction: peak offset and bounds (plane coordinates, m)."""

    rho: float
    lo: float
    hi: float
    votes: float


def _strips(h: np.ndarray, lo: float, bin_m: float, wbin: int, rmax_bins: int) -> list[Strip]:
    """Peaks of one angle's offset histogram, each with the bounds where it stays significant."""
    nb = h.size
    cs = np.concatenate([[0.0], np.cumsum(h)])
    half = wbin // 2
    a = np.clip(np.arange(nb) - half, 0, nb)
    b = np.clip(np.arange(nb) + half + 1, 0, nb)
    sm = cs[b] - cs[a]  # votes within +- half bins
    out: list[Strip] = []
    used = np.zeros(nb, bool)
    for i in np.argsort(-sm):
        if sm[i] <= 0 or used[i]:
            continue
        peak = h[max(0, i - half) : i + half + 1].max()
        k0 = i
        while k0 > 0 and i - k0 < rmax_bins and h[k0 - 1] > 0.1 * peak:
            k0 -= 1
        k1 = i
        while k1 < nb - 1 and k1 - i < rmax_bins and h[k1 + 1] > 0.1 * peak:
            k1 += 1
        used[max(0, k0 - half) : k1 + half + 1] = True
        out.append(
            Strip(lo + (i + 0.5) * bin_m, lo + k0 * bin_m, lo + (k1 + 1) * bin_m, float(sm[i]))
        )
        if len(out) >= 6:
            break
    return out


def _strip_pairs(
    q: np.ndarray, cfg: GearConfig, angles: int = 180, bin_m: float = 0.002, top: int = 8
) -> list[tuple[float, Strip, Strip, float]]:
    """Candidate (angle, strip 1, strip 2, votes): parallel strips at a spacing of the prior.

    Best first. A pair's votes are those of its weaker strip, so both skids must be there.
    """
    th = np.linspace(0.0, np.pi, angles, endpoint=False)
    m = np.stack([-np.sin(th), np.cos(th)], axis=1)  # (A, 2) across-strip directions
    rho = q @ m.T  # (N, A)
    lo, hi = float(rho.min()), float(rho.max())
    nb = int(np.ceil((hi - lo) / bin_m)) + 1
    idx = np.clip(((rho - lo) / bin_m).astype(np.int64), 0, nb - 1)
    flat = (np.arange(angles)[None, :] * nb + idx).ravel()
    hist = np.bincount(flat, minlength=angles * nb).reshape(angles, nb).astype(np.float64)
    # votes within a skid's width (the smallest skid fits inside, a big one piles up too)
    wbin = max(3, int(round((cfg.skid_radius_min_m + cfg.skid_radius_max_m) / bin_m)) | 1)
    cs = np.cumsum(np.pad(hist, ((0, 0), (wbin, wbin))), axis=1)
    sm = cs[:, wbin + wbin // 2 : wbin + wbin // 2 + nb] - cs[:, wbin // 2 : wbin // 2 + nb]
    rmax_bins = int(np.ceil((cfg.skid_radius_max_m + 0.002) / bin_m))
    ker = np.array([0.25, 0.5, 0.25])
    cands: list[tuple[float, Strip, Strip, float]] = []
    for a in np.nonzero(sm.max(axis=1) > 0)[0]:
        strips = _strips(np.convolve(hist[a], ker, mode="same"), lo, bin_m, wbin, rmax_bins)
        for i, s1 in enumerate(strips):
            for s2 in strips[i + 1 :]:
                sep = abs(s2.rho - s1.rho)
                if cfg.spacing_min_m <= sep <= cfg.spacing_max_m:
                    a1, a2 = (s1, s2) if s1.rho < s2.rho else (s2, s1)
                    cands.append((float(th[a]), a1, a2, min(s1.votes, s2.votes)))
    cands.sort(key=lambda c: -c[3])
    # non-maximum suppression: the same pair seen from a neighbouring direction is one candidate
    kept: list[tuple[float, Strip, Strip, float]] = []
    for c in cands:
        dup = False
        for k in kept:
            dth = min(abs(c[0] - k[0]), np.pi - abs(c[0] - k[0]))
            same = abs(c[1].rho - k[1].rho) < 0.015 and abs(c[2].rho - k[2].rho) < 0.015
            if dth < np.radians(4) and same:
                dup = True
                break
        if not dup:
            kept.append(c)
        if len(kept) >= top:
            break
    cands = kept
    cands.sort(key=lambda c: -c[3])
    return cands[:top]


# -- 3. the whole reconstruction ----------------------------------------------------------------
def reconstruct(P: np.ndarray, plane: Plane | None, cfg: GearConfig) -> GearFit:
    """Fit the two-skid model to camera-frame points P (N, 3) of the fused mask, after SOR."""
    n_in = int(P.shape[0])
    if n_in < 30:
        return GearFit(False, points=n_in, rejected=None, details={"why": "too few points"})
    if plane is None:
        return GearFit(False, points=n_in, rejected="no platform plane in view to fit the skids on")
    nrm = plane.normal
    h = plane.height_m(P)
    P = P[h > 0.5 * cfg.height_min_m]
    h = h[h > 0.5 * cfg.height_min_m]
    if P.shape[0] < 30:
        return GearFit(False, points=int(P.shape[0]), details={"why": "nothing above the platform"})
    e1, e2 = _basis(nrm)
    q = np.stack([P @ e1, P @ e2], axis=1)
    qv = q if q.shape[0] <= 2500 else q[np.random.default_rng(0).choice(q.shape[0], 2500, False)]
    cands = _strip_pairs(qv, cfg)
    if not cands:
        return GearFit(
            False,
            points=int(P.shape[0]),
            rejected="structure above the platform has no two parallel strips at a skid spacing",
        )
    reasons: list[str] = []
    best: GearFit | None = None
    fitted: dict[tuple[float, Strip], Skid | None] = {}
    for theta, st1, st2, _votes in cands:
        m2 = np.array([-np.sin(theta), np.cos(theta)])
        d2 = np.array([np.cos(theta), np.sin(theta)])
        u0 = d2[0] * e1 + d2[1] * e2
        rho = q @ m2
        skids: list[Skid] = []
        for st in (st1, st2):
            if (theta, st) not in fitted:
                fitted[(theta, st)] = _fit_strip(P, h, q, rho, d2, m2, u0, st, plane, cfg)
            sk = fitted[(theta, st)]
            if sk is None:
                break
            skids.append(sk)
        if len(skids) < 2:
            reasons.append("a strip has too few points")
            continue
        why = _check_priors(skids, plane, cfg)
        if why:
            reasons.append(why)
            continue
        fit = _joint_fit(skids, cfg)
        if fit.fit_rmse_m is not None and fit.fit_rmse_m > cfg.max_fit_rmse_m:
            reasons.append(f"joint fit rmse {fit.fit_rmse_m * 1000:.1f} mm too large")
            continue
        best = fit  # candidates come best-voted first: the first that keeps the priors wins
        break
    if best is None:
        return GearFit(
            False,
            points=int(P.shape[0]),
            rejected="structure above the platform breaks the gear priors: "
            + "; ".join(reasons[:3]),
        )
    return best


def _fit_strip(
    P: np.ndarray,
    h: np.ndarray,
    q: np.ndarray,
    rho: np.ndarray,
    d2: np.ndarray,
    m2: np.ndarray,
    u0: np.ndarray,
    st: Strip,
    plane: Plane,
    cfg: GearConfig,
) -> Skid | None:
    """Cylinder fit of one strip's points (seeded from the strip and the plane)."""
    sel = (rho >= st.lo - 0.002) & (rho <= st.hi + 0.002)
    sel &= _longest_run(q @ d2, sel, gap_m=0.02)
    if sel.sum() < 20:
        return None
    Pk, hk = P[sel], h[sel]
    full_k = Pk
    if Pk.shape[0] > FIT_POINTS:  # the fit needs ~1000 points; extents use all
        pick = np.random.default_rng(len(Pk)).choice(Pk.shape[0], FIT_POINTS, False)
        Pk, hk = Pk[pick], hk[pick]
    r0 = float(np.clip(0.5 * (st.hi - st.lo), cfg.skid_radius_min_m, cfg.skid_radius_max_m))
    # axis point: strip centre in the plane, a radius below the visible top. q are coordinates
    # along e1, e2 through the camera centre, so the plane point with coordinates q is the
    # camera's foot on the plane (-offset n) plus q1 e1 + q2 e2
    e1, e2 = _basis(plane.normal)
    t0 = float(np.median(q[sel] @ d2))
    hz = max(float(np.quantile(hk, 0.9)) - r0, 0.5 * r0)
    foot = -plane.offset_m * plane.normal
    a0 = foot + e1 * (t0 * d2[0] + st.rho * m2[0]) + e2 * (t0 * d2[1] + st.rho * m2[1])
    a0 = a0 + plane.normal * hz
    sk = fit_cylinder(Pk, a0, u0, r0, cfg.skid_radius_min_m, cfg.skid_radius_max_m)
    sk.all_pts = full_k
    return sk


def _longest_run(t: np.ndarray, sel: np.ndarray, gap_m: float) -> np.ndarray:
    """Selected points forming the longest run along t with no gap wider than gap_m."""
    idx = np.nonzero(sel)[0]
    if idx.size == 0:
        return sel
    order = idx[np.argsort(t[idx])]
    ts = t[order]
    breaks = np.nonzero(np.diff(ts) > gap_m)[0]
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [ts.size]])
    k = int(np.argmax(ends - starts))
    out = np.zeros_like(sel)
    out[order[starts[k] : ends[k]]] = True
    return out


def _check_priors(sk: list[Skid], plane: Plane, cfg: GearConfig) -> str | None:
    a, b = sk
    for s in sk:
        if s.rmse > cfg.max_fit_rmse_m:
            return f"skid fit rmse {s.rmse * 1000:.1f} mm"
        if s.length < cfg.skid_length_min_m:
            return f"strip {s.length * 1000:.0f} mm long, shorter than a skid"
        if not (cfg.skid_radius_min_m < s.radius < cfg.skid_radius_max_m):
            return f"radius {s.radius * 1000:.1f} mm outside the prior"
        ha = float(plane.height_m(s.mid[None])[0])
        if ha < 0.5 * s.radius:
            return f"axis {ha * 1000:.1f} mm above the deck: flat marking, not a skid"
    if abs(a.radius - b.radius) > cfg.radius_tol_m:
        return f"unequal radii {a.radius * 1000:.1f}/{b.radius * 1000:.1f} mm"
    ang = np.degrees(np.arccos(min(1.0, abs(float(a.u @ b.u)))))
    if ang > cfg.parallel_tol_deg:
        return f"strips {ang:.1f} deg from parallel"
    u = a.u if float(a.u @ b.u) > 0 else -a.u
    dm = b.mid - a.mid
    along = abs(float(dm @ u))
    sep = float(np.linalg.norm(dm - u * (dm @ u)))
    if not (cfg.spacing_min_m <= sep <= cfg.spacing_max_m):
        return f"spacing {sep * 1000:.0f} mm outside the prior"
    if along > cfg.symmetry_tol_m:
        return f"skids offset {along * 1000:.0f} mm along their length: not symmetric"
    return None


def _joint_fit(sk: list[Skid], cfg: GearConfig) -> GearFit:
    a, b = sk
    u0 = a.u if float(a.u @ b.u) > 0 else -a.u
    u0 = u0 + (b.u if float(a.u @ b.u) > 0 else -b.u)
    u0 /= np.linalg.norm(u0)
    c0 = 0.5 * (a.mid + b.mid)
    dv = b.mid - a.mid
    dv -= u0 * (dv @ u0)
    s0 = float(np.linalg.norm(dv))
    v0 = dv / s0
    w0 = np.cross(u0, v0)
    r0 = 0.5 * (a.radius + b.radius)
    P = np.concatenate([a.pts, b.pts])
    side = np.concatenate([np.zeros(len(a.pts), bool), np.ones(len(b.pts), bool)])

    def model(x: np.ndarray):
        R = _rodrigues(x[2:5])
        u, v = R @ u0, R @ v0
        c = c0 + x[0] * v0 + x[1] * w0
        return c, u, v, x[5], float(np.clip(x[6], cfg.skid_radius_min_m, cfg.skid_radius_max_m))

    def res(x: np.ndarray) -> np.ndarray:
        c, u, v, s, r = model(x)
        da = axis_distance(P, c - 0.5 * s * v, u)
        db = axis_distance(P, c + 0.5 * s * v, u)
        return np.where(side, db, da) - r

    x, r = _robust_gn(res, np.array([0.0, 0.0, 0.0, 0.0, 0.0, s0, r0]), iters=15)
    c, u, v, s, rad = model(x)
    scale = 1.4826 * float(np.median(np.abs(r)))
    # final residuals on every strip point with the fitted model
    pa = a.all_pts if a.all_pts is not None else a.pts
    pb = b.all_pts if b.all_pts is not None else b.pts
    P = np.concatenate([pa, pb])
    side = np.concatenate([np.zeros(len(pa), bool), np.ones(len(pb), bool)])
    r = (
        np.where(side, axis_distance(P, c + 0.5 * s * v, u), axis_distance(P, c - 0.5 * s * v, u))
        - rad
    )
    inl = np.abs(r) < max(3.0 * scale, 1e-3)
    rmse = float(np.sqrt(np.mean(r[inl] ** 2)))
    # centre along the skids: middle of the two skids' extents (the gear is symmetric)
    t = (P[inl] - c) @ u
    ta, tb = t[~side[inl]], t[side[inl]]
    mids = [0.5 * sum(_extent(tt)) for tt in (ta, tb) if tt.size > 10]
    lengths = [float(np.subtract(*_extent(tt)[::-1])) for tt in (ta, tb) if tt.size > 10]
    c = c + u * float(np.mean(mids)) if mids else c
    return GearFit(
        True,
        center_m=c,
        direction=u,
        spacing_m=float(s),
        radius_m=rad,
        fit_rmse_m=rmse,
        points=int(inl.sum()),
        length_m=float(np.mean(lengths)) if lengths else None,
        inliers=P[inl],
    )
