"""What a trial file carries besides the bus: how the trial was run, so it can be told years on.

Attachments (MCAP attachment records, at the head of every trial file):

- ``calibration/stereo.yaml`` (``application/x-yaml``): the stereo calibration the pipelines
  used, as OpenCV FileStorage (what ``--calib`` reads);
- ``statecharts/<profile>.yaml`` (``application/x-yaml``): the statechart file of the profile (the
  shipped one, or the one in ``charts.charts_dir``);
- ``config/resolved.json`` (``application/json``): the resolved configuration, secrets redacted.

Metadata record ``cormorant``: ``trial_id``, ``dock``, ``profile``, ``scenario``, ``seed``,
``software_version``, ``git_commit``, ``operators`` (the control lease holder at the start),
``calibration_source``; record ``cormorant.end``, written when the trial ends: ``outcome``,
``operators`` (everyone who commanded during the trial, comma-separated), ``end``.
"""

from __future__ import annotations

import functools
import importlib.metadata
import json
import os
import subprocess
import tempfile
from pathlib import Path

from cormorant.camera.calibration import StereoCalibration
from cormorant.charts.loader import ChartError, chart_path
from cormorant.config import Settings, redact
from cormorant.record.mcap_writer import Attachment

CALIBRATION = "calibration/stereo.yaml"
CONFIG = "config/resolved.json"
CHARTS_DIR = "statecharts"
#: set by a deployment without a git checkout (a container build) to name its commit
COMMIT_ENV = "CORMORANT_GIT_COMMIT"


def software_version() -> str:
    try:
        return importlib.metadata.version("cormorant")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.cache
def git_commit() -> str:
    """The commit the running code came from: ``CORMORANT_GIT_COMMIT``, else the source tree's
    ``git rev-parse HEAD`` (with ``+dirty`` when it has changes), else ``unknown``."""
    env = os.environ.get(COMMIT_ENV)
    if env:
        return env
    src = Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True, timeout=5
        )
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=src,
            capture_output=True,
            text=True,
            timeout=5,
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def calibration_yaml(cal: StereoCalibration) -> bytes:
    """The calibration as the FileStorage YAML ``StereoCalibration.load`` reads back."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "stereo.yaml"
        cal.save(p)
        return p.read_bytes()


def resolved_config(settings: Settings) -> bytes:
    return json.dumps(redact(settings.model_dump(mode="json")), indent=2, sort_keys=True).encode()


def attachments(settings: Settings, profile: str, cal: StereoCalibration) -> list[Attachment]:
    out = [Attachment(CALIBRATION, "application/x-yaml", calibration_yaml(cal))]
    try:
        chart = chart_path(profile, settings.charts.charts_dir)
        out.append(
            Attachment(f"{CHARTS_DIR}/{chart.name}", "application/x-yaml", chart.read_bytes())
        )
    except (ChartError, OSError):
        pass  # an unknown profile has no chart: the file says so by not carrying one
    out.append(Attachment(CONFIG, "application/json", resolved_config(settings)))
    return out


def seed_of(settings: Settings) -> str:
    """The simulator's seed when any device is simulated, else empty (a real station)."""
    d = settings.drivers
    simulated = "sim" in (d.stereo, d.pressure, d.clamp, d.nav, d.thrusters)
    return str(settings.sim.seed) if simulated else ""


def trial_metadata(
    settings: Settings,
    trial_id: str,
    dock: str,
    profile: str,
    scenario: str,
    operators: str,
    calibration_source: str,
) -> dict[str, str]:
    return {
        "trial_id": trial_id,
        "dock": dock,
        "profile": profile,
        "scenario": scenario,
        "seed": seed_of(settings),
        "software_version": software_version(),
        "git_commit": git_commit(),
        "operators": operators,
        "calibration_source": calibration_source,
    }
