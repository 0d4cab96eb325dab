"""Error answers: every bad input is a 422 naming the field and the reason, never a 500.

A store past its quota (:class:`~server.store.StoreFull`, from any route) is a 507 whose
``detail`` gives the quota, the current size and the runs to delete.

Body of a 422: ``{"detail": [{"loc": [...], "field": "sim.end_time", "msg": "...", "type":
"..."}]}``, the shape FastAPI uses, plus ``field``, the dotted path inside the request part
(body, query or path) named by ``loc[0]``. The offending input is not echoed (it may be huge
or hold a NaN that JSON cannot carry).
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable, Coroutine, Mapping, Sequence
from typing import Any

from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute

from server.store import StoreFull
from sim.config import ConfigError

log = logging.getLogger(__name__)

_PATH_PREFIX = re.compile(r"^([A-Za-z_][\w]*(?:\.[\w]+)*): (.*)$", re.DOTALL)


def _reject_constant(name: str) -> Any:
    raise json.JSONDecodeError(f"{name} is not a valid JSON number", name, 0)


class _StrictJSONRequest(Request):
    """A request whose JSON body may not hold NaN, Infinity or -Infinity."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            self._json = json.loads(await self.body(), parse_constant=_reject_constant)
        return self._json


class StrictJSONRoute(APIRoute):
    """Route class parsing bodies with :class:`_StrictJSONRequest` (NaN in a body is a 422)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def strict_handler(request: Request) -> Response:
            return await handler(_StrictJSONRequest(request.scope, request.receive))

        return strict_handler


def config_error(
    err: ConfigError,
    *,
    overrides: Mapping[str, Any] | None = None,
    loc: Sequence[str] = ("body", "config"),
    overrides_loc: Sequence[str] = ("body", "overrides"),
) -> RequestValidationError:
    """A ConfigError (lines ``field.path: reason``) as a validation error.

    A line about an override (its key, or a section holding one) goes under
    ``overrides_loc + (key,)``, the dotted key kept whole; any other under ``loc`` plus the
    path's parts.
    """
    keys = set(overrides or ())
    errors = []
    for line in str(err).splitlines():
        match = _PATH_PREFIX.match(line)
        path, msg = (match.group(1), match.group(2)) if match else ("", line)
        if path and any(key == path or key.startswith(f"{path}.") for key in keys):
            where: tuple[str, ...] = (*overrides_loc, path)
        elif not path and keys:
            where = tuple(overrides_loc)
        else:
            where = (*loc, *(path.split(".") if path else ()))
        errors.append({"loc": where, "msg": msg, "type": "config_error"})
    return RequestValidationError(errors)


def _entry(error: dict[str, Any]) -> dict[str, Any]:
    loc = [part if isinstance(part, int | str) else str(part) for part in error.get("loc", ())]
    msg = str(error.get("msg", "invalid")).removeprefix("Value error, ")
    match = _PATH_PREFIX.match(msg)
    if match and error.get("type") != "config_error" and loc[-1:] != ["overrides"]:
        # a model validator naming a nested field: move the path into loc
        loc += match.group(1).split(".")
        msg = match.group(2)
    if error.get("type") == "json_invalid":
        reason = (error.get("ctx") or {}).get("error")
        msg = f"malformed JSON: {reason}" if reason else "malformed JSON"
    field = "" if error.get("type") == "json_invalid" else ".".join(map(str, loc[1:]))
    return {"loc": loc, "field": field, "msg": msg, "type": error.get("type", "value_error")}


async def _validation_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError)
    detail = [_entry(dict(error)) for error in exc.errors()]
    return JSONResponse({"detail": detail}, status_code=422)


async def _store_full_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StoreFull)
    return JSONResponse({"detail": str(exc)}, status_code=507)


async def _unexpected_handler(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error", extra={"path": request.url.path})
    return JSONResponse({"detail": "internal server error"}, status_code=500)


def install_error_handlers(app: FastAPI) -> None:
    """422 for every validation problem, 507 for a full store; a logged, generic 500 for
    anything unexpected."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(StoreFull, _store_full_handler)
    app.add_exception_handler(Exception, _unexpected_handler)
