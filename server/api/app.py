"""The FastAPI application factory: routers, middleware, error handlers, dashboard, lifespan."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.concurrency import run_in_threadpool
from fastapi.middleware.cors import CORSMiddleware
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline

import sim
from server.access import AccessPolicy
from server.api import studies
from server.api.errors import install_error_handlers
from server.api.guard import GuardMiddleware, authorize, document_access
from server.api.middleware import AccessLogMiddleware, BodyLimitMiddleware
from server.api.routes import health, labels, presets, runs
from server.api.routes import live as live_routes
from server.live import LiveSession
from server.runs import RunManager
from server.settings import Settings
from server.store import RunStore

log = logging.getLogger(__name__)

DESCRIPTION = """Runs of the SwarmLab drone swarm simulator over REST: queue a run from a preset
or a full configuration, follow it, read its metric series and trajectory, export its files;
steer the live simulation of the 3D viewer. The dashboard is served at `/`."""


DOCS_URL = "/docs"
REDOC_URL = "/redoc"


def documentation_paths(app: FastAPI) -> list[str]:
    """The pages of the API's documentation and its OpenAPI document (the presenter's)."""
    paths = (app.openapi_url, DOCS_URL, REDOC_URL, app.swagger_ui_oauth2_redirect_url)
    return [path for path in paths if path]


def create_app(
    settings: Settings | None = None,
    *,
    live: LiveSession | None = None,
    policy: AccessPolicy | None = None,
) -> FastAPI:
    """A new application with its own store and run manager.

    Args:
        settings: server settings (default: read from ``SWARMLAB_*`` variables).
        live: the live simulation to expose under ``/api/live`` (its owner starts and stops
            it); without one those endpoints answer 404.
        policy: the access model (default: the one of ``settings``; an exposed host without a
            token is a ValueError, never an open server).

    The run manager starts with the application's lifespan (``with TestClient(app)``, or
    uvicorn); at shutdown the viewer of ``app.state.viewer`` stops, the manager interrupts
    running runs and stops its workers, and the store closes.
    """
    settings = settings or Settings()
    policy = policy or AccessPolicy.from_settings(settings)
    store = RunStore(settings.db_path, max_bytes=settings.max_store_bytes)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        manager = RunManager(store, settings)
        app.state.manager = manager
        await run_in_threadpool(manager.start)
        try:
            yield
        finally:
            if app.state.viewer is not None:  # it saves runs to the store: it stops first
                await run_in_threadpool(app.state.viewer.stop)
            await run_in_threadpool(manager.close)
            store.close()
            log.info("api stopped")

    app = FastAPIOffline(  # /docs and /redoc from packaged assets: a classroom may be offline
        title="SwarmLab API",
        version=sim.__version__,
        description=DESCRIPTION,
        lifespan=lifespan,
        favicon_url="/favicon.svg",
        docs_url=DOCS_URL,
        redoc_url=REDOC_URL,
    )
    app.state.settings = settings
    app.state.policy = policy
    app.state.store = store
    app.state.live = live
    app.state.viewer = None  # swarmlab serve puts its 3D viewer here
    install_error_handlers(app)
    for module in (runs, presets, live_routes):
        app.include_router(module.router, dependencies=[Depends(authorize)])
    studies.install(app)  # /api/studies, presenter only
    app.include_router(health.router)
    app.include_router(labels.router)
    document_access(app)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type"],
        )
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(
        GuardMiddleware,
        policy=policy,
        origins=settings.cors_origins,
        presenter_paths=documentation_paths(app),
    )
    app.add_middleware(AccessLogMiddleware)
    if settings.web_dir.is_dir():
        app.mount("/", StaticFiles(directory=settings.web_dir, html=True), name="dashboard")
    else:
        log.warning("no dashboard", extra={"web_dir": str(settings.web_dir)})
    return app
