"""Landing-gear reconstruction (seed 000 Sec. II.C after eq 8): denoise, then fit the gear model.

Input: the camera-frame points of the fused mask (eq 8) and the platform plane. Output: the gear
as two parallel skids of equal radius, symmetric about the centre, or a rejection saying why.

1. Statistical outlier removal on the pixel grid: a point's neighbours are the masked pixels of a
   3 x 3 window (depth discontinuities are exactly where they disagree); a point whose mean
   distance to its ``k`` nearest such neighbours, over its depth (the pixel footprint), exceeds
   the mean + ``std`` sigma of all points is dropped.
2. Candidate skids: each fused instance is first fitted whole as one cylinder (robust
   Gauss-Newton, analytic Jacobian). Only when no gear comes out of those are the instances that
   are not one skid split into straight strips (a Hough vote over in-plane directions of the
   points' offsets across them: a skid touching a jaw, two skids joined by struts); an instance
   whose strips hold under half its points is mesh-like (a net). Pieces of one skid split by an
   occluder are merged when collinear.
3. Pairs must keep the priors (radius range, equal radii, parallel axes, spacing range, level
   along their length = symmetric, one seen length); the best pair gets the joint model: one
   direction u, centre c, spacing s, radius r, axes c +- s/2 v; residual = distance to the axis
   minus r; the centre along u is the middle of the skids' seen extents. A pair with other
   structure over its footprint (a net draped over strips) is not trusted.

Physical definitions (shared with the simulator): centre = midpoint between the two skid axes at
the skid-axis height, direction = unit vector along the skids, spacing = distance between axes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from cormorant.config import GearConfig
from cormorant.perception.gear import kernels as kernels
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
    across: np.ndarray | None = None  # unit vector from one skid axis to the other
    details: dict = field(default_factory=dict)


FIT_POINTS = 300  # per candidate skid, for the iterative fits (extents and the joint fit use all)
JOINT_POINTS = 400  # per skid, for the joint two-skid fit
CORE_ITERS = 4  # iterations of a strip's first (core) cylinder fit
MAX_STRUCTURES = 10  # the largest fused instances considered as candidate structures
GLOBAL_DIRECTIONS = 4  # in-plane directions searched for strips over all the points
ONE_SKID = "one skid-like structure, no second skid"
PINNED_M = 1e-5  # a fitted radius this close to a bound of the prior is held by the bound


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
    P = xyz[v, u]
    kk = min(k, (2 * radius_px + 1) ** 2 - 1)
    # the one layout warmed up and cached: np.nonzero's arrays are strided views, which numba
    # would compile for anew (seconds, holding the GIL) on the first frame that is not subsampled
    v, u = np.ascontiguousarray(v, np.intp), np.ascontiguousarray(u, np.intp)
    xyz = np.ascontiguousarray(xyz, np.float32)
    mean_d, cnt = kernels.grid_mean_distance(xyz, v, u, int(radius_px), int(kk))
    # neighbouring pixels are Z/f apart on a fronto-parallel surface: compare distances in
    # pixel-footprint units, or the far end of a skid (sparser in 3D) is trimmed more than the
    # near end and its centre moves towards the camera
    mean_d = mean_d / np.maximum(np.abs(P[:, 2]), 1e-3)
    ok = cnt >= max(2, kk // 2)
    if ok.sum() < 3:
        return np.zeros_like(mask)
    mu, sd = float(mean_d[ok].mean()), float(mean_d[ok].std())
    keep_pts = ok & (mean_d <= mu + std * sd)
    out = np.zeros_like(mask)
    out[v[keep_pts], u[keep_pts]] = True
    return out


# -- geometry helpers ---------------------------------------------------------------------------
def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs ~20 times more on one pair)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to n and to each other."""
    e1 = _cross(n, np.array([1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0]))
    e1 /= math.sqrt(e1.dot(e1))
    e2 = _cross(n, e1)
    return e1, e2 / math.sqrt(e2.dot(e2))


def _f64(x) -> np.ndarray:
    """A C-contiguous float64 array of ``x``: the one type the compiled kernels take."""
    return np.ascontiguousarray(x, np.float64)


def _axis_offsets(P: np.ndarray, a: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance to the line through ``a`` along unit ``u``, coordinate along it) of points P."""
    d = P - a
    t = d @ u
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - t * t, 0.0)), t


def axis_distance(P: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Distance of points (N, 3) to the line through ``a`` along unit ``u``."""
    return _axis_offsets(P, a, u)[0]


def _joint_gn(
    P: np.ndarray,
    sign: np.ndarray,
    pose: tuple[np.ndarray, np.ndarray, np.ndarray, float, float],
    rlo: float,
    rhi: float,
    iters: int = 15,
    tol: float = 1e-5,
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, float, float], np.ndarray]:
    """The two-skid model fitted to P (N, 3): robust Levenberg-Marquardt, analytic Jacobian.

    ``pose`` = (c, u, v, s, r): centre, skid direction, unit vector across from skid a to b,
    spacing and radius; ``sign`` (N,) is -1 for a point of skid a (axis through c - s v / 2) and
    +1 for skid b. The residual is a point's distance to its skid's axis minus r. As in
    :func:`fit_cylinder`, the model is re-linearised about the current pose at every step: with n
    the unit vector from the axis to a point and t its coordinate along u, moving the axis point
    by e changes the residual by -n.e and turning u by w x u by -t n.(w x u); a turn w moves the
    axis point by sign s/2 (w x v), the spacing by sign v/2, the radius by -1. A radius held at
    the top of its range (or fixed, rlo = rhi) does not take part in a step: its column would
    make the others compensate for a change that the clip then undoes.
    Weights: Huber for three steps, then Tukey's biweight (scale from the MAD, >= 0.3 mm); stops
    once a step is under ``tol`` (10 um, and radians) after the Huber steps. The loop itself is
    compiled (:func:`gear_kernels.joint_gn`).
    """
    c, u, v, s, rad = pose
    arrays = (_f64(x) for x in (P, sign, c, u, v))
    bounds = (float(s), float(rad), float(rlo), float(rhi))
    c, u, v, s, rad, r = kernels.joint_gn(*arrays, *bounds, int(iters), float(tol))
    return (c, u, v, float(s), float(rad)), r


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
    confirmed: bool = False  # its mask was confirmed by both domains (eq 7 intersection)

    @property
    def mid(self) -> np.ndarray:
        return self.point + self.u * 0.5 * (self.t_lo + self.t_hi)

    @property
    def length(self) -> float:
        return self.t_hi - self.t_lo


def _median(x: np.ndarray) -> float:
    """Median of a 1-D array (np.median without its generic-axis overhead)."""
    n = x.size
    k = n // 2
    p = x.copy()
    if n % 2:
        p.partition(k)
        return float(p[k])
    p.partition((k - 1, k))
    return 0.5 * float(p[k - 1] + p[k])


def _quantiles(x: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """np.quantile's default (linear) quantiles of a 1-D array, by one partial sort."""
    n = x.size
    pos = [q * (n - 1) for q in qs]
    below = [math.floor(p) for p in pos]
    above = [min(n - 1, i + 1) for i in below]
    part = x.copy()
    part.partition(sorted(set(below + above)))
    lo, hi = part[below].tolist(), part[above].tolist()
    return [a + (b - a) * (p - i) for a, b, p, i in zip(lo, hi, pos, below, strict=True)]


def _extent(t: np.ndarray) -> tuple[float, float]:
    lo, hi = _quantiles(t, (0.005, 0.995))
    return lo, hi


def fit_cylinder(
    P: np.ndarray,
    a0: np.ndarray,
    u0: np.ndarray,
    r0: float,
    rmin: float,
    rmax: float,
    iters: int = 8,
    tol: float = 1e-5,
) -> Skid:
    """One skid: axis through ~a0 along ~u0, radius ~r0 (kept in the prior's range).

    Robust Gauss-Newton (Levenberg damped) with the analytic Jacobian, re-linearised about the
    current axis at every step. Residual: distance to the axis minus r. With n the unit vector
    from the axis to a point and t its coordinate along the axis, moving the axis by e (ortho-
    gonal to u) changes the residual by -n.e, tilting u towards e by -t n.e, and r by -1.
    Weights: Huber for three steps, then Tukey's biweight (scale from the MAD, >= 0.3 mm).
    Stops once a step moves the axis by less than ``tol`` (metres, and radians of tilt): 10 um
    by default, two orders below the depth noise, where the reweighting otherwise keeps taking
    ever smaller steps until the iteration limit. The loop itself is compiled
    (:func:`gear_kernels.cylinder_gn`).
    """
    a, u, rad, r, t = kernels.cylinder_gn(
        _f64(P), _f64(a0), _f64(u0), float(r0), float(rmin), float(rmax), int(iters), float(tol)
    )
    lo, hi = _extent(t)
    ab = np.abs(r)
    inl = ab < max(3.0 * 1.4826 * _median(ab), 1e-3)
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
    half_m: float = 0.0  # half width at half the peak: about the skid radius seen from above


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
        above = np.nonzero(h[k0 : k1 + 1] >= 0.5 * peak)[0]
        fw = (above[-1] - above[0] + 1) * bin_m if above.size else bin_m
        out.append(
            Strip(
                lo + (i + 0.5) * bin_m,
                lo + k0 * bin_m,
                lo + (k1 + 1) * bin_m,
                float(sm[i]),
                0.5 * fw,
            )
        )
        if len(out) >= 6:
            break
    return out


def _angle_hist(q: np.ndarray, bin_m: float, angles: int = 180):
    """Offset histograms of plane points across every direction: (angles, hist, lo)."""
    th = np.linspace(0.0, np.pi, angles, endpoint=False)
    hist, lo = kernels.angle_hist(_f64(q), th, float(bin_m))
    return th, hist, float(lo)


def split_strips(
    q: np.ndarray, cfg: GearConfig, bin_m: float = 0.002, directions: int = 2, per_dir: int = 2
) -> tuple[list[tuple[float, Strip]], float]:
    """Straight strips inside one structure: ([(direction, strip)], share of points they hold).

    Directions are where the points' offsets across them pile up most sharply (a Hough vote over
    in-plane directions, local maxima at least 10 deg apart); the strips are the peaks of that
    direction's offset histogram with their bounds. A skid touching a jaw gives two directions,
    two skids joined by struts two strips of one direction, a net many weak ones.
    """
    th, hist, lo = _angle_hist(q, bin_m)
    wbin = max(3, int(round((cfg.skid_radius_min_m + cfg.skid_radius_max_m) / bin_m)) | 1)
    cs = np.cumsum(np.pad(hist, ((0, 0), (wbin, wbin))), axis=1)
    nb = hist.shape[1]
    sm = cs[:, wbin + wbin // 2 : wbin + wbin // 2 + nb] - cs[:, wbin // 2 : wbin // 2 + nb]
    score = sm.max(axis=1)
    rmax_bins = int(np.ceil((cfg.skid_radius_max_m + 0.002) / bin_m))
    m_all = np.stack([-np.sin(th), np.cos(th)], axis=1)
    out: list[tuple[float, Strip]] = []
    held = np.zeros(q.shape[0], bool)
    taken: list[float] = []
    for a in np.argsort(-score):
        if len(taken) >= directions or score[a] < 0.15 * score.max():
            break
        if any(min(abs(th[a] - t), np.pi - abs(th[a] - t)) < np.radians(10) for t in taken):
            continue
        taken.append(float(th[a]))
        smooth = np.convolve(hist[a], np.array([0.25, 0.5, 0.25]), mode="same")
        rho = q @ m_all[a]
        for st in _strips(smooth, lo, bin_m, wbin, rmax_bins)[:per_dir]:
            if st.votes < 0.15 * score.max():
                continue
            out.append((float(th[a]), st))
            held |= (rho >= st.lo) & (rho <= st.hi)
    return out, float(held.mean()) if held.size else 0.0


# -- 3. the whole reconstruction ----------------------------------------------------------------
def reconstruct(
    P: np.ndarray,
    plane: Plane | None,
    cfg: GearConfig,
    labels: np.ndarray | None = None,
    confirmed: np.ndarray | None = None,
    end_slack: EndSlack | None = None,
    skid_place: SkidPlace | None = None,
) -> GearFit:
    """Fit the two-skid model to camera-frame points P (N, 3) of the fused mask, after SOR.

    ``labels`` (N,) says which structure each point belongs to; each is a candidate. One that is
    not a single skid is split into straight strips (two skids joined by struts, or a skid
    touching a jaw); one whose strips hold too little of it is mesh-like. ``end_slack`` tells
    how far a skid may go on beyond where it is seen to end (see :data:`EndSlack`); without it
    every end is taken as seen. ``skid_place`` says why a skid cannot lie where a candidate does
    (inside or against a jaw), when that is known.
    """
    n_in = int(P.shape[0])
    if n_in < 30:
        return GearFit(False, points=n_in, details={"why": "too few points"})
    if plane is None:
        return GearFit(False, points=n_in, rejected="no platform plane in view to fit the skids on")
    labels = np.zeros(n_in, np.int64) if labels is None else np.asarray(labels)
    confirmed = np.zeros(n_in, bool) if confirmed is None else np.asarray(confirmed, bool)
    h = plane.height_m(P)
    up = h > 0.5 * cfg.height_min_m
    P, h, labels, confirmed = P[up], h[up], labels[up], confirmed[up]
    if P.shape[0] < 30:
        return GearFit(False, points=int(P.shape[0]), details={"why": "nothing above the platform"})
    e1, e2 = _basis(plane.normal)
    q_all = np.stack([P @ e1, P @ e2], axis=1)
    skids: list[Skid] = []
    reasons: list[str] = []  # why a structure is not a skid
    near: list[str] = []  # why two skid candidates are not the gear
    to_split: list[tuple] = []
    labs, counts = np.unique(labels, return_counts=True)
    for lab in labs[np.argsort(-counts)][:MAX_STRUCTURES]:
        sel = np.flatnonzero(labels == lab)  # one index array for the four selections
        if sel.size < 40:
            continue
        Pi, hi, qi, ci = P[sel], h[sel], q_all[sel], confirmed[sel]
        # the whole structure as one skid, seeded by its principal in-plane direction
        qc = qi - qi.mean(axis=0)
        w, V = np.linalg.eigh(qc.T @ qc)
        d2 = V[:, 1]
        span = float(np.ptp(qc @ d2))
        if span < SEGMENT_MIN_M:
            reasons.append(f"{span * 1000:.0f} mm long, shorter than a skid")
            continue
        theta = float(np.arctan2(d2[1], d2[0]))
        rho = qi @ np.array([-d2[1], d2[0]])
        q02, q25, q50, q75, q98 = _quantiles(rho, (0.02, 0.25, 0.5, 0.75, 0.98))
        whole = Strip(
            float(q50),
            q02,
            q98,
            float(sel.size),
            float(q75 - q25),
        )
        sk = _fit_strip(Pi, hi, qi, theta, whole, plane, cfg, ci)
        why = _skid_problem(sk, plane, cfg)
        if why is None:
            skids.append(sk)
        elif span < cfg.skid_length_min_m or sel.size < 200:
            reasons.append(why)  # too small to hold a skid beside something else
        else:
            to_split.append((Pi, hi, qi, ci, why))
    best = _best_pair(P, skids, plane, cfg, reasons, end_slack, skid_place, near)
    if best is None and to_split:
        # second look: structures that are not one skid may hold one (a skid touching a jaw,
        # two skids joined by struts); split them into straight strips
        for Pi, hi, qi, ci, why in to_split:
            strips, share = split_strips(qi, cfg)
            if share < 0.5:
                reasons.append(f"mesh-like structure ({share:.0%} in straight strips): {why}")
                continue
            found = False
            for theta, st in strips:
                sk = _fit_strip(Pi, hi, qi, theta, st, plane, cfg, ci)
                if _skid_problem(sk, plane, cfg) is None:
                    skids.append(sk)
                    found = True
            if not found:
                reasons.append(why)
        best = _best_pair(P, skids, plane, cfg, reasons, end_slack, skid_place, near)
    if best is None and P.shape[0] >= 200:
        # third look: the skids seen in pieces between things in front of them (a net's
        # strands), each piece too short to be a candidate: straight strips over every point
        found = []
        strips, _share = split_strips(q_all, cfg, directions=GLOBAL_DIRECTIONS, per_dir=3)
        for theta, st in strips:
            sk = _fit_strip(P, h, q_all, theta, st, plane, cfg, confirmed)
            if _skid_problem(sk, plane, cfg) is None:
                found.append(sk)
        if found:
            best = _best_pair(P, skids + found, plane, cfg, reasons, end_slack, skid_place, near)
            skids += found
    if best is None:
        if not skids and not reasons:
            return GearFit(False, points=int(P.shape[0]), details={"why": "no structure"})
        others = [r for r in dict.fromkeys(reasons) if r != ONE_SKID]
        if near:
            why = "two skid-like structures, but " + "; ".join(list(dict.fromkeys(near))[:2])
        elif ONE_SKID in reasons:
            why = ONE_SKID + (f" (others: {others[0]})" if others else "")
        else:
            why = "no skid-like structure" + (": " + "; ".join(others[:3]) if others else "")
        return GearFit(False, points=int(P.shape[0]), rejected="no gear measured: " + why)
    return best


def _best_pair(
    P: np.ndarray,
    cands: list[Skid],
    plane: Plane,
    cfg: GearConfig,
    reasons: list[str],
    end_slack: EndSlack | None = None,
    skid_place: SkidPlace | None = None,
    near: list[str] | None = None,
) -> GearFit | None:
    """The joint fit of the best pair of skid candidates that keeps every prior, or None.

    Why a pair of skid candidates is not the gear goes to ``near`` (it comes closest to one),
    why a candidate is not a skid to ``reasons``."""
    near = reasons if near is None else near
    skids, why_short = _merge_collinear(list(cands), plane, cfg)
    reasons += why_short
    if skid_place is not None:
        placed = []
        for sk in skids:
            why = skid_place(sk.point + sk.u * sk.t_lo, sk.point + sk.u * sk.t_hi, sk.radius)
            if why is None:
                placed.append(sk)
            else:
                reasons.append(why)
        skids = placed
    if len(skids) == 1:
        reasons.insert(0, ONE_SKID)
    seen = [max(_end_slacks(sk, end_slack)) == 0.0 for sk in skids]
    pairs = []
    for i in range(len(skids)):
        for j in range(i + 1, len(skids)):
            why = _pair_problem(skids[i], skids[j], plane, cfg, seen[i] and seen[j])
            if why is None:
                pairs.append((min(len(skids[i].pts), len(skids[j].pts)), i, j))
            else:
                near.append(why)
    for _score, i, j in sorted(pairs, reverse=True):
        fit = _joint_fit([skids[i], skids[j]], cfg, end_slack)
        if fit.rejected:
            near.insert(0, fit.rejected)
            continue
        rad = fit.radius_m or 0.0
        if not (cfg.skid_radius_min_m + PINNED_M < rad < cfg.skid_radius_max_m - PINNED_M):
            # the joint model holds the radius inside the prior; held at a bound, it is not a gear
            near.append(f"joint fit radius {rad * 1000:.1f} mm at the bound of the skid prior")
            continue
        if fit.fit_rmse_m is not None and fit.fit_rmse_m > cfg.max_fit_rmse_m:
            near.append(f"joint fit rmse {fit.fit_rmse_m * 1000:.1f} mm")
            continue
        fit.details["skid_candidates"] = len(skids)
        return fit
    return None


def _subsample(P: np.ndarray, n: int) -> np.ndarray:
    """``n`` evenly spaced points (P is in image order: evenly spread over the structure)."""
    if P.shape[0] <= n:
        return P
    return P[np.linspace(0, P.shape[0] - 1, n).astype(np.int64)]


def _fit_strip(
    P: np.ndarray,
    h: np.ndarray,
    q: np.ndarray,
    theta: float,
    st: Strip,
    plane: Plane,
    cfg: GearConfig,
    confirmed: np.ndarray | None = None,
) -> Skid | None:
    """Cylinder fit of one strip's points, seeded from the strip's core and the plane.

    The first fit uses only the strip's core (within its half width of the peak), where a
    neighbouring structure that crosses or touches the strip contributes least; the points of
    the wider band that lie on that cylinder are then re-selected and fitted again.
    """
    d2 = np.array([np.cos(theta), np.sin(theta)])
    m2 = np.array([-np.sin(theta), np.cos(theta)])
    e1, e2 = _basis(plane.normal)
    u0 = d2[0] * e1 + d2[1] * e2
    rho = q @ m2
    t_along = q @ d2
    r0 = float(np.clip(st.half_m, cfg.skid_radius_min_m, cfg.skid_radius_max_m))
    core_w = max(st.half_m, cfg.skid_radius_min_m)
    off = np.abs(rho - st.rho)
    band = off <= 2.0 * rmax_band(cfg)
    if _longest_span(t_along, band, gap_m=0.02) < SPAN_MARGIN * SEGMENT_MIN_M:
        # the final points are a subset of this band in one run (gaps <= 20 mm), so their seen
        # length cannot exceed the band's longest run: too short to be a skid, skip the fits
        return None
    core = off <= core_w
    core &= _longest_run(t_along, core, gap_m=0.02)
    if core.sum() < 20:
        return None
    # axis point: strip centre in the plane, a radius below the visible top. q are coordinates
    # along e1, e2 through the camera centre, so the plane point with coordinates q is the
    # camera's foot on the plane (-offset n) plus q1 e1 + q2 e2
    t0 = _median(t_along[core])
    rc = _median(rho[core])
    hz = max(_quantiles(h[core], (0.9,))[0] - r0, 0.5 * r0)
    foot = -plane.offset_m * plane.normal
    a0 = foot + e1 * (t0 * d2[0] + rc * m2[0]) + e2 * (t0 * d2[1] + rc * m2[1])
    a0 = a0 + plane.normal * hz
    rmin, rmax = cfg.skid_radius_min_m, cfg.skid_radius_max_m
    # this first fit only selects the band's points for the second, which iterates fully
    P_core = P[core]
    sk = fit_cylinder(_subsample(P_core, FIT_POINTS), a0, u0, r0, rmin, rmax, iters=CORE_ITERS)
    if sk.rmse > 2.0 * cfg.max_fit_rmse_m:
        sk.all_pts = P_core
        return sk  # not a cylinder at all: no second look
    if not (rmin + PINNED_M < sk.radius < rmax - PINNED_M):
        sk.all_pts = P_core
        return sk  # its core is pinned at a bound of the radius prior: not a skid either
    # re-select: every point of the band on this cylinder, in one run along it
    dist, t_axis = _axis_offsets(P, sk.point, sk.u)
    on = band & (np.abs(dist - sk.radius) < max(3.0 * sk.rmse, 0.0015))
    on &= _longest_run(t_axis, on, gap_m=0.02)
    if on.sum() < 20:
        return None
    P_on = P[on]
    sk = fit_cylinder(_subsample(P_on, FIT_POINTS), sk.point, sk.u, sk.radius, rmin, rmax)
    sk.all_pts = P_on
    sk.confirmed = bool(confirmed is not None and confirmed[on].mean() > 0.5)
    t = (P_on - sk.point) @ sk.u
    sk.t_lo, sk.t_hi = _extent(t)
    return sk


LENGTH_RATIO_MIN = 0.8  # a symmetric gear in full view shows two skids of one length


def rmax_band(cfg: GearConfig) -> float:
    """Half width of the band around a strip whose points may belong to its skid, metres."""
    return cfg.skid_radius_max_m + 0.002


SPAN_MARGIN = 0.8  # the strip direction may differ from the fitted axis (a tilt shortens spans)


def _longest_span(t: np.ndarray, sel: np.ndarray, gap_m: float) -> float:
    """Greatest extent along t of a run of selected points with no gap wider than gap_m."""
    ts = np.sort(t[sel])
    if ts.size < 2:
        return 0.0
    breaks = np.nonzero(np.diff(ts) > gap_m)[0]
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks, [ts.size - 1]])
    return float((ts[ends] - ts[starts]).max())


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


SEGMENT_MIN_M = 0.03  # a piece of skid seen between occluders is at least this long


def _merge_collinear(
    segs: list[Skid], plane: Plane, cfg: GearConfig
) -> tuple[list[Skid], list[str]]:
    """Join pieces of one skid (split by an occluder) and keep those long enough to be a skid."""
    segs = sorted(segs, key=lambda s: -len(s.all_pts if s.all_pts is not None else s.pts))
    groups: list[list[Skid]] = []
    for s in segs:
        for g in groups:
            a = g[0]
            if np.degrees(np.arccos(min(1.0, abs(float(a.u @ s.u))))) > cfg.parallel_tol_deg:
                continue
            if float(axis_distance(s.mid[None], a.point, a.u)[0]) > max(a.radius, 0.004):
                continue
            if abs(s.radius - a.radius) > cfg.radius_tol_m:
                continue
            g.append(s)
            break
        else:
            groups.append([s])
    out: list[Skid] = []
    why: list[str] = []
    for g in groups:
        if len(g) == 1:
            sk = g[0]
        else:
            pts = np.concatenate([x.all_pts if x.all_pts is not None else x.pts for x in g])
            fit_pts = pts
            if pts.shape[0] > FIT_POINTS:
                pick = np.random.default_rng(len(pts)).choice(pts.shape[0], FIT_POINTS, False)
                fit_pts = pts[pick]
            a = g[0]
            sk = fit_cylinder(
                fit_pts, a.point, a.u, a.radius, cfg.skid_radius_min_m, cfg.skid_radius_max_m
            )
            t = (pts - sk.point) @ sk.u
            sk.t_lo, sk.t_hi = _extent(t)
            sk.all_pts = pts
            sk.confirmed = all(x.confirmed for x in g)
            w = _skid_problem(sk, plane, cfg, SEGMENT_MIN_M)
            if w is not None:
                why.append(w)
                continue
        if sk.length < cfg.skid_length_min_m:
            why.append(f"{sk.length * 1000:.0f} mm long, shorter than a skid")
            continue
        out.append(sk)
    return out, why


def _skid_problem(
    s: Skid | None, plane: Plane, cfg: GearConfig, min_len: float = SEGMENT_MIN_M
) -> str | None:
    """Why this fit is not a skid or a piece of one (None: it is)."""
    if s is None:
        return "too few points in a strip"
    if s.rmse > cfg.max_fit_rmse_m:
        return f"not a cylinder (fit rmse {s.rmse * 1000:.1f} mm)"
    if s.length < min_len:
        return f"{s.length * 1000:.0f} mm long, shorter than a skid"
    if not (cfg.skid_radius_min_m < s.radius < cfg.skid_radius_max_m):
        return f"radius {s.radius * 1000:.1f} mm outside the skid prior"
    # a skid's axis cannot be under the deck; allow half a radius for the depth noise of murky
    # water (which flattens the seen profile: larger radius, lower axis)
    ha = float(plane.height_m(s.mid[None])[0])
    if ha < -0.5 * s.radius:
        return f"axis {-ha * 1000:.1f} mm under the deck: not a skid"
    return None


def _pair_problem(
    a: Skid, b: Skid, plane: Plane, cfg: GearConfig, ends_seen: bool = True
) -> str | None:
    """Why two skids are not one gear (None: they are).

    The gear is rigid and level: its skids have equal radii, are parallel, their axes stand
    as high above the deck (``level_tol_m``) and as far apart as the priors allow.

    Seen lengths and the level of the mid-points are compared only when all four ends are in
    view (``ends_seen``): a strand or a pebble in front of an end shortens what is seen of that
    skid, not the skid. Otherwise what is seen of each must lie along the other's (the two
    seen extents overlap over at least half the shorter one), as two parts of one gear do."""
    if abs(a.radius - b.radius) > cfg.radius_tol_m:
        return f"unequal radii {a.radius * 1000:.1f}/{b.radius * 1000:.1f} mm"
    ang = np.degrees(np.arccos(min(1.0, abs(float(a.u @ b.u)))))
    if ang > cfg.parallel_tol_deg:
        return f"skids {ang:.1f} deg from parallel"
    ha, hb = (float(h) for h in plane.height_m(np.stack([a.mid, b.mid])))
    if abs(ha - hb) > cfg.level_tol_m:
        return f"skid axes {ha * 1000:.0f}/{hb * 1000:.0f} mm above the deck: not a level gear"
    u = a.u if float(a.u @ b.u) > 0 else -a.u
    dm = b.mid - a.mid
    along = abs(float(dm @ u))
    sep = float(np.linalg.norm(dm - u * (dm @ u)))
    if not (cfg.spacing_min_m <= sep <= cfg.spacing_max_m):
        return f"spacing {sep * 1000:.0f} mm outside the prior"
    if ends_seen and along > cfg.symmetry_tol_m:
        return f"skids offset {along * 1000:.0f} mm along their length: not symmetric"
    if not ends_seen:
        ta = (a.mid - a.point) @ u  # a's seen extent on u, about a.point
        half_a, half_b = 0.5 * a.length, 0.5 * b.length
        tb = ta + float(dm @ u)
        overlap = min(ta + half_a, tb + half_b) - max(ta - half_a, tb - half_b)
        if overlap < 0.5 * min(a.length, b.length):
            return f"skids offset {along * 1000:.0f} mm along their length: not side by side"
    if ends_seen and min(a.length, b.length) < LENGTH_RATIO_MIN * max(a.length, b.length):
        return (
            f"skids seen {a.length * 1000:.0f}/{b.length * 1000:.0f} mm long: one is partly "
            "hidden, or they are not a gear"
        )
    return None


def lateral_radius(s: Skid) -> float:
    """Half the skid's seen width across the line of sight (silhouette to silhouette), m."""
    P = s.all_pts if s.all_pts is not None else s.pts
    mid = s.mid
    across = _cross(s.u, mid / np.linalg.norm(mid))
    across /= np.linalg.norm(across)
    lat = (P - s.point) @ across
    lo, hi = _quantiles(lat, (0.003, 0.997))
    return 0.5 * float(hi - lo)


def _cap_reach(end_m: np.ndarray, outward: np.ndarray) -> float:
    """How far along ``outward`` (in radii) the seen surface of a round skid end reaches.

    A hemispherical cap (a tube bent or closed round at its end) shows its tip when the end faces
    the camera; when it faces away, the farthest seen point is on the silhouette circle, which
    is perpendicular to the line of sight ``w``: ``sqrt(1 - (outward . w)^2)`` radii beyond the
    cap's centre. Seen from above at an angle, the far end of a skid thus looks shorter than the
    near one, which would move the centre towards the camera by up to a third of a radius.
    """
    w = end_m / max(float(np.linalg.norm(end_m)), 1e-9)
    c = float(outward @ w)
    return 1.0 if c <= 0.0 else float(np.sqrt(max(0.0, 1.0 - c * c)))


def _skid_ends(
    P: np.ndarray,
    side: np.ndarray,
    c: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    spacing: float,
    rad: float,
    cfg: GearConfig,
) -> list[tuple[float, float] | None]:
    """Where each skid's seen extent starts and ends along u, from c (None: too few points).

    Pixels sample the near part of a skid far more densely than the far part, so quantiles or
    means along the axis are pulled towards the camera; the extreme points (the mean of the few
    outermost, after the outlier removal) are not. Round ends: see :func:`_cap_reach`.
    """
    t = (P - c) @ u
    out: list[tuple[float, float] | None] = []
    for sel, sv in ((~side, -0.5), (side, 0.5)):
        ts = t[sel]
        if ts.size <= 20:
            out.append(None)
            continue
        k = max(3, ts.size // 400)
        # the k outermost at each end, in sorted order (their means as of a full sort)
        ts.partition((k - 1, ts.size - k))
        lo, hi = float(np.sort(ts[:k]).mean()), float(np.sort(ts[-k:]).mean())
        if cfg.skid_ends == "round":
            axis_pt = c + sv * spacing * v
            lo -= rad * (1.0 - _cap_reach(axis_pt + lo * u, -u))
            hi += rad * (1.0 - _cap_reach(axis_pt + hi * u, u))
        out.append((lo, hi))
    return out


def _along_extent(
    ends: list[tuple[float, float] | None], slacks: list[tuple[float, float]]
) -> tuple[float, float] | None:
    """(offset of the gear's centre along u, skid length) from the skids' ends.

    The gear is symmetric, so its two skids end level. Each skid's seen end bounds the gear's
    end there from inside, and its slack (how far the skid may go on hidden, 0 when the deck is
    seen right beyond it) from outside: the gear's end is the mean of the ends seen exactly, else
    the middle of the interval both skids allow when that is at most ``END_SLACK_MAX_M`` wide;
    None when one side of the gear is hidden more than that (no centre along the skids).
    """
    out = []
    for k, sign in ((0, -1.0), (1, 1.0)):
        ts = [sign * e[k] for e in ends if e is not None]
        ss = [sl[k] for e, sl in zip(ends, slacks, strict=True) if e is not None]
        if not ts:
            return None
        exact = [t for t, sl in zip(ts, ss, strict=True) if sl <= 0.0]
        if exact:
            out.append(sign * float(np.mean(exact)))
            continue
        lower = max(ts)
        upper = min(t + sl for t, sl in zip(ts, ss, strict=True))
        if not math.isfinite(upper) or upper - lower > END_SLACK_MAX_M:
            return None
        out.append(sign * 0.5 * (lower + max(upper, lower)))
    lo, hi = out
    return 0.5 * (lo + hi), hi - lo


END_SLACK_MAX_M = 0.008  # a gear's end bounded within this (hidden under a strand) still counts

#: ``end_slack(end_m, outward, radius_m)``: how far (metres) a skid whose axis is seen to end at
#: the camera-frame point ``end_m``, pointing ``outward`` (unit), radius ``radius_m``, may go on
#: hidden beyond it: 0 when the deck is seen right beyond the end, inf when it cannot be told
EndSlack = Callable[[np.ndarray, np.ndarray, float], float]

#: ``skid_place(a_m, b_m, radius_m)``: why a skid whose axis runs from ``a_m`` to ``b_m`` (camera
#: frame) cannot lie there (None: it can)
SkidPlace = Callable[[np.ndarray, np.ndarray, float], str | None]


def _end_slacks(sk: Skid, end_slack: EndSlack | None) -> tuple[float, float]:
    """(slack at the start, slack at the end) of one skid candidate along its own axis."""
    if end_slack is None:
        return 0.0, 0.0
    lo = sk.point + sk.u * sk.t_lo
    hi = sk.point + sk.u * sk.t_hi
    return end_slack(lo, -sk.u, sk.radius), end_slack(hi, sk.u, sk.radius)


def _joint_fit(sk: list[Skid], cfg: GearConfig, end_slack: EndSlack | None = None) -> GearFit:
    a, b = sk
    u0 = a.u if float(a.u @ b.u) > 0 else -a.u
    u0 = u0 + (b.u if float(a.u @ b.u) > 0 else -b.u)
    u0 /= np.linalg.norm(u0)
    c0 = 0.5 * (a.mid + b.mid)
    dv = b.mid - a.mid
    dv -= u0 * (dv @ u0)
    s0 = float(np.linalg.norm(dv))
    v0 = dv / s0
    r0 = 0.5 * (a.radius + b.radius)
    rlo, rhi = cfg.skid_radius_min_m, cfg.skid_radius_max_m
    if a.confirmed and b.confirmed:
        # both masks confirmed by appearance: their silhouettes are the skids' true outline,
        # and the seen width (unbiased by the block matcher's smoothing of a small convex
        # surface, which shrinks the radius of a depth-only fit) gives the radius
        r_lat = 0.5 * (lateral_radius(a) + lateral_radius(b))
        if rlo < r_lat < rhi:
            # the seen surface stays, the axis lies the larger radius behind it: start there
            # (from the smaller radius' axis the fit can settle with the axis in front)
            sight = c0 / max(float(np.linalg.norm(c0)), 1e-9)
            c0 = c0 + sight * (r_lat - r0)
            r0 = rlo = rhi = r_lat
    pa0 = _subsample(a.all_pts if a.all_pts is not None else a.pts, JOINT_POINTS)
    pb0 = _subsample(b.all_pts if b.all_pts is not None else b.pts, JOINT_POINTS)
    P = np.concatenate([pa0, pb0])
    side = np.concatenate([np.zeros(len(pa0), bool), np.ones(len(pb0), bool)])

    sign = np.where(side, 1.0, -1.0)
    (c, u, v, s, rad), r = _joint_gn(P, sign, (c0, u0, v0, s0, r0), rlo, rhi)
    scale = 1.4826 * _median(np.abs(r))
    # final residuals on every strip point with the fitted model
    pa = a.all_pts if a.all_pts is not None else a.pts
    pb = b.all_pts if b.all_pts is not None else b.pts
    P = np.concatenate([pa, pb])
    side = np.concatenate([np.zeros(len(pa), bool), np.ones(len(pb), bool)])
    # each skid's points against its own axis
    r = (
        np.concatenate(
            [axis_distance(pa, c - 0.5 * s * v, u), axis_distance(pb, c + 0.5 * s * v, u)]
        )
        - rad
    )
    inl = np.abs(r) < max(3.0 * scale, 1e-3)
    rmse = float(np.sqrt(np.mean(r[inl] ** 2)))
    ends = _skid_ends(P[inl], side[inl], c, u, v, float(s), rad, cfg)
    slacks = []
    for e, sv in zip(ends, (-0.5, 0.5), strict=True):
        axis_pt = c + sv * float(s) * v
        if e is None or end_slack is None:
            slacks.append((0.0, 0.0))
        else:
            slacks.append(
                (end_slack(axis_pt + e[0] * u, -u, rad), end_slack(axis_pt + e[1] * u, u, rad))
            )
    extent = _along_extent(ends, slacks)
    if extent is None:
        return GearFit(
            False,
            points=int(inl.sum()),
            rejected="the skids' ends are hidden at one side (structure in front of them): "
            "no centre along the skids",
        )
    along, length = extent
    c = c + u * along
    return GearFit(
        True,
        center_m=c,
        direction=u,
        spacing_m=float(s),
        radius_m=rad,
        fit_rmse_m=rmse,
        points=int(inl.sum()),
        length_m=length,
        inliers=P[inl],
        across=v,
    )
