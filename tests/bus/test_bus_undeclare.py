"""Undeclaring a node's handles (Bus.undeclare, bus.handles.undeclare_all) on real loopback
sessions: the handles go from the other peer's view, failures are logged and never raised, a
closed session is no error, and the bus's own close does not undeclare them again."""

from __future__ import annotations

import logging

import pytest
import zenoh
from cormorant.bus.handles import undeclare_all
from cormorant.bus.session import Bus, open_session
from cormorant.msgs.types import PressureSample

from tests.conftest import free_port, listen_config, until_routed, wait_for

FAILED = "not undeclared"


def test_undeclared_handles_are_gone_for_the_other_peer(
    bus_pair: tuple[Bus, Bus], caplog: pytest.LogCaptureFixture
) -> None:
    a, b = bus_pair
    alive: dict[str, bool] = {}
    b.watch_alive(lambda driver, up: alive.__setitem__(driver, up))
    sub = a.subscribe("sensor/pressure", PressureSample, lambda m: None)
    q = a.queryable(a.keys.key("probe"), lambda key, payload: b"here")
    tok = a.declare_alive("prober")
    pub = a.session.declare_publisher(a.keys.key("raw"))  # one the bus did not declare
    until_routed(b, "sensor/pressure")
    assert wait_for(lambda: alive.get("prober") is True)
    assert wait_for(lambda: b.query(b.keys.key("probe"), timeout_s=2.0) == [b"here"])

    with caplog.at_level(logging.DEBUG, logger="cormorant.bus"):
        a.undeclare([sub, q, tok, pub, None])
        assert wait_for(lambda: alive.get("prober") is False)
        assert wait_for(lambda: b.query(b.keys.key("probe"), timeout_s=1.0) == [], timeout=20.0)
        probe = b.session.declare_publisher(b.keys.key("sensor/pressure"))
        try:
            assert wait_for(lambda: not probe.matching_status.matching, timeout=20.0)
        finally:
            probe.undeclare()
        a.close()  # the bus forgot them: its close does not undeclare them a second time
    assert not [r for r in caplog.records if FAILED in r.getMessage()]


def test_a_failure_is_logged_and_the_rest_still_go(
    zport: int, caplog: pytest.LogCaptureFixture
) -> None:
    bus = Bus(listen_config(zport), dock="test")
    try:
        first = bus.subscribe_raw(bus.keys.key("a"), lambda k, p: None)
        second = bus.subscribe_raw(bus.keys.key("b"), lambda k, p: None)
        first.undeclare()  # its owner undeclared it already: the next undeclare fails
        with caplog.at_level(logging.WARNING, logger="cormorant.bus"):
            assert undeclare_all([first, second], "prober") == 1
            bus.undeclare([first])  # through the bus: logged, not raised
        failures = [r for r in caplog.records if FAILED in r.getMessage()]
        assert len(failures) == 2 and all(r.levelno == logging.WARNING for r in failures)
        assert "prober: Subscriber" in failures[0].getMessage()
        with pytest.raises(zenoh.ZError):
            second.undeclare()  # undeclare_all did undeclare the second one
    finally:
        bus.close()


def test_undeclaring_after_the_session_closed_raises_nothing(
    zport: int, caplog: pytest.LogCaptureFixture
) -> None:
    """A node that closes after its bus (a supervisor's shutdown order, a test's fixture)."""
    bus = Bus(listen_config(zport), dock="test")
    handles = [
        bus.subscribe_raw(bus.keys.key("a"), lambda k, p: None),
        bus.queryable(bus.keys.key("q"), lambda k, p: None),
        bus.declare_alive("late"),
    ]
    bus.close()
    with caplog.at_level(logging.DEBUG, logger="cormorant.bus"):
        bus.undeclare(handles)  # the bus's close undeclared them: nothing left to do
    assert not [r for r in caplog.records if FAILED in r.getMessage()]

    # a session closed underneath a bus that shares it (not by the bus's close)
    session = open_session(listen_config(free_port()))
    shared = Bus(dock="test", session=session)
    handles = [
        shared.subscribe_raw(shared.keys.key("a"), lambda k, p: None),
        shared.declare_alive("x"),
    ]
    session.close()
    shared.undeclare(handles)  # raises nothing
    shared.close()
