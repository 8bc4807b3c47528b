"""Retention of trial files, and pulling a station's trials to shore over a link that breaks."""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from cormorant.bus.session import Bus
from cormorant.cli import app
from cormorant.clock import WallClock
from cormorant.config import DashboardConfig, RecordConfig, Settings
from cormorant.dashboard import DashboardNode
from cormorant.record.index import TrialIndex
from cormorant.record.mcap_writer import McapLog
from cormorant.record.pull import PullError, pull
from cormorant.record.retention import apply_policy, plan
from mcap.reader import make_reader
from typer.testing import CliRunner

from tests.conftest import free_port, listen_config

DAY = 86400.0


def _trial(
    folder: Path, trial_id: str, start: float, n: int, outcome: str | None = "locked"
) -> int:
    """A real trial file of ``n`` messages (incompressible payloads) and its index row."""
    path = folder / f"{trial_id}.mcap"
    log = McapLog(path, compression="none")
    for i in range(n):
        payload = json.dumps({"stamp": start + i, "blob": os.urandom(900).hex()}).encode()
        log.write("cormorant/test/custom/blob", payload, start + i * 0.01)
    log.close()
    idx = TrialIndex(folder)
    idx.begin(trial_id, start, path.name, profile="uaav", scenario="s")
    size = path.stat().st_size
    if outcome is not None:
        idx.finish(trial_id, start + 60, outcome, {}, size, {"cormorant/test/custom/blob": n})
    return size


def test_retention_removes_the_oldest_finished_never_kept_or_recording(tmp_path: Path) -> None:
    now = time.time()
    sizes = {
        "old-kept": _trial(tmp_path, "old-kept", now - 40 * DAY, 50),
        "old": _trial(tmp_path, "old", now - 30 * DAY, 50),
        "mid": _trial(tmp_path, "mid", now - 5 * DAY, 50),
        "new": _trial(tmp_path, "new", now - 1 * DAY, 50),
        "live": _trial(tmp_path, "live", now - 50 * DAY, 50, outcome=None),  # still recording
    }
    idx = TrialIndex(tmp_path)
    assert idx.set_keep("old-kept") and not idx.set_keep("nope")
    total = sum(sizes.values())

    cfg = RecordConfig(directory=tmp_path, max_age_days=20.0)
    assert [t.id for t in plan(idx, cfg, now).remove] == ["old"]
    # room for about three trials: after the aged one, the oldest finished one goes too
    cfg = RecordConfig(
        directory=tmp_path, max_age_days=20.0, max_total_bytes=total - 2 * sizes["old"] + 10
    )
    p = plan(idx, cfg, now)
    assert [t.id for t in p.remove] == ["old", "mid"] and p.why == {"old": "age", "mid": "size"}

    # the command line shows it without removing anything
    r = CliRunner().invoke(
        app,
        [
            "trials",
            "prune",
            "--dir",
            str(tmp_path),
            "--dry-run",
            "--max-age-days",
            "20",
            "--max-total-bytes",
            str(cfg.max_total_bytes),
        ],
    )
    assert r.exit_code == 0, r.output
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert last["dry_run"] and last["remove"] == ["old", "mid"] and last["removed"] == []
    assert all((tmp_path / f"{t}.mcap").is_file() for t in sizes)

    assert apply_policy(idx, cfg, now) == ["old", "mid"]
    assert sorted(t.id for t in idx.list()) == ["live", "new", "old-kept"]
    assert not (tmp_path / "old.mcap").exists() and (tmp_path / "old-kept.mcap").is_file()
    # a limit nothing removable can meet: kept and recording trials stay all the same
    tiny = RecordConfig(directory=tmp_path, max_total_bytes=1)
    assert apply_policy(idx, tiny, now) == ["new"]
    assert sorted(t.id for t in idx.list()) == ["live", "old-kept"]


class CuttingProxy:
    """A TCP proxy to ``port`` that cuts each connection after ``cut_after`` bytes towards the
    client while ``cutting`` is set: a link that breaks in the middle of a download."""

    def __init__(self, port: int, cut_after: int) -> None:
        self.upstream = port
        self.cut_after = cut_after
        self.cutting = True
        self.cuts = 0
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self._stop = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            up = socket.create_connection(("127.0.0.1", self.upstream))
            threading.Thread(target=self._pump, args=(client, up, False), daemon=True).start()
            threading.Thread(target=self._pump, args=(up, client, True), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, down: bool) -> None:
        sent = 0
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                if down and self.cutting and sent + len(data) > self.cut_after:
                    dst.sendall(data[: self.cut_after - sent])
                    self.cuts += 1
                    break
                dst.sendall(data)
                sent += len(data)
        except OSError:
            pass
        for s in (src, dst):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        self._stop = True
        self.sock.close()


@pytest.fixture
def station(tmp_path: Path) -> Iterator[dict[str, Any]]:
    folder = tmp_path / "station"
    folder.mkdir()
    sizes = {"t-1": _trial(folder, "t-1", 1000.0, 2500), "t-2": _trial(folder, "t-2", 2000.0, 300)}
    _trial(folder, "t-3", 3000.0, 10, outcome=None)  # being recorded: not pulled
    settings = Settings(
        dock="test",
        record=RecordConfig(directory=folder),
        dashboard=DashboardConfig(port=free_port(), viser_enabled=False, viewer_token="v-tok"),
    )
    bus = Bus(listen_config(free_port()), dock="test")
    door = DashboardNode(bus, settings, WallClock())
    door.start()
    try:
        yield {"folder": folder, "sizes": sizes, "port": door.port}
    finally:
        door.close()
        bus.close()


def test_pull_interrupted_mid_file_resumes_with_range(
    station: dict[str, Any], tmp_path: Path
) -> None:
    shore = tmp_path / "shore"
    proxy = CuttingProxy(station["port"], cut_after=1_000_000)
    try:
        url = f"http://127.0.0.1:{proxy.port}"
        with pytest.raises(PullError, match="run again"):
            pull(url, shore, token="v-tok")
        assert proxy.cuts >= 1
        part = shore / "t-1.mcap.part"
        have = part.stat().st_size
        assert 0 < have < station["sizes"]["t-1"]
        assert not (shore / "t-1.mcap").exists()

        proxy.cutting = False
        report = pull(url, shore, token="v-tok")
    finally:
        proxy.close()
    # newest first: t-2 came whole before the link broke in t-1; t-3 is still being recorded
    assert report.resumed == {"t-1": have} and report.pulled == ["t-1"]
    assert set(report.skipped) == {"t-2", "t-3"}
    # only the missing bytes travelled the second time
    assert report.bytes == station["sizes"]["t-1"] - have
    for tid in ("t-1", "t-2"):
        got = (shore / f"{tid}.mcap").read_bytes()
        assert got == (station["folder"] / f"{tid}.mcap").read_bytes()
        with open(shore / f"{tid}.mcap", "rb") as f:
            assert make_reader(f).get_summary() is not None
    assert not part.exists()
    rows = {t.id: t for t in TrialIndex(shore).list()}
    assert set(rows) == {"t-1", "t-2"} and rows["t-1"].outcome == "locked"

    # a second pull finds everything here and moves nothing
    again = CliRunner().invoke(
        app,
        [
            "trials",
            "pull",
            "--from",
            f"http://127.0.0.1:{station['port']}",
            "--dir",
            str(shore),
            "--token",
            "v-tok",
        ],
    )
    assert again.exit_code == 0, again.output
    out = json.loads(again.stdout.strip().splitlines()[-1])
    assert (
        out["pulled"] == [] and out["bytes"] == 0 and set(out["skipped"]) == {"t-1", "t-2", "t-3"}
    )


def test_pull_without_a_token_is_a_one_line_error(station: dict[str, Any], tmp_path: Path) -> None:
    r = CliRunner().invoke(
        app,
        ["trials", "pull", "--from", f"http://127.0.0.1:{station['port']}", "--dir", str(tmp_path)],
    )
    assert r.exit_code != 0 and "401" in r.output
    time.sleep(0)  # nothing left running
