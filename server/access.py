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

Guessing is slowed, the same on both ports and counted together: a client address that made
:data:`FAILURE_BURST` failed checks (a wrong token or join code) is refused with 429 and
``Retry-After`` until it regains one, one every :data:`FAILURE_REFILL` seconds
(:class:`FailureLimiter`, one per policy). Loopback addresses are never held back.

Request hygiene, the same on both ports: the ``Host`` header must name this server (loopback
names, an IP address, the bound host or ``allowed_hosts``: a hostname an attacker controls,
as in DNS rebinding, is refused), and a browser's ``Origin`` must be the server's own.
"""

from __future__ import annotations

import http.cookies
import ipaddress
import math
import secrets
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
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

        join = query.get("join") or cookie(JOIN_COOKIE)
        return cls(
            token=query.get("token") or bearer or cookie(TOKEN_COOKIE),
            join=join.strip() if join else None,  # a code typed with a space round it
        )


@dataclass(frozen=True)
class Decision:
    """The outcome of a check: a role, or a refusal with its HTTP status and reason (and for
    a 429, the seconds to wait in ``retry_after``)."""

    role: Role | None
    status: int = 200
    reason: str = ""
    retry_after: int | None = None

    @property
    def allowed(self) -> bool:
        """Whether the request may go on (as ``role``)."""
        return self.role is not None


FAILURE_BURST = 10
"""Failed credential checks a client address may make in a row before it is held back."""
FAILURE_REFILL = 6.0
"""Time in which a held-back client address regains one failed check [s]: 10 a minute, at
which one address needs about 100 years on average to find a 6-letter join code (32^6)."""
MAX_CLIENTS = 10_000
"""Client addresses a :class:`FailureLimiter` remembers (the longest quiet is forgotten first)."""


def client_key(address: str) -> str:
    """The key of a client address in a :class:`FailureLimiter`: an IPv4 address, the /64
    network of an IPv6 address (one host holds a whole /64), or the text of anything else."""
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return address
    if ip.version == 6:
        return str(ipaddress.ip_network(f"{ip}/64", strict=False))
    return str(ip)


class FailureLimiter:
    """Failed credential checks per client address, as a token bucket: ``burst`` failures
    in a row, then one more every ``refill`` seconds. Thread-safe (both ports call it).

    Args:
        burst: failures a fresh address may make at once.
        refill: time in which an address regains one [s].
        clock: the time [s] (monotonic; tests inject theirs).
        max_clients: addresses remembered at most.
        exempt: the addresses never held back (default: loopback ones, the presenter at the
            machine; no remote client can send from them).
    """

    def __init__(
        self,
        burst: int = FAILURE_BURST,
        refill: float = FAILURE_REFILL,
        clock: Callable[[], float] = time.monotonic,
        max_clients: int = MAX_CLIENTS,
        exempt: Callable[[str], bool] = is_loopback,
    ) -> None:
        self.burst, self.refill, self._clock, self._max = burst, refill, clock, max_clients
        self._exempt = exempt
        self._left: OrderedDict[str, tuple[float, float]] = OrderedDict()
        """Per key: the failures left and when that was counted [s of ``clock``]."""
        self._lock = threading.Lock()

    def retry_after(self, address: str) -> float:
        """Seconds until ``address`` may fail a check again (0: now; exempt: always 0)."""
        if self._exempt(address):
            return 0.0
        with self._lock:
            left = self._refilled(client_key(address), self._clock())
        return 0.0 if left >= 1.0 else (1.0 - left) * self.refill

    def record_failure(self, address: str) -> None:
        """Count one failed check of ``address`` (exempt: not counted)."""
        if self._exempt(address):
            return
        key, now = client_key(address), self._clock()
        with self._lock:
            self._left[key] = (max(self._refilled(key, now) - 1.0, 0.0), now)
            self._left.move_to_end(key)
            while len(self._left) > self._max:
                self._left.popitem(last=False)

    def _refilled(self, key: str, now: float) -> float:
        left, since = self._left.get(key, (float(self.burst), now))
        return min(float(self.burst), left + (now - since) / self.refill)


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
        failures: the failed checks per client address (both ports share the policy's).
    """

    token: str | None
    audience: AudienceMode = "anyone"
    join_code: str | None = None
    hosts: frozenset[str] = frozenset()
    failures: FailureLimiter = field(default_factory=FailureLimiter, compare=False, repr=False)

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

    def decide(self, credentials: Credentials, client: str | None = None) -> Decision:
        """The role ``credentials`` earn, or a refusal (401: none given, 403: wrong).

        With ``client``, the address the request came from (given once per request), a wrong
        token or join code counts against it, and an address that has none left
        (:attr:`failures`) is refused with 429 whatever it presents, a right one too (a right
        guess must not tell itself apart while the wrong ones are refused).
        """
        decision = self._decide(credentials)
        if client is None or self.open or not self._checks(credentials):
            return decision
        wait = self.failures.retry_after(client)
        if wait > 0.0:
            seconds = math.ceil(wait)
            reason = f"too many wrong tokens or join codes from this address: retry in {seconds} s"
            return Decision(None, 429, reason, retry_after=seconds)
        if not decision.allowed:
            self.failures.record_failure(client)
        return decision

    def _checks(self, credentials: Credentials) -> bool:
        """Whether deciding on ``credentials`` compares a secret they carry (a guess)."""
        return credentials.token is not None or (
            self.audience == "code" and credentials.join is not None
        )

    def _decide(self, credentials: Credentials) -> Decision:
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

    def admit(
        self, credentials: Credentials, *, published: bool, client: str | None = None
    ) -> Decision:
        """The decision on one resource: the presenter may use everything; the audience only
        what is ``published`` (else 403); anyone else gets the refusal of :meth:`decide`
        (``client``: the request's address, as there)."""
        decision = self.decide(credentials, client)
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

    def url_credential(
        self, credentials: Credentials, decision: Decision
    ) -> tuple[str, str] | None:
        """The cookie (name, value) to set for a valid credential given in a URL, which
        earned ``decision``."""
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
    ``set_cookie``, or (``set_cookie`` None) the refusal ``refused`` (403 for a wrong
    credential, 429 for a client with too many)."""

    location: str = ""
    set_cookie: str | None = None
    refused: Decision = Decision(None, 403, "refused")


def trade_for_cookie(
    policy: AccessPolicy, path: str, query: list[tuple[str, str]], client: str | None = None
) -> CookieTrade:
    """Both ports' answer to ``path?token=...`` / ``?join=...`` from address ``client``: the
    same URL without the credential, which now travels as a cookie; a wrong one is refused."""
    given = dict(query)
    credentials = Credentials(token=given.get("token"), join=given.get("join"))
    decision = policy.decide(credentials, client)
    cookie = policy.url_credential(credentials, decision)
    if cookie is None:  # refused, or an open server (no credential to keep)
        return CookieTrade() if decision.allowed else CookieTrade(refused=decision)
    rest = urlencode([(k, v) for k, v in query if k not in URL_CREDENTIALS])
    return CookieTrade(path + (f"?{rest}" if rest else ""), cookie_header(*cookie))


def cookie_header(name: str, value: str) -> str:
    """A ``Set-Cookie`` value: host-only, every path, not readable by scripts, same-site."""
    return f"{name}={value}; Path=/; HttpOnly; SameSite=Strict"
