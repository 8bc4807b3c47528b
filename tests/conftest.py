"""Shared fixtures: real Zenoh sessions on loopback, with a port chosen per test."""

from __future__ import annotations

import datetime
import ipaddress
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from cormorant.bus.session import Bus
from cormorant.clock import VirtualClock
from cormorant.config import BusConfig


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def listen_config(port: int) -> BusConfig:
    return BusConfig(listen=[f"tcp/127.0.0.1:{port}"])


def connect_config(port: int) -> BusConfig:
    return BusConfig(connect=[f"tcp/127.0.0.1:{port}"])


@pytest.fixture
def zport() -> int:
    return free_port()


@pytest.fixture
def bus_pair(zport: int) -> Iterator[tuple[Bus, Bus]]:
    """Two peers on one loopback link: (listener, connector), dock ``test``."""
    a = Bus(listen_config(zport), dock="test")
    b = Bus(connect_config(zport), dock="test")
    yield a, b
    b.close()
    a.close()


def wait_for(
    pred: Callable[[], Any],
    timeout: float = 10.0,
    poll: float = 0.02,
    poke: Callable[[], object] | None = None,
) -> Any:
    """Poll ``pred()`` until it gives something true or ``timeout`` seconds pass; its last answer.

    The one wait of the suite: a test waits for exactly what it then asserts (a result that has
    crossed the bus, not a counter that moved before it was sent). ``poke`` is repeated meanwhile,
    for a first sample that may find nobody listening yet (a subscriber's declaration reaches the
    other peer asynchronously)."""
    end = time.monotonic() + timeout
    while True:
        if poke is not None:
            poke()
        got = pred()
        if got or time.monotonic() > end:
            return got
        time.sleep(poll)


def until_routed(bus: Bus, *keys: str, timeout: float = 20.0) -> None:
    """Until a subscriber in another session matches each key (a suffix of the bus's dock, or a
    whole key expression), as Zenoh's matching status of a publisher on ``bus`` tells: what
    ``bus`` publishes on them from then on is routed to it. Waits on the route itself, not on a
    guess of how long declarations take to cross (a fixed sleep, too short on a loaded machine).

    It says only that one subscriber is known: where several processes subscribe to a key, wait
    on something of each of them instead (their bus reports, for one)."""
    import time

    import zenoh

    for key in keys:
        expr = key if key.startswith("cormorant/") else bus.keys.key(key)
        pub = bus.session.declare_publisher(expr, allowed_destination=zenoh.Locality.REMOTE)
        try:
            end = time.monotonic() + timeout
            while not pub.matching_status.matching:
                assert time.monotonic() < end, f"no subscriber matched {expr} in {timeout} s"
                time.sleep(0.005)
        finally:
            pub.undeclare()


class SteppedClock(VirtualClock):
    """A virtual clock whose wall time can be stepped (NTP, an operator setting the date)
    while its monotonic time runs on."""

    def __init__(self, start: float = 0.0) -> None:
        super().__init__(start)
        self.wall_offset = 0.0

    def now(self) -> float:
        return super().now() + self.wall_offset

    def monotonic(self) -> float:
        return super().now()


class Demo:
    """A ``cormorant demo`` station in a subprocess (one process per node), on ports of its own."""

    def __init__(
        self, tmp: object, args: list[str] | None = None, env: dict[str, str] | None = None
    ) -> None:
        import os
        import subprocess
        import sys
        from pathlib import Path

        self.tmp = Path(str(tmp))
        self.zport, self.hport = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.zport}"
        self.url = f"http://127.0.0.1:{self.hport}"
        e = dict(os.environ)
        e.pop("CORMORANT_OPERATOR_TOKEN", None)
        e.update(
            CORMORANT_RECORD__DIRECTORY=str(self.tmp / "trials"),
            CORMORANT_DASHBOARD__VISER_PORT=str(free_port()),
        )
        e.update(env or {})
        self.out = self.tmp / "demo.out"
        argv = ["demo", "--port", str(self.hport), "--endpoint", self.endpoint, *(args or [])]
        with self.out.open("w") as fh:
            self.proc = subprocess.Popen(
                [sys.executable, "-c", "from cormorant.cli import main; main()", *argv],
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=e,
                cwd=self.tmp,
            )

    def text(self) -> str:
        return self.out.read_text()

    def wait_up(self, timeout: float = 120.0) -> None:
        """Until the banner says every node is up (the supervisor prints it then)."""
        ok = wait_for(lambda: "Ctrl-C" in self.text() or self.proc.poll() is not None, timeout)
        assert ok and self.proc.poll() is None, self.text()[-5000:]

    def stop(self, timeout: float = 60.0) -> int:
        import signal
        import subprocess

        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise AssertionError("demo did not stop on SIGINT\n" + self.text()[-5000:]) from None


# -- Foxglove's published schemas (foxglove-schemas-protobuf), independent of the SDK that wrote


def _fields(desc) -> dict:  # type: ignore[no-untyped-def]
    """Every message reachable from ``desc``: full name -> [(field, number, type, label, type)]."""
    out: dict = {}
    todo = [desc]
    while todo:
        d = todo.pop()
        if d.full_name in out:
            continue
        out[d.full_name] = sorted(
            (
                f.name,
                f.number,
                f.type,
                f.is_repeated,
                f.message_type.full_name if f.message_type else "",
            )
            for f in d.fields
        )
        todo += [f.message_type for f in d.fields if f.message_type is not None]
    return out


def _published(name: str):  # type: ignore[no-untyped-def]
    import importlib

    short = name.split(".", 1)[1]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2"), short)


def _no_unknown_fields(msg) -> None:  # type: ignore[no-untyped-def]
    from google.protobuf.unknown_fields import UnknownFieldSet

    assert len(UnknownFieldSet(msg)) == 0, f"unknown fields in {msg.DESCRIPTOR.full_name}"
    for fd, value in msg.ListFields():
        if fd.message_type is None:
            continue
        for v in value if fd.is_repeated else [value]:
            _no_unknown_fields(v)


def _color_ok(c) -> bool:  # type: ignore[no-untyped-def]
    return all(0.0 <= v <= 1.0 for v in (c.r, c.g, c.b, c.a))


def validate_foxglove(schema, data: bytes):  # type: ignore[no-untyped-def]
    """Check one ``foxglove.*`` message of a file against Foxglove's published schema: the file's
    schema has the published fields, the payload parses with the published class without unknown
    fields, and it keeps the rules the schema documents. Returns the parsed message."""
    import cv2
    import numpy as np
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    assert schema.encoding == "protobuf", schema.name
    cls = _published(schema.name)
    pool = descriptor_pool.DescriptorPool()
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pending = {f.name: f for f in fds.file}

    def add(fd) -> None:  # type: ignore[no-untyped-def]
        for dep in fd.dependency:
            if dep in pending:
                add(pending.pop(dep))
        pool.Add(fd)

    while pending:
        add(pending.popitem()[1])
    theirs = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)).DESCRIPTOR
    assert _fields(theirs) == _fields(cls.DESCRIPTOR), f"{schema.name} differs from the published"
    msg = cls.FromString(data)
    _no_unknown_fields(msg)
    for fd, value in msg.ListFields():
        if fd.message_type is not None and fd.message_type.full_name == "google.protobuf.Timestamp":
            assert 0 <= value.nanos < 1_000_000_000
    name = schema.name
    if name == "foxglove.CompressedImage":
        assert msg.format in ("jpeg", "png", "webp", "avif") and msg.frame_id
        img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.size > 0
    elif name == "foxglove.CameraCalibration":
        assert msg.frame_id and msg.width > 0 and msg.height > 0
        assert (len(msg.K), len(msg.R), len(msg.P)) == (9, 9, 12)
        assert msg.distortion_model in ("plumb_bob", "rational_polynomial", "kannala_brandt")
        assert len(msg.D) >= (8 if msg.distortion_model == "rational_polynomial" else 4)
    elif name == "foxglove.FrameTransforms":
        assert msg.transforms
        for t in msg.transforms:
            assert t.parent_frame_id and t.child_frame_id and t.parent_frame_id != t.child_frame_id
            q = t.rotation
            assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-6
    elif name == "foxglove.PointCloud":
        assert msg.frame_id and msg.point_stride > 0 and len(msg.data) % msg.point_stride == 0
        sizes = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}
        for f in msg.fields:
            assert f.type in sizes and f.offset + sizes[f.type] <= msg.point_stride
        assert {f.name for f in msg.fields} >= {"x", "y", "z"}
    elif name == "foxglove.SceneUpdate":
        assert msg.entities or msg.deletions
        for e in msg.entities:
            assert e.id and e.frame_id
            prims = [*e.cubes, *e.cylinders, *e.spheres, *e.arrows, *e.lines, *e.texts]
            assert prims, e.id
            for p in prims:
                assert _color_ok(p.color)
            for p in [*e.cubes, *e.cylinders, *e.spheres]:
                assert min(p.size.x, p.size.y, p.size.z) > 0
    elif name == "foxglove.ImageAnnotations":
        for c in msg.circles:
            assert c.diameter > 0 and _color_ok(c.outline_color) and _color_ok(c.fill_color)
        for p in msg.points:
            assert p.type != 0 and len(p.points) >= 2 and _color_ok(p.outline_color)
        for t in msg.texts:
            assert t.text and _color_ok(t.text_color)
    elif name == "foxglove.Log":
        assert msg.level != 0 and msg.message and msg.name
    return msg


class Feed:
    """A chart service's inputs, kept arriving while virtual time passes, as the bus brings them.

    The last message of each stream the profile consumes is repeated at the stream's rate
    (a tactile result without its events), with one service tick every ``dt``: the service sees
    fresh streams, as on a station, unless a test stops one (a dead or stalled process). Time is
    the clock's monotonic time (``arrivals`` too), so a test may step the wall clock.
    """

    RATES_HZ = {
        "pressure": 100.0,
        "tactile": 50.0,
        "clamp": 50.0,
        "nav": 20.0,
        "gear": 10.0,
        "marker": 30.0,
    }

    def __init__(self, svc: Any, clk: Any, dt: float = 0.01) -> None:
        self.svc, self.clk, self.dt = svc, clk, dt
        self.stream_of = svc.spec.stream_of()
        self.last: dict[str, Any] = {}
        self.due: dict[str, float] = {}
        self.stopped: set[str] = set()
        self.arrivals: dict[str, list[float]] = {}  # when each stream's messages were handed over

    def send(self, msg: Any) -> Any:
        """Hand ``msg`` to the service now; it is repeated from then on."""
        stream = self.stream_of[type(msg)]
        events = getattr(msg, "events", None)
        self.last[stream] = msg.model_copy(update={"events": []}) if events else msg
        self.due[stream] = self.clk.monotonic() + 1.0 / self.RATES_HZ[stream]
        self.stopped.discard(stream)
        self.arrivals.setdefault(stream, []).append(self.clk.monotonic())
        return self.svc.handle(msg)

    def stop(self, *streams: str) -> None:
        self.stopped.update(streams)

    def start(self, *streams: str) -> None:
        self.stopped.difference_update(streams)

    def run(self, seconds: float, until: Callable[[], object] | None = None) -> bool:
        """Let ``seconds`` pass (or until ``until()``); True when ``until`` was met."""
        end = self.clk.monotonic() + seconds - 1e-9
        while self.clk.monotonic() < end:
            self.clk.advance(self.dt)
            now = self.clk.monotonic()
            for stream, msg in list(self.last.items()):
                if stream in self.stopped or now < self.due[stream] - 1e-9:
                    continue
                self.due[stream] = now + 1.0 / self.RATES_HZ[stream]
                self.arrivals[stream].append(now)
                self.svc.handle(msg)
            self.svc.tick()
            if until is not None and until():
                return True
        return False


def _name(cn: str) -> Any:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def make_pki(directory: Path, ca_name: str, names: list[str]) -> None:
    """A CA (``<ca_name>.pem``) and one certificate and key per name (``<name>.pem``,
    ``<name>.key``, common name = the name, valid for 127.0.0.1 and localhost), for tls/ links."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    now = datetime.datetime.now(datetime.UTC)
    valid = (now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=1))

    def builder(cn: str, issuer: Any, key: Any) -> Any:
        return (
            x509.CertificateBuilder()
            .subject_name(_name(cn))
            .issuer_name(issuer)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(valid[0])
            .not_valid_after(valid[1])
        )

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        builder(ca_name, _name(ca_name), ca_key)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    (directory / f"{ca_name}.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    san = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for cn in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (
            builder(cn, ca.subject, key)
            .add_extension(x509.SubjectAlternativeName(san), critical=False)
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .sign(ca_key, hashes.SHA256())
        )
        (directory / f"{cn}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        pem = key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
        (directory / f"{cn}.key").write_bytes(pem)


# -- a recorded trial, written by the recorder's own writer ------------------------------------
#: the state lane of :func:`write_trial`: (seconds after its start, active configuration)
TRIAL_LANE: list[tuple[float, list[str]]] = [
    (0.0, ["station", "operating", "approach"]),
    (8.0, ["station", "operating", "docking", "touchdown"]),
    (11.0, ["station", "operating", "docking", "clamping"]),
    (16.0, ["station", "operating", "locked"]),
    (30.0, ["station", "operating", "release", "opening"]),
    (34.0, ["station", "operating", "release", "detaching"]),
    (36.0, ["station", "operating", "approach"]),
]
TRIAL_SPAN_S = 40.0


def trial_leaf_at(dt: float) -> str:
    """The leaf state :func:`write_trial` records ``dt`` seconds after its start."""
    leaf = TRIAL_LANE[0][1][-1]
    for t, active in TRIAL_LANE:
        if t <= dt:
            leaf = active[-1]
    return leaf


def write_trial(path: Path, dock: str = "test", t0: float = 1000.0, trial_id: str = "t-1") -> Path:
    """A 40 s uaav trial as the recorder writes one (its :class:`McapLog`, foxglove channels and
    all): the state lane of :data:`TRIAL_LANE` (state at 2 Hz and on change, a transition event
    at each change), pressure at 100 Hz with the vehicle's weight from touchdown to detaching,
    tactile results at 20 Hz, clamp status at 20 Hz closing during clamping and opening during
    release, a gear result at 5 Hz while the vehicle is over the platform, and a stereo pair at
    2 Hz whose left image names the state (so a replay's image shows the moment). Log times are
    ``t0 + dt`` seconds. Deterministic."""
    import cv2
    import numpy as np
    from cormorant.bus.codec import encode
    from cormorant.config import Settings
    from cormorant.foxglove.view import FoxgloveView
    from cormorant.msgs.stereo import StereoPair, encode_stereo
    from cormorant.msgs.types import (
        ClampStatus,
        Event,
        GearResult,
        PressureSample,
        StateMsg,
        TactileEvent,
        TactileResult,
        ThrusterCmd,
    )
    from cormorant.record.mcap_writer import McapLog
    from cormorant.sim.scenarios import load_scenario
    from cormorant.sim.uaav import camera_calibration

    settings = Settings(dock=dock)
    cal = camera_calibration(load_scenario("uaav-nominal"))  # what the camera's twin publishes
    source = cal.source
    view = FoxgloveView(settings, cal, "uaav", 5.0, source)
    log = McapLog(path, metadata={"trial_id": trial_id, "dock": dock}, view=view, created_s=t0)
    key = f"cormorant/{dock}/"
    log.begin(dock, t0)
    rng = np.random.default_rng(7)
    c = settings.clamp
    prev_leaf = None

    def pub(suffix: str, msg: Any, dt: float) -> None:
        log.write(key + suffix, encode(msg), t0 + dt)

    pub("event", Event(stamp=t0, kind="trial", name="start", trial_id=trial_id), 0.0)
    steps = int(TRIAL_SPAN_S * 100)
    for i in range(steps + 1):
        dt = i / 100.0
        t = t0 + dt
        active = TRIAL_LANE[0][1]
        for start, act in TRIAL_LANE:
            if start <= dt:
                active = act
        leaf = active[-1]
        on = 8.0 <= dt < 34.5
        weight = 9.0 if on else 0.0
        if leaf != prev_leaf:
            if prev_leaf is not None:
                ev = Event(
                    stamp=t,
                    kind="transition",
                    name="step",
                    source=prev_leaf,
                    target=leaf,
                    reason=f"to {leaf}",
                    trial_id=trial_id,
                )
                pub("event", ev, dt)
            pub(
                "state",
                StateMsg(
                    stamp=t, profile="uaav", active=active, leaf=leaf, since=t, trial_id=trial_id
                ),
                dt,
            )
            prev_leaf = leaf
        elif i % 50 == 0:
            pub(
                "state",
                StateMsg(
                    stamp=t, profile="uaav", active=active, leaf=leaf, since=t, trial_id=trial_id
                ),
                dt,
            )
        if i % 100 == 0 and i:
            log.flush()  # a chunk a second, as the recorder's record.chunk_max_s closes them
        noise = rng.normal(0.0, 0.02, 4)
        forces = tuple(float(weight / 4 + n) for n in noise)
        pub("sensor/pressure", PressureSample(stamp=t, forces_n=forces, seq=i), dt)
        if i % 5 == 0:
            events = [TactileEvent(t=t, type="contact")] if i == 800 else []
            tac = TactileResult(
                stamp=t,
                state="stable" if on else "empty",
                total_n=weight,
                baseline_n=9.0 if dt >= 16.0 and on else None,
                threshold=0.1,
                events=events,
            )
            pub("perception/tactile", tac, dt)
            if 11.0 <= dt < 16.0:
                gap = c.gap_open_m - (c.gap_open_m - 0.13) * (dt - 11.0) / 5.0
            elif 16.0 <= dt < 30.0:
                gap = 0.13
            elif 30.0 <= dt < 34.0:
                gap = 0.13 + (c.gap_open_m - 0.13) * (dt - 30.0) / 4.0
            else:
                gap = c.gap_open_m
            load = 20.0 if 16.0 <= dt < 30.0 else 0.0
            pub("actuator/clamp/status", ClampStatus(stamp=t, gap_m=gap, load_n=load), dt)
            pub("actuator/thrusters/cmd", ThrusterCmd(stamp=t), dt)
        if i % 20 == 0 and 6.0 <= dt < 35.0:
            g = GearResult(
                stamp=t,
                detected=True,
                center_m=(0.01, 0.0, 0.45),
                direction=(0.0, 1.0, 0.0),
                spacing_m=0.12,
                points=900,
                center_platform_m=(0.01, 0.0, 0.0),
                yaw_platform_rad=0.05,
                feasible=True,
                phi_m=-0.02,
                in_touchdown_zone=dt >= 8.0,
            )
            pub("perception/gear", g, dt)
        if i % 50 == 0:
            img = np.full((240, 320, 3), (40 + i % 200, 60, 90), np.uint8)
            cv2.putText(img, leaf, (10, 120), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
            pair = StereoPair(stamp=t, left=img, right=img, seq=i)
            log.write(key + "sensor/stereo", encode_stereo(pair), t)
    pub(
        "event",
        Event(
            stamp=t0 + TRIAL_SPAN_S,
            kind="trial",
            name="end",
            trial_id=trial_id,
            values={"outcome": "released"},
        ),
        TRIAL_SPAN_S,
    )
    log.close()
    return path
