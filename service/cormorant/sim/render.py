"""The stereo renderer: vectorised ray casting of analytic primitives, then water optics.

Each camera is rendered as an ideal pinhole image with its own intrinsics (``K_l`` / ``K_r``) and,
when the calibration has distortion, remapped through the distortion model once at the end, so
the published images are the UNRECTIFIED images the calibration describes.

Pipeline for one camera:

1. background planes (platform deck, seabed, station face) by homography (``cv2.warpPerspective``)
   and an exact per-pixel range; cached while the camera and the planes do not move (the UAAV
   station's camera is fixed, so its deck is rendered once);
2. the water model on the background, per channel: ``I = J e^(-c d) + A (1 - e^(-c d))`` with
   ``d`` the range along the ray (attenuation ``c`` and veiling light ``A`` from the scenario);
3. solid primitives (capsules, boxes, spheres) intersected only inside the image rectangle their
   bounding points project to, z-tested against the range buffer, shaded (Lambert, light at the
   camera), textured in their own surface coordinates (so both cameras see the same texture),
   then attenuated at their own range;
4. particles (marine snow, bubble rings) and thin lines (a net) drawn at their projected size;
5. forward-scattering blur, the lens distortion, then sensor noise from a pre-drawn bank.

The right camera is drawn in a worker thread while the calling thread draws the left
(:attr:`StereoRenderer.parallel`): what a render spends its time in (the compiled capsule kernel,
``nogil``; OpenCV's warps, blur, remap and saturating adds; numpy's whole-array operations)
runs without the GIL, so on two cores a pair takes about the time of one image. The two cameras
share nothing they write (each has its own caches, keyed by camera), and each image's noise is
drawn from the generator before either is drawn, in camera order, so a pair is the same, bit
for bit, as drawn one camera after the other.

Every random choice comes from the generator it is given.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import cv2
import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.sim import geometry as g
from cormorant.sim import render_kernels

# --------------------------------------------------------------------------------------------
# primitives (poses and points in the scene frame)


@dataclass
class Plane:
    """A textured rectangle: the local z = 0 plane of ``scene_T_plane``; texel (0, 0) sits at
    local (x0_m, y0_m) and texel (i, j) at (x0 + i texel, y0 + j texel)."""

    scene_T_plane: np.ndarray
    texture: np.ndarray  # (h, w, 3) uint8 BGR
    texel_m: float
    x0_m: float
    y0_m: float
    key: str = ""  # identity of the texture, for the background cache
    _bgra: np.ndarray | None = field(default=None, repr=False)

    @property
    def bgra(self) -> np.ndarray:
        """The texture with an opaque alpha channel (what the warp carries as the mask)."""
        if self._bgra is None:
            h, w = self.texture.shape[:2]
            self._bgra = np.dstack([self.texture[..., :3], np.full((h, w), 255, np.uint8)])
        return self._bgra


@dataclass
class Capsule:
    """A cylinder with hemispherical ends from ``a`` to ``b`` (skids, poles)."""

    a: np.ndarray
    b: np.ndarray
    radius_m: float
    color_bgr: tuple[float, float, float]
    detail: np.ndarray  # (n, n) float32 in [0, 1]
    texel_m: float = 0.0008
    contrast: float = 0.6


@dataclass
class Box:
    """An oriented box of half sizes ``half_m`` at ``scene_T_box`` (jaws, marker box, debris)."""

    scene_T_box: np.ndarray
    half_m: tuple[float, float, float]
    color_bgr: tuple[float, float, float]
    detail: np.ndarray
    texel_m: float = 0.0008
    contrast: float = 0.6


@dataclass
class Sphere:
    """A glowing sphere (an LED ball): ``emission_bgr`` may exceed 255 (it saturates)."""

    center: np.ndarray
    radius_m: float
    emission_bgr: tuple[float, float, float]


@dataclass
class Particles:
    """Points drawn at their projected size: ``kind`` snow (specks) or bubble (bright rings)."""

    positions: np.ndarray  # (n, 3)
    radii_m: np.ndarray  # (n,)
    kind: str = "snow"
    brightness: np.ndarray | None = None  # (n,) in [0, 1]


@dataclass
class Lines:
    """Polylines of 3D points (a net's threads), drawn dark at their projected thickness."""

    polylines: list[np.ndarray]  # each (k, 3)
    radius_m: float
    color_bgr: tuple[float, float, float]


@dataclass
class Scene:
    """What one frame shows; ``planes`` form the (cacheable) background."""

    planes: list[Plane] = field(default_factory=list)
    #: solids that rarely move (clamp jaws): drawn into the cached background
    background: list[Capsule | Box | Sphere] = field(default_factory=list)
    solids: list[Capsule | Box | Sphere] = field(default_factory=list)
    particles: list[Particles] = field(default_factory=list)
    lines: list[Lines] = field(default_factory=list)


@dataclass(frozen=True)
class WaterOptics:
    attenuation_per_m: tuple[float, float, float]
    backscatter_bgr: tuple[float, float, float]
    noise_dn: float = 2.0
    blur_px: float = 0.0


@dataclass(frozen=True)
class RenderSetup:
    """What a :class:`StereoRenderer` is built from, so that another process builds the same one.

    The sensor noise comes from ``numpy.random.SeedSequence(seed, spawn_key=spawn_key)``: the
    world's own render stream, named rather than handed over. ``static_camera`` allows the ray
    caches of a camera that never moves in the scene (the UAAV station's mast).
    """

    calibration: StereoCalibration
    optics: WaterOptics
    seed: int
    spawn_key: tuple[int, ...] = ()
    static_camera: bool = False

    def make(self) -> StereoRenderer:
        rng = np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=self.spawn_key))
        renderer = StereoRenderer(self.calibration, self.optics, rng)
        renderer.static_camera = self.static_camera
        return renderer


# --------------------------------------------------------------------------------------------


class _Camera:
    """Per-camera constants: intrinsics, unit rays, distortion map, noise bank."""

    def __init__(self, K: np.ndarray, D: np.ndarray, size: tuple[int, int]) -> None:
        w, h = size
        self.K = K.astype(np.float64)
        self.w, self.h = w, h
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        x = (u - K[0, 2]) / K[0, 0]
        y = (v - K[1, 2]) / K[1, 1]
        n = np.sqrt(x * x + y * y + 1.0)
        self.rx = (x / n).astype(np.float32)
        self.ry = (y / n).astype(np.float32)
        self.rz = (1.0 / n).astype(np.float32)
        self.dist_map: tuple[np.ndarray, np.ndarray] | None = None
        D = np.asarray(D, dtype=np.float64).ravel()
        if np.any(np.abs(D) > 0):
            # for each distorted (published) pixel, where it lies in the ideal pinhole image
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            und = cv2.undistortPoints(pts, self.K, D, P=self.K).reshape(h, w, 2)
            self.dist_map = (
                und[..., 0].astype(np.float32),
                und[..., 1].astype(np.float32),
            )


class StereoRenderer:
    """Renders the left and right images of a :class:`Scene` for a calibrated rig."""

    def __init__(
        self,
        calibration: StereoCalibration,
        optics: WaterOptics,
        rng: np.random.Generator,
        noise_bank: int = 8,
    ) -> None:
        render_kernels.warm_up()  # from the on-disk cache: no frame waits for the compiler
        self.calibration = calibration
        self.optics = optics
        self.rng = rng
        size = calibration.size
        self.cams = [
            _Camera(calibration.K_l, calibration.D_l, size),
            _Camera(calibration.K_r, calibration.D_r, size),
        ]
        right_T_left = g.pose(calibration.R, calibration.T.ravel())
        self.left_T_right = g.inv(right_T_left)
        self.c = np.asarray(optics.attenuation_per_m, np.float32)
        self.A = np.asarray(optics.backscatter_bgr, np.float32)
        w, h = size
        self._noise: list[tuple[np.ndarray, np.ndarray]] | None = None
        if optics.noise_dn > 0:
            # each noise image as its positive and negative parts, so that adding it is two
            # saturating uint8 operations
            self._noise = []
            for _ in range(noise_bank):
                n = rng.standard_normal((h, w, 3), dtype=np.float32) * np.float32(optics.noise_dn)
                n = np.clip(np.round(n), -127, 127)
                self._noise.append(
                    (np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8))
                )
        #: the cameras do not move in the scene (the UAAV station's mast): enables ray caches
        self.static_camera = False
        self._dir_cache: dict[tuple[int, bytes], tuple[np.ndarray, ...]] = {}
        self._plane_cache: dict[int, tuple[bytes, np.ndarray, np.ndarray]] = {}
        self._bg_cache: dict[int, tuple[bytes, np.ndarray, np.ndarray]] = {}
        self._u8_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last_bg_key: dict[int, bytes] = {}
        #: draw the right image in a worker thread while this one draws the left (see the
        #: module docstring); False draws them one after the other, with the same result
        self.parallel = True
        self._worker: ThreadPoolExecutor | None = None

    # -- public ----------------------------------------------------------------------------
    def render(self, scene_T_camera: np.ndarray, scene: Scene) -> tuple[np.ndarray, np.ndarray]:
        """Left and right BGR uint8 images; ``scene_T_camera`` is the LEFT camera's pose."""
        cTs = [g.inv(scene_T_camera), g.inv(scene_T_camera @ self.left_T_right)]
        # the noise of each image, drawn here in camera order: the generator is not shared
        # with the worker, and the pair does not depend on which image finishes first
        noise = [self._noise_pick(), self._noise_pick()]
        if not self.parallel:
            left = self._render_one(0, self.cams[0], cTs[0], scene, noise[0])
            return left, self._render_one(1, self.cams[1], cTs[1], scene, noise[1])
        if self._worker is None:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix="render-right")
        right = self._worker.submit(self._render_one, 1, self.cams[1], cTs[1], scene, noise[1])
        try:
            left = self._render_one(0, self.cams[0], cTs[0], scene, noise[0])
        finally:
            right_img = right.result()  # never left running into the next frame
        return left, right_img

    def close(self) -> None:
        """Let the worker thread go (a renderer no longer used lets it go when collected)."""
        if self._worker is not None:
            self._worker.shutdown(wait=True)
            self._worker = None

    def _noise_pick(self) -> tuple[np.ndarray, np.ndarray] | None:
        if self._noise is None:
            return None
        return self._noise[int(self.rng.integers(len(self._noise)))]

    def range_image(self, scene_T_camera: np.ndarray, scene: Scene, which: int = 0) -> np.ndarray:
        """Range along each ray (m, inf = open water) of the pinhole image (tests, truth)."""
        poses = [scene_T_camera, scene_T_camera @ self.left_T_right]
        cam = self.cams[which]
        cTs = g.inv(poses[which])
        _, rng_buf = self._background(which, cam, cTs, scene.planes, scene.background)
        rng_buf = rng_buf.copy()
        col = np.zeros((cam.h, cam.w, 3), np.float32)
        for s in scene.solids:
            self._solid(cam, cTs, s, col, rng_buf, attenuate=False)
        return rng_buf

    # -- one camera ------------------------------------------------------------------------
    def _render_one(
        self,
        idx: int,
        cam: _Camera,
        cTs: np.ndarray,
        scene: Scene,
        noise: tuple[np.ndarray, np.ndarray] | None,
    ) -> np.ndarray:
        # slow solids (the jaws) join the cached background once they stop; while they move
        # they are cast with the moving solids, which spares re-making the whole background
        skey = b"".join(_solid_key(s) for s in scene.background)
        moving = skey != self._last_bg_key.get(idx)
        self._last_bg_key[idx] = skey
        if moving:
            img, rng_buf = self._background(idx, cam, cTs, scene.planes)
            extra = scene.background
        else:
            img, rng_buf = self._background(idx, cam, cTs, scene.planes, scene.background)
            extra = []
        u8 = self._u8_cache.get(idx)
        if u8 is None or u8[0] is not img:  # the background's 8-bit image, made once
            u8 = (img, np.clip(img + 0.5, 0, 255).astype(np.uint8))
            self._u8_cache[idx] = u8
        out = u8[1].copy()
        rng_buf = rng_buf.copy()
        for s in (*extra, *scene.solids):  # moving solids straight into the 8-bit image
            self._solid(cam, cTs, s, out, rng_buf, attenuate=True)
        for lines in scene.lines:
            self._lines(cam, cTs, lines, out, rng_buf)
        for p in scene.particles:
            self._particles(cam, cTs, p, out, rng_buf)
        if self.optics.blur_px > 0:
            out = cv2.GaussianBlur(out, (0, 0), self.optics.blur_px)
        if cam.dist_map is not None:
            out = cv2.remap(
                out, cam.dist_map[0], cam.dist_map[1], cv2.INTER_LINEAR, cv2.BORDER_REPLICATE
            )
        if noise is not None:  # sensor noise is per published pixel: after the lens
            pos, neg = noise
            out = cv2.subtract(cv2.add(out, pos), neg)
        return out

    def _background(
        self,
        idx: int,
        cam: _Camera,
        cTs: np.ndarray,
        planes: list[Plane],
        solids: list[Capsule | Box | Sphere] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Attenuated background colour (float32) and range: the planes (cached while the
        camera and the planes stay put), then the slow solids (cached while they stay put)."""
        solids = solids or []
        key = cTs.tobytes() + b"".join(p.scene_T_plane.tobytes() + p.key.encode() for p in planes)
        hit = self._plane_cache.get(idx)
        if hit is not None and hit[0] == key:
            col, rng_buf = hit[1], hit[2]
        else:
            h, w = cam.h, cam.w
            col = np.zeros((h, w, 3), np.float32)
            rng_buf = np.full((h, w), np.inf, np.float32)
            for p in planes:
                self._plane(cam, cTs, p, col, rng_buf)
            T = np.exp(-np.minimum(rng_buf, 1e3)[..., None] * self.c)
            col = self.A + (col - self.A) * T
            self._plane_cache[idx] = (key, col, rng_buf)
            self._bg_cache.pop(idx, None)
        if not solids:
            return col, rng_buf
        skey = b"".join(_solid_key(s) for s in solids)
        hit = self._bg_cache.get(idx)
        if hit is not None and hit[0] == skey:
            return hit[1], hit[2]
        col = col.copy()
        rng_buf = rng_buf.copy()
        for s in solids:
            self._solid(cam, cTs, s, col, rng_buf, attenuate=True)
        self._bg_cache[idx] = (skey, col, rng_buf)
        return col, rng_buf

    def _plane(
        self, cam: _Camera, cTs: np.ndarray, p: Plane, col: np.ndarray, rng_buf: np.ndarray
    ) -> None:
        cTp = cTs @ p.scene_T_plane
        R, org = cTp[:3, :3], cTp[:3, 3]
        e1, e2, n = R[:, 0], R[:, 1], R[:, 2]
        denom = cam.rx * np.float32(n[0]) + cam.ry * np.float32(n[1]) + cam.rz * np.float32(n[2])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(n @ org) / denom
        origin = org + p.x0_m * e1 + p.y0_m * e2
        H = cam.K @ np.column_stack([p.texel_m * e1, p.texel_m * e2, origin])
        tex = p.bgra
        warped = cv2.warpPerspective(
            tex, H, (cam.w, cam.h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        m = (warped[..., 3] > 128) & (t > 0) & (t < rng_buf)
        col[m] = warped[..., :3][m]
        rng_buf[m] = t[m]

    # -- solids ----------------------------------------------------------------------------
    def _roi(self, cam: _Camera, pts_c: np.ndarray, pad: int = 3) -> tuple[int, int, int, int]:
        """Image rectangle (u0, v0, u1, v1) covering camera-frame points; empty if behind."""
        return self._rois(cam, pts_c[None], pad)[0]

    def _rois(
        self, cam: _Camera, pts_c: np.ndarray, pad: int = 3
    ) -> list[tuple[int, int, int, int]]:
        """The image rectangle (u0, v0, u1, v1) covering each group of camera-frame points
        ``pts_c[i]`` (groups x points x 3): empty when the group is wholly behind the camera, the
        whole image when partly. One vectorised pass for all groups: a capsule is cast in six
        rectangles, in both images at 30 Hz, and numpy's overhead per call was most of it."""
        z = pts_c[..., 2]
        behind = z <= 0.005
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pts_c[..., :2] / z[..., None]) * np.diag(cam.K)[:2] + cam.K[:2, 2]
        lo = np.floor(uv.min(axis=1)) - pad
        hi = np.ceil(uv.max(axis=1)) + pad + 1
        out = []
        for i in range(pts_c.shape[0]):
            if behind[i].all():
                out.append((0, 0, 0, 0))
            elif behind[i].any():
                out.append((0, 0, cam.w, cam.h))
            else:
                u0 = int(max(0, lo[i, 0]))
                v0 = int(max(0, lo[i, 1]))
                u1 = int(min(cam.w, hi[i, 0]))
                v1 = int(min(cam.h, hi[i, 1]))
                out.append((u0, v0, max(u0, u1), max(v0, v1)))
        return out

    def _solid(
        self,
        cam: _Camera,
        cTs: np.ndarray,
        s: Capsule | Box | Sphere,
        col: np.ndarray,
        rng_buf: np.ndarray,
        attenuate: bool,
    ) -> None:
        if isinstance(s, Sphere):
            c = g.apply(cTs, s.center)
            corners = c + s.radius_m * _CUBE
            roi = self._roi(cam, corners)
            fn = self._sphere_hits
            args: tuple = (c, s)
        elif isinstance(s, Capsule):
            a, b = g.apply(cTs, s.a), g.apply(cTs, s.b)
            # a long, slanted capsule: cast in a few boxes along its length, not in one big one
            n = 6 if min(a[2], b[2]) > 0.05 else 1
            ends = a + (b - a) * (np.arange(n + 1) / n)[:, None]
            cube = s.radius_m * _CUBE
            pts = np.concatenate([ends[:-1, None] + cube, ends[1:, None] + cube], axis=1)
            up_c = cTs[:3, 2].copy()  # the scene's z axis in the camera frame
            frame = self._capsule_frame(a, b, s, up_c)
            for roi in self._rois(cam, pts):
                self._capsule(cam, roi, a, b, s, frame, col, rng_buf, attenuate)
            return
        else:
            cTb = cTs @ s.scene_T_box
            half = np.asarray(s.half_m, np.float64)
            # a long box (a jaw): cast in slices along its longest side
            k = int(np.argmax(half))
            n = 4 if half[k] > 2.5 * np.partition(half, 1)[1] else 1
            for i in range(n):
                lo, hi = -half[k] + 2 * half[k] * i / n, -half[k] + 2 * half[k] * (i + 1) / n
                box = _CUBE * half
                box[:, k] = np.where(_CUBE[:, k] < 0, lo, hi)
                roi = self._roi(cam, g.apply(cTb, box))
                self._cast(cam, roi, self._box_hits, (cTb, s, cam), col, rng_buf, attenuate)
            return
        self._cast(cam, roi, fn, args, col, rng_buf, attenuate)

    def _cast(self, cam, roi, fn, args, col, rng_buf, attenuate: bool) -> None:
        """Intersect the rays of one image rectangle, z-test, shade, attenuate, write."""
        u0, v0, u1, v1 = roi
        if u1 <= u0 or v1 <= v0:
            return
        rx, ry, rz = cam.rx[v0:v1, u0:u1], cam.ry[v0:v1, u0:u1], cam.rz[v0:v1, u0:u1]
        t, hitm, colour = fn(rx, ry, rz, roi, *args)
        if colour is None:
            return
        sub_r = rng_buf[v0:v1, u0:u1]
        tm = t[hitm]  # row-major order, as ``colour``
        keep = tm < sub_r[hitm]
        if not keep.any():
            return
        m = hitm.copy()
        m[hitm] = keep  # hit and in front of what is there
        tm, cm = tm[keep], colour[keep]
        if attenuate:
            T = np.exp(-tm[:, None] * self.c)
            cm = self.A + (cm - self.A) * T
        if col.dtype == np.uint8:
            cm = np.clip(cm + 0.5, 0, 255).astype(np.uint8)
        col[v0:v1, u0:u1][m] = cm
        sub_r[m] = tm

    @staticmethod
    def _lookup(detail: np.ndarray, a: np.ndarray, b: np.ndarray, texel: float) -> np.ndarray:
        n0, n1 = detail.shape
        i = np.floor(a / texel).astype(np.int64) % n0
        j = np.floor(b / texel).astype(np.int64) % n1
        return detail[i, j]

    def _capsule_frame(
        self, a: np.ndarray, b: np.ndarray, s: Capsule, up_c: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """What every rectangle of one capsule's cast shares: the unit vectors across its axis
        the texture angle is measured from (``e1``, ``e2``, fixed in the scene: ``up_c`` is the
        scene's z axis in the camera frame), its detail map and its colour."""
        ba = b - a
        ax = ba / math.sqrt(float(ba @ ba))
        up = up_c if abs(float(ax @ up_c)) < 0.9 else np.array([up_c[1], up_c[2], up_c[0]])
        e1 = _cross3(ax, up)
        e1 /= math.sqrt(float(e1 @ e1))
        e2 = _cross3(ax, e1)
        detail = np.ascontiguousarray(s.detail, np.float32)
        return e1, e2, detail, np.asarray(s.color_bgr, np.float64)

    def _capsule(
        self,
        cam: _Camera,
        roi,
        a,
        b,
        s: Capsule,
        frame: tuple[np.ndarray, ...],
        col,
        rng_buf,
        attenuate: bool,
    ) -> None:
        """A capsule in one rectangle: a ray-capsule quadratic (body, then the hemispherical
        caps), z-tested, Lambert-shaded with the light at the camera, textured in the surface's
        own coordinates (length along the axis, arc about it from a reference fixed in the
        scene, so both cameras see the same surface: ``frame`` from :meth:`_capsule_frame`),
        attenuated at its range. Compiled (:mod:`cormorant.sim.render_kernels`): a numpy cast
        of the skids held the stereo twin's process at a whole core."""
        u0, v0, u1, v1 = roi
        if u1 <= u0 or v1 <= v0:
            return
        e1, e2, detail, colour = frame
        render_kernels.capsule_draw(
            cam.rx[v0:v1, u0:u1],
            cam.ry[v0:v1, u0:u1],
            cam.rz[v0:v1, u0:u1],
            a,
            b,
            float(s.radius_m),
            e1,
            e2,
            detail,
            float(s.texel_m),
            float(s.contrast),
            colour,
            col[v0:v1, u0:u1],
            rng_buf[v0:v1, u0:u1],
            attenuate,
            self.c,
            self.A,
            col.dtype == np.uint8,
        )

    def _box_dirs(self, cam: _Camera, R: np.ndarray) -> tuple[np.ndarray, ...] | None:
        """Full-image ray directions in a box's frame and their inverses, kept while a static
        camera sees boxes of one orientation (the jaws): their slab tests then skip the
        rotation and the divisions."""
        if not self.static_camera:
            return None
        key = (id(cam), np.round(R, 12).tobytes())
        hit = self._dir_cache.get(key)
        if hit is None:
            if len(self._dir_cache) >= 8:
                self._dir_cache.clear()
            Rf = [[float(v) for v in row] for row in R]
            d = [cam.rx * Rf[0][k] + cam.ry * Rf[1][k] + cam.rz * Rf[2][k] for k in range(3)]
            with np.errstate(divide="ignore"):
                inv = [1.0 / dk for dk in d]
            hit = (*d, *inv)
            self._dir_cache[key] = hit
        return hit

    def _box_hits(self, rx, ry, rz, roi, cTb: np.ndarray, s: Box, cam: _Camera):
        R, c = cTb[:3, :3], cTb[:3, 3]
        o = -R.T @ c  # camera origin in the box frame
        o = [float(v) for v in o]
        full = self._box_dirs(cam, R)
        if full is not None:
            u0, v0, u1, v1 = roi
            d = [a[v0:v1, u0:u1] for a in full[:3]]
            invs = [a[v0:v1, u0:u1] for a in full[3:]]
        else:
            Rf = [[float(v) for v in row] for row in R]
            d = [rx * Rf[0][k] + ry * Rf[1][k] + rz * Rf[2][k] for k in range(3)]
            with np.errstate(divide="ignore"):
                invs = [1.0 / dk for dk in d]  # +-inf for rays parallel to a slab: still fine
        half = [float(v) for v in s.half_m]
        tmin = tmax = None
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for k in range(3):
                inv_d = invs[k]
                t1 = inv_d * (-half[k] - o[k])
                t2 = inv_d * (half[k] - o[k])
                lo = np.minimum(t1, t2)
                hi = np.maximum(t1, t2)
                tmin = lo if tmin is None else np.maximum(tmin, lo)
                tmax = hi if tmax is None else np.minimum(tmax, hi)
        hit = (tmin <= tmax) & (tmin > 0)
        if not hit.any():
            return tmin, hit, None
        t = tmin
        th = t[hit]
        pb = np.stack([o[k] + d[k][hit] * th for k in range(3)], axis=1)
        # the face hit: the coordinate closest to its half size
        ax = np.argmax(np.abs(pb) / np.asarray(half), axis=1)
        ua = np.where(ax == 0, pb[:, 1], pb[:, 0]) + half[0] + half[1]
        ub = np.where(ax == 2, pb[:, 1], pb[:, 2]) + half[2] + 7.0 * ax
        tex = self._lookup(s.detail, ua, ub, s.texel_m)
        cosang = np.abs(np.choose(ax, [d[0][hit], d[1][hit], d[2][hit]]))
        shade = 0.35 + 0.65 * cosang
        lum = (1.0 - s.contrast + s.contrast * tex) * shade
        return t, hit, (lum[:, None] * np.asarray(s.color_bgr, np.float32)).astype(np.float32)

    def _sphere_hits(self, rx, ry, rz, roi, c: np.ndarray, s: Sphere):
        b = rx * float(c[0]) + ry * float(c[1]) + rz * float(c[2])
        h = b * b - (float(c @ c) - s.radius_m**2)
        t = np.where(h > 0, b - np.sqrt(np.maximum(h, 0)), -1.0).astype(np.float32)
        hit = t > 0
        if not hit.any():
            return t, hit, None
        th = t[hit]
        P = np.stack([rx[hit] * th, ry[hit] * th, rz[hit] * th], axis=1)
        nrm = (P - c) / s.radius_m
        facing = np.abs(np.sum(nrm * np.stack([rx[hit], ry[hit], rz[hit]], axis=1), axis=1))
        lum = 0.8 + 0.2 * facing
        return t, hit, (lum[:, None] * np.asarray(s.emission_bgr, np.float32)).astype(np.float32)

    # -- overlays --------------------------------------------------------------------------
    def _project(self, cam: _Camera, pts_c: np.ndarray) -> np.ndarray:
        return (pts_c[:, :2] / pts_c[:, 2:3]) * np.diag(cam.K)[:2] + cam.K[:2, 2]

    def _attenuate(self, colour: np.ndarray, rng_m: float) -> tuple[float, float, float]:
        T = np.exp(-rng_m * self.c)
        c = self.A + (np.asarray(colour, np.float32) - self.A) * T
        # the ignore below: a tuple from a generator has no length for mypy; the colour has three
        # channels
        return tuple(float(v) for v in np.clip(c, 0, 255))  # type: ignore[return-value]

    def _particles(
        self, cam: _Camera, cTs: np.ndarray, p: Particles, out: np.ndarray, rng_buf: np.ndarray
    ) -> None:
        if len(p.positions) == 0:
            return
        pc = g.apply(cTs, p.positions)
        sel = pc[:, 2] > 0.03
        if not sel.any():
            return
        pc = pc[sel]
        radii = p.radii_m[sel]
        bright = np.ones(len(pc)) if p.brightness is None else p.brightness[sel]
        uv = self._project(cam, pc)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < cam.w) & (uv[:, 1] >= 0) & (uv[:, 1] < cam.h)
        pc, radii, bright, uv = pc[inside], radii[inside], bright[inside], uv[inside]
        dist = np.linalg.norm(pc, axis=1)
        front = dist < rng_buf[uv[:, 1].astype(int), uv[:, 0].astype(int)]
        pc, radii, bright, uv, dist = pc[front], radii[front], bright[front], uv[front], dist[front]
        if not len(pc):
            return
        r_px = cam.K[0, 0] * radii / pc[:, 2]
        T = np.exp(-dist[:, None] * self.c)
        base = (235.0, 240.0, 240.0) if p.kind == "bubble" else (200.0, 205.0, 195.0)
        col = self.A + (bright[:, None] * np.asarray(base, np.float32) - self.A) * T
        col = np.clip(col, 0, 255)
        cen = np.round(uv * 4).astype(int)
        if p.kind == "bubble":
            rr = np.maximum(1, np.round(r_px * 4)).astype(int)
            thick = np.maximum(1, np.round(np.maximum(1.0, r_px * 0.25))).astype(int)
            hl = np.round((uv - 0.35 * r_px[:, None]) * 4).astype(int)
            for k in range(len(pc)):
                c = (float(col[k, 0]), float(col[k, 1]), float(col[k, 2]))
                cv2.circle(out, (cen[k, 0], cen[k, 1]), rr[k], c, thick[k], cv2.LINE_AA, 2)
                cv2.circle(out, (hl[k, 0], hl[k, 1]), max(1, rr[k] // 4), c, -1, cv2.LINE_AA, 2)
        else:
            rr = np.maximum(2, np.round(r_px * 4)).astype(int)
            for k in range(len(pc)):
                c = (float(col[k, 0]), float(col[k, 1]), float(col[k, 2]))
                cv2.circle(out, (cen[k, 0], cen[k, 1]), rr[k], c, -1, cv2.LINE_AA, 2)

    def _lines(
        self, cam: _Camera, cTs: np.ndarray, lines: Lines, out: np.ndarray, rng_buf: np.ndarray
    ) -> None:
        """Each polyline drawn anti-aliased at its mean thickness and colour, where it is in
        front of what the range buffer holds: a thread behind a solid (a net lying on the deck
        behind a skid) is hidden. The range of a drawn pixel is that of its segment."""
        f = cam.K[0, 0]
        for poly in lines.polylines:
            pc = g.apply(cTs, poly)
            if np.any(pc[:, 2] < 0.03):
                continue
            uv = self._project(cam, pc)
            zmean = float(np.mean(pc[:, 2]))
            thick = max(1, int(round(2 * f * lines.radius_m / zmean)))
            colour = self._attenuate(lines.color_bgr, float(np.linalg.norm(pc.mean(axis=0))))
            pts = np.round(uv * 4).astype(np.int32).reshape(-1, 1, 2)
            pad = thick + 3
            u0 = max(0, int(np.floor(uv[:, 0].min())) - pad)
            v0 = max(0, int(np.floor(uv[:, 1].min())) - pad)
            u1 = min(cam.w, int(np.ceil(uv[:, 0].max())) + pad + 1)
            v1 = min(cam.h, int(np.ceil(uv[:, 1].max())) + pad + 1)
            if u1 <= u0 or v1 <= v0:
                continue
            sub = out[v0:v1, u0:u1]
            drawn = sub.copy()
            local = pts - np.array([u0 * 4, v0 * 4], np.int32)
            cv2.polylines(drawn, [local], False, colour, thick, cv2.LINE_AA, shift=2)
            changed = np.any(drawn != sub, axis=2)
            if not changed.any():
                continue
            # each segment's range over its pixels (a little wider than the drawn line)
            seg_rng = np.full(changed.shape, np.inf, np.float32)
            rng = np.linalg.norm(pc, axis=1)
            for k in range(len(local) - 1):
                cv2.line(
                    seg_rng,
                    tuple(int(v) for v in local[k, 0]),
                    tuple(int(v) for v in local[k + 1, 0]),
                    float(0.5 * (rng[k] + rng[k + 1])),
                    thick + 2,
                    cv2.LINE_8,
                    shift=2,
                )
            hidden = np.isfinite(seg_rng) & (seg_rng >= rng_buf[v0:v1, u0:u1])
            show = changed & ~hidden
            sub[show] = drawn[show]


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs more in overhead than in arithmetic)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _solid_key(s: Capsule | Box | Sphere) -> bytes:
    if isinstance(s, Box):
        return b"B" + s.scene_T_box.tobytes() + np.asarray(s.half_m).tobytes()
    if isinstance(s, Capsule):
        return b"C" + np.asarray(s.a).tobytes() + np.asarray(s.b).tobytes()
    return b"S" + np.asarray(s.center).tobytes()


_CUBE = np.array([[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)])
