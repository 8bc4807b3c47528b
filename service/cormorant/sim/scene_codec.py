"""One rendered instant of the simulated world as bytes: what the camera twin of another process
needs to draw the frame the world's process sees.

The world steps in one process and the simulated stereo camera renders in its own (as a real
camera is a device apart from the world it films). Between them travels a :class:`SceneFrame`:
the camera's pose, the :class:`~cormorant.sim.render.Scene` of that instant and how the renderer
is set up. Textures (plane images, the solids' detail maps) are large and never change within a
trial, so a frame carries only their content hashes; the receiver asks the world's process for a
texture it has not seen yet (:class:`AssetTable` on one side, ``fetch`` on the other) and keeps it.

Layout (little-endian)::

    b"CSC1"            4 bytes magic
    header_len         uint32
    header             UTF-8 JSON: stamp, camera pose, render setup, primitives; each array
                       field is {"a": index} into the array table below
    arrays             the header's "arrays" list gives dtype, shape and byte offset of each,
                       from the end of the header
"""

from __future__ import annotations

import hashlib
import json
import struct
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cormorant.camera.calibration import StereoCalibration
from cormorant.sim.render import (
    Box,
    Capsule,
    Lines,
    Particles,
    Plane,
    RenderSetup,
    Scene,
    Sphere,
    WaterOptics,
)

MAGIC = b"CSC1"
_MAX_HEADER = 4 * 1024 * 1024


class SceneDecodeError(ValueError):
    """A payload that is not a scene frame; the message says why."""


@dataclass
class SceneFrame:
    """What the camera saw at ``stamp`` (seconds, the station clock)."""

    stamp: float
    scene_T_camera: np.ndarray  # 4x4, the left camera's pose in the scene frame
    scene: Scene
    setup: RenderSetup
    seq: int = 0


def asset_id(arr: np.ndarray) -> str:
    """The content hash a texture is known by on both sides (dtype, shape and bytes)."""
    a = np.ascontiguousarray(arr)
    h = hashlib.blake2b(digest_size=12)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def encode_asset(arr: np.ndarray) -> bytes:
    """A texture as ``.npy`` bytes (what the asset query answers)."""
    import io

    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(arr), allow_pickle=False)
    return buf.getvalue()


def decode_asset(payload: bytes) -> np.ndarray:
    import io

    try:
        arr = np.load(io.BytesIO(payload), allow_pickle=False)
    except (ValueError, OSError) as exc:
        raise SceneDecodeError(f"not a texture: {exc}") from exc
    arr.setflags(write=False)
    return arr


class AssetTable:
    """The world's side: the textures its frames have referred to, by content hash.

    Hashing a texture costs a pass over it, so each array object is hashed once (arrays are
    held here, so an id is never reused while it is in the table). Thread-safe: the world's
    stepping thread encodes while the asset queryable answers.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_obj: dict[int, tuple[np.ndarray, str]] = {}
        self._by_id: dict[str, np.ndarray] = {}

    def ref(self, arr: np.ndarray) -> str:
        with self._lock:
            hit = self._by_obj.get(id(arr))
            if hit is not None and hit[0] is arr:
                return hit[1]
        aid = asset_id(arr)
        with self._lock:
            self._by_obj[id(arr)] = (arr, aid)
            self._by_id.setdefault(aid, arr)
        return aid

    def get(self, aid: str) -> np.ndarray | None:
        with self._lock:
            return self._by_id.get(aid)

    def clear(self) -> None:
        with self._lock:
            self._by_obj.clear()
            self._by_id.clear()


def scene_textures(scene: Scene) -> list[np.ndarray]:
    """The textures a frame of ``scene`` refers to by hash (planes' images, solids' details)."""
    out = [p.texture for p in scene.planes]
    out += [s.detail for s in (*scene.background, *scene.solids) if isinstance(s, Capsule | Box)]
    return out


# -- encoding -----------------------------------------------------------------------------------


class _Writer:
    def __init__(self, assets: AssetTable) -> None:
        self.assets = assets
        self.arrays: list[np.ndarray] = []

    def arr(self, a: np.ndarray) -> dict[str, int]:
        self.arrays.append(np.ascontiguousarray(a))
        return {"a": len(self.arrays) - 1}

    def solid(self, s: Capsule | Box | Sphere) -> dict[str, Any]:
        if isinstance(s, Capsule):
            return {
                "type": "capsule",
                "a": _floats(s.a),
                "b": _floats(s.b),
                "radius_m": float(s.radius_m),
                "color_bgr": _floats(s.color_bgr),
                "detail": self.assets.ref(s.detail),
                "texel_m": float(s.texel_m),
                "contrast": float(s.contrast),
            }
        if isinstance(s, Box):
            return {
                "type": "box",
                "scene_T_box": _floats(s.scene_T_box),
                "half_m": _floats(s.half_m),
                "color_bgr": _floats(s.color_bgr),
                "detail": self.assets.ref(s.detail),
                "texel_m": float(s.texel_m),
                "contrast": float(s.contrast),
            }
        if isinstance(s, Sphere):
            return {
                "type": "sphere",
                "center": _floats(s.center),
                "radius_m": float(s.radius_m),
                "emission_bgr": _floats(s.emission_bgr),
            }
        raise TypeError(f"cannot encode a {type(s).__name__} solid")


def _floats(v: Any) -> list[float]:
    return [float(x) for x in np.asarray(v, np.float64).ravel()]


def setup_to_dict(setup: RenderSetup) -> dict[str, Any]:
    c, o = setup.calibration, setup.optics
    return {
        "calibration": {
            "image_width": int(c.image_width),
            "image_height": int(c.image_height),
            **{n: _floats(getattr(c, n)) for n in ("K_l", "D_l", "K_r", "D_r", "R", "T")},
            # the camera twin publishes the calibration it draws with: all of it travels
            "platform_T_camera": None
            if c.platform_T_camera is None
            else _floats(c.platform_T_camera),
            "source": c.source,
        },
        "optics": {
            "attenuation_per_m": list(o.attenuation_per_m),
            "backscatter_bgr": list(o.backscatter_bgr),
            "noise_dn": o.noise_dn,
            "blur_px": o.blur_px,
        },
        "seed": setup.seed,
        "spawn_key": list(setup.spawn_key),
        "static_camera": setup.static_camera,
    }


def setup_from_dict(d: dict[str, Any]) -> RenderSetup:
    c, o = d["calibration"], d["optics"]
    cal = StereoCalibration(
        image_width=int(c["image_width"]),
        image_height=int(c["image_height"]),
        K_l=np.array(c["K_l"], np.float64).reshape(3, 3),
        D_l=np.array(c["D_l"], np.float64),
        K_r=np.array(c["K_r"], np.float64).reshape(3, 3),
        D_r=np.array(c["D_r"], np.float64),
        R=np.array(c["R"], np.float64).reshape(3, 3),
        T=np.array(c["T"], np.float64).reshape(3, 1),
        platform_T_camera=None
        if c.get("platform_T_camera") is None
        else np.array(c["platform_T_camera"], np.float64).reshape(4, 4),
        source=str(c.get("source", "")),
    )
    optics = WaterOptics(
        tuple(o["attenuation_per_m"]),
        tuple(o["backscatter_bgr"]),
        float(o["noise_dn"]),
        float(o["blur_px"]),
    )
    return RenderSetup(cal, optics, int(d["seed"]), tuple(d["spawn_key"]), bool(d["static_camera"]))


def encode_frame(frame: SceneFrame, assets: AssetTable) -> bytes:
    """The frame as bytes; its textures are entered in ``assets`` for the asset query."""
    w = _Writer(assets)
    sc = frame.scene
    header: dict[str, Any] = {
        "stamp": float(frame.stamp),
        "seq": int(frame.seq),
        "scene_T_camera": _floats(frame.scene_T_camera),
        "setup": setup_to_dict(frame.setup),
        "planes": [
            {
                "scene_T_plane": _floats(p.scene_T_plane),
                "texture": assets.ref(p.texture),
                "texel_m": float(p.texel_m),
                "x0_m": float(p.x0_m),
                "y0_m": float(p.y0_m),
                "key": p.key,
            }
            for p in sc.planes
        ],
        "background": [w.solid(s) for s in sc.background],
        "solids": [w.solid(s) for s in sc.solids],
        "particles": [
            {
                "positions": w.arr(np.asarray(p.positions, np.float64)),
                "radii_m": w.arr(np.asarray(p.radii_m, np.float64)),
                "kind": p.kind,
                "brightness": None
                if p.brightness is None
                else w.arr(np.asarray(p.brightness, np.float64)),
            }
            for p in sc.particles
        ],
        "lines": [
            {
                "points": w.arr(
                    np.concatenate([np.asarray(q, np.float64) for q in ln.polylines])
                    if ln.polylines
                    else np.zeros((0, 3))
                ),
                "lengths": [int(len(q)) for q in ln.polylines],
                "radius_m": float(ln.radius_m),
                "color_bgr": _floats(ln.color_bgr),
            }
            for ln in sc.lines
        ],
    }
    table, offset = [], 0
    for a in w.arrays:
        table.append([a.dtype.str, list(a.shape), offset])
        offset += a.nbytes
    header["arrays"] = table
    hb = json.dumps(header, separators=(",", ":")).encode()
    return b"".join([MAGIC, struct.pack("<I", len(hb)), hb, *(memoryview(a) for a in w.arrays)])


# -- decoding -----------------------------------------------------------------------------------


#: textures, planes and render setups a decoder keeps (a world uses about ten)
KEEP = 32


class SceneDecoder:
    """The camera twin's side: frames back into scenes, textures fetched once and kept.

    ``fetch(asset_id)`` returns the ``.npy`` bytes of a texture (a query to the world's
    process) or None when it cannot be had; a frame whose texture cannot be had is an error.
    Planes are kept as objects across frames, so the renderer's background cache holds.
    """

    def __init__(self, fetch: Callable[[str], bytes | None], keep: int = KEEP) -> None:
        self._fetch = fetch
        self._keep = keep
        self._assets: OrderedDict[str, np.ndarray] = OrderedDict()
        self._planes: OrderedDict[str, Plane] = OrderedDict()
        self._setups: OrderedDict[str, RenderSetup] = OrderedDict()

    def _kept(self, cache: OrderedDict[str, Any], key: str) -> Any:
        """The cached item, now the most recently used; the least recently used beyond
        ``keep`` go (each trial's world brings textures of its own, so a cache that only grows
        grew the camera twin's memory by tens of MB a trial)."""
        item = cache.get(key)
        if item is not None:
            cache.move_to_end(key)
        return item

    def _put(self, cache: OrderedDict[str, Any], key: str, item: Any) -> Any:
        cache[key] = item
        while len(cache) > self._keep:
            cache.popitem(last=False)
        return item

    def asset(self, aid: str) -> np.ndarray:
        arr = self._kept(self._assets, aid)
        if arr is None:
            payload = self._fetch(aid)
            if payload is None:
                raise SceneDecodeError(f"texture {aid} is not available from the world")
            arr = decode_asset(payload)
            if asset_id(arr) != aid:
                raise SceneDecodeError(f"texture {aid} arrived with other content")
            self._put(self._assets, aid, arr)
        return arr

    def decode(self, payload: bytes | memoryview) -> SceneFrame:
        header, arrays = _split(payload)
        try:
            return self._frame(header, arrays)
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            if isinstance(exc, SceneDecodeError):
                raise
            raise SceneDecodeError(f"malformed scene frame: {exc!r}") from exc

    def _frame(self, h: dict[str, Any], arrays: list[np.ndarray]) -> SceneFrame:
        def arr(ref: dict[str, int]) -> np.ndarray:
            return arrays[int(ref["a"])]

        def solid(d: dict[str, Any]) -> Capsule | Box | Sphere:
            t = d["type"]
            if t == "capsule":
                return Capsule(
                    np.array(d["a"]),
                    np.array(d["b"]),
                    float(d["radius_m"]),
                    tuple(d["color_bgr"]),
                    self.asset(d["detail"]),
                    float(d["texel_m"]),
                    float(d["contrast"]),
                )
            if t == "box":
                return Box(
                    np.array(d["scene_T_box"]).reshape(4, 4),
                    tuple(d["half_m"]),
                    tuple(d["color_bgr"]),
                    self.asset(d["detail"]),
                    float(d["texel_m"]),
                    float(d["contrast"]),
                )
            if t == "sphere":
                return Sphere(
                    np.array(d["center"]),
                    float(d["radius_m"]),
                    tuple(d["emission_bgr"]),
                )
            raise SceneDecodeError(f"unknown solid type {t!r}")

        scene = Scene(
            planes=[self._plane(p) for p in h["planes"]],
            background=[solid(s) for s in h["background"]],
            solids=[solid(s) for s in h["solids"]],
            particles=[
                Particles(
                    arr(p["positions"]),
                    arr(p["radii_m"]),
                    str(p["kind"]),
                    None if p["brightness"] is None else arr(p["brightness"]),
                )
                for p in h["particles"]
            ],
            lines=[self._lines(ln, arr(ln["points"])) for ln in h["lines"]],
        )
        key = json.dumps(h["setup"], sort_keys=True)
        setup = self._kept(self._setups, key)
        if setup is None:
            setup = self._put(self._setups, key, setup_from_dict(h["setup"]))
        return SceneFrame(
            stamp=float(h["stamp"]),
            scene_T_camera=np.array(h["scene_T_camera"]).reshape(4, 4),
            scene=scene,
            setup=setup,
            seq=int(h.get("seq", 0)),
        )

    def _plane(self, p: dict[str, Any]) -> Plane:
        key = json.dumps(p, sort_keys=True)
        plane = self._kept(self._planes, key)
        if plane is None:
            plane = Plane(
                np.array(p["scene_T_plane"]).reshape(4, 4),
                self.asset(p["texture"]),
                float(p["texel_m"]),
                float(p["x0_m"]),
                float(p["y0_m"]),
                key=str(p["key"]),
            )
            self._put(self._planes, key, plane)
        return plane

    @staticmethod
    def _lines(d: dict[str, Any], points: np.ndarray) -> Lines:
        lengths = [int(n) for n in d["lengths"]]
        if sum(lengths) != len(points):
            raise SceneDecodeError("net polylines do not add up to their points")
        polys, i = [], 0
        for n in lengths:
            polys.append(points[i : i + n])
            i += n
        return Lines(polys, float(d["radius_m"]), tuple(d["color_bgr"]))


def check_frame(payload: bytes | memoryview) -> None:
    """Raise :class:`SceneDecodeError` unless ``payload`` is framed as a scene frame (magic,
    header, array table within the payload): the cheap check made as each frame arrives."""
    _split(payload)


def _split(payload: bytes | memoryview) -> tuple[dict[str, Any], list[np.ndarray]]:
    buf = memoryview(payload)
    if len(buf) < 8 or bytes(buf[:4]) != MAGIC:
        raise SceneDecodeError("not a scene frame: bad magic")
    (hlen,) = struct.unpack("<I", buf[4:8])
    if hlen > _MAX_HEADER or 8 + hlen > len(buf):
        raise SceneDecodeError("scene header length out of range")
    try:
        header = json.loads(bytes(buf[8 : 8 + hlen]))
    except (ValueError, RecursionError) as exc:  # bad UTF-8 or JSON, or nested too deep
        raise SceneDecodeError(f"scene header is not JSON: {exc}") from exc
    if not isinstance(header, dict) or not isinstance(header.get("arrays"), list):
        raise SceneDecodeError("scene header lacks its array table")
    body = buf[8 + hlen :]
    arrays = []
    try:
        for dtype, shape, off in header["arrays"]:
            dt = np.dtype(dtype)
            n = int(np.prod(shape)) * dt.itemsize
            if off < 0 or off + n > len(body):
                raise SceneDecodeError("scene array out of the payload")
            arrays.append(np.frombuffer(body[off : off + n], dt).reshape(shape))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, SceneDecodeError):
            raise
        raise SceneDecodeError(f"bad scene array table: {exc}") from exc
    return header, arrays
