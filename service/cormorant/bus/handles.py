"""Undeclaring what a process declared on the bus (subscribers, publishers, queryables,
liveliness tokens, link-event listeners), in one way.

Why one place. Every node ends by undeclaring its handles, and a node may close after its
session did (a supervisor's shutdown, a test's fixture) or twice. A handle that fails to go must
neither stop the others from going nor make the node's own close raise; but the failure is
written to the log, so that a handle that stays declared is seen. :meth:`Bus.undeclare
<cormorant.bus.session.Bus.undeclare>` is the form a node uses (it also drops the handles from
the bus's own list, so that the bus's close does not undeclare them a second time).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Protocol

log = logging.getLogger("cormorant.bus")


class Declared(Protocol):
    """Anything Zenoh declared that ends with ``undeclare()``."""

    def undeclare(self) -> None: ...


def undeclare_all(
    handles: Iterable[Declared | None], owner: str = "", level: int = logging.WARNING
) -> int:
    """Undeclare each of ``handles`` (None skipped); each failure is logged at ``level`` with
    ``owner`` (who held it) and the rest still go. Returns how many failed."""
    failed = 0
    for h in handles:
        if h is None:
            continue
        try:
            h.undeclare()
        except Exception as exc:
            failed += 1
            log.log(level, "%s: %s not undeclared: %s", owner or "bus", type(h).__name__, exc)
    return failed
