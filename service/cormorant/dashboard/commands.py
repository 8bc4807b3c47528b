"""Operator commands go through the statechart, never around it.

The door sends an :class:`~cormorant.msgs.types.OperatorCommand` as the payload of a Zenoh query on
``cormorant/{dock}/service/command``; the service's queryable answers with a
:class:`~cormorant.msgs.types.CommandReply`. The door never publishes a clamp command itself.
"""

from __future__ import annotations

import logging
import uuid
from dataclasses import dataclass

import zenoh

from cormorant.bus.codec import CodecError, decode, encode
from cormorant.bus.session import Bus
from cormorant.clock import Clock
from cormorant.msgs.types import CommandReply, OperatorCommand

log = logging.getLogger("cormorant.dashboard")


@dataclass
class Outcome:
    """What became of a command: ``status`` is the HTTP answer (200, 409 or 503)."""

    status: int
    reason: str
    reply: CommandReply | None = None


def send_command(
    bus: Bus,
    clock: Clock,
    command: str,
    operator: str,
    timeout_s: float,
    target_gap_m: float | None = None,
) -> Outcome:
    """Ask the statechart service; blocks up to ``timeout_s`` (call it from a worker thread)."""
    req_id = uuid.uuid4().hex[:12]
    msg = OperatorCommand(
        stamp=clock.now(),
        command=command,
        target_gap_m=target_gap_m,
        operator=operator,
        request_id=req_id,
    )
    try:
        replies = bus.ask(
            bus.keys.service_command,
            encode(msg),
            timeout_s,
            json_payload=True,
            every_queryable=True,
        )
        errors: list[str] = []
        for reply in replies:
            if reply.payload is None:
                errors.append(reply.error or "error reply")
                continue
            try:
                rep = decode(reply.payload, CommandReply)
            except CodecError as exc:
                errors.append(str(exc))
                continue
            log.info(
                "command %s by %s: %s %s",
                command,
                operator,
                "accepted" if rep.accepted else "refused",
                rep.reason,
            )
            if rep.accepted:
                return Outcome(200, rep.reason, rep)
            return Outcome(409, rep.reason or f"{command} is not allowed in {rep.state}", rep)
    except zenoh.ZError as exc:
        return Outcome(503, f"the bus cannot carry the command: {str(exc).splitlines()[0]}")
    if errors:
        return Outcome(503, f"the statechart service answered with an error: {errors[0]}")
    return Outcome(
        503, f"no statechart service answered on {bus.keys.service_command} in {timeout_s:g} s"
    )
