"""The 3D marker model file: spheres with colour, hue range per camera, radius and position.

Format (``docs/formats.md``): ``spheres: [{color, hue_deg: [min, max], radius_m, position_m}]``;
hue in degrees 0-360, a range with min > max wraps through 0; ``hue_deg`` may also be a mapping
``{left: [min, max], right: [min, max]}`` for cameras whose hue differs (seed 001, Table 2).
An optional ``face_z_m`` gives the plane ``z = face_z_m`` of the marker frame that carries the balls
(the marker's box face; the body of the marker lies at larger z): a ball sunk into it shows only its
part in front of it, which the sub-pixel finish must know (the silhouette there is the cut, not the
ball's limb), and ``face_half_m: [x, y]`` its half sizes about the marker origin (past its edge
nothing hides a ball). Leave them out for balls that stand free.
Models shipped with Cormorant live in ``cormorant/data/markers/`` and can be named without a path
(``seed001``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

DATA_DIR = Path(__file__).resolve().parent.parent / "data" / "markers"


class MarkerModelError(ValueError):
    """A marker model file that cannot be used; the message says why."""


@dataclass(frozen=True)
class Sphere:
    color: str
    hue_left_deg: tuple[float, float]
    hue_right_deg: tuple[float, float]
    radius_m: float
    position_m: tuple[float, float, float]

    def hue_deg(self, camera: str) -> tuple[float, float]:
        return self.hue_left_deg if camera == "left" else self.hue_right_deg


@dataclass(frozen=True)
class MarkerModel:
    name: str
    spheres: tuple[Sphere, ...]
    #: the mounting face z = face_z_m (marker frame, metres) hiding what lies behind it, or None
    face_z_m: float | None = None
    #: the face's half sizes along marker x and y about the marker origin (metres), None = unbounded
    face_half_m: tuple[float, float] | None = None

    @property
    def positions_m(self) -> np.ndarray:
        """(N, 3) sphere centres in the marker frame, metres."""
        return np.array([s.position_m for s in self.spheres], dtype=np.float64)

    @property
    def radii_m(self) -> np.ndarray:
        return np.array([s.radius_m for s in self.spheres], dtype=np.float64)


def hue_in_range(hue_deg: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Boolean mask of hues (degrees) in [lo, hi], wrapping through 0 when lo > hi."""
    if lo <= hi:
        return (hue_deg >= lo) & (hue_deg <= hi)
    return (hue_deg >= lo) | (hue_deg <= hi)


def _range(value: object, where: str) -> tuple[float, float]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise MarkerModelError(f"{where}: hue range must be [min, max] in degrees")
    lo, hi = float(value[0]), float(value[1])
    if not (0 <= lo <= 360 and 0 <= hi <= 360):
        raise MarkerModelError(f"{where}: hue degrees must lie in 0-360")
    return lo, hi


def parse_marker_model(data: object, source: str = "marker model") -> MarkerModel:
    if not isinstance(data, dict) or not isinstance(data.get("spheres"), list):
        raise MarkerModelError(f"{source}: needs a list 'spheres'")
    spheres = []
    for i, s in enumerate(data["spheres"]):
        where = f"{source}: sphere {i}"
        if not isinstance(s, dict):
            raise MarkerModelError(f"{where} must be a mapping")
        for k in ("color", "hue_deg", "radius_m", "position_m"):
            if k not in s:
                raise MarkerModelError(f"{where} lacks {k!r}")
        hue = s["hue_deg"]
        if isinstance(hue, dict):
            if set(hue) != {"left", "right"}:
                raise MarkerModelError(f"{where}: hue_deg mapping needs exactly left and right")
            hl, hr = _range(hue["left"], where), _range(hue["right"], where)
        else:
            hl = hr = _range(hue, where)
        r = s["radius_m"]
        if not isinstance(r, int | float) or not (0 < float(r) < 1.0):
            raise MarkerModelError(f"{where}: radius_m must be a number in (0, 1) metres")
        p = s["position_m"]
        if not isinstance(p, list | tuple) or len(p) != 3:
            raise MarkerModelError(f"{where}: position_m must be [x, y, z] metres")
        x, y, z = (float(v) for v in p)
        spheres.append(Sphere(str(s["color"]), hl, hr, float(r), (x, y, z)))
    if len(spheres) < 3:
        raise MarkerModelError(f"{source}: a 6-DOF pose needs at least 3 spheres")
    face = data.get("face_z_m")
    if face is not None and (not isinstance(face, int | float) or isinstance(face, bool)):
        raise MarkerModelError(f"{source}: face_z_m must be a number (metres) or left out")
    half = data.get("face_half_m")
    if half is not None:
        if (
            not isinstance(half, list | tuple)
            or len(half) != 2
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and v > 0 for v in half
            )
        ):
            raise MarkerModelError(f"{source}: face_half_m must be [x, y] metres, both > 0")
        half = (float(half[0]), float(half[1]))
    return MarkerModel(
        str(data.get("name", Path(source).stem)),
        tuple(spheres),
        None if face is None else float(face),
        half,
    )


def load_marker_model(path_or_name: str | Path) -> MarkerModel:
    """Load a marker model from a YAML file, or a shipped one by name (``seed001``)."""
    p = Path(path_or_name)
    if not p.is_file():
        shipped = DATA_DIR / f"{path_or_name}.yaml"
        if shipped.is_file():
            p = shipped
        else:
            raise MarkerModelError(f"marker model {path_or_name} does not exist")
    try:
        data = yaml.safe_load(p.read_text())
    except yaml.YAMLError as exc:
        raise MarkerModelError(f"marker model {p} is not YAML: {exc}") from exc
    return parse_marker_model(data, str(p))
