"""The compiled inner loops of the gear fit, against geometry and brute force written here."""

from __future__ import annotations

import importlib.util

import numba
import numpy as np
from cormorant.perception.gear import kernels as kernels
from cormorant.perception.gear.fit import _angle_hist, _joint_gn, fit_cylinder, grid_sor


def _cylinder_points(rng, axis_pt, u, radius, n, noise_m, half_len=0.06, arc=(-2.2, 2.2)):
    """Points on the seen side (an arc of the circumference) of a cylinder, with noise."""
    u = u / np.linalg.norm(u)
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    t = rng.uniform(-half_len, half_len, n)
    phi = rng.uniform(*arc, n)
    r = radius + rng.normal(0.0, noise_m, n)
    return axis_pt + np.outer(t, u) + np.outer(r * np.cos(phi), e1) + np.outer(r * np.sin(phi), e2)


def test_cylinder_fit_recovers_axis_and_radius_despite_outliers() -> None:
    rng = np.random.default_rng(3)
    a_true = np.array([0.02, -0.01, 0.45])
    u_true = np.array([0.3, 1.0, 0.1])
    u_true /= np.linalg.norm(u_true)
    P = _cylinder_points(rng, a_true, u_true, 0.008, 300, 0.0003)
    P[:30] += rng.normal(0.0, 0.01, (30, 3))  # 10 % gross outliers
    # started 3 mm off, 6 degrees off, radius 2 mm off
    u0 = u_true + np.array([0.1, 0.0, 0.0])
    sk = fit_cylinder(P, a_true + [0.003, 0.0, 0.001], u0, 0.010, 0.003, 0.015)
    assert abs(sk.radius - 0.008) < 2e-4
    assert np.degrees(np.arccos(min(1.0, abs(float(sk.u @ u_true))))) < 0.5
    off = (sk.point - a_true) - ((sk.point - a_true) @ u_true) * u_true
    assert np.linalg.norm(off) < 3e-4  # the axis line, not a point on it
    assert sk.rmse < 6e-4


def test_cylinder_fit_holds_the_radius_inside_the_prior() -> None:
    rng = np.random.default_rng(4)
    P = _cylinder_points(rng, np.array([0.0, 0.0, 0.5]), np.array([0.0, 1.0, 0.0]), 0.02, 200, 0)
    sk = fit_cylinder(P, np.array([0.0, 0.0, 0.5]), np.array([0.0, 1.0, 0.0]), 0.01, 0.003, 0.015)
    assert sk.radius == 0.015  # a 20 mm tube is pinned at the 15 mm bound, not fitted past it


def test_joint_fit_recovers_spacing_radius_and_centre() -> None:
    rng = np.random.default_rng(5)
    c = np.array([0.01, 0.02, 0.44])
    u = np.array([0.1, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(u, [0.0, 0.0, 1.0])
    v /= np.linalg.norm(v)
    s, r = 0.16, 0.008
    pa = _cylinder_points(rng, c - 0.5 * s * v, u, r, 400, 0.0003)
    pb = _cylinder_points(rng, c + 0.5 * s * v, u, r, 400, 0.0003)
    P = np.concatenate([pa, pb])
    sign = np.concatenate([-np.ones(400), np.ones(400)])
    u0 = u + np.array([0.05, 0.0, 0.02])
    u0 /= np.linalg.norm(u0)
    v0 = np.cross(u0, [0.0, 0.0, 1.0])
    v0 /= np.linalg.norm(v0)
    cf, uf, vf, sf, rf, res = kernels.joint_gn(
        P, sign, c + [0.004, 0.0, -0.002], u0, v0, 0.15, 0.01, 0.003, 0.015, 15, 1e-5
    )
    assert abs(sf - s) < 3e-4 and abs(rf - r) < 2e-4
    assert np.degrees(np.arccos(min(1.0, abs(float(uf @ u))))) < 0.3
    off = (cf - c) - ((cf - c) @ u) * u
    assert np.linalg.norm(off) < 3e-4
    assert abs(float(vf @ uf)) < 1e-9 and abs(np.linalg.norm(vf) - 1.0) < 1e-12  # turned rigidly
    assert res.shape == (800,) and np.median(np.abs(res)) < 4e-4


def test_joint_fit_with_a_fixed_radius_keeps_it() -> None:
    rng = np.random.default_rng(6)
    u, v = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    c = np.array([0.0, 0.0, 0.45])
    P = np.concatenate(
        [
            _cylinder_points(rng, c - 0.08 * v, u, 0.008, 200, 0.0002),
            _cylinder_points(rng, c + 0.08 * v, u, 0.008, 200, 0.0002),
        ]
    )
    sign = np.repeat([-1.0, 1.0], 200)
    *_, rf, _ = kernels.joint_gn(P, sign, c, u, v, 0.17, 0.009, 0.009, 0.009, 15, 1e-5)
    assert rf == 0.009


def test_small_solve_matches_lapack() -> None:
    rng = np.random.default_rng(7)
    for n in (5, 7):
        for _ in range(20):
            M = rng.normal(size=(n, n))
            A = M @ M.T + n * np.eye(n)
            b = rng.normal(size=n)
            np.testing.assert_allclose(kernels._solve(A, b), np.linalg.solve(A, b), rtol=1e-10)
    A = np.array([[0.0, 1.0], [1.0, 0.0]])  # needs a row swap
    np.testing.assert_allclose(kernels._solve(A, np.array([2.0, 3.0])), [3.0, 2.0])


def test_robust_weights_are_huber_and_tukey() -> None:
    ab = np.array([0.0, 0.0001, 0.0002, 0.001, 0.002, 0.01])
    sc = max(1.4826 * np.median(ab), 3e-4)
    k = 1.345 * sc
    np.testing.assert_allclose(
        kernels.robust_weights(ab, True), np.minimum(1.0, k / np.maximum(ab, 1e-30))
    )
    x = ab / (4.685 * sc)
    np.testing.assert_allclose(
        kernels.robust_weights(ab, False), np.where(x < 1, (1 - x**2) ** 2, 0.0)
    )


def test_grid_mean_distance_matches_brute_force() -> None:
    rng = np.random.default_rng(8)
    H, W = 12, 15
    xyz = rng.normal(size=(H, W, 3)).astype(np.float32)
    xyz[rng.random((H, W)) < 0.3] = np.nan
    v, u = (np.ascontiguousarray(a) for a in np.nonzero(np.isfinite(xyz[..., 2])))
    for k in (3, 8):
        mean_d, cnt = kernels.grid_mean_distance(xyz, v, u, 1, k)
        for i in range(v.size):
            d = []
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    y, x = v[i] + dy, u[i] + dx
                    if (dy or dx) and 0 <= y < H and 0 <= x < W and np.isfinite(xyz[y, x, 2]):
                        d.append(
                            float(np.linalg.norm(xyz[y, x].astype(np.float64) - xyz[v[i], u[i]]))
                        )
            d = sorted(d)[:k]
            assert cnt[i] == len(d)
            if d:
                assert abs(mean_d[i] - np.mean(d)) < 1e-6
            else:
                assert mean_d[i] == np.inf


def test_angle_hist_matches_the_numpy_histograms() -> None:
    """The compiled offset histograms of the strip vote: the counts numpy's bincount gives over
    the same offsets (points kept off the bins' edges, where rounding may differ)."""
    rng = np.random.default_rng(12)
    q = rng.uniform(-0.1, 0.1, (500, 2))
    th = np.linspace(0.0, np.pi, 36, endpoint=False)
    bin_m = 0.002
    rho = q[:, :1] * -np.sin(th) + q[:, 1:] * np.cos(th)  # (N, directions), as the loop
    lo = float(rho.min())
    frac = ((rho - lo) / bin_m) % 1.0
    edge = ((frac < 1e-6) | (frac > 1.0 - 1e-6)).any(axis=1) & (rho.min(axis=1) > lo)
    q, rho = q[~edge], rho[~edge]
    hist, lo_k = kernels.angle_hist(np.ascontiguousarray(q), th, bin_m)
    assert lo_k == float(rho.min())
    nb = int(np.ceil((rho.max() - lo_k) / bin_m)) + 1
    idx = np.clip(((rho - lo_k) / bin_m).astype(np.int64), 0, nb - 1)
    for a in range(th.size):
        assert np.array_equal(hist[a], np.bincount(idx[:, a], minlength=nb).astype(float))
    th_f, hist_f, lo_f = _angle_hist(q, bin_m, angles=36)  # the fit's wrapper: the same
    assert np.array_equal(th_f, th) and np.array_equal(hist_f, hist) and lo_f == lo_k


def test_grid_sor_drops_a_flying_pixel_and_keeps_the_surface() -> None:
    H, W = 20, 20
    vv, uu = np.mgrid[0:H, 0:W]
    z = 0.5 + 0.0005 * uu  # a gently sloped surface, ~0.8 mm pixels at 0.5 m
    xyz = np.stack([(uu - 10) * z / 600.0, (vv - 10) * z / 600.0, z], axis=-1).astype(np.float32)
    xyz[10, 10, 2] += 0.05  # one pixel 5 cm off the surface (a mixed pixel at an edge)
    mask = np.ones((H, W), bool)
    keep = grid_sor(xyz, mask, k=8, std=2.0)
    gone = {tuple(p) for p in np.argwhere(~keep)}
    # the flier, and its 8 neighbours, whose mean distance it raised
    flier = {(10 + dy, 10 + dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)}
    corners = {(0, 0), (0, W - 1), (H - 1, 0), (H - 1, W - 1)}  # 3 neighbours < k / 2: untested
    assert gone == flier | corners


def test_without_a_writable_cache_directory_the_kernels_still_compile(monkeypatch) -> None:
    """Under a read-only systemd unit without its cache directory numba finds nowhere to cache;
    the module then compiles in each process instead of failing at import."""
    real = numba.njit

    def njit(*args, cache: bool = False, **kw):
        if cache:
            raise RuntimeError("cannot cache function: no locator available for file")
        return real(*args, **kw)

    monkeypatch.setattr(numba, "njit", njit)
    spec = importlib.util.spec_from_file_location("gear_kernels_uncached", kernels.__file__)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    np.testing.assert_allclose(mod._solve(np.diag([2.0, 4.0]), np.array([2.0, 4.0])), [1.0, 1.0])


def test_every_call_uses_the_one_signature_warmed_up() -> None:
    """A kernel met with a new argument type (a strided view, another dtype) compiles again at
    that moment, for seconds and holding the GIL, stalling every thread of the process (the gear
    node shares it with the charts and the simulator). The wrappers give the kernels one type."""
    kernels.warm_up()
    rng = np.random.default_rng(9)
    xyz = rng.normal(size=(30, 30, 3))  # float64, where the pipeline's image is float32
    small = np.zeros((30, 30), bool)
    small[5:9, 5:9] = True  # too few points to be subsampled: np.nonzero's strided arrays
    grid_sor(xyz, small)
    grid_sor(xyz.astype(np.float32), np.ones((30, 30), bool), max_points=50)
    P = _cylinder_points(rng, np.array([0.0, 0.0, 0.5]), np.array([0.0, 1.0, 0.0]), 0.008, 400, 0)
    fit_cylinder(P[::2], [0.0, 0.0, 0.5], (0.0, 1.0, 0.0), 0.01, 0.003, 0.015, iters=4)
    fit_cylinder(
        P.astype(np.float32), np.zeros(3, np.float32), np.array([0, 1, 0]), 0.01, 0.003, 0.015
    )
    sign = np.repeat([-1, 1], 100)  # integers
    pose = (
        np.array([0.0, 0.0, 0.5]),
        np.array([0.0, 1.0, 0.0]),
        np.array([1.0, 0.0, 0.0]),
        0.1,
        0.01,
    )
    _joint_gn(P[:200], sign, pose, 0.003, 0.015)
    _angle_hist(P[::3, :2], 0.002)  # a strided view
    _angle_hist(P[:50, :2].astype(np.float32), 0.002)
    for name in ("cylinder_gn", "joint_gn", "grid_mean_distance", "angle_hist"):
        assert len(getattr(kernels, name).signatures) == 1, (
            name,
            getattr(kernels, name).signatures,
        )


def test_every_kernel_releases_the_gil() -> None:
    """A compiled fit runs beside the process's other threads (the node's bus callbacks)."""
    for name, k in kernels.kernels().items():
        assert k.targetoptions.get("nogil") is True, name  # type: ignore[attr-defined]


def test_a_restarted_process_loads_the_kernels_from_the_cache() -> None:
    """After the installation's `cormorant warmup`, a perception node that starts (or is
    restarted by its supervisor) compiles nothing: every kernel comes from the disk cache."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    exe = str(Path(sys.executable).parent / "cormorant")
    first = subprocess.run([exe, "warmup"], capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    again = subprocess.run([exe, "warmup"], capture_output=True, text=True, timeout=120)
    report = json.loads(again.stdout)
    from cormorant.perception import kernels as shared_kernels
    from cormorant.sim import render_kernels

    # perception's shared kernels, the gear fits and the renderer
    every = [*shared_kernels.kernels(), *kernels.kernels(), *render_kernels.kernels()]
    assert report["compiled"] == [] and sorted(report["loaded"]) == sorted(every)
