"""The Zenoh session of a Cormorant process, and typed publish/subscribe over it.

:func:`zenoh_config` turns :class:`~cormorant.config.BusConfig` into a Zenoh config: peer mode on
explicit endpoints by default, multicast scouting off, a short link lease so that a peer that
vanishes is noticed within about a second. :class:`Bus` wraps one session for one dock.
"""

from __future__ import annotations

import json
import logging
import os
import re
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

import zenoh

from cormorant.bus import access
from cormorant.bus.codec import CodecError, Rejections, decode, encode
from cormorant.bus.handles import Declared, undeclare_all
from cormorant.bus.keys import Keys
from cormorant.config import BusConfig
from cormorant.msgs.stereo import (
    Encoding,
    StereoDecodeError,
    StereoPair,
    decode_stereo,
    encode_stereo,
    stereo_parts,
)
from cormorant.msgs.types import Message

M = TypeVar("M", bound=Message)
log = logging.getLogger("cormorant.bus")


#: decisions and commands must not be lost when the link is saturated by images: their
#: publishers block rather than drop. Every key keeps one priority on purpose: Zenoh delivers
#: samples of one priority from one publisher's session in publication order. Each subscriber's
#: callback runs in a thread of its own, though, so only a consumer that subscribes once to the
#: whole key space sees that order across keys (the recorder does: it splits trials at the trial
#: events, and a sample must not overtake the event after it).
_DECISION_KEYS = (
    "state",
    "event",
    "operator/cmd",
    "actuator/clamp/cmd",
    "actuator/thrusters/cmd",
    "sensor/nav/reset",
    "sim/world/command",
    "sim/world/fault",
    "nodes",
)


def publisher_qos(suffix: str) -> dict[str, Any]:
    """Zenoh publisher options for a key suffix: decisions block, streams drop when congested."""
    if suffix in _DECISION_KEYS:
        return {"congestion_control": zenoh.CongestionControl.BLOCK}
    return {"congestion_control": zenoh.CongestionControl.DROP}


class BusError(RuntimeError):
    """The bus cannot be opened or used; the message says why in one line."""


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(cfg.multicast_scouting))
    conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    lease_ms = max(200, int(cfg.liveliness_timeout_s * 1000 * 0.8))
    conf.insert_json5("transport/link/tx/lease", str(lease_ms))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(cfg.shared_memory))
    if cfg.mode == "client":
        conf.insert_json5("connect/timeout_ms", "3000")
    tls = access.tls(cfg)
    if tls is not None:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    acl = access.access_control(cfg)
    if acl is not None:
        conf.insert_json5("access_control", json.dumps(acl))
    return conf


def zenoh_log_from_env() -> None:
    """With ``RUST_LOG`` set, Zenoh's own log goes to stdout at that filter (for example
    ``zenoh::net::routing::interceptor::access_control=trace``: every access decision)."""
    if os.environ.get("RUST_LOG"):
        zenoh.try_init_log_from_env()


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a Zenoh session or raise :class:`BusError` with a one-line reason."""
    zenoh_log_from_env()
    try:
        return zenoh.open(zenoh_config(cfg))
    except Exception as exc:  # zenoh raises ZError with a multi-line text
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        first = re.sub(r"\s+at \S+\.rs:\d+\.?", "", first).strip()  # Zenoh's source location
        where = ", ".join(cfg.connect or cfg.listen) or "(no endpoint)"
        raise BusError(f"cannot open the Zenoh session ({cfg.mode} at {where}): {first}") from exc


@dataclass(frozen=True)
class QueryReply:
    """One reply to a query: its payload, or the error the queryable answered with."""

    payload: bytes | None = None
    error: str | None = None


@dataclass(frozen=True)
class BusLinks:
    """A session's id and the ids of the peers and routers it is linked to (Zenoh ZIDs)."""

    zid: str
    peers: list[str]
    routers: list[str]


class Bus:
    """One dock's view of the bus: typed, validated publish and subscribe, liveliness tokens.

    ``publish`` and ``subscribe`` take key *suffixes* (``"sensor/pressure"``) of this dock;
    ``subscribe_key`` takes any key expression.
    """

    def __init__(
        self,
        cfg: BusConfig | None = None,
        dock: str = "dock1",
        session: zenoh.Session | None = None,
    ) -> None:
        self.cfg = cfg or BusConfig()
        self.keys = Keys(dock)
        self._own_session = session is None
        self.session = session if session is not None else open_session(self.cfg)
        self.rejections = Rejections()
        #: the node this process runs, once it reports on the bus (bus.report.BusReporter)
        self.node_name: str | None = None
        self.audit = (
            access.LinkAudit(self.session, self.cfg)
            if self.cfg.command_publishers is not None
            else None
        )
        self._publishers: dict[str, Any] = {}
        self._handles: list[Any] = []
        self._subscribed: list[str] = []  # key expressions subscribed to or answered (bus.report)
        self._lock = threading.Lock()
        self._closed = False
        self._shm: Any = None

    # -- publishing -------------------------------------------------------------------------
    def _publisher(self, key: str, encoding: zenoh.Encoding) -> Any:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                qos = (
                    publisher_qos(self.keys.suffix(key))
                    if key.startswith(self.keys.prefix + "/")
                    else {}
                )
                pub = self.session.declare_publisher(key, encoding=encoding, **qos)
                self._publishers[key] = pub
            return pub

    def publish(self, suffix: str, msg: Message) -> None:
        """Publish a JSON message on this dock's ``suffix``."""
        key = self.keys.key(suffix)
        self._publisher(key, zenoh.Encoding.APPLICATION_JSON).put(encode(msg))

    def publish_bytes(
        self,
        suffix: str,
        payload: bytes,
        encoding: zenoh.Encoding = zenoh.Encoding.APPLICATION_OCTET_STREAM,
    ) -> None:
        key = self.keys.key(suffix)
        self._publisher(key, encoding).put(payload)

    def publish_raw(
        self,
        key: str,
        payload: bytes,
        encoding: zenoh.Encoding = zenoh.Encoding.APPLICATION_OCTET_STREAM,
    ) -> None:
        """Publish ``payload`` on a whole key expression, which may belong to another dock (a
        replay played back under a chosen dock name); the publisher is declared once per key."""
        self._publisher(key, encoding).put(payload)

    def links(self) -> BusLinks:
        """Who this session has met: its own id, and the peers and routers it is linked to."""
        info = self.session.info
        return BusLinks(
            zid=str(self.session.zid()),
            peers=[str(z) for z in info.peers_zid()],
            routers=[str(z) for z in info.routers_zid()],
        )

    def publish_stereo(self, pair: StereoPair, encoding: Encoding = "bgr8") -> None:
        """One pair on ``sensor/stereo``; raw pairs go through shared memory (see below)."""
        from cormorant.bus.keys import STEREO

        if encoding in ("bgr8", "mono8") and self.cfg.shared_memory:
            key = self.keys.key(STEREO)
            buf = self._shm_pair(pair, encoding)
            if buf is not None:
                self._publisher(key, zenoh.Encoding.APPLICATION_OCTET_STREAM).put(buf)
                return
        self.publish_bytes(STEREO, encode_stereo(pair, encoding))

    def _shm_pair(self, pair: StereoPair, encoding: Encoding) -> Any:
        """The encoded pair written straight into a shared-memory buffer, or None (no room).

        A subscriber in another process of this machine then maps the buffer instead of
        receiving 1.8 MB over the loopback socket; one on another machine gets the bytes as
        usual (Zenoh copies them out). The pixels are copied once, into the buffer."""
        import zenoh.shm as zshm

        with self._lock:
            if self._shm is None:
                self._shm = zshm.ShmProvider.default_backend(self.cfg.shared_memory_bytes)
            provider = self._shm
        header, left, right = stereo_parts(pair, encoding)
        size = len(header) + len(left) + len(right)
        try:  # wait for a buffer the subscribers have let go, rather than fail
            buf = provider.alloc(size, policy=zshm.BlockOn(zshm.GarbageCollect()))
        except Exception as exc:  # a pool too small for one pair: plain bytes instead
            log.warning("stereo pair not sent through shared memory: %s", exc)
            return None
        a, b = len(header), len(header) + len(left)
        buf[0:a] = header
        buf[a:b] = bytes(left)  # a shared-memory buffer takes bytes only, not a view
        buf[b:size] = bytes(right)
        return buf

    # -- subscribing ------------------------------------------------------------------------
    def subscribe(self, suffix: str, msg_type: type[M], callback: Callable[[M], None]) -> Any:
        """Call ``callback`` with every valid message on ``suffix``; reject and count the rest."""
        return self.subscribe_key(self.keys.key(suffix), msg_type, callback)

    def subscribe_key(self, key_expr: str, msg_type: type[M], callback: Callable[[M], None]) -> Any:
        def handler(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if "*" in key:  # a put on a wildcard reaches past the access control (bus.access)
                self.rejections.reject(key, "a sample on a wildcard key expression")
                return
            payload = sample.payload.to_bytes()
            if len(payload) > self.cfg.max_message_bytes:  # never parsed: bus.max_message_bytes
                self.rejections.reject(
                    key,
                    f"{len(payload)} bytes, over bus.max_message_bytes"
                    f" ({self.cfg.max_message_bytes})",
                )
                return
            try:
                msg = decode(payload, msg_type)
            except CodecError as exc:
                self.rejections.reject(key, str(exc))
                return
            except Exception as exc:  # a payload no codec foresaw is still only a rejection
                self.rejections.reject(key, f"undecodable: {type(exc).__name__}: {exc}"[:300])
                return
            self._call(callback, msg, key)

        return self._declare(key_expr, handler)

    def subscribe_stereo(self, callback: Callable[[StereoPair], None]) -> Any:
        from cormorant.bus.keys import STEREO

        key_expr = self.keys.key(STEREO)

        def handler(sample: zenoh.Sample) -> None:
            try:
                pair = decode_stereo(sample.payload.to_bytes())
            except StereoDecodeError as exc:
                self.rejections.reject(key_expr, str(exc))
                return
            except Exception as exc:  # a payload no codec foresaw is still only a rejection
                self.rejections.reject(key_expr, f"undecodable: {type(exc).__name__}: {exc}"[:300])
                return
            self._call(callback, pair, key_expr)

        return self._declare(key_expr, handler)

    def subscribe_raw(
        self,
        key_expr: str,
        callback: Callable[[str, bytes], None],
        admit: Callable[[str], bool] | None = None,
    ) -> Any:
        """Every sample under ``key_expr`` as (key, payload bytes), unvalidated.

        ``admit(key)``, when given, is asked first, and a sample it turns down is passed over
        before its payload is copied out of Zenoh's buffer: a recorder that keeps 5 of the 30
        stereo pairs (1.8 MB each) a second copies those 5 only."""

        def handler(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            if admit is not None:
                try:
                    if not admit(key):
                        return
                except Exception:  # a subscriber's bug must not kill Zenoh's callback thread
                    log.exception("subscriber admit on %s failed", key_expr)
                    return
            self._call(callback, (key, sample.payload.to_bytes()), key_expr, star=True)

        return self._declare(key_expr, handler)

    def subscribe_payload(self, key_expr: str, callback: Callable[[Any], None]) -> Any:
        """Every sample's payload under ``key_expr`` as Zenoh holds it (``ZBytes``, not copied),
        unvalidated: for a receiver that reads only some of what arrives (the dashboard's
        images) and counts what it rejects then, in :attr:`rejections`."""

        def handler(sample: zenoh.Sample) -> None:
            self._call(callback, sample.payload, key_expr)

        return self._declare(key_expr, handler)

    def _declare(self, key_expr: str, handler: Callable[[zenoh.Sample], None]) -> Any:
        sub = self.session.declare_subscriber(key_expr, handler)
        with self._lock:
            self._handles.append(sub)
            self._subscribed.append(key_expr)
        return sub

    def subscriptions(self) -> list[str]:
        """The key expressions this bus subscribes to or answers queries on, each once."""
        with self._lock:
            return list(dict.fromkeys(self._subscribed))

    @staticmethod
    def _call(callback: Callable[..., None], arg: Any, key: str, star: bool = False) -> None:
        try:
            callback(*arg) if star else callback(arg)
        except Exception:  # a subscriber's bug must not kill Zenoh's callback thread silently
            log.exception("subscriber callback on %s failed", key)

    # -- queries ------------------------------------------------------------------------------
    def queryable(self, key_expr: str, answer: Callable[[str, bytes], bytes | None]) -> Any:
        """Answer queries on ``key_expr``: ``answer(key, payload)`` returns the reply's bytes,
        or None for no reply. A failing ``answer`` is logged, and the query gets no reply."""

        def handler(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            key = str(query.key_expr)
            if "*" in key:  # a query over a wildcard names no one thing to answer for
                self.rejections.reject(key, "a query on a wildcard key expression")
                return
            if len(payload) > self.cfg.max_message_bytes:
                self.rejections.reject(key, f"a query of {len(payload)} bytes, too long")
                return
            try:
                reply = answer(key, payload)
            except Exception:
                log.exception("queryable %s failed", key_expr)
                return
            if reply is not None:
                try:
                    query.reply(key, reply)
                except Exception as exc:  # the querier gone, or a key it may not be answered on
                    log.debug("reply on %s not sent: %s", key, exc)

        q = self.session.declare_queryable(key_expr, handler)
        with self._lock:
            self._handles.append(q)
            self._subscribed.append(key_expr)
        return q

    def query(self, key_expr: str, payload: bytes = b"", timeout_s: float = 3.0) -> list[bytes]:
        """The payloads of every reply to one query (empty: nobody answered in time)."""
        return [r.payload for r in self.ask(key_expr, payload, timeout_s) if r.payload is not None]

    def ask(
        self,
        key_expr: str,
        payload: bytes = b"",
        timeout_s: float = 3.0,
        json_payload: bool = False,
        every_queryable: bool = False,
    ) -> list[QueryReply]:
        """Every reply to one query, the error replies included (a command's sender reports
        them). ``every_queryable`` asks all that match, not only the nearest complete one."""
        kwargs: dict[str, Any] = {"payload": payload, "timeout": timeout_s}
        if json_payload:
            kwargs["encoding"] = zenoh.Encoding.APPLICATION_JSON
        if every_queryable:
            kwargs["target"] = zenoh.QueryTarget.ALL
        out: list[QueryReply] = []
        for r in self.session.get(key_expr, **kwargs):
            if r.ok is not None:
                out.append(QueryReply(payload=r.ok.payload.to_bytes()))
            else:
                out.append(QueryReply(error=r.err.payload.to_string() if r.err else "error reply"))
        return out

    @property
    def closed(self) -> bool:
        """True once the session is closed (by :meth:`close` or by Zenoh)."""
        return bool(self.session.is_closed())

    # -- liveliness ---------------------------------------------------------------------------
    def declare_alive(self, driver: str) -> Any:
        """Hold the liveliness token ``cormorant/{dock}/alive/{driver}`` while the process lives."""
        tok = self.session.liveliness().declare_token(self.keys.alive(driver))
        with self._lock:
            self._handles.append(tok)
        return tok

    def watch_alive(self, callback: Callable[[str, bool], None]) -> Any:
        """Call ``callback(driver, alive)`` when a driver token appears or disappears."""
        prefix = self.keys.alive("")

        def handler(sample: zenoh.Sample) -> None:
            driver = str(sample.key_expr)[len(prefix) :]
            self._call(callback, (driver, sample.kind == zenoh.SampleKind.PUT), prefix, star=True)

        sub = self.session.liveliness().declare_subscriber(
            self.keys.alive("*"), handler, history=True
        )
        with self._lock:
            self._handles.append(sub)
        return sub

    # -- lifetime -----------------------------------------------------------------------------
    def undeclare(self, handles: Iterable[Declared | None]) -> None:
        """Undeclare ``handles`` (subscribers, queryables, publishers, liveliness tokens this bus
        declared; None skipped) and forget them: each failure is logged, none raised
        (:func:`~cormorant.bus.handles.undeclare_all`). Once the bus is closed there is nothing
        left to do: its close undeclared every handle it held."""
        todo = [h for h in handles if h is not None]
        gone = {id(h) for h in todo}
        with self._lock:
            if self._closed:
                return
            self._handles = [h for h in self._handles if id(h) not in gone]
        undeclare_all(todo, self.node_name or "bus")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with self._lock:
            handles, self._handles = self._handles, []
            pubs, self._publishers = list(self._publishers.values()), {}
        # what the owners left; a handle an owner undeclared without :meth:`undeclare` fails
        # here again, harmlessly: written at debug only
        undeclare_all(handles + pubs, self.node_name or "bus", logging.DEBUG)
        if self.audit is not None:
            self.audit.close()
        if self._own_session:
            try:
                self.session.close()
            except Exception:
                pass

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
