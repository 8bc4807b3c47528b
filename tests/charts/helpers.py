"""The messages the chart tests feed a service, written once: a gear result, a tactile result,
a clamp status, an operator command, and the landing that ends locked."""

from __future__ import annotations

from collections.abc import Sequence

from cormorant.charts.outputs import ListOutputs
from cormorant.charts.service import ChartService
from cormorant.msgs.types import (
    ClampStatus,
    Event,
    GearResult,
    OperatorCommand,
    TactileEvent,
    TactileResult,
)

from tests.conftest import Feed


def gear(
    in_zone: bool = True, feasible: bool | None = True, detected: bool = True, **kw: object
) -> GearResult:
    """A gear result; a detected gear's jaws' sweep was seen with nothing in it (``kw`` may say
    otherwise: ``obstructions``, ``sweep_checked``)."""
    kw.setdefault("sweep_checked", detected)
    return GearResult(
        stamp=0.0,
        detected=detected,
        in_touchdown_zone=in_zone,
        feasible=feasible,
        spacing_m=0.2,
        phi_m=-0.01 if feasible else 0.02,
        **kw,  # type: ignore[arg-type]
    )


def tactile(*events: str, state: str = "stable", total: float = 9.0) -> TactileResult:
    return TactileResult(
        stamp=0.0,
        state=state,  # type: ignore[arg-type]
        total_n=total,
        baseline_n=9.0,
        events=[TactileEvent(t=0.0, type=e) for e in events],  # type: ignore[arg-type]
    )


def clamp(gap: float, moving: bool = False, load: float = 0.0, **kw: object) -> ClampStatus:
    return ClampStatus(stamp=0.0, gap_m=gap, moving=moving, load_n=load, **kw)  # type: ignore[arg-type]


def op(command: str, **kw: object) -> OperatorCommand:
    return OperatorCommand(stamp=0.0, command=command, **kw)  # type: ignore[arg-type]


def named(out: ListOutputs, name: str, **values: object) -> list[Event]:
    """The events called ``name`` whose values include ``values``."""
    return [
        e
        for e in out.events
        if e.name == name and all(e.values.get(k) == v for k, v in values.items())
    ]


def land(svc: ChartService, feed: Feed) -> None:
    """A gear in the zone, then its contact: the clamp is closing."""
    feed.send(gear())
    assert svc.leaf == "touchdown"
    feed.run(0.1)
    feed.send(tactile("contact", state="contact"))
    assert svc.leaf == "clamping"


def land_and_lock(
    svc: ChartService, feed: Feed, gaps_m: Sequence[float] = (0.33, 0.28, 0.24)
) -> None:
    """:func:`land`, the jaws closing through ``gaps_m`` (moving while wider than 0.24 m), half
    a second apart, then closed on the gear under load: locked."""
    land(svc, feed)
    for g in gaps_m:
        feed.run(0.5)
        feed.send(clamp(g, moving=g > 0.24))
    feed.run(0.5)
    feed.send(clamp(0.215, load=22.0))
    assert svc.leaf == "locked"
