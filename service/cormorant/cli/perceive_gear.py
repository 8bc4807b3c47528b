"""``cormorant perceive gear`` (one stereo pair -> gear JSON) and ``cormorant clamp-map``.

Every user mistake (a missing or unreadable file, a calibration for another image size, a model
that does not load) is one line on stderr and exit 2; a scene without a landing gear prints its
JSON (``detected: false`` and the reason) and exits 1, so scripts can tell the three apart.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from cormorant.cli.perceive import perceive_app


def _read_image(path: Path, which: str):
    import cv2

    from cormorant.cli import fail

    if not path.is_file():
        fail(f"{which} image {path} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        fail(f"{which} image {path} cannot be read as an image")
    return img


def gear_command(
    left: Path = typer.Option(..., "--left", help="left image (PNG/JPEG), unrectified"),
    right: Path = typer.Option(..., "--right", help="right image, same size"),
    calib: Path = typer.Option(..., "--calib", help="stereo calibration (OpenCV FileStorage YAML)"),
    debug_dir: Path | None = typer.Option(
        None, "--debug-dir", help="also write the rectified image, depth and masks here"
    ),
    jaw_gap_m: float | None = typer.Option(
        None,
        "--jaw-gap-m",
        min=0.0,
        help="the clamp's jaw gap when the pair was taken, metres: leaves the jaws out of the "
        "fit (needs platform_T_camera in the calibration)",
    ),
) -> None:
    """Landing gear from one stereo pair: prints detected, center_m, direction, spacing_m, ..."""
    from cormorant.camera.calibration import CalibrationError, StereoCalibration
    from cormorant.cli import fail
    from cormorant.config import ConfigError, load_settings
    from cormorant.perception.gear.pipeline import GearPipeline
    from cormorant.perception.masks.onnx_seg import OnnxModelError

    try:
        settings = load_settings()
    except (ConfigError, ValueError) as exc:
        fail(str(exc).splitlines()[0])
    try:
        cal = StereoCalibration.load(calib)
    except CalibrationError as exc:
        fail(str(exc))
    li = _read_image(left, "left")
    ri = _read_image(right, "right")
    if li.shape != ri.shape:
        fail(f"left image is {li.shape[1]}x{li.shape[0]} but right is {ri.shape[1]}x{ri.shape[0]}")
    try:
        cal.check_image(li, "the left image")
        pipe = GearPipeline(cal, settings.gear, settings.clamp)
        pipe.set_jaw_gap(jaw_gap_m)
        try:
            frame = pipe.process(li, ri)
        finally:
            pipe.close()
    except (CalibrationError, OnnxModelError, ValueError) as exc:
        fail(str(exc).splitlines()[0])
    if debug_dir is not None:
        _write_debug(debug_dir, frame)
    out = frame.result.model_dump(exclude={"stamp", "frame_stamp"})
    typer.echo(json.dumps(out, indent=2))
    if not frame.result.detected:
        why = frame.result.rejected or "nothing stands above the platform"
        typer.echo(f"cormorant: no landing gear found: {why}", err=True)
        raise typer.Exit(1)


def _write_debug(directory: Path, frame) -> None:
    import cv2
    import numpy as np

    from cormorant.perception.ddmf import fused_mask

    directory.mkdir(parents=True, exist_ok=True)
    d = frame.depth
    cv2.imwrite(str(directory / "left_rect.png"), d.left)
    disp = np.nan_to_num(d.disparity_px, nan=0.0)
    scale = 255.0 / max(1.0, float(disp.max()))
    cv2.imwrite(
        str(directory / "disparity.png"),
        cv2.applyColorMap((disp * scale).astype(np.uint8), cv2.COLORMAP_TURBO),
    )
    overlay = d.left.copy() if d.left.ndim == 3 else cv2.cvtColor(d.left, cv2.COLOR_GRAY2BGR)
    for masks, colour in ((frame.masks_2d, (255, 0, 0)), (frame.masks_3d, (0, 0, 255))):
        for m in masks:
            overlay[m.mask] = (0.6 * overlay[m.mask] + 0.4 * np.array(colour)).astype(np.uint8)
    fm = fused_mask(frame.fused, d.depth_m.shape)
    contours, _ = cv2.findContours(fm.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(overlay, contours, -1, (0, 255, 0), 1)
    cv2.imwrite(str(directory / "masks.png"), overlay)


def clamp_map_command(
    out: Path = typer.Option(Path("clamp-map.png"), "--out", help="PNG to write"),
    half_range_m: float = typer.Option(0.25, "--range", help="half width of the (x, y) map, m"),
) -> None:
    """Draw the max clampable landing angle over (x, y), shovel vs flat clamper (Fig. 4)."""
    from cormorant.cli import fail
    from cormorant.config import ConfigError, load_settings
    from cormorant.perception.gear.clamp_map import draw_clamp_map

    try:
        settings = load_settings()
    except (ConfigError, ValueError) as exc:
        fail(str(exc).splitlines()[0])
    if not half_range_m > 0:
        fail("--range must be positive")
    if out.parent and not out.parent.exists():
        fail(f"folder {out.parent} does not exist")
    import cv2

    img = draw_clamp_map(settings.clamp, half_range_m)
    if not cv2.imwrite(str(out), img):
        fail(f"cannot write {out}")
    typer.echo(str(out))


def register(app: typer.Typer) -> None:
    """Add this pipeline's commands (to cormorant.cli.perceive.perceive_app)."""
    perceive_app.command("gear")(gear_command)
    app.command("clamp-map")(clamp_map_command)
