"""The API's side of the access model (``server.access``): request hygiene and roles.

:class:`GuardMiddleware` runs before routing: an unknown ``Host`` is a 400; a page URL carrying
``?token=`` or ``?join=`` is answered with a redirect that sets the cookie instead; a
state-changing request from a foreign ``Origin`` is a 403 and one with a form or text body a
415 (the JSON endpoints take JSON only), so that no other site can drive the server through a
visitor's browser, token or not; a method that an ``/api/`` path does not take is a 405 with
``Allow``. :func:`authorize` is the routes' dependency: the presenter may call everything, the
audience only the endpoints marked :func:`published`. The API's documentation (``/docs``,
``/redoc``, ``/openapi.json``: the middleware's ``presenter_paths``) is the presenter's too,
open only on an open (loopback, no token) server.

:func:`document_access` writes the same model into the OpenAPI schema: the security schemes
(the bearer token, its cookie, the join code's cookie), each operation's requirement under the
policy in force (none on an open loopback server; optional on a published endpoint that anyone
may read) and the 400/401/403/415 answers above.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Any, TypeVar
from urllib.parse import parse_qsl

from fastapi import FastAPI, HTTPException, Request
from starlette.types import ASGIApp, Receive, Scope, Send

from server.access import (
    JOIN_COOKIE,
    TOKEN_COOKIE,
    AccessPolicy,
    CookieTrade,
    Credentials,
    Decision,
    carries_credential,
    trade_for_cookie,
)
from server.api.errors import RETRY_AFTER, WRITE_METHODS, extend_openapi
from server.api.schemas import ErrorBody

SAFE_METHODS = frozenset(("GET", "HEAD", "OPTIONS"))
JSON_TYPES = ("application/json",)

Endpoint = TypeVar("Endpoint", bound=Callable[..., Any])

SECURITY_SCHEMES: dict[str, dict[str, Any]] = {
    "presenterToken": {
        "type": "http",
        "scheme": "bearer",
        "description": "The presenter's token (SWARMLAB_API_TOKEN, or the one 'swarmlab serve' "
        "prints): `Authorization: Bearer <token>`",
    },
    "presenterCookie": {
        "type": "apiKey",
        "in": "cookie",
        "name": TOKEN_COOKIE,
        "description": "The presenter's token as the cookie that opening a page with "
        "`?token=<token>` sets",
    },
    "joinCookie": {
        "type": "apiKey",
        "in": "cookie",
        "name": JOIN_COOKIE,
        "description": "The audience's join code as the cookie that opening a page with "
        "`?join=<code>` sets (audience 'code')",
    },
}
PRESENTER = [{"presenterToken": []}, {"presenterCookie": []}]


def published(endpoint: Endpoint) -> Endpoint:
    """Mark a read endpoint as published: the audience may call it too."""
    endpoint.__swarmlab_published__ = True  # type: ignore[attr-defined]
    return endpoint


def is_published(endpoint: Any) -> bool:
    """Whether ``endpoint`` was marked with :func:`published`."""
    return bool(getattr(endpoint, "__swarmlab_published__", False))


def endpoint_routes(app: Any) -> list[Any]:
    """The app's routes that have a path and methods (routers included flattened: recent
    FastAPI versions keep an included router as one node of ``app.routes``). Each has
    ``path_format``, ``path_regex``, ``methods``, ``endpoint`` and ``dependencies`` (those of
    its router's inclusion too)."""
    try:
        from fastapi.routing import iter_route_contexts  # type: ignore[attr-defined]
    except ImportError:
        routes: Iterable[Any] = getattr(app, "routes", ())
    else:
        routes = iter_route_contexts(getattr(app, "routes", ()))
    return [
        route
        for route in routes
        if getattr(route, "path_regex", None) is not None and getattr(route, "methods", None)
    ]


def request_headers(scope: Scope) -> dict[str, str]:
    """An ASGI scope's headers, lower-case names."""
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}


def client_address(scope: Scope) -> str | None:
    """The address an ASGI request came from (None when the server does not tell)."""
    client = scope.get("client")
    return str(client[0]) if client else None


def refusal_headers(decision: Decision) -> dict[str, str] | None:
    """The headers of a refusal: ``WWW-Authenticate`` with a 401, ``Retry-After`` with a 429."""
    if decision.status == 401:
        return {"WWW-Authenticate": "Bearer"}
    if decision.retry_after is not None:
        return {"Retry-After": str(decision.retry_after)}
    return None


async def authorize(request: Request) -> None:
    """The presenter passes; the audience passes published endpoints; others get 401/403.

    The OpenAPI schema declares the credentials (:func:`document_access`), not this
    dependency: they depend on the policy in force.
    """
    policy: AccessPolicy = request.app.state.policy
    credentials = Credentials.from_request(request_headers(request.scope), request.query_params)
    published = is_published(request.scope.get("endpoint"))
    decision = policy.admit(credentials, published=published, client=client_address(request.scope))
    if not decision.allowed:
        raise HTTPException(decision.status, decision.reason, headers=refusal_headers(decision))


class GuardMiddleware:
    """Host check, URL credentials traded for cookies, same-origin and JSON-only writes, and
    the presenter's pages.

    Args:
        app: the wrapped application.
        policy: the access model (its hosts and credentials).
        origins: origins trusted besides the server's own (the CORS list).
        presenter_paths: paths outside the routers only the presenter may read (the API's
            documentation and its OpenAPI document): open when the policy is.
    """

    def __init__(
        self,
        app: ASGIApp,
        policy: AccessPolicy,
        origins: Iterable[str] = (),
        presenter_paths: Iterable[str] = (),
    ) -> None:
        self.app = app
        self.policy = policy
        self.origins = tuple(origins)
        self.presenter_paths = frozenset(presenter_paths)
        self._routes: list[Any] | None = None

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
        preflight = method == "OPTIONS" and "access-control-request-method" in headers
        if path.startswith("/api/") and not preflight:
            if self._routes is None:  # the app's routes are complete by its first request
                self._routes = endpoint_routes(scope.get("app"))
            allowed = _allowed_methods(self._routes, method, path)
            if allowed is not None:
                allow = ", ".join(sorted(allowed))
                await _refuse(send, 405, f"method {method} not allowed here", {"allow": allow})
                return
        query = parse_qsl(scope.get("query_string", b"").decode("latin-1"))
        if method in SAFE_METHODS:
            if not path.startswith("/api/") and carries_credential(query):
                trade = trade_for_cookie(self.policy, path, query, client_address(scope))
                await _answer_trade(send, trade)
                return
            if path in self.presenter_paths and not preflight:
                credentials = Credentials.from_request(headers, dict(query))
                decision = self.policy.admit(
                    credentials, published=False, client=client_address(scope)
                )
                if not decision.allowed:
                    headers_out = refusal_headers(decision)
                    await _refuse(send, decision.status, decision.reason, headers_out)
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


async def _answer_trade(send: Send, trade: CookieTrade) -> None:
    """A 303 that sets the cookie, or the trade's refusal."""
    if trade.set_cookie is None:
        refused = trade.refused
        await _refuse(send, refused.status, refused.reason, refusal_headers(refused))
        return
    headers = [
        (b"location", trade.location.encode("latin-1")),
        (b"set-cookie", trade.set_cookie.encode("latin-1")),
        (b"content-length", b"0"),
    ]
    await send({"type": "http.response.start", "status": 303, "headers": headers})
    await send({"type": "http.response.body", "body": b""})


def _allowed_methods(routes: Iterable[Any], method: str, path: str) -> set[str] | None:
    """The methods of the routes of ``path`` when none takes ``method`` (None when one does,
    or when no route has this path: the router answers then).

    The dashboard's static files are mounted at ``/``, which matches every path: without
    this, the router would hand a wrong method on an API path to them (405 with the files'
    ``Allow``, or 404)."""
    allowed: set[str] = set()
    for route in routes:
        if route.path_regex.match(path):
            if method in route.methods:
                return None
            allowed |= route.methods
    return allowed or None


async def _refuse(
    send: Send, status: int, detail: str, headers: dict[str, str] | None = None
) -> None:
    body = json.dumps({"detail": detail}).encode()
    extra = [(k.encode("latin-1"), v.encode("latin-1")) for k, v in (headers or {}).items()]
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *extra,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


# ------------------------------------------------------------------------------ OpenAPI


def document_access(app: FastAPI) -> None:
    """Make the app's OpenAPI schema declare the access model of ``app.state.policy``."""
    extend_openapi(
        app, lambda schema: access_schema(schema, app.state.policy, endpoint_routes(app))
    )


def security_of(policy: AccessPolicy, published: bool) -> list[dict[str, list[str]]] | None:
    """The OpenAPI security requirement of an endpoint behind :func:`authorize` (None: no
    credential needed)."""
    if policy.open:
        return None
    if not published or policy.audience == "nobody":
        return list(PRESENTER)
    if policy.audience == "anyone":
        return [{}, *PRESENTER]
    return [*PRESENTER, {"joinCookie": []}]


def _refusals(policy: AccessPolicy, published: bool) -> dict[str, dict[str, Any]]:
    """The 401 and 403 that :func:`authorize` may answer under ``policy``."""
    if policy.open:
        return {}
    answers = {}
    if policy.audience != "anyone":  # with "anyone", no credential makes the audience
        join = published and policy.audience == "code"
        answers["401"] = {
            "description": "No credential: "
            + ("the token or the join code is needed" if join else "the token is needed"),
            "headers": {
                "WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}
            },
        }
    wrong = "A wrong token" + (" or join code" if policy.audience == "code" else "")
    if not published and policy.audience != "nobody":
        wrong += "; or the audience, who may only read published runs: this needs the token"
    answers["403"] = {"description": wrong}
    answers["429"] = {"description": TOO_MANY_FAILURES, "headers": RETRY_AFTER}
    return answers


TOO_MANY_FAILURES = (
    "Too many wrong tokens or join codes from this client address: retry after Retry-After seconds"
)


def access_schema(
    schema: dict[str, Any], policy: AccessPolicy, routes: Iterable[Any]
) -> dict[str, Any]:
    """``schema`` (an OpenAPI document) with the security of ``policy`` and the guard's
    answers: 400 for a foreign Host everywhere; 403 for a foreign Origin and 415 for a body
    that is not JSON on writes; 401/403 of the roles behind :func:`authorize`."""
    guarded: dict[tuple[str, str], bool] = {}
    for route in routes:
        if any(dep.dependency is authorize for dep in getattr(route, "dependencies", ())):
            for method in route.methods:
                guarded[(route.path_format, method.lower())] = is_published(route.endpoint)
    if not policy.open:
        schema.setdefault("components", {})["securitySchemes"] = SECURITY_SCHEMES
    host = {"description": "The Host header names another server (DNS rebinding)"}
    for path, methods in schema.get("paths", {}).items():
        for method, operation in methods.items():
            responses = operation.setdefault("responses", {})
            answers: dict[str, dict[str, Any]] = {"400": dict(host)}
            if (path, method) in guarded:
                published = guarded[(path, method)]
                security = security_of(policy, published)
                operation.pop("security", None)
                if security is not None:
                    operation["security"] = security
                answers.update(_refusals(policy, published))
            if method in WRITE_METHODS:
                origin = "A cross-site request: the Origin header names another site"
                refused = answers.get("403", {}).get("description")
                answers["403"] = {"description": f"{refused}; or: {origin}" if refused else origin}
                answers["415"] = {
                    "description": "A body that is not JSON (Content-Type other than "
                    "application/json)"
                }
            for code, answer in answers.items():
                if code in responses and code == "429":  # the endpoint's own 429 comes first
                    own = responses[code]
                    own["description"] += f"; or: {answer['description']}"
                    continue
                responses.setdefault(code, {**answer, "content": _error_content()})
    return schema


def _error_content() -> dict[str, Any]:
    return {"application/json": {"schema": {"$ref": f"#/components/schemas/{ErrorBody.__name__}"}}}
