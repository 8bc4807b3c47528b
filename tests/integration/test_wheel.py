"""The package as a user gets it: a plain wheel, installed into a clean venv, run from elsewhere.

The source tree is not on the path of that venv, so what the product reads at run time (the
statecharts, the page, the marker models, the scenarios) must travel in the wheel as package
data. The wheel's dependencies come from the package registry (pip's cache makes a second run
cheap); the test takes about two minutes on a busy 2-core machine, so it carries the ``wheel``
marker (deselect it locally with ``-m 'not wheel'``) and runs once in every ``make test``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.conftest import free_port

#: the fixture builds and installs: bounded by that work on a loaded machine, not by the default
pytestmark = [pytest.mark.wheel, pytest.mark.timeout(1800)]

ROOT = Path(__file__).resolve().parents[2]
#: what a built wheel must carry besides the modules: the files the product reads at run time
PACKAGE_DATA = (
    "cormorant/data/statecharts/uaav.yaml",
    "cormorant/data/statecharts/auv.yaml",
    "cormorant/data/web/index.html",
    "cormorant/data/web/app.js",
    "cormorant/data/web/style.css",
    "cormorant/data/markers/seed001.yaml",
    "cormorant/sim/scenarios/uaav-nominal.yaml",
    "cormorant/py.typed",
)


def _clean_env(**extra: str) -> dict[str, str]:
    """The environment without this checkout's venv, path or settings in it."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("CORMORANT_", "PYTHON", "VIRTUAL_ENV"))
    }
    env["PATH"] = os.pathsep.join(
        p for p in env.get("PATH", "").split(os.pathsep) if not p.startswith(str(ROOT))
    )
    return {**env, **extra}


def _run(argv: list[str], cwd: Path, timeout: float, **env: str) -> subprocess.CompletedProcess:
    r = subprocess.run(
        argv, cwd=cwd, env=_clean_env(**env), capture_output=True, text=True, timeout=timeout
    )
    assert r.returncode == 0, f"{argv[:4]} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Path]]:
    """(the clean venv's bin folder, a folder outside the source tree to run from)."""
    base = tmp_path_factory.mktemp("wheel")
    # the wheel is built from a copy, so the checkout gets no build/ or egg-info of it
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    shutil.copytree(
        ROOT / "service",
        src / "service",
        ignore=shutil.ignore_patterns("__pycache__", "*.egg-info", "*.nbi", "*.nbc"),
    )
    dist = base / "dist"
    _run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(dist), str(src)],
        base,
        900,
    )
    (wheel,) = dist.glob("cormorant-*.whl")
    # a venv of its own (no system site-packages); this venv's pip installs into it, which spares
    # the new venv a pip of its own
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], base, 300)
    bin_dir = venv / "bin"
    pip = [sys.executable, "-m", "pip", "--python", str(bin_dir / "python")]
    _run([*pip, "install", "--quiet", "--no-compile", str(wheel)], base, 1500)
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    yield bin_dir, elsewhere


def test_the_wheel_carries_the_package_data(installed: tuple[Path, Path]) -> None:
    bin_dir, elsewhere = installed
    (wheel,) = (elsewhere.parent / "dist").glob("cormorant-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [p for p in PACKAGE_DATA if p not in names]
    assert not missing, missing
    # and the venv imports the installed copy, not this checkout
    r = _run(
        [str(bin_dir / "python"), "-c", "import cormorant; print(cormorant.__file__)"],
        elsewhere,
        60,
    )
    where = Path(r.stdout.strip())
    assert where.is_relative_to(bin_dir.parent), where
    assert not where.is_relative_to(ROOT), where


def test_a_whole_trial_runs_from_the_installed_wheel(installed: tuple[Path, Path]) -> None:
    """The charts, scenarios, tactile detection and clamp of the installed copy, with the gear
    seen from the world's truth: the packaging is under test here, and a fresh installation's
    first gear fit would spend minutes compiling the kernels (``cormorant warmup``'s job)."""
    bin_dir, elsewhere = installed
    argv = ["sim", "--profile", "uaav", "--until-done", "--json", "--vision", "truth"]
    r = _run([str(bin_dir / "cormorant"), *argv], elsewhere, 900)
    summary = json.loads(r.stdout)
    assert summary["errors"] == [], summary["errors"]
    assert summary["outcome"] == "released", summary
    targets = [t["target"] for t in summary["transitions"]]
    assert "locked" in targets, targets


def test_the_installed_dashboard_serves_the_page(installed: tuple[Path, Path]) -> None:
    bin_dir, elsewhere = installed
    port, zport = free_port(), free_port()
    env = _clean_env(
        CORMORANT_BUS__LISTEN=json.dumps([f"tcp/127.0.0.1:{zport}"]),
        CORMORANT_DASHBOARD__VISER_ENABLED="false",
        CORMORANT_RECORD__DIRECTORY=str(elsewhere / "trials"),
    )
    proc = subprocess.Popen(
        [str(bin_dir / "cormorant"), "dashboard", "--port", str(port)],
        cwd=elsewhere,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        url = f"http://127.0.0.1:{port}"
        page = None
        end = time.monotonic() + 60
        while time.monotonic() < end and proc.poll() is None:
            try:
                page = httpx.get(url + "/", timeout=2)
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        assert page is not None, proc.communicate(timeout=10) if proc.poll() is not None else ""
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert 'src="/web/app.js"' in page.text
        shipped = ROOT / "service" / "cormorant" / "data" / "web"
        assert page.text == (shipped / "index.html").read_text()
        script = httpx.get(url + "/web/app.js", timeout=5)
        assert script.status_code == 200
        assert script.content == (shipped / "app.js").read_bytes()
        assert "javascript" in script.headers["content-type"]
        style = httpx.get(url + "/web/style.css", timeout=5)
        assert style.status_code == 200 and style.headers["content-type"].startswith("text/css")
        assert httpx.get(url + "/web/nothing.js", timeout=5).status_code == 404
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
