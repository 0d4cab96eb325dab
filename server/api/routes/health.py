"""``/api/health``: liveness and load, for health checks and dashboards."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request

import sim
from server.api.deps import ManagerDep, StoreDep
from server.api.schemas import Health

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=Health)
def health(request: Request, store: StoreDep, manager: ManagerDep) -> dict[str, Any]:
    """``ok`` with the version, the schema version, the queue and the workers."""
    return {
        "status": "ok",
        "version": sim.__version__,
        "schema_version": store.schema_version,
        "live": request.app.state.live is not None,
        **manager.stats(),
    }
