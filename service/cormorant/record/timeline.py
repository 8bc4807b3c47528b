"""A recorded trial on a timeline: what was the station doing at any moment of it.

The dashboard's replay (:mod:`cormorant.dashboard.routers.replay`) asks two things of a trial file:

- its **overview**, once: the span, the state lane (each change of the chart's active
  configuration), every event, and the traces the plots draw (pressure, aggregate load with its
  baseline and threshold, clamp gap and load, navigation, thruster commands, marker fitness),
  bucketed to at most :data:`MAX_POINTS` points each;
- a **moment**, as often as an operator drags the playhead: the newest message of each result
  stream at or before that time (gear, marker, clamp, nav, tactile, thrusters, gear cloud), and
  the left camera image.

Both go through the file's index (``mcap``'s seeking reader: the summary's chunk indexes, reading
only the chunks that hold the topics and the time range asked for), never the whole file into
memory; a moment reads the chunks of the :data:`LOOKBACK_S` before it. The time base is the log
time (when the recorder received each message), in seconds. A file without a summary (a trial
still being recorded) is read from a recovered copy made when it is opened.
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mcap.reader import SeekingReader
from mcap.records import Channel, Schema

from cormorant.bus.keys import (
    CLAMP_STATUS,
    EVENT,
    GEAR,
    GEAR_CLOUD,
    MARKER,
    NAV,
    PRESSURE,
    STATE,
    STEREO,
    TACTILE,
    THRUSTERS_CMD,
)
from cormorant.record.channels import split_key
from cormorant.record.images import parse_image_message
from cormorant.record.reader import LogReadError, is_complete
from cormorant.record.recover import recover

#: points per trace of the overview, at most
MAX_POINTS = 20000
#: shortest bucket of the overview's traces, seconds
MIN_BUCKET_S = 0.02
#: how far back a moment looks for the newest message of each stream, seconds
LOOKBACK_S = 3.0
#: events kept in the overview, at most (the newest are dropped beyond)
MAX_EVENTS = 20000
#: the result streams a moment shows (stream name -> key suffix)
MOMENT_STREAMS = {
    "gear": GEAR,
    "marker": MARKER,
    "clamp": CLAMP_STATUS,
    "nav": NAV,
    "tactile": TACTILE,
    "thrusters": THRUSTERS_CMD,
    "cloud": GEAR_CLOUD,
}
LEFT_IMAGE = f"{STEREO}/left"
NS = 1_000_000_000


def _s(ns: int) -> float:
    return ns / NS


class _Traces:
    """Columns of the overview's traces, one row per bucket (the last sample in it)."""

    def __init__(self, bucket_s: float) -> None:
        self.bucket_s = bucket_s
        self.cols: dict[str, dict[str, list[Any]]] = {}
        self._last_bucket: dict[str, int] = {}

    def add(self, name: str, t: float, row: dict[str, Any]) -> None:
        b = int(t / self.bucket_s)
        cols = self.cols.get(name)
        if cols is None:
            cols = self.cols[name] = {"t": [], **{k: [] for k in row}}
        if self._last_bucket.get(name) == b:  # the bucket's newest sample stands for it
            cols["t"][-1] = round(t, 4)
            for k, v in row.items():
                cols[k][-1] = v
            return
        self._last_bucket[name] = b
        cols["t"].append(round(t, 4))
        for k, v in row.items():
            cols[k].append(v)


def _rounded(v: Any, nd: int = 4) -> Any:
    return round(v, nd) if isinstance(v, float) else v


class TrialTimeline:
    """One trial file, opened for replay (thread-safe: reads are serialised)."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._tmp: Path | None = None
        src = self.path
        if not is_complete(src):
            fd, tmp = tempfile.mkstemp(prefix="cormorant-replay-", suffix=".mcap")
            os.close(fd)
            self._tmp = Path(tmp)
            try:
                recover(src, self._tmp)
            except BaseException:
                self._tmp.unlink(missing_ok=True)
                raise
            src = self._tmp
        self._lock = threading.Lock()
        self._fh = open(src, "rb")  # noqa: SIM115 (closed in close())
        try:
            self._reader = SeekingReader(self._fh)
            summary = self._reader.get_summary()
        except Exception as exc:
            self._fh.close()
            raise LogReadError(f"{self.path.name} cannot be read: {exc}") from exc
        if summary is None or summary.statistics is None:
            self.close()
            raise LogReadError(f"{self.path.name} has no summary to read it by")
        self.summary = summary
        st = summary.statistics
        self.start_s = _s(st.message_start_time)
        self.end_s = _s(st.message_end_time)
        #: key suffix -> topic, for the suffixes of this file (one dock a trial)
        self.topics: dict[str, str] = {}
        for ch in summary.channels.values():
            parsed = split_key(ch.topic)
            if parsed is not None:
                self.topics.setdefault(parsed[1], ch.topic)
        self._overview: dict[str, Any] | None = None
        self._decoders: dict[int, Any] = {}

    # -- reading ------------------------------------------------------------------------------
    def _topics(self, suffixes: Iterable[str]) -> list[str]:
        return [self.topics[s] for s in suffixes if s in self.topics]

    def _messages(
        self,
        suffixes: Iterable[str],
        start_s: float | None,
        end_s: float | None,
        reverse: bool = False,
        in_order: bool = True,
    ) -> Iterable[tuple[Schema | None, Channel, Any]]:
        """Messages of these suffixes in a time range, through the chunk indexes; ``in_order``
        False takes them in file order (the recorder's is the log time's), without a heap."""
        topics = self._topics(suffixes)
        if not topics:
            return []
        return self._reader.iter_messages(
            topics=topics,
            # both ends inclusive (mcap's start_time/end_time, exclusive at the end, are deprecated)
            starting_at=None if start_s is None else max(0, int(start_s * NS)),
            ending_at=None if end_s is None else int(end_s * NS),
            log_time_order=in_order,
            reverse=reverse,
        )

    def overview(self) -> dict[str, Any]:
        """Span, state lane, events and traces of the whole trial (computed once)."""
        with self._lock:
            if self._overview is None:
                self._overview = self._read_overview()
            return self._overview

    def _read_overview(self) -> dict[str, Any]:
        duration = max(self.end_s - self.start_s, 1e-3)
        traces = _Traces(max(MIN_BUCKET_S, duration / MAX_POINTS))
        lane: list[dict[str, Any]] = []
        events: list[dict[str, Any]] = []
        profile = None
        suffixes = (STATE, EVENT, PRESSURE, TACTILE, CLAMP_STATUS, NAV, THRUSTERS_CMD, MARKER)
        suffix_of = {t: s for s, t in self.topics.items()}
        for _schema, ch, msg in self._messages(suffixes, None, None, in_order=False):
            suffix = suffix_of.get(ch.topic)
            try:
                obj = json.loads(msg.data)
            except (UnicodeDecodeError, json.JSONDecodeError):
                continue
            if not isinstance(obj, dict):
                continue
            t = _s(msg.log_time)
            try:
                if suffix == STATE:
                    profile = obj.get("profile", profile)
                    active, leaf = list(obj.get("active") or []), str(obj.get("leaf", ""))
                    if not lane or lane[-1]["leaf"] != leaf or lane[-1]["active"] != active:
                        lane.append({"t": round(t, 4), "leaf": leaf, "active": active})
                elif suffix == EVENT:
                    if len(events) < MAX_EVENTS:
                        events.append({**obj, "t": round(t, 4)})
                elif suffix == PRESSURE:
                    f = [_rounded(float(v)) for v in obj["forces_n"]]
                    traces.add("pressure", t, {"p1": f[0], "p2": f[1], "p3": f[2], "p4": f[3]})
                elif suffix == TACTILE:
                    traces.add(
                        "load",
                        t,
                        {
                            "total": _rounded(obj.get("total_n")),
                            "baseline": _rounded(obj.get("baseline_n")),
                            "threshold": _rounded(obj.get("threshold")),
                        },
                    )
                elif suffix == CLAMP_STATUS:
                    row = {
                        "gap_m": _rounded(obj.get("gap_m"), 5),
                        "load_n": _rounded(obj.get("load_n")),
                    }
                    traces.add("clamp", t, row)
                elif suffix == NAV:
                    x, y, z = obj["position_m"]
                    row = {
                        "x": _rounded(x),
                        "y": _rounded(y),
                        "z": _rounded(z),
                        "yaw": _rounded(obj.get("yaw_rad")),
                    }
                    traces.add("nav", t, row)
                elif suffix == THRUSTERS_CMD:
                    row = {
                        k: _rounded(obj.get(f"{k}_mps" if k != "yaw" else "yaw_radps", 0.0))
                        for k in ("surge", "sway", "heave", "yaw")
                    }
                    traces.add("thrusters", t, row)
                elif suffix == MARKER:
                    traces.add("fitness", t, {"fitness": _rounded(obj.get("fitness"))})
            except (KeyError, TypeError, ValueError, IndexError):
                continue  # a malformed message: the recorder kept it, the overview skips it
        return {
            "start_s": self.start_s,
            "end_s": self.end_s,
            "profile": profile,
            "lane": lane,
            "events": events,
            "traces": traces.cols,
            "bucket_s": traces.bucket_s,
        }

    def state_at(self, t: float) -> dict[str, Any] | None:
        """The lane's entry in force at ``t`` (None before the first state)."""
        lane = self.overview()["lane"]
        lo, hi = 0, len(lane)
        while lo < hi:  # the last entry with entry.t <= t
            mid = (lo + hi) // 2
            if lane[mid]["t"] <= t:
                lo = mid + 1
            else:
                hi = mid
        return lane[lo - 1] if lo else None

    def moment(self, t: float) -> dict[str, Any]:
        """The newest message of each result stream at or before ``t`` (within the lookback),
        as the JSON objects they were, with ``t`` their log time; missing streams are absent."""
        want = {suffix: name for name, suffix in MOMENT_STREAMS.items()}
        suffix_of = {topic: s for s, topic in self.topics.items()}
        out: dict[str, Any] = {}
        with self._lock:
            for _schema, ch, msg in self._messages(want, t - LOOKBACK_S, t, reverse=True):
                name = want.get(suffix_of.get(ch.topic, ""))
                if name is None or name in out:
                    continue
                try:
                    obj = json.loads(msg.data)
                except (UnicodeDecodeError, json.JSONDecodeError):
                    continue
                if isinstance(obj, dict):
                    out[name] = {**obj, "t": round(_s(msg.log_time), 4)}
                if len(out) == len(want):
                    break
        return out

    def image(self, t: float) -> tuple[float, str, bytes] | None:
        """(log time s, format, bytes) of the newest left image at or before ``t``."""
        with self._lock:
            for schema, ch, msg in self._messages([LEFT_IMAGE], t - LOOKBACK_S, t, reverse=True):
                decode = None
                if ch.message_encoding == "protobuf" and schema is not None:
                    decode = self._decoders.get(schema.id)
                    if decode is None:
                        from mcap_protobuf.decoder import DecoderFactory

                        decode = DecoderFactory().decoder_for(ch.message_encoding, schema)
                        self._decoders[schema.id] = decode
                try:
                    _stamp, _frame, fmt, data = parse_image_message(
                        msg.data, ch.message_encoding, decode
                    )
                except Exception:
                    continue
                return _s(msg.log_time), fmt, data
        return None

    def close(self) -> None:
        with self._lock:  # never under a reader
            try:
                self._fh.close()
            finally:
                if self._tmp is not None:
                    self._tmp.unlink(missing_ok=True)


class Timelines:
    """Trial files open for replay, the least recently used closed beyond ``size``."""

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._open: OrderedDict[tuple[str, int, int], TrialTimeline] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, path: Path) -> TrialTimeline:
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns)
        with self._lock:
            tl = self._open.get(key)
            if tl is not None:
                self._open.move_to_end(key)
                return tl
        made = TrialTimeline(path)  # outside the lock: a recovery may take a while
        with self._lock:
            tl = self._open.get(key)
            if tl is not None:  # another request opened it meanwhile
                closing = [made]
            else:
                tl = self._open[key] = made
                # older versions of the same file, then the least recently used
                closing = [
                    self._open.pop(k) for k in list(self._open) if k[0] == key[0] and k != key
                ]
                while len(self._open) > self.size:
                    closing.append(self._open.popitem(last=False)[1])
        for c in closing:
            c.close()
        return tl

    def close(self) -> None:
        with self._lock:
            items, self._open = list(self._open.values()), OrderedDict()
        for tl in items:
            tl.close()
