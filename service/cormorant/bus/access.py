"""Who may command the station: Zenoh's TLS and access control, from :class:`BusConfig`.

Identity is the common name (CN) of a process's certificate, signed by the station's CA: on a
``tls/`` link with mutual TLS both ends learn the other's CN, so a peer knows who sent what it
receives. (Zenoh's user/password authentication tells only the end that accepted a link who
opened it; in a peer mesh either end may open, so it cannot name the service reliably.)

:func:`access_control` builds Zenoh's ``access_control`` section: ``put``/``delete`` on the
command keys (:data:`~cormorant.bus.keys.COMMAND_KEYS`, any dock) are denied at this process's
ingress to every link, and allowed again to the links whose CN is in ``bus.command_publishers``.
Everything else stays allowed. Zenoh matches a rule when the rule's key expression *includes* the
sample's, so a put on a wildcard such as ``cormorant/dock1/actuator/**`` slips past it;
:class:`~cormorant.bus.session.Bus` therefore rejects (counts and logs) every sample whose key
holds a wildcard, which the bus contract never publishes.

Zenoh logs each dropped message only at trace level, and counts none that a Python process can
read; :class:`LinkAudit` logs, when a link opens, who is on it and whether its commands will be
dropped, and ``RUST_LOG=zenoh::net::routing::interceptor::access_control=trace`` makes Zenoh print
every decision (:func:`~cormorant.bus.session.open_session` passes ``RUST_LOG`` to Zenoh).
"""

from __future__ import annotations

import logging
from collections import deque
from typing import Any

from cormorant.bus.handles import undeclare_all
from cormorant.bus.keys import COMMAND_KEYS, every_dock
from cormorant.config import BusConfig

log = logging.getLogger("cormorant.bus")
DENY_RULE = "command-keys-denied"
ALLOW_RULE = "command-keys-allowed"


def tls(cfg: BusConfig) -> dict[str, Any] | None:
    """Zenoh's ``transport/link/tls`` section, or None without a certificate."""
    if cfg.tls_certificate is None:
        if cfg.tls_private_key is not None or cfg.tls_root_ca is not None:
            raise ValueError("bus.tls_root_ca and tls_private_key need bus.tls_certificate")
        return None
    if cfg.tls_private_key is None or cfg.tls_root_ca is None:
        raise ValueError("bus.tls_certificate needs bus.tls_private_key and bus.tls_root_ca")
    cert, key = str(cfg.tls_certificate), str(cfg.tls_private_key)
    return {
        "root_ca_certificate": str(cfg.tls_root_ca),
        "listen_certificate": cert,
        "listen_private_key": key,
        "connect_certificate": cert,
        "connect_private_key": key,
        "enable_mtls": cfg.tls_mutual,
        "verify_name_on_connect": cfg.tls_verify_name,
    }


def access_control(cfg: BusConfig) -> dict[str, Any] | None:
    """Zenoh's ``access_control`` section, or None when ``command_publishers`` is None."""
    if cfg.command_publishers is None:
        return None
    if cfg.command_publishers and cfg.tls_certificate is None:
        raise ValueError("bus.command_publishers names certificates: it needs bus.tls_certificate")
    keys = [every_dock(k) for k in COMMAND_KEYS]
    rule = {"flows": ["ingress"], "messages": ["put", "delete"], "key_exprs": keys}
    subjects: list[dict[str, Any]] = [{"id": "every-link"}]
    policies: list[dict[str, Any]] = [{"rules": [DENY_RULE], "subjects": ["every-link"]}]
    if cfg.command_publishers:
        subjects.append({"id": "command-publishers", "cert_common_names": cfg.command_publishers})
        policies.append({"rules": [ALLOW_RULE], "subjects": ["command-publishers"]})
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [
            {"id": DENY_RULE, "permission": "deny", **rule},
            {"id": ALLOW_RULE, "permission": "allow", **rule},
        ],
        "subjects": subjects,
        "policies": policies,
    }


class LinkAudit:
    """Logs every link that opens to this session: the remote's id, its certificate's CN, and
    whether its commands pass the access control."""

    def __init__(self, session: Any, cfg: BusConfig) -> None:
        self.allowed = set(cfg.command_publishers or ())
        #: the latest links: (remote id, certificate CN or None, may command)
        self.seen: deque[tuple[str, str | None, bool]] = deque(maxlen=256)
        try:
            self._listener = session.info.declare_link_events_listener(self._on_event)
        except Exception as exc:  # an older zenoh-python without link events: say so once
            log.warning("links to this process are not audited: %s", exc)
            self._listener = None

    def _on_event(self, event: Any) -> None:
        import zenoh

        if event.kind != zenoh.SampleKind.PUT:
            return
        link = event.link
        cn = link.auth_identifier or None
        may = cn is not None and cn in self.allowed
        self.seen.append((str(link.zid), cn, may))
        who = f"certificate {cn!r}" if cn else "no certificate"
        if may:
            log.info("link from %s (%s, %s): may command actuators", link.zid, who, link.dst)
        else:
            log.warning(
                "link from %s (%s, %s): its actuator commands (%s) are dropped",
                link.zid,
                who,
                link.dst,
                ", ".join(COMMAND_KEYS),
            )

    def close(self) -> None:
        listener, self._listener = self._listener, None
        undeclare_all([listener], "link audit")
