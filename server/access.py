"""Who may do what, on both ports: one access model for the REST API and the 3D viewer.

Two roles. The *presenter* holds the token; everyone else who may connect is *audience*. On a
loopback address with no token, the single local user is the presenter. An exposed server
(any other address) is never open: it needs a token (``swarmlab serve`` generates one).

Who may join as audience (``audience``): ``anyone``; ``code``, the holders of the join code;
``nobody``. The audience watches the live scene and reads what is published (the run list, a
run, its metrics, the live status); it never changes the live simulation or writes to the store,
nor reads the API's documentation (``/docs``, ``/redoc``, ``/openapi.json``): that is the
presenter's, open only when the server is (loopback, no token).

Credentials travel as ``Authorization: Bearer <token>``, as the cookies :data:`TOKEN_COOKIE`
and :data:`JOIN_COOKIE`, or once in a URL (``?token=...``, ``?join=...``), which each port
trades for a cookie. Cookies belong to a host, not a port, so one login serves both ports.

Request hygiene, the same on both ports: the ``Host`` header must name this server (loopback
names, an IP address, the bound host or ``allowed_hosts``: a hostname an attacker controls,
as in DNS rebinding, is refused), and a browser's ``Origin`` must be the server's own.
"""

from __future__ import annotations

import http.cookies
import ipaddress
import secrets
import socket
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal
from urllib.parse import urlencode, urlsplit

if TYPE_CHECKING:
    from server.settings import Settings

Role = Literal["presenter", "audience"]
AudienceMode = Literal["anyone", "code", "nobody"]

TOKEN_COOKIE = "swarmlab_token"
JOIN_COOKIE = "swarmlab_join"
LOOPBACK_NAMES = frozenset(("localhost", "127.0.0.1", "::1"))
AUDIENCE_REFUSED = "the audience may only read published runs: this needs the token"
JOIN_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"
"""Join-code letters: no 0/O or 1/I, so a code read off a projector is typed right."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a bind address or host name) is on the loopback range."""
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def new_token() -> str:
    """A fresh presenter token (32 URL-safe characters)."""
    return secrets.token_urlsafe(24)


def new_join_code(length: int = 6) -> str:
    """A fresh join code, short enough to type from a projector."""
    return "".join(secrets.choice(JOIN_ALPHABET) for _ in range(length))


def host_name(host_header: str) -> str:
    """The host part of a ``Host`` header or URL netloc (no port, no brackets), lower case."""
    return (urlsplit(f"//{host_header}").hostname or "").lower()


@dataclass(frozen=True)
class Credentials:
    """What a request presents: a token and/or a join code (either may be missing)."""

    token: str | None = None
    join: str | None = None

    @classmethod
    def from_request(cls, headers: Mapping[str, str], query: Mapping[str, str]) -> Credentials:
        """Read the bearer header, the cookies and the ``token``/``join`` query parameters.

        ``headers`` must map lower-case names to values.
        """
        cookies = http.cookies.SimpleCookie()
        try:
            cookies.load(headers.get("cookie", ""))
        except http.cookies.CookieError:
            cookies.clear()
        auth = headers.get("authorization", "")
        bearer = auth[7:].strip() if auth[:7].lower() == "bearer " else None

        def cookie(name: str) -> str | None:
            morsel = cookies.get(name)
            return morsel.value if morsel is not None else None

        return cls(
            token=query.get("token") or bearer or cookie(TOKEN_COOKIE),
            join=query.get("join") or cookie(JOIN_COOKIE),
        )


@dataclass(frozen=True)
class Decision:
    """The outcome of a check: a role, or a refusal with its HTTP status and reason."""

    role: Role | None
    status: int = 200
    reason: str = ""

    @property
    def allowed(self) -> bool:
        """Whether the request may go on (as ``role``)."""
        return self.role is not None


def _same(given: str | None, expected: str) -> bool:
    return given is not None and secrets.compare_digest(given.encode(), expected.encode())


@dataclass(frozen=True)
class AccessPolicy:
    """The access model in force; :meth:`decide` is the one check both ports use.

    Args:
        token: the presenter's token (None: open, loopback only).
        audience: who may watch without the token.
        join_code: the code of ``audience="code"``.
        hosts: host names this server answers to besides IP addresses and loopback names.
    """

    token: str | None
    audience: AudienceMode = "anyone"
    join_code: str | None = None
    hosts: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        if self.audience == "code" and not self.join_code:
            raise ValueError("audience 'code' needs a join code")

    @classmethod
    def open_local(cls) -> AccessPolicy:
        """The loopback default: no token, the local user is the presenter."""
        return cls(token=None)

    @classmethod
    def from_settings(cls, settings: Settings) -> AccessPolicy:
        """The policy of ``settings``; ValueError for an exposed host without a token."""
        exposed = not is_loopback(settings.host)
        token = settings.api_token.get_secret_value() if settings.api_token else None
        if exposed and token is None:
            raise ValueError(
                f"host {settings.host}: an exposed server needs a token "
                "(SWARMLAB_API_TOKEN or --token; swarmlab serve generates one)"
            )
        audience = settings.audience or ("code" if exposed else "anyone")
        join = settings.join_code.get_secret_value() if settings.join_code else None
        hosts = {host_name(h) for h in settings.allowed_hosts}
        if exposed:
            hosts.add(host_name(settings.host))
            hosts.add(socket.gethostname().lower())
        return cls(token=token, audience=audience, join_code=join, hosts=frozenset(hosts))

    @property
    def open(self) -> bool:
        """No token: everyone who reaches the (loopback) port is the presenter."""
        return self.token is None

    def decide(self, credentials: Credentials) -> Decision:
        """The role ``credentials`` earn, or a refusal (401: none given, 403: wrong)."""
        if self.token is None:
            return Decision("presenter")
        if credentials.token is not None:
            if _same(credentials.token, self.token):
                return Decision("presenter")
            return Decision(None, 403, "wrong token")
        if self.audience == "anyone":
            return Decision("audience")
        if self.audience == "nobody":
            return Decision(None, 401, "this server admits its presenter only (token needed)")
        assert self.join_code is not None
        if credentials.join is None:
            return Decision(None, 401, "a join code is needed: open the link the presenter shows")
        if _same(credentials.join.upper(), self.join_code.upper()):
            return Decision("audience")
        return Decision(None, 403, "wrong join code")

    def admit(self, credentials: Credentials, *, published: bool) -> Decision:
        """The decision on one resource: the presenter may use everything; the audience only
        what is ``published`` (else 403); anyone else gets the refusal of :meth:`decide`."""
        decision = self.decide(credentials)
        if decision.role == "audience" and not published:
            return Decision(None, 403, AUDIENCE_REFUSED)
        return decision

    def host_allowed(self, host_header: str | None) -> bool:
        """Whether a ``Host`` header names this server (missing: a non-HTTP/1.1 client)."""
        if not host_header:
            return True
        name = host_name(host_header)
        if name in LOOPBACK_NAMES or name in self.hosts:
            return True
        try:
            ipaddress.ip_address(name)
        except ValueError:
            return False
        return True

    def origin_allowed(
        self, origin: str | None, host_header: str | None, extra: Iterable[str] = ()
    ) -> bool:
        """Whether a browser's ``Origin`` is the server's own (the request's host and port)
        or one of ``extra``; no ``Origin`` (not a browser) passes."""
        if origin is None:
            return True
        if origin in extra:
            return True
        netloc = urlsplit(origin).netloc.lower()
        return bool(host_header) and netloc == (host_header or "").lower()

    def url_credential(self, credentials: Credentials) -> tuple[str, str] | None:
        """The cookie (name, value) to set for a valid credential given in a URL."""
        decision = self.decide(credentials)
        if credentials.token is not None and decision.role == "presenter" and self.token:
            return TOKEN_COOKIE, credentials.token
        if credentials.join is not None and decision.role == "audience":
            return JOIN_COOKIE, credentials.join
        return None


URL_CREDENTIALS = ("token", "join")
"""Query parameters that carry a credential in a page URL."""


def carries_credential(query: list[tuple[str, str]]) -> bool:
    """Whether a page URL's query holds ``?token=`` or ``?join=``."""
    return any(key in URL_CREDENTIALS for key, _ in query)


@dataclass(frozen=True)
class CookieTrade:
    """The answer to a page URL carrying a credential: a redirect to ``location`` setting
    ``set_cookie``, or (``set_cookie`` None) a 403 with ``reason``."""

    location: str = ""
    set_cookie: str | None = None
    reason: str = ""


def trade_for_cookie(policy: AccessPolicy, path: str, query: list[tuple[str, str]]) -> CookieTrade:
    """Both ports' answer to ``path?token=...`` / ``?join=...``: the same URL without the
    credential, which now travels as a cookie; a wrong one is refused."""
    given = dict(query)
    credentials = Credentials(token=given.get("token"), join=given.get("join"))
    cookie = policy.url_credential(credentials)
    if cookie is None:
        return CookieTrade(reason=policy.decide(credentials).reason or "refused")
    rest = urlencode([(k, v) for k, v in query if k not in URL_CREDENTIALS])
    return CookieTrade(path + (f"?{rest}" if rest else ""), cookie_header(*cookie))


def cookie_header(name: str, value: str) -> str:
    """A ``Set-Cookie`` value: host-only, every path, not readable by scripts, same-site."""
    return f"{name}={value}; Path=/; HttpOnly; SameSite=Strict"
