"""``cormorant perceive marker`` (pose of the 3D marker from one stereo pair) and ``marker hue``.

``perceive marker`` runs the RM-GA on one pair as if the same pair came ``--frames`` times in a row
(offline there is no frame period, so the budget is a fixed number of generations per frame and the
result is deterministic for a ``--seed``), and prints the JSON of ``docs/formats.md``.
``--baseline`` prints the colour-blob baseline's answer instead.

``marker hue`` measures the hue ranges of a physical marker from sample images: for each ball of
the model, the pixels of the largest saturated, bright blob whose hue lies near the model's range
(within ``--search-deg``) give the 2nd-98th percentile of hue, widened by ``--margin-deg``; the
result is printed as a marker model YAML with per-camera ranges, ready for ``--marker``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import typer
import yaml

from cormorant.cli.perceive import marker_app, perceive_app


def _read_image(path: Path, which: str) -> np.ndarray:
    from cormorant.cli import fail

    if not path.is_file():
        fail(f"{which} image {path} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        fail(f"{which} image {path} cannot be read as an image")
    return img


def _circular_range(hues_deg: np.ndarray, margin: float) -> tuple[float, float]:
    """A [min, max] hue range (degrees, may wrap) covering the 2-98 % of ``hues``."""
    ang = np.radians(hues_deg)
    mean = np.degrees(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) % 360
    rel = (hues_deg - mean + 180) % 360 - 180
    lo, hi = np.percentile(rel, [2, 98])
    return float(round((mean + lo - margin) % 360, 1)), float(round((mean + hi + margin) % 360, 1))


def measure_hue(
    img: np.ndarray,
    lo: float,
    hi: float,
    search_deg: float,
    min_s: float,
    min_v: float,
    margin: float,
) -> tuple[float, float, int] | None:
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    hue = hsv[..., 0].astype(np.float64) * 2
    gate = (hsv[..., 1] >= min_s * 255) & (hsv[..., 2] >= min_v * 255)
    from cormorant.camera.marker_model import hue_in_range

    near = hue_in_range(hue, (lo - search_deg) % 360, (hi + search_deg) % 360) & gate
    n, labels, stats, _ = cv2.connectedComponentsWithStats(near.astype(np.uint8), connectivity=8)
    if n <= 1:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[k, cv2.CC_STAT_AREA] < 10:
        return None
    sel = hue[labels == k]
    a, b = _circular_range(sel, margin)
    return a, b, int(sel.size)


def register(app: typer.Typer) -> None:
    """Add ``perceive marker`` and ``marker hue``."""

    @perceive_app.command("marker")
    def perceive_marker(
        left: Path = typer.Option(..., "--left", help="left image (PNG/JPEG, raw, unrectified)"),
        right: Path = typer.Option(..., "--right", help="right image"),
        calib: Path = typer.Option(..., "--calib", help="stereo calibration FileStorage YAML"),
        marker: str = typer.Option("seed001", "--marker", help="marker model YAML or shipped name"),
        frames: int = typer.Option(12, "--frames", min=1, help="frames to evolve on the pair"),
        generations: int = typer.Option(15, "--generations", min=1, help="generations a frame"),
        seed: int = typer.Option(1, "--seed", help="GA random seed"),
        baseline: bool = typer.Option(False, "--baseline", help="colour-blob baseline instead"),
    ) -> None:
        """Estimate the marker's pose (marker frame in the left camera frame) and print JSON."""
        from cormorant.camera.calibration import CalibrationError, StereoCalibration
        from cormorant.camera.marker_model import MarkerModelError, load_marker_model
        from cormorant.cli import fail
        from cormorant.config import ConfigError, load_settings
        from cormorant.perception.marker.baseline import BlobBaseline
        from cormorant.perception.marker.fitness import HueGates, StereoGeometry, prepare_frame
        from cormorant.perception.marker.rmga import RMGA

        try:
            settings = load_settings()
        except (ConfigError, ValueError) as exc:
            fail(str(exc).splitlines()[0])
        try:
            model = load_marker_model(marker)
        except MarkerModelError as exc:
            fail(str(exc).splitlines()[0])
        try:
            cal = StereoCalibration.load(calib)
        except CalibrationError as exc:
            fail(str(exc))
        except (cv2.error, SystemError):  # OpenCV's parser error surfaces as SystemError
            fail(f"calibration file {calib} is not an OpenCV FileStorage YAML")
        li, ri = _read_image(left, "left"), _read_image(right, "right")
        if li.shape != ri.shape:
            fail(f"left image is {li.shape[1]}x{li.shape[0]}, right is {ri.shape[1]}x{ri.shape[0]}")
        cfg = settings.marker.model_copy(
            update={"generations_per_frame": generations, "seed": seed}
        )
        try:
            geom = StereoGeometry(cal)
            gates = HueGates.of(cfg)
            frame = prepare_frame(li, ri, geom, model, gates)
        except (CalibrationError, ValueError) as exc:
            fail(str(exc))
        except cv2.error as exc:
            fail(f"calibration {calib} cannot rectify: {str(exc).strip().splitlines()[-1]}")
        if baseline:
            est = BlobBaseline(model, geom, cfg).track(frame)
            out = est.as_json()
        else:
            ga = RMGA(model, geom, cfg)
            total_gens, total_ms = 0, 0.0
            for _ in range(frames):
                est = ga.track(frame)
                total_gens += est.generations
                total_ms += est.ms - est.prepare_ms
            out = est.as_json()
            out["generations"] = total_gens
            out["ms"] = round(total_ms + frame.prepare_ms, 2)
        out["method"] = "baseline" if baseline else "rmga"
        typer.echo(json.dumps(out))

    @marker_app.command("hue")
    def marker_hue(
        left: Path = typer.Option(..., "--left", help="left sample image of the lit marker"),
        right: Path = typer.Option(..., "--right", help="right sample image"),
        marker: str = typer.Option("seed001", "--marker", help="model whose balls to measure"),
        search_deg: float = typer.Option(
            30.0, "--search-deg", help="look this far outside the model's ranges, degrees"
        ),
        margin_deg: float = typer.Option(6.0, "--margin-deg", help="widen measured ranges"),
        min_saturation: float = typer.Option(0.35, "--min-saturation", help="0-1"),
        min_value: float = typer.Option(
            0.6, "--min-value", help="0-1; lit LEDs are the brightest colours in view"
        ),
        out: Path | None = typer.Option(None, "--out", help="write the model YAML here"),
    ) -> None:
        """Measure per-camera hue ranges of the marker's balls; print a marker model YAML."""
        from cormorant.camera.marker_model import MarkerModelError, load_marker_model
        from cormorant.cli import fail

        try:
            model = load_marker_model(marker)
        except MarkerModelError as exc:
            fail(str(exc).splitlines()[0])
        imgs = {"left": _read_image(left, "left"), "right": _read_image(right, "right")}
        spheres = []
        for sph in model.spheres:
            ranges = {}
            for cam, img in imgs.items():
                got = measure_hue(
                    img, *sph.hue_deg(cam), search_deg, min_saturation, min_value, margin_deg
                )
                if got is None:
                    fail(
                        f"no {sph.color} ball found in the {cam} image near hue {sph.hue_deg(cam)}"
                    )
                ranges[cam] = [got[0], got[1]]
            spheres.append(
                {
                    "color": sph.color,
                    "hue_deg": ranges,
                    "radius_m": sph.radius_m,
                    "position_m": list(sph.position_m),
                }
            )
        text = "# measured by `cormorant marker hue`\n" + yaml.safe_dump(
            {"name": f"{model.name}-measured", "spheres": spheres}, sort_keys=False
        )
        if out is not None:
            out.write_text(text)
        typer.echo(text.rstrip())
