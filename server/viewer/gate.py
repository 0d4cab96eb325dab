"""The viewer's public port: the access model (``server.access``) in front of viser.

viser 1.1.1 serves its page and its websocket on one port with no hook for access control,
so the viewer runs its viser servers on private loopback ports and this gate listens on the
public one. For every request it checks, with the same :class:`~server.access.AccessPolicy` as
the API: the ``Host`` (400), the credentials (401 none, 403 wrong; a ``?token=`` or ``?join=``
page URL is traded for a cookie by a redirect; 429 for an address with too many wrong ones),
and for a websocket the ``Origin`` (403 unless the page's own). It serves viser's client page
itself and relays each admitted websocket, frame for frame, to the viser server of the client's
role: the presenter's, with every control, or the audience's, which has none. A message an
audience browser forges can therefore reach nothing but the audience's server, and of what any
browser sends only the message types its role needs pass (:data:`RELAYED_MESSAGES`).

The gate runs its own asyncio loop in a daemon thread (``start``/``stop``).
"""

from __future__ import annotations

import asyncio
import contextlib
import gzip
import hmac
import http
import logging
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any
from urllib.parse import parse_qsl, urlsplit

import msgspec
import viser
import viser._messages as viser_messages
import websockets
from websockets.asyncio.client import ClientConnection, connect
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from server.access import (
    AccessPolicy,
    Credentials,
    Decision,
    Role,
    carries_credential,
    trade_for_cookie,
)
from server.viewer.join_page import WRONG_CODE, join_page, too_many

log = logging.getLogger(__name__)

CLIENT_BUILD = Path(viser.__file__).parent / "client" / "build"
"""viser's self-contained browser client (index.html with its scripts inlined)."""

JOIN_PATHS = frozenset({"/", "/index.html"})
"""The paths of the viewer's page, where a browser without a credential gets the join page."""

MAX_MESSAGE_BYTES = 50 * 1024 * 1024
"""Largest websocket message relayed (viser's own limit)."""

UPSTREAM_CLOSE_TIMEOUT = 1.0
"""Longest wait for viser to answer the close of a relayed connection [s] (on loopback; without
it a browser that left could hold the gate's shutdown for websockets' default 10 s)."""

GATE_HEADER = "X-Swarmlab-Gate"
"""The header carrying the gate's secret to the private viser servers (no browser can set a
header on a websocket, so a page that finds a private port is still turned away)."""


RELAYED_MESSAGES: Mapping[Role, frozenset[str]] = MappingProxyType(
    {
        "presenter": frozenset({"ViewerCameraMessage", "GuiUpdateMessage"}),
        "audience": frozenset({"ViewerCameraMessage", "GuiUpdateMessage"}),
    }
)
"""The viser messages the gate relays from a browser of each role; it drops every other.

A browser reports its camera and sends its GUI input (buttons, sliders, fields, dropdowns):
that is all the panels of either role take, the audience's sandbox panel included. The other
messages viser's client can send (file uploads, scene clicks and drags, transform controls,
forms, the command palette, replies to render and local-storage requests, and
``ShareUrlRequest``, which opens a tunnel to viser's public share service) serve no panel.
"""

MAX_LOGGED_DROPS = 64
"""Distinct (role, message type) pairs logged when dropped (the type names come from the
client, so their number is bounded)."""


class _Kind(msgspec.Struct):
    type: str


_read_kind = msgspec.msgpack.Decoder(_Kind).decode


def message_kind(message: str | bytes) -> str:
    """The type name of a viser client message (msgpack with a ``type`` field), or what else
    it is: ``"text frame"`` or ``"undecodable"``."""
    if isinstance(message, str):
        return "text frame"
    try:
        return _read_kind(message).type[:80]
    except (msgspec.DecodeError, msgspec.ValidationError):
        return "undecodable"


class ClientMessages:
    """The gate's filter of what browsers send: :data:`RELAYED_MESSAGES` by role.

    A dropped message is logged once per role and type (``dropped`` keeps the pairs), not
    per frame; the connection stays open, so that a browser that sent something the viewer
    does not take (a newer client, a forged message) goes on working.
    """

    def __init__(self, relayed: Mapping[Role, frozenset[str]] = RELAYED_MESSAGES) -> None:
        self._relayed = relayed
        self.dropped: set[tuple[Role, str]] = set()

    def admits(self, role: Role, message: str | bytes) -> bool:
        """Whether to relay ``message`` of a browser of ``role`` to viser."""
        kind = message_kind(message)
        if kind in self._relayed[role]:
            return True
        if (role, kind) not in self.dropped and len(self.dropped) < MAX_LOGGED_DROPS:
            self.dropped.add((role, kind))
            log.warning(
                "viewer gate: dropped %s from a browser of the %s (not relayed)", kind, role
            )
        return False


def _headers(request: Request) -> dict[str, str]:
    return {name.lower(): value for name, value in request.headers.raw_items()}


def _query(request: Request) -> list[tuple[str, str]]:
    return parse_qsl(urlsplit(request.path).query)


class ViewerGate:
    """Access checks and a websocket relay on ``host:port`` in front of private viser ports.

    Args:
        policy: the access model.
        host, port: the public address (port 0: any free port; a busy port is an error).
        upstream: the private loopback port of the viser server for a role.
        secret: sent to the private servers in :data:`GATE_HEADER` (see :func:`admit_gate_only`).
    """

    def __init__(
        self,
        policy: AccessPolicy,
        *,
        host: str,
        port: int,
        upstream: Callable[[Role], int],
        secret: str,
    ) -> None:
        self.policy = policy
        self.messages = ClientMessages()
        """What browsers may send on (see :data:`RELAYED_MESSAGES`)."""
        self._secret = secret
        self._host, self._port = host, port
        self._upstream = upstream
        self._files: dict[tuple[str, bool], bytes] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stopping: asyncio.Event | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._failure: BaseException | None = None
        self.port = port

    # ---------------------------------------------------------------- lifecycle

    def start(self) -> None:
        """Bind and serve in a background thread; raises OSError if the port is taken."""
        self._thread = threading.Thread(target=self._run, name="viewer-gate", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._failure is not None:
            raise OSError(f"viewer port {self._port}: {self._failure}") from self._failure

    def stop(self) -> None:
        """Close every connection and stop serving."""
        if self._loop is not None and self._stopping is not None:
            self._loop.call_soon_threadsafe(self._stopping.set)
        if self._thread is not None:
            self._thread.join(5.0)

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as err:  # reported to start(), which re-raises
            self._failure = err
            self._ready.set()

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopping = asyncio.Event()
        server: Server = await serve(
            self._relay,
            self._host,
            self._port,
            create_connection=BrowserConnection,
            process_request=self._check,
            select_subprotocol=_viser_subprotocol,
            max_size=MAX_MESSAGE_BYTES,
            compression=None,
        )
        self.port = server.sockets[0].getsockname()[1]
        self._ready.set()
        async with server:
            await self._stopping.wait()
            server.close()

    # ---------------------------------------------------------------- requests

    def decide(self, request: Request, client: str | None = None) -> Decision:
        """The role of a request's credentials (the policy's one check); with ``client``, the
        request's address, a wrong credential counts against it (once per request)."""
        credentials = Credentials.from_request(_headers(request), dict(_query(request)))
        return self.policy.decide(credentials, client)

    def _check(self, connection: ServerConnection, request: Request) -> Response | None:
        """Refuse, redirect or serve a page; None lets an admitted websocket handshake go on."""
        headers = _headers(request)
        host = headers.get("host")
        if not self.policy.host_allowed(host):
            return _text(connection, 400, f"unknown host {host!r} (SWARMLAB_ALLOWED_HOSTS)")
        query = _query(request)
        client = _address(connection)
        websocket = headers.get("upgrade", "").lower() == "websocket"
        path = urlsplit(request.path).path
        if not websocket and carries_credential(query):
            trade = trade_for_cookie(self.policy, path, query, client)
            if trade.set_cookie is None:
                return self._refuse_page(connection, request, trade.refused)
            response = _text(connection, 303, "")
            response.headers["Location"] = trade.location
            response.headers["Set-Cookie"] = trade.set_cookie
            return response
        decision = self.decide(request, client)
        if not decision.allowed:
            if websocket:
                return _refusal(connection, decision)
            return self._refuse_page(connection, request, decision)
        if websocket:
            if not self.policy.origin_allowed(headers.get("origin"), host):
                return _text(connection, 403, "cross-site connection refused (foreign Origin)")
            return None
        return self._page(connection, request, "gzip" in headers.get("accept-encoding", ""))

    def _refuse_page(
        self, connection: ServerConnection, request: Request, decision: Decision
    ) -> Response:
        """The answer to a refused page request: the join page (with why it came again) for
        the viewer's own page on a server that admits students by code, else the refusal in
        plain text (and ``Retry-After`` for a 429 either way)."""
        message = self._join_message(request, decision)
        if message is None:
            return _refusal(connection, decision)
        body = join_page(message)
        headers = Headers(
            [
                ("Content-Type", "text/html; charset=utf-8"),
                ("Content-Length", str(len(body))),
                ("Cache-Control", "no-store"),
            ]
        )
        if decision.retry_after is not None:
            headers["Retry-After"] = str(decision.retry_after)
        status = http.HTTPStatus(decision.status)
        return Response(status.value, status.phrase, headers, body)

    def _join_message(self, request: Request, decision: Decision) -> str | None:
        """What the join page says for ``decision`` on ``request`` ("": nothing, the first
        visit), or None when the join page is not the answer (another path, a wrong token, a
        server without join codes)."""
        if self.policy.audience != "code" or urlsplit(request.path).path not in JOIN_PATHS:
            return None
        credentials = Credentials.from_request(_headers(request), dict(_query(request)))
        if decision.status == 429 and decision.retry_after is not None:
            return too_many(decision.retry_after)
        if credentials.token is not None:
            return None
        if decision.status == 403 and credentials.join is not None:
            return WRONG_CODE
        return "" if decision.status == 401 else None

    def _page(self, connection: ServerConnection, request: Request, use_gzip: bool) -> Response:
        """A file of viser's client build (index.html for /)."""
        parts = [p for p in urlsplit(request.path).path.split("/") if p and p != "."]
        if ".." in parts:
            return _text(connection, 404, "not found")
        source = CLIENT_BUILD.joinpath(*parts) if parts else CLIENT_BUILD / "index.html"
        if not source.is_file():
            return _text(connection, 404, "not found")
        key = (str(source), use_gzip)
        if key not in self._files:
            data = source.read_bytes()
            self._files[key] = gzip.compress(data) if use_gzip else data
        body = self._files[key]
        html = source.suffix == ".html"
        kind = "text/html; charset=utf-8" if html else "application/octet-stream"
        headers = Headers(
            [
                ("Content-Type", kind),
                ("Content-Length", str(len(body))),
                ("Content-Encoding", "gzip" if use_gzip else "identity"),
                ("Cache-Control", "no-store"),
            ]
        )
        return Response(200, "OK", headers, body)

    # ---------------------------------------------------------------- the relay

    async def _relay(self, client: ServerConnection) -> None:
        """Pipe an admitted browser to the viser server of its role until either side closes
        or the browser sends its close frame."""
        role = self.decide(client.request).role if client.request is not None else None
        if role is None:  # the credentials were checked in _check; a race with a new token
            await client.close(1008, "refused")
            return
        port = self._upstream(role)
        protocols = [client.subprotocol] if client.subprotocol else None
        try:
            async with connect(
                f"ws://127.0.0.1:{port}/",
                subprotocols=protocols,  # type: ignore[arg-type]
                additional_headers={GATE_HEADER: self._secret},
                max_size=MAX_MESSAGE_BYTES,
                compression=None,
                ping_interval=None,
                close_timeout=UPSTREAM_CLOSE_TIMEOUT,
            ) as upstream:
                await _pipe(client, upstream, lambda message: self.messages.admits(role, message))
                code = upstream.close_code or client.close_code or 1000
                reason = upstream.close_reason or ""
                await _close_discarding(upstream)
        except (OSError, websockets.exceptions.WebSocketException) as err:
            log.warning("viewer relay failed: %s", err)
            code, reason = 1011, "viewer unavailable"
        await client.close(code if code not in (1005, 1006) else 1000, reason)


class BrowserConnection(ServerConnection):
    """A browser's websocket to the gate that tells when the browser sent its close frame.

    websockets ends ``recv()`` only once the TCP connection is gone, which a browser that
    stopped reading (or left the network) delays by the gate's close timeout (websockets'
    default, 10 s) or more; the relay lets viser's client go at the close frame instead.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.close_received = asyncio.Event()
        """Set once the browser's close frame arrived (nothing else can follow it)."""

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        if self.protocol.close_rcvd is not None:
            self.close_received.set()


async def _pipe(
    client: ServerConnection,
    upstream: ClientConnection,
    admits: Callable[[str | bytes], bool],
) -> None:
    """Relay both ways, of ``client``'s messages those that ``admits``, until either side
    closes or ``client`` sends its close frame."""
    tasks = [
        asyncio.create_task(_pump(client, upstream, admits)),
        asyncio.create_task(_pump(upstream, client)),
    ]
    if isinstance(client, BrowserConnection):
        tasks.append(asyncio.create_task(client.close_received.wait()))
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        # awaited, so that no pump still reads ``upstream`` when _close_discarding does
        for result in await asyncio.gather(*tasks, return_exceptions=True):
            if isinstance(result, Exception):
                log.warning("viewer relay: %r", result)


async def _close_discarding(upstream: ClientConnection) -> None:
    """Close ``upstream``, dropping what viser still sends meanwhile: frames left unread (the
    browser was slower than viser) pause reading, which would hide viser's answer to the close
    until :data:`UPSTREAM_CLOSE_TIMEOUT`, and viser lets its client go only once it is read."""
    drain = asyncio.create_task(_discard(upstream))
    try:
        await upstream.close()
    finally:
        drain.cancel()  # the connection is closed (or its close failed): nothing left to read
        await asyncio.gather(drain, return_exceptions=True)


async def _discard(source: ClientConnection) -> None:
    """Read and drop every message of ``source`` until it closes."""
    with contextlib.suppress(websockets.exceptions.ConnectionClosed):
        async for _ in source:
            pass


def admit_gate_only(server: viser.ViserServer, secret: str) -> None:
    """Refuse (403, at the opening handshake) every request to ``server`` that does not carry
    the gate's ``secret``: a connection straight to a private port ends before it can send a
    single frame, and the page is not served there either (the gate serves its own).

    viser 1.1.1 has no public hook for this: the check wraps the ``process_request`` of the
    websockets server behind viser's port (pinned version; ``tests/test_access_viewer.py``
    fails if that changes). Call it right after creating ``server``, before its port is told
    to anyone.
    """
    websockets_server = _websockets_server(server)
    serve_page = websockets_server.process_request
    expected = secret.encode()

    def check(connection: ServerConnection, request: Request) -> Any:
        given = request.headers.get(GATE_HEADER, "")
        if not hmac.compare_digest(given.encode(), expected):
            log.warning("refused a connection to a private viewer port (no gate secret)")
            return _text(connection, 403, "connect through the viewer's public port")
        return serve_page(connection, request) if serve_page is not None else None

    websockets_server.process_request = check


def refuse_share_url(server: viser.ViserServer) -> None:
    """Refuse viser's share-URL requests on ``server``, and start nothing for them.

    viser 1.1.1 answers a client's ``ShareUrlRequest`` by opening a tunnel from this machine
    to its public share service (``share.viser.studio``), in a forked process of about
    150 MB. Its handlers for that message and for ``ShareUrlDisconnect`` are replaced by one
    that logs the refusal.
    """
    connection = server._websock_server
    for kind in (viser_messages.ShareUrlRequest, viser_messages.ShareUrlDisconnect):
        connection.unregister_handler(kind)
        connection.register_handler(kind, _refuse_share)


def _refuse_share(client_id: int, message: object) -> None:
    log.warning(
        "refused a share-URL request (%s) from viewer client %d: the viewer is served "
        "on its own ports only",
        type(message).__name__,
        client_id,
    )


def _websockets_server(server: viser.ViserServer) -> Server:
    """The websockets server behind ``server``'s port.

    viser keeps it only as a local variable of the coroutine that serves the port, which is
    read here, on viser's event loop, from that coroutine's frame.
    """

    async def find() -> Server:
        for task in asyncio.all_tasks():
            frame = getattr(task.get_coro(), "cr_frame", None)
            for value in frame.f_locals.values() if frame is not None else ():
                if isinstance(value, Server):
                    return value
        raise RuntimeError("viser's websocket server not found (has the viser version changed?)")

    return asyncio.run_coroutine_threadsafe(find(), server.get_event_loop()).result(5.0)


async def _pump(
    source: ServerConnection | object,
    target: ServerConnection | object,
    admits: Callable[[str | bytes], bool] = lambda message: True,
) -> None:
    """Forward the messages of ``source`` that ``admits`` to ``target`` (text as text, binary
    as binary)."""
    try:
        async for message in source:  # type: ignore[attr-defined]
            if admits(message):
                await target.send(message)  # type: ignore[attr-defined]
    except websockets.exceptions.ConnectionClosed:
        pass


def _viser_subprotocol(connection: ServerConnection, offered: list[str]) -> str | None:
    """The client's ``viser-v<version>`` subprotocol (viser checks the version itself)."""
    return next((p for p in offered if p.startswith("viser-v")), None)


def _address(connection: ServerConnection) -> str | None:
    """The address of the client at the other end of ``connection`` (None: unknown)."""
    peer = connection.remote_address
    return str(peer[0]) if peer else None


def _refusal(connection: ServerConnection, decision: Decision) -> Response:
    """The answer to a refused request, with ``Retry-After`` for a 429."""
    response = _text(connection, decision.status, decision.reason)
    if decision.retry_after is not None:
        response.headers["Retry-After"] = str(decision.retry_after)
    return response


def _text(connection: ServerConnection, status: int, text: str) -> Response:
    response = connection.respond(http.HTTPStatus(status), text + ("\n" if text else ""))
    return response
