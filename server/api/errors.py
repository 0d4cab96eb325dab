"""Error answers: every bad input is a 422 naming the field and the reason, never a 500.

A body that is not JSON at all (malformed, not UTF-8, nested deeper than
:data:`MAX_JSON_DEPTH`) is a 422 too, its problem's ``loc`` the body.

A store past its quota (:class:`~server.store.StoreFull`, from any route) is a 507 whose
``detail`` gives the quota, the current size and the runs to delete; so is a store whose file
cannot be written (:class:`~server.store.StoreWriteError`: a full disk...), naming the file and
what failed. Every other error's body
is ``{"detail": "..."}`` (:class:`~server.api.schemas.ErrorBody`); :func:`error_response`
documents one in a route's ``responses``, and :func:`install_error_handlers` documents the 422
body and the request body limit (413) on every operation of the OpenAPI schema.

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

from fastapi import FastAPI, HTTPException, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute

from server.api.columnar import split_names, unknown_series
from server.api.schemas import SERIES_PATTERN, ErrorBody, ValidationErrorBody
from server.store import StoreFull, StoreWriteError
from sim.config import ConfigError

log = logging.getLogger(__name__)

_PATH_PREFIX = re.compile(r"^([A-Za-z_][\w]*(?:\.[\w]+)*): (.*)$", re.DOTALL)
_SERIES = re.compile(SERIES_PATTERN)

WRITE_METHODS = frozenset(("post", "put", "patch", "delete"))

RETRY_AFTER = {
    "Retry-After": {
        "description": "Seconds to wait before trying again",
        "schema": {"type": "integer", "minimum": 0},
    }
}


def error_response(description: str, *, headers: dict[str, Any] | None = None) -> dict[str, Any]:
    """A ``responses`` entry of an error answer: its meaning and the ``{"detail"}`` body."""
    entry: dict[str, Any] = {"model": ErrorBody, "description": description}
    if headers:
        entry["headers"] = headers
    return entry


STORE_FULL = error_response(
    "The run store is at its quota (SWARMLAB_MAX_STORE_BYTES): the detail gives the quota, "
    "the current size, the bytes needed and the largest runs to delete; or its file cannot be "
    "written (a full disk): the detail names the file and what failed"
)

VALIDATION_DESCRIPTION = "Refused input: the detail lists each problem with its field and reason"


def series_names(values: list[str] | None) -> list[str]:
    """The series a ``series`` query asks for (default: all); a 422 for an unknown name or a
    value that is not a comma-separated list of names."""
    names = split_names(values)
    unknown = unknown_series(names)
    malformed = [value for value in values or () if not _SERIES.match(value)]
    if unknown or malformed:
        msg = f"unknown series {unknown}" if unknown else f"malformed series list {malformed}"
        raise RequestValidationError([{"loc": ("query", "series"), "msg": msg, "type": "enum"}])
    return names


MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects in a request body (a configuration needs 5)."""


class UnreadableBody(HTTPException):
    """A request body that cannot be read as JSON at all (not UTF-8, nested too deeply): a
    422 whose one problem names the body, ``loc: ["body"]``.

    An HTTPException, since FastAPI turns any other error of reading a body into a 400.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(422, reason)


def _reject_constant(name: str) -> Any:
    raise json.JSONDecodeError(f"{name} is not a valid JSON number", name, 0)


def _nested_deeper_than(data: Any, limit: int) -> bool:
    """Whether arrays and objects nest more than ``limit`` levels in ``data`` (no recursion)."""
    pending = [(data, 1)]
    while pending:
        node, depth = pending.pop()
        if isinstance(node, dict | list):
            if depth > limit:
                return True
            children = node.values() if isinstance(node, dict) else node
            pending.extend((child, depth + 1) for child in children)
    return False


def read_json_body(body: bytes) -> Any:
    """A request body as JSON: UTF-8, no NaN or infinities, nested at most MAX_JSON_DEPTH
    levels. :class:`UnreadableBody` for text that is not UTF-8 or nests too deeply (the
    parser gives up with a RecursionError long before the stack could overflow);
    ``json.JSONDecodeError`` for malformed JSON."""
    too_deep = UnreadableBody(f"the JSON body nests deeper than {MAX_JSON_DEPTH} levels")
    try:
        data = json.loads(body, parse_constant=_reject_constant)
    except UnicodeDecodeError as err:
        raise UnreadableBody(
            f"the body is not UTF-8 text: {err.reason} at byte {err.start}"
        ) from None
    except RecursionError:
        raise too_deep from None
    if _nested_deeper_than(data, MAX_JSON_DEPTH):
        raise too_deep
    return data


class _StrictJSONRequest(Request):
    """A request whose JSON body is read by :func:`read_json_body`."""

    async def json(self) -> Any:
        if not hasattr(self, "_json"):
            self._json = read_json_body(await self.body())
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


async def _unreadable_body_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, UnreadableBody)
    problem = {"loc": ["body"], "field": "", "msg": exc.detail, "type": "json_invalid"}
    return JSONResponse({"detail": [problem]}, status_code=422)


async def _store_full_handler(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StoreFull | StoreWriteError)
    return JSONResponse({"detail": str(exc)}, status_code=507)


async def _unexpected_handler(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error", extra={"path": request.url.path})
    return JSONResponse({"detail": "internal server error"}, status_code=500)


def install_error_handlers(app: FastAPI) -> None:
    """422 for every validation problem, 507 for a full or unwritable store; a logged,
    generic 500 for anything unexpected. The OpenAPI schema documents the 422 body and the 413
    of the body limit (:func:`document_errors`)."""
    app.add_exception_handler(RequestValidationError, _validation_handler)
    app.add_exception_handler(UnreadableBody, _unreadable_body_handler)
    app.add_exception_handler(StoreFull, _store_full_handler)
    app.add_exception_handler(StoreWriteError, _store_full_handler)
    app.add_exception_handler(Exception, _unexpected_handler)
    extend_openapi(
        app,
        lambda schema: document_errors(
            schema, max_body_bytes=getattr(app.state.settings, "max_body_bytes", None)
        ),
    )


def extend_openapi(app: FastAPI, change: Callable[[dict[str, Any]], dict[str, Any]]) -> None:
    """Make ``app.openapi()`` answer its schema passed once through ``change``."""
    generate = app.openapi
    done: list[dict[str, Any]] = []

    def openapi() -> dict[str, Any]:
        if not done:
            done.append(change(generate()))
        app.openapi_schema = done[0]
        return done[0]

    app.openapi = openapi  # type: ignore[method-assign]


def _ref(model: type[Any]) -> dict[str, Any]:
    return {"application/json": {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}}


def _add_component(schema: dict[str, Any], model: type[Any]) -> None:
    """Put ``model``'s JSON schema (and its definitions) into the components."""
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    body = model.model_json_schema(ref_template="#/components/schemas/{model}")
    for name, definition in body.pop("$defs", {}).items():
        components.setdefault(name, definition)
    components[model.__name__] = body


def document_errors(schema: dict[str, Any], *, max_body_bytes: int | None) -> dict[str, Any]:
    """``schema`` (an OpenAPI document) with this API's 422 body, ``{"detail": [...]}`` with
    ``field``, in place of FastAPI's, and the 413 of a request body past the limit on every
    write."""
    _add_component(schema, ValidationErrorBody)
    _add_component(schema, ErrorBody)
    components = schema["components"]["schemas"]
    for unused in ("HTTPValidationError", "ValidationError"):
        components.pop(unused, None)
    limit = f", {max_body_bytes:,} bytes here" if max_body_bytes else ""
    for methods in schema.get("paths", {}).values():
        for method, operation in methods.items():
            responses = operation.setdefault("responses", {})
            parameters = operation.get("parameters", [])
            if "requestBody" not in operation and all(p["in"] == "path" for p in parameters):
                # this API's path parameters are plain strings: nothing to refuse with 422
                responses.pop("422", None)
            if "422" in responses:
                answer = responses["422"]
                if answer.get("description") in (None, "", "Validation Error"):
                    answer["description"] = VALIDATION_DESCRIPTION
                answer["content"] = _ref(ValidationErrorBody)
            if method in WRITE_METHODS:
                responses.setdefault(
                    "413",
                    {
                        "description": "The request body is larger than the server's limit "
                        f"(SWARMLAB_MAX_BODY_BYTES{limit})",
                        "content": _ref(ErrorBody),
                    },
                )
    return schema
