"""Dependencies of the routes, as ``Annotated`` types (``store: StoreDep``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, HTTPException, Request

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


async def get_live(request: Request) -> LiveSession:
    """The live simulation, or 404 when the server has none."""
    live = request.app.state.live
    if live is None:
        raise HTTPException(404, "this server has no live simulation (see 'swarmlab serve')")
    return live


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[RunStore, Depends(get_store)]
ManagerDep = Annotated[RunManager, Depends(get_manager)]
LiveDep = Annotated[LiveSession, Depends(get_live)]
