"""Dependencies of the routes, as ``Annotated`` types (``store: StoreDep``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request

from server.api.limits import HeavyReads
from server.live import LiveSession
from server.runs import RunManager
from server.settings import Settings
from server.store import RunStore


async def get_settings(request: Request) -> Settings:
    """The app's settings."""
    return request.app.state.settings


async def get_store(request: Request) -> RunStore:
    """The app's run store."""
    return request.app.state.store


async def get_manager(request: Request) -> RunManager:
    """The app's run manager (started by the app's lifespan)."""
    return request.app.state.manager


async def get_heavy_reads(request: Request) -> HeavyReads:
    """The app's bound on heavy reads, made from its settings on first use (dependencies run
    on the event loop, one at a time: no two are made)."""
    state = request.app.state
    if getattr(state, "heavy_reads", None) is None:
        settings: Settings = state.settings
        state.heavy_reads = HeavyReads(settings.max_heavy_reads, settings.heavy_read_bytes)
    return state.heavy_reads


async def get_live(request: Request) -> LiveSession:
    """The live simulation, or 404 when the server has none."""
    live = request.app.state.live
    if live is None:
        raise HTTPException(404, "this server has no live simulation (see 'swarmlab serve')")
    return live


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[RunStore, Depends(get_store)]
ManagerDep = Annotated[RunManager, Depends(get_manager)]
HeavyReadsDep = Annotated[HeavyReads, Depends(get_heavy_reads)]
LiveDep = Annotated[LiveSession, Depends(get_live)]
