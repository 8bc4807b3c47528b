"""A tiny independent ray caster for gear tests (textured deck + two skid cylinders + clutter).

Independent of the simulator on purpose: the pipeline is checked against geometry written here
from first principles, so a shared mistake cannot hide. Platform frame: z up, origin at the
centre of the clamping region, skids nominally along y.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.config import GearConfig
from cormorant.perception.gear.pipeline import GearPipeline


def look_at(eye, target) -> np.ndarray:
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def _texture(rng: np.random.Generator, n: int = 1024) -> np.ndarray:
    """Multi-scale noise in [0, 1]: rich enough for block matching, not periodic."""
    t = np.zeros((n, n), np.float32)
    for s in (4, 16, 64):
        small = rng.random((n // s + 1, n // s + 1)).astype(np.float32)
        t += cv2.resize(small, (n, n), interpolation=cv2.INTER_CUBIC)[:n, :n] / 3
    return np.clip(t, 0, 1)


def _sample(tex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear texture lookup at float texel coordinates (flat arrays of one image's rays)."""
    x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0).reshape(480, -1)
    y = np.nan_to_num(y, nan=0.0, posinf=0.0, neginf=0.0).reshape(480, -1)
    return cv2.remap(tex, x, y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).ravel()


class Scene:
    def __init__(
        self,
        center_xy=(0.0, 0.0),
        yaw_rad: float = 0.0,
        spacing: float = 0.18,
        radius: float = 0.01,
        length: float = 0.26,
        gear: bool = True,
        height: float = 0.0,
        net: bool = False,
        seed: int = 1,
        round_ends: bool = False,
        pebbles: tuple[tuple[float, float, float], ...] = (),
        strands: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = (),
    ) -> None:
        rng = np.random.default_rng(seed)
        self.tex_deck = _texture(rng)
        self.tex_skid = _texture(rng, 512)
        self.center = np.array([center_xy[0], center_xy[1], radius + height])
        self.u = np.array([-np.sin(yaw_rad), np.cos(yaw_rad), 0.0])
        self.v = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
        self.spacing, self.radius, self.length = spacing, radius, length
        self.gear, self.net = gear, net
        self.round_ends = round_ends  # hemispherical caps within the length, else cut tubes
        self.pebbles = pebbles  # (x, y, radius) of spheres lying on the deck
        self.strands = strands  # (start, end) of dark threads 1 mm in radius (a net's twine)
        self.tex_pebble = _texture(rng, 256)
        self.platform_T_camera = look_at([0.0, -0.30, 0.36], [0.0, 0.0, 0.0])
        self.calib = StereoCalibration.ideal(
            640, 480, 600.0, 0.06, platform_T_camera=self.platform_T_camera
        )

    def truth_camera(self) -> tuple[np.ndarray, np.ndarray]:
        cTp = np.linalg.inv(self.platform_T_camera)
        return cTp[:3, :3] @ self.center + cTp[:3, 3], cTp[:3, :3] @ self.u

    def render(self, baseline_shift: float = 0.0) -> np.ndarray:
        K = self.calib.K_l
        H, W = 480, 640
        uu, vv = np.meshgrid(np.arange(W), np.arange(H))
        d_cam = np.stack(
            [(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1
        )
        R = self.platform_T_camera[:3, :3]
        o = self.platform_T_camera[:3, 3] + R @ np.array([baseline_shift, 0, 0])
        d = d_cam.reshape(-1, 3) @ R.T
        tbest = np.full(d.shape[0], np.inf)
        col = np.zeros((d.shape[0], 3), np.float32)
        # deck z = 0
        t = -o[2] / d[:, 2]
        ok = t > 0
        p = o + d * t[:, None]
        tx = ((p[:, 0] + 0.5) / 1.0 * 1023).astype(np.float32)
        ty = ((p[:, 1] + 0.5) / 1.0 * 1023).astype(np.float32)
        g = _sample(self.tex_deck, tx, ty)
        deck = np.stack([0.35 + 0.3 * g, 0.45 + 0.3 * g, 0.5 + 0.35 * g], -1)
        tbest = np.where(ok, t, np.inf)
        col[ok] = deck[ok]
        if self.net:  # a mesh of dark strands 12 cm above the deck, on a plane
            tn = -(o[2] - 0.12) / d[:, 2]
            pn = o + d * tn[:, None]
            on = (np.abs((pn[:, 0] * 40) % 1 - 0.5) > 0.42) | (
                np.abs((pn[:, 1] * 40) % 1 - 0.5) > 0.42
            )
            on &= (np.abs(pn[:, 0]) < 0.2) & (np.abs(pn[:, 1]) < 0.2) & (tn > 0) & (tn < tbest)
            tbest = np.where(on, tn, tbest)
            col[on] = np.array([0.12, 0.1, 0.08]) + 0.1 * g[on, None]
        if self.gear:
            for sgn in (-1.0, 1.0):
                a = self.center + sgn * 0.5 * self.spacing * self.v
                w = o - a
                dp = d - np.outer(d @ self.u, self.u)
                wp = w - (w @ self.u) * self.u
                A = (dp * dp).sum(1)
                B = 2 * (dp @ wp)
                C = wp @ wp - self.radius**2
                disc = B * B - 4 * A * C
                hit = disc > 0
                tc = np.where(hit, (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A), np.inf)
                pc = o + d * np.where(hit, tc, 0.0)[:, None]
                along = (pc - a) @ self.u
                half = 0.5 * self.length - (self.radius if self.round_ends else 0.0)
                hit &= (tc > 0) & (np.abs(along) < half) & (tc < tbest)
                if self.round_ends:
                    for end in (-1.0, 1.0):
                        e = a + end * half * self.u
                        oe = o - e
                        Bs = 2 * (d @ oe)
                        Cs = oe @ oe - self.radius**2
                        As = (d * d).sum(1)
                        ds = Bs * Bs - 4 * As * Cs
                        ts = np.where(ds > 0, (-Bs - np.sqrt(np.maximum(ds, 0))) / (2 * As), np.inf)
                        cap = (ts > 0) & (ts < np.where(hit, tc, tbest))
                        tc = np.where(cap, ts, tc)
                        hit |= cap
                    pc = o + d * np.where(hit, tc, 0.0)[:, None]
                    along = (pc - a) @ self.u
                rad = pc - a - np.outer(along, self.u)
                phi = np.arctan2(rad @ np.array([0, 0, 1.0]), rad @ self.v)
                sx = ((along / self.length + 0.5) * 511).astype(np.float32)
                sy = (((phi / (2 * np.pi)) % 1.0) * 511).astype(np.float32)
                gs = _sample(self.tex_skid, sx, sy)
                shade = 0.55 + 0.45 * np.clip(rad[:, 2] / self.radius, 0, 1)
                skid = (
                    np.stack([0.1 + 0.3 * gs, 0.35 + 0.4 * gs, 0.8 + 0.2 * gs], -1) * shade[:, None]
                )
                tbest = np.where(hit, tc, tbest)
                col[hit] = skid[hit]
        for px, py, pr in self.pebbles:  # textured spheres on the deck
            c = np.array([px, py, pr])
            oc = o - c
            b = d @ oc
            disc = b * b - (d * d).sum(1) * (oc @ oc - pr * pr)
            tp = np.where(disc > 0, (-b - np.sqrt(np.maximum(disc, 0))) / (d * d).sum(1), np.inf)
            hit = (tp > 0) & (tp < tbest)
            n = (o + d * np.where(hit, tp, 0.0)[:, None] - c) / pr
            gs = _sample(
                self.tex_pebble,
                ((np.arctan2(n[:, 1], n[:, 0]) / (2 * np.pi)) % 1.0 * 255).astype(np.float32),
                ((n[:, 2] * 0.5 + 0.5) * 255).astype(np.float32),
            )
            shade = 0.5 + 0.5 * np.clip(n[:, 2], 0, 1)
            peb = np.stack([0.2 + 0.3 * gs, 0.22 + 0.3 * gs, 0.25 + 0.3 * gs], -1) * shade[:, None]
            tbest = np.where(hit, tp, tbest)
            col[hit] = peb[hit]
        for a, b in self.strands:  # thin dark cylinders (no caps)
            a, b = np.asarray(a, float), np.asarray(b, float)
            ax = (b - a) / np.linalg.norm(b - a)
            w_ = o - a
            dp = d - np.outer(d @ ax, ax)
            wp = w_ - (w_ @ ax) * ax
            A = (dp * dp).sum(1)
            B = 2 * (dp @ wp)
            C = wp @ wp - 0.001**2
            disc = B * B - 4 * A * C
            ts = np.where(disc > 0, (-B - np.sqrt(np.maximum(disc, 0))) / (2 * A), np.inf)
            along = ((o + d * np.where(np.isfinite(ts), ts, 0.0)[:, None]) - a) @ ax
            hit = (ts > 0) & (ts < tbest) & (along >= 0) & (along <= np.linalg.norm(b - a))
            tbest = np.where(hit, ts, tbest)
            col[hit] = np.array([0.12, 0.14, 0.1])
        img = (np.clip(col, 0, 1) * 255).reshape(H, W, 3).astype(np.uint8)
        return img

    def pair(self) -> tuple[np.ndarray, np.ndarray]:
        return self.render(0.0), self.render(0.06)


@pytest.fixture(scope="module")
def nominal() -> tuple[Scene, object]:
    sc = Scene(center_xy=(0.03, -0.02), yaw_rad=np.radians(12))
    left, right = sc.pair()
    return sc, GearPipeline(sc.calib, GearConfig(skid_ends="flat")).process(left, right, 1.0)


def test_synthetic_gear_is_measured_to_the_millimetre(nominal) -> None:
    sc, fr = nominal
    r = fr.result
    assert r.detected, r.rejected
    c_true, u_true = sc.truth_camera()
    err = np.linalg.norm(np.array(r.center_m) - c_true)
    ang = np.degrees(np.arccos(min(1.0, abs(float(np.dot(r.direction, u_true))))))
    assert err < 0.002, err
    assert ang < 0.5, ang
    assert abs(r.spacing_m - sc.spacing) < 0.001
    assert r.fit_rmse_m < 0.002


def test_platform_fields_and_feasibility(nominal) -> None:
    sc, fr = nominal
    r = fr.result
    assert r.center_platform_m is not None
    assert abs(r.center_platform_m[0] - 0.03) < 0.002
    assert abs(r.center_platform_m[1] + 0.02) < 0.002
    assert abs(r.center_platform_m[2] - sc.radius) < 0.002
    assert abs(np.degrees(r.yaw_platform_rad) - 12.0) < 0.5
    assert r.feasible is True and r.phi_m < 0 and r.in_touchdown_zone
    # outer width 0.18 + 0.02 minus the 2 mm squeeze
    assert abs(r.target_gap_m - 0.198) < 0.002


def test_empty_deck_reports_nothing() -> None:
    sc = Scene(gear=False)
    r = GearPipeline(sc.calib).process(*sc.pair()).result
    assert not r.detected


def test_net_alone_is_not_a_gear() -> None:
    sc = Scene(gear=False, net=True)
    r = GearPipeline(sc.calib).process(*sc.pair()).result
    assert not r.detected


def test_round_skid_ends_put_the_centre_between_the_tips() -> None:
    """Seen from above at an angle, a round far end shows less of itself than the near one.

    With the end shape configured the centre is where the tips say; modelled as cut tubes the
    same skids put it towards the camera by a good part of a millimetre.
    """
    sc = Scene(center_xy=(0.0, 0.02), yaw_rad=np.radians(5), radius=0.009, round_ends=True)
    left, right = sc.pair()
    c_true, u_true = sc.truth_camera()
    along = {}
    for ends in ("round", "flat"):
        r = GearPipeline(sc.calib, GearConfig(skid_ends=ends)).process(left, right).result
        assert r.detected, r.rejected
        e = np.array(r.center_m) - c_true
        along[ends] = float(e @ u_true)  # u_true points away from the camera here
    assert abs(along["round"]) < 0.8e-3, along
    assert along["flat"] < along["round"] - 1.0e-3, along


def test_the_2d_source_beside_sgbm_changes_nothing(nominal) -> None:
    sc, _ = nominal
    left, right = sc.pair()
    serial = GearPipeline(sc.calib, GearConfig(skid_ends="flat", parallel_2d=False))
    beside = GearPipeline(sc.calib, GearConfig(skid_ends="flat", parallel_2d=True))
    for _ in range(2):  # the second frame searches the deck band in both
        a, b = serial.process(left, right), beside.process(left, right)
        assert a.result.center_m == b.result.center_m and a.result.points == b.result.points
        assert "mask_2d" in b.stage_ms and "mask_2d_wait" in b.stage_ms
    beside.close()
    beside.close()  # idempotent; it still works, in one thread
    c = beside.process(left, right)
    assert c.result.center_m == serial.process(left, right).result.center_m


def test_pebbles_beside_and_between_the_skids_leave_the_gear_measured() -> None:
    """Pebbles on the deck between the skids and beyond their ends (outside the jaws' sweep):
    the gear is measured as without them, and nothing blocks the jaws."""
    pebbles = ((0.02, 0.0, 0.008), (-0.03, 0.06, 0.006), (0.0, -0.1, 0.009), (0.12, 0.17, 0.01))
    bare = Scene(center_xy=(0.0, 0.01), yaw_rad=np.radians(8), radius=0.009)
    sc = Scene(center_xy=(0.0, 0.01), yaw_rad=np.radians(8), radius=0.009, pebbles=pebbles)
    c_true, _ = sc.truth_camera()
    a = GearPipeline(bare.calib, GearConfig(skid_ends="flat")).process(*bare.pair()).result
    b = GearPipeline(sc.calib, GearConfig(skid_ends="flat")).process(*sc.pair()).result
    assert a.detected and b.detected, b.rejected
    assert np.linalg.norm(np.array(b.center_m) - c_true) < 0.002
    assert np.linalg.norm(np.subtract(a.center_m, b.center_m)) < 0.001
    assert b.sweep_checked and not b.obstructions


def test_a_pebble_between_a_skid_and_a_jaw_is_reported_where_it_lies() -> None:
    """A pebble beside a skid, in the path of the (open) jaws, and a thread across the
    closing path on the other side: both are reported, with their kind and place."""
    strand = ((-0.17, 0.05, 0.02), (-0.11, -0.04, 0.012))
    sc = Scene(
        center_xy=(0.0, 0.0),
        yaw_rad=0.0,
        radius=0.009,
        pebbles=((0.14, 0.02, 0.009),),
        strands=(strand,),
    )
    r = GearPipeline(sc.calib, GearConfig(skid_ends="flat")).process(*sc.pair()).result
    assert r.detected, r.rejected
    kinds = {o.kind: o for o in r.obstructions}
    assert set(kinds) == {"debris", "strand"}, r.obstructions
    x, y, z = kinds["debris"].center_platform_m
    assert abs(x - 0.14) < 0.006 and abs(y - 0.02) < 0.006 and 0 < z < 0.018
    assert kinds["strand"].center_platform_m[0] < -0.1


def test_one_skid_alone_is_no_gear_and_says_so() -> None:
    """A single skid on the deck, nothing else: rejected with the reason, never an error."""
    sc = Scene(spacing=0.6, center_xy=(0.3, 0.0))  # the second skid far out of view
    r = GearPipeline(sc.calib).process(*sc.pair()).result
    assert not r.detected
    assert r.rejected and "one skid-like structure" in r.rejected
