"""Who may look and who may command: bearer tokens, two roles, one control lease.

Roles: a *viewer* may read (REST GETs, the live stream, the 3D scene, log downloads); an
*operator* may also command. Tokens come from :class:`~cormorant.config.DashboardConfig`
(or ``CORMORANT_OPERATOR_TOKEN`` / ``CORMORANT_VIEWER_TOKEN``). With no viewer token set, viewing
is open; with no operator token set, nobody can command (the door never runs control open).

A browser cannot put an ``Authorization`` header on a page navigation, a WebSocket or an
``<iframe>``, so ``POST /api/login`` also hands out an HttpOnly, SameSite=Strict cookie holding a
random session id (never the token; see :class:`Sessions`). The cookie is accepted for *viewing*
only: control endpoints need the header, which a cross-site page cannot send, so the cookie opens
no CSRF hole. Tokens are compared in constant time and never logged.
"""

from __future__ import annotations

import hmac
import secrets
import threading
from dataclasses import dataclass
from typing import Literal

from cormorant.clock import Clock
from cormorant.config import DashboardConfig

Role = Literal["viewer", "operator"]
COOKIE = "cormorant_token"


class AuthError(Exception):
    """Not allowed; ``status`` is 401 (who are you?) or 403 (not with that role, or
    ``control_disabled``: with no operator token configured, not with any role)."""

    def __init__(self, status: int, reason: str, control_disabled: bool = False) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason
        self.control_disabled = control_disabled


@dataclass(frozen=True)
class Principal:
    role: Role
    name: str


def _same(a: str, b: str) -> bool:
    return hmac.compare_digest(a.encode(), b.encode())


class Tokens:
    """Checks bearer tokens against the configured ones."""

    def __init__(self, cfg: DashboardConfig) -> None:
        self._operator = cfg.operator_token.get_secret_value() if cfg.operator_token else None
        self._viewer = cfg.viewer_token.get_secret_value() if cfg.viewer_token else None

    @property
    def control_enabled(self) -> bool:
        return bool(self._operator)

    @property
    def viewing_open(self) -> bool:
        return not self._viewer

    def role_of(self, token: str | None) -> Role | None:
        """The role a token grants, or None for a missing or unknown token."""
        if not token:
            return None
        if self._operator and _same(token, self._operator):
            return "operator"
        if self._viewer and _same(token, self._viewer):
            return "viewer"
        return None


class Sessions:
    """Viewing sessions of browsers that signed in: random id -> role, for ``max_age_s`` on the
    monotonic clock (a wall clock step neither ends them nor stretches them)."""

    def __init__(self, clock: Clock, max_age_s: float = 12 * 3600.0) -> None:
        self._clock = clock
        self.max_age_s = max_age_s
        self._lock = threading.Lock()
        self._by_id: dict[str, tuple[Role, float]] = {}

    def open(self, role: Role) -> str:
        sid = secrets.token_urlsafe(24)
        with self._lock:
            now = self._clock.monotonic()
            self._by_id = {k: v for k, v in self._by_id.items() if v[1] > now}
            self._by_id[sid] = (role, now + self.max_age_s)
        return sid

    def role_of(self, sid: str | None) -> Role | None:
        if not sid:
            return None
        with self._lock:
            got = self._by_id.get(sid)
            if got is None or got[1] <= self._clock.monotonic():
                return None
            return got[0]

    def close(self, sid: str | None) -> None:
        with self._lock:
            self._by_id.pop(sid or "", None)


def bearer(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, or None."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        return None
    return value.strip()


def authorize(
    tokens: Tokens,
    header_token: str | None,
    cookie_role: Role | None,
    need: Role,
    name: str = "operator",
) -> Principal:
    """Decide a request: the principal, or :class:`AuthError` with 401/403 and the reason."""
    if need == "operator":
        if not tokens.control_enabled:
            raise AuthError(
                403, "control is disabled: no operator token is configured", control_disabled=True
            )
        role = tokens.role_of(header_token)
        if role is None:
            if header_token is None:
                raise AuthError(401, "control needs 'Authorization: Bearer <operator token>'")
            raise AuthError(401, "unknown token")
        if role != "operator":
            raise AuthError(403, "this needs the operator role; the token is a viewer's")
        return Principal("operator", name)
    role = tokens.role_of(header_token) if header_token else cookie_role
    if role is not None:
        return Principal(role, name if role == "operator" else "viewer")
    if tokens.viewing_open:
        return Principal("viewer", "viewer")
    if header_token is None:
        raise AuthError(401, "viewing needs a viewer or operator token (or sign in)")
    raise AuthError(401, "unknown token")


class Lease:
    """One operator holds control at a time; the lease lapses ``lease_s`` after its last use,
    measured on the monotonic clock (a wall clock step neither ends nor stretches it).

    E-stop is not gated by the lease (any operator may stop the station); every other command
    takes the lease when it is free and renews it when it is the holder's.
    """

    def __init__(self, clock: Clock, lease_s: float) -> None:
        self._clock = clock
        self._lease_s = lease_s
        self._lock = threading.Lock()
        self._holder: str | None = None
        self._until = 0.0

    def holder(self) -> tuple[str | None, float | None]:
        """(who holds it, until when in monotonic seconds of the clock), or (None, None)."""
        with self._lock:
            if self._holder is not None and self._clock.monotonic() >= self._until:
                self._holder = None
            return self._holder, (self._until if self._holder else None)

    def acquire(self, name: str, force: bool = False) -> tuple[bool, str]:
        """Take or renew the lease for ``name``; (False, reason) when another holds it."""
        with self._lock:
            now = self._clock.monotonic()
            if self._holder is not None and now >= self._until:
                self._holder = None
            if self._holder not in (None, name) and not force:
                left = self._until - now
                return False, f"control lease held by {self._holder} for {left:.0f} s more"
            self._holder = name
            self._until = now + self._lease_s
            return True, ""

    def release(self, name: str) -> bool:
        with self._lock:
            if self._holder == name:
                self._holder = None
                return True
            return False
