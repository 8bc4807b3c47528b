"""``cormorant perceive gear`` and ``cormorant clamp-map`` on files: JSON out, clear errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from cormorant.camera.calibration import StereoCalibration
from cormorant.cli import app
from typer.testing import CliRunner

from tests.perception.gear.test_gear_synth import Scene

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("gear")
    sc = Scene(center_xy=(0.01, 0.02), yaw_rad=np.radians(20))
    left, right = sc.pair()
    cv2.imwrite(str(d / "L.png"), left)
    cv2.imwrite(str(d / "R.png"), right)
    sc.calib.save(d / "calib.yaml")
    empty = Scene(gear=False)
    el, er = empty.pair()
    cv2.imwrite(str(d / "EL.png"), el)
    cv2.imwrite(str(d / "ER.png"), er)
    StereoCalibration.ideal(320, 240).save(d / "small.yaml")
    (d / "junk.png").write_bytes(b"not an image")
    return d, sc


def run(*args: str):
    return runner.invoke(app, list(args))


def test_perceive_gear_prints_the_design_json(files) -> None:
    d, sc = files
    r = run(
        "perceive",
        "gear",
        "--left",
        str(d / "L.png"),
        "--right",
        str(d / "R.png"),
        "--calib",
        str(d / "calib.yaml"),
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    for k in ("detected", "center_m", "direction", "spacing_m", "points", "fit_rmse_m", "ms"):
        assert k in out
    c_true, u_true = sc.truth_camera()
    assert out["detected"] and np.linalg.norm(np.array(out["center_m"]) - c_true) < 0.003
    assert abs(out["spacing_m"] - sc.spacing) < 0.002
    assert out["center_platform_m"] is not None and out["feasible"] is True


@pytest.mark.parametrize(
    "args, message",
    [
        (("--left", "nope.png", "--right", "R.png", "--calib", "calib.yaml"), "does not exist"),
        (("--left", "junk.png", "--right", "R.png", "--calib", "calib.yaml"), "cannot be read"),
        (("--left", "L.png", "--right", "R.png", "--calib", "nope.yaml"), "does not exist"),
        (("--left", "L.png", "--right", "R.png", "--calib", "junk.png"), "calibration"),
        (("--left", "L.png", "--right", "R.png", "--calib", "small.yaml"), "640x480 but"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(files, args, message) -> None:
    d, _ = files
    full = [str(d / a) if i % 2 else a for i, a in enumerate(args)]
    r = run("perceive", "gear", *full)
    assert r.exit_code == 2
    assert message in r.stderr and "Traceback" not in r.output
    assert len(r.stderr.strip().splitlines()) == 1


def test_empty_scene_prints_json_and_exits_1(files) -> None:
    d, _ = files
    r = run(
        "perceive",
        "gear",
        "--left",
        str(d / "EL.png"),
        "--right",
        str(d / "ER.png"),
        "--calib",
        str(d / "calib.yaml"),
    )
    assert r.exit_code == 1
    assert json.loads(r.stdout)["detected"] is False
    assert "no landing gear found" in r.stderr


def test_clamp_map_writes_a_png(tmp_path) -> None:
    out = tmp_path / "map.png"
    r = run("clamp-map", "--out", str(out))
    assert r.exit_code == 0, r.output
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 1000
    r = run("clamp-map", "--out", str(tmp_path / "no" / "map.png"))
    assert r.exit_code == 2 and "does not exist" in r.stderr
