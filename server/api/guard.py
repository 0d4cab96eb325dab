"""The API's side of the access model (``server.access``): request hygiene and roles.

:class:`GuardMiddleware` runs before routing: an unknown ``Host`` is a 400; a page URL carrying
``?token=`` or ``?join=`` is answered with a redirect that sets the cookie instead; a
state-changing request from a foreign ``Origin`` is a 403 and one with a form or text body a
415 (the JSON endpoints take JSON only), so that no other site can drive the server through a
visitor's browser, token or not. :func:`authorize` is the routes' dependency: the presenter may
call everything, the audience only the endpoints marked :func:`published`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Annotated, Any, TypeVar
from urllib.parse import parse_qsl, urlencode

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.types import ASGIApp, Receive, Scope, Send

from server.access import AccessPolicy, Credentials, cookie_header

SAFE_METHODS = frozenset(("GET", "HEAD", "OPTIONS"))
JSON_TYPES = ("application/json",)

_bearer = HTTPBearer(auto_error=False, description="The presenter's token (SWARMLAB_API_TOKEN)")

Endpoint = TypeVar("Endpoint", bound=Callable[..., Any])


def published(endpoint: Endpoint) -> Endpoint:
    """Mark a read endpoint as published: the audience may call it too."""
    endpoint.__swarmlab_published__ = True  # type: ignore[attr-defined]
    return endpoint


def is_published(endpoint: Any) -> bool:
    """Whether ``endpoint`` was marked with :func:`published`."""
    return bool(getattr(endpoint, "__swarmlab_published__", False))


def request_headers(scope: Scope) -> dict[str, str]:
    """An ASGI scope's headers, lower-case names."""
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}


async def authorize(
    request: Request,
    _: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """The presenter passes; the audience passes published endpoints; others get 401/403."""
    policy: AccessPolicy = request.app.state.policy
    credentials = Credentials.from_request(request_headers(request.scope), request.query_params)
    decision = policy.decide(credentials)
    if decision.role == "presenter":
        return
    if decision.role == "audience":
        if is_published(request.scope.get("endpoint")):
            return
        raise HTTPException(403, "the audience may only read published runs: this needs the token")
    headers = {"WWW-Authenticate": "Bearer"} if decision.status == 401 else None
    raise HTTPException(decision.status, decision.reason, headers=headers)


class GuardMiddleware:
    """Host check, URL credentials traded for cookies, same-origin and JSON-only writes.

    Args:
        app: the wrapped application.
        policy: the access model (its hosts and credentials).
        origins: origins trusted besides the server's own (the CORS list).
    """

    def __init__(self, app: ASGIApp, policy: AccessPolicy, origins: Iterable[str] = ()) -> None:
        self.app = app
        self.policy = policy
        self.origins = tuple(origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = request_headers(scope)
        host = headers.get("host")
        if not self.policy.host_allowed(host):
            await _refuse(send, 400, f"unknown host {host!r} (add it to SWARMLAB_ALLOWED_HOSTS)")
            return
        method, path = scope["method"], scope["path"]
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"))
        if method in SAFE_METHODS:
            if not path.startswith("/api/") and any(k in ("token", "join") for k, _ in query):
                await self._trade_for_cookie(send, path, query)
                return
        else:
            if not self.policy.origin_allowed(headers.get("origin"), host, self.origins):
                await _refuse(send, 403, "cross-site request refused (foreign Origin)")
                return
            media = headers.get("content-type", "").split(";")[0].strip().lower()
            if media and media not in JSON_TYPES:
                await _refuse(send, 415, f"content type {media!r}: this API takes JSON bodies")
                return
        await self.app(scope, receive, send)

    async def _trade_for_cookie(self, send: Send, path: str, query: list[tuple[str, str]]) -> None:
        """Answer a page URL with ``?token=``/``?join=``: a redirect without them that sets
        the cookie, or 403 for a wrong one."""
        given = dict(query)
        credentials = Credentials(token=given.get("token"), join=given.get("join"))
        cookie = self.policy.url_credential(credentials)
        if cookie is None:
            await _refuse(send, 403, self.policy.decide(credentials).reason or "refused")
            return
        rest = urlencode([(k, v) for k, v in query if k not in ("token", "join")])
        location = path + (f"?{rest}" if rest else "")
        await send(
            {
                "type": "http.response.start",
                "status": 303,
                "headers": [
                    (b"location", location.encode("latin-1")),
                    (b"set-cookie", cookie_header(*cookie).encode("latin-1")),
                    (b"content-length", b"0"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": b""})


async def _refuse(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
