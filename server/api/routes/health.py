"""``/api/health`` (liveness and load) and ``/api/access`` (the caller's role): public."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request

import sim
from server.access import AccessPolicy, Credentials
from server.api.deps import ManagerDep, StoreDep
from server.api.errors import RETRY_AFTER, error_response
from server.api.guard import TOO_MANY_FAILURES, client_address, refusal_headers, request_headers
from server.api.schemas import Access, Health

router = APIRouter(prefix="/api", tags=["health"])


@router.get(
    "/access",
    response_model=Access,
    responses={429: error_response(TOO_MANY_FAILURES, headers=RETRY_AFTER)},
)
def access(request: Request) -> dict[str, Any]:
    """The caller's role under the access model (the dashboard shows or hides its controls);
    429 for an address with too many wrong credentials (this too tells a right one)."""
    policy: AccessPolicy = request.app.state.policy
    credentials = Credentials.from_request(request_headers(request.scope), request.query_params)
    decision = policy.decide(credentials, client_address(request.scope))
    if decision.status == 429:
        raise HTTPException(429, decision.reason, headers=refusal_headers(decision))
    return {
        "role": decision.role,
        "audience": policy.audience,
        "open": policy.open,
        "reason": decision.reason,
    }


@router.get("/health", response_model=Health)
def health(request: Request, store: StoreDep, manager: ManagerDep) -> dict[str, Any]:
    """``ok`` with the version, the schema version, the queue, the workers and the
    dispatchers; ``degraded`` with ``store_error`` while the store cannot be written (a full
    disk), or while a dispatcher thread is gone."""
    stats = manager.stats()
    error = store.write_error
    healthy = error is None and stats["dispatchers_alive"] == stats["workers"]
    return {
        "status": "ok" if healthy else "degraded",
        "version": sim.__version__,
        "schema_version": store.schema_version,
        "live": request.app.state.live is not None,
        "store_error": error,
        **stats,
    }
