"""``cormorant perceive tactile --csv FILE``: JSON out, bad CSV refused with the line number."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cormorant.cli import app
from cormorant.sim import traces
from typer.testing import CliRunner

runner = CliRunner()


def perceive(*args: str):
    return runner.invoke(app, ["perceive", "tactile", *args])


def test_fig6_csv_prints_events_and_baseline(tmp_path: Path) -> None:
    tr = traces.fig6(3)
    path = tmp_path / "fig6.csv"
    tr.to_csv(path)
    res = perceive("--csv", str(path))
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert [e["type"] for e in out["events"]] == [
        "contact",
        "settled",
        "release_intent",
        "detached",
    ]
    assert set(out["events"][0]) == {"t", "type"}
    assert 1.1 < out["events"][0]["t"] <= 1.2
    assert out["baseline_n"] == pytest.approx(tr.info["load_n"], rel=0.05)
    assert out["channels_ok"] == [True, True, True, True]
    detailed = json.loads(perceive("--csv", str(path), "--detail").stdout)
    # B over the settle window at the event, then over the whole stable segment
    assert detailed["events"][1]["detail"]["baseline_n"] == pytest.approx(
        out["baseline_n"], rel=0.03
    )


def test_columns_in_any_order_extra_columns_and_no_header(tmp_path: Path) -> None:
    tr = traces.landing_takeoff(2)
    ref = json.loads(_run_csv(tmp_path, "ref.csv", tr, order=["t", "p1", "p2", "p3", "p4"]))
    odd = json.loads(_run_csv(tmp_path, "odd.csv", tr, order=["P3", "t", "x", "p1", "p4", "p2"]))
    bare = json.loads(_run_csv(tmp_path, "bare.csv", tr, order=None))
    assert ref == odd == bare
    assert len(ref["events"]) == 4


def _run_csv(tmp_path: Path, name: str, tr: traces.Trace, order: list[str] | None) -> str:
    cols = {"t": tr.t, "p1": tr.forces[:, 0], "p2": tr.forces[:, 1], "p3": tr.forces[:, 2]}
    cols |= {"p4": tr.forces[:, 3], "x": tr.t * 0 + 7}
    names = order or ["t", "p1", "p2", "p3", "p4"]
    lines = [",".join(names)] if order else []
    for i in range(tr.t.size):
        lines.append(",".join(f"{cols[n.lower()][i]:.6f}" for n in names))
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    res = perceive("--csv", str(path))
    assert res.exit_code == 0, res.output
    return res.stdout


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("t,p1,p2,p4\n0,1,2,3\n", "line 1: missing column p3"),
        ("t,p1,p2,p3,p4\n0,1,2,3,4\n0.01,1,abc,3,4\n", "line 3: column p2 is not a number: 'abc'"),
        ("t,p1,p2,p3,p4\n0,1,2,3,4\n0.02,1,2,3,4\n0.01,1,2,3,4\n", "line 4: time goes backwards"),
        ("t,p1,p2,p3,p4\n0,1,2,3,4\n0.01,1,2\n", "line 3: expected 5 fields, got 3"),
        ("t,p1,p2,p3,p4\n0,1,nan,3,4\n", "line 2: column p2 is not a finite number"),
        ("t,p1,p2,p3,p4\n", "no samples"),
    ],
)
def test_bad_csv_one_line_error(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(text)
    res = perceive("--csv", str(path))
    assert res.exit_code == 2
    err = res.stderr.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert "Traceback" not in res.output


def test_missing_file(tmp_path: Path) -> None:
    res = perceive("--csv", str(tmp_path / "nope.csv"))
    assert res.exit_code == 2 and "no such file" in res.stderr


def _panel(tmp_path: Path, name: str, t0: float, t1: float) -> dict:
    tr = traces.fig6(4)
    m = (tr.t >= t0) & (tr.t < t1)
    path = tmp_path / name
    traces.Trace(tr.t[m] - t0, tr.forces[m]).to_csv(path)
    res = perceive("--csv", str(path))
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_fig6_panels_separately(tmp_path: Path) -> None:
    # landing panel: contact at 1.1 s, settling near 9 N
    landing = _panel(tmp_path, "landing.csv", 0.0, 5.0)
    assert [e["type"] for e in landing["events"]] == ["contact", "settled"]
    assert 1.1 < landing["events"][0]["t"] <= 1.2
    assert landing["baseline_n"] == pytest.approx(9.0, rel=0.06)
    # take-off panel starts with the vehicle locked on the platform (no empty period first):
    # sustained rise from 1.6 s, back at the empty baseline by 5.2 s
    takeoff = _panel(tmp_path, "takeoff.csv", 8.0, 16.0)
    assert [e["type"] for e in takeoff["events"]] == ["settled", "release_intent", "detached"]
    ev = {e["type"]: e["t"] for e in takeoff["events"]}
    assert 1.6 < ev["release_intent"] <= 1.9
    assert 5.2 <= ev["detached"] <= 5.5
    assert takeoff["baseline_n"] == pytest.approx(9.0, rel=0.06)


def test_contact_soon_after_the_recording_starts(tmp_path: Path) -> None:
    late = _panel(tmp_path, "late.csv", 0.7, 5.0)  # only 0.4 s of empty platform
    assert [e["type"] for e in late["events"]] == ["contact", "settled"]
    assert 0.4 < late["events"][0]["t"] <= 0.5


def test_lock_times_like_the_chart(tmp_path: Path) -> None:
    tr = traces.fig6(5)
    path = tmp_path / "fig6.csv"
    tr.to_csv(path)
    res = perceive("--csv", str(path), "--locked-at", "5.0")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert [e["type"] for e in out["events"]] == [
        "contact",
        "settled",
        "release_intent",
        "detached",
    ]
    assert 5.0 + 0.2 <= out["events"][1]["t"] <= 5.0 + 0.5  # stable for settle_s since the lock
    # the clamp opened before the press: no release intent, only the departure
    res = perceive("--csv", str(path), "--locked-at", "5.0", "--unlocked-at", "8.0")
    out = json.loads(res.stdout)
    assert [e["type"] for e in out["events"]] == ["contact", "settled", "detached"]
    # never locked: never settled (nor an intent), but the departure is seen
    res = perceive("--csv", str(path), "--locked-at", "100")
    assert [e["type"] for e in json.loads(res.stdout)["events"]] == ["contact", "detached"]
    bad = perceive("--csv", str(path), "--unlocked-at", "3")
    assert bad.exit_code == 2 and "--locked-at" in bad.stderr


def test_fast_and_careful_readers_agree(tmp_path: Path) -> None:
    from cormorant.perception.tactile import csvio

    tr = traces.landing_takeoff(7)
    path = tmp_path / "a.csv"
    tr.to_csv(path)
    t1, f1 = csvio.read_pressure_csv(path)
    t2, f2 = csvio._read_careful(path)
    assert csvio._read_fast(path) is not None
    assert (t1 == t2).all() and (f1 == f2).all() and f1.shape == (tr.t.size, 4)
