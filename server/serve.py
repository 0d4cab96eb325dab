"""``swarmlab serve``: the live simulation, its 3D viewer and the REST API, in one process.

The live simulation steps in its own thread; the viewer (viser, ``server.viewer``, when
installed) listens on the viewer port; uvicorn serves the API and the dashboard on the API
port. Ctrl-C or SIGTERM: uvicorn stops taking requests, the run manager interrupts running
runs, then the viewer and the simulation stop.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from server.live import LiveSession
    from server.settings import Settings

log = logging.getLogger(__name__)

DEFAULT_PRESET = "classroom"


def add_serve_parser(sub: Any) -> None:
    """Register the ``serve`` sub-command."""
    serve = sub.add_parser(
        "serve", help="the live 3D viewer plus the REST API and dashboard (127.0.0.1)"
    )
    serve.add_argument(
        "preset", nargs="?", default=DEFAULT_PRESET, help=f"live preset (default {DEFAULT_PRESET})"
    )
    serve.add_argument("--host", help="interface to bind (default 127.0.0.1, SWARMLAB_HOST)")
    serve.add_argument("--viewer-port", type=int, help="3D viewer port (default 8080)")
    serve.add_argument("--api-port", type=int, help="REST API and dashboard port (default 8000)")
    serve.set_defaults(func=run_serve)


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Settings from ``SWARMLAB_*`` variables, with the command line's values on top."""
    from server.settings import Settings

    given = {"host": args.host, "viewer_port": args.viewer_port, "api_port": args.api_port}
    return Settings(**{k: v for k, v in given.items() if v is not None})


def run_serve(args: argparse.Namespace) -> int:
    """Run until Ctrl-C or SIGTERM; return the exit status."""
    import uvicorn  # imported here: the other sub-commands start faster without the servers

    from server.api import create_app
    from server.api.logs import configure_logging
    from server.live import LiveSession
    from sim.config import load_config

    settings = settings_from_args(args)
    configure_logging(settings.log_format, settings.log_level)
    session = LiveSession(load_config(args.preset), speed=1.0, playing=True)
    app = create_app(settings, live=session)
    viewer = _start_viewer(session, settings, app.state.store)
    app.state.viewer = viewer
    session.start()
    server = uvicorn.Server(
        uvicorn.Config(
            app,
            host=settings.host,
            port=settings.api_port,
            log_config=None,
            access_log=False,
            timeout_graceful_shutdown=math.ceil(settings.shutdown_grace) + 5,
        )
    )
    print(f"REST API and dashboard: http://{_display(settings.host)}:{settings.api_port}/")
    print(f"API documentation:      http://{_display(settings.host)}:{settings.api_port}/docs")
    if viewer is not None:
        print(f"3D viewer:              {viewer.url}")
    received: list[int] = []

    def note(signum: int, frame: FrameType | None) -> None:
        received.append(signum)  # uvicorn re-raises the signal it stopped on; keep it quiet

    previous = {sig: signal.signal(sig, note) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        server.run()
    finally:
        if viewer is not None:
            viewer.stop()
        session.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    log.info("stopped", extra={"signals": received})
    return 0


def _start_viewer(session: LiveSession, settings: Settings, store: Any) -> Any:
    try:
        from server.viewer import Viewer
    except ImportError:
        log.warning("3D viewer not available (server.viewer is missing)")
        return None
    viewer = Viewer(session, host=settings.host, port=settings.viewer_port, store=store)
    viewer.start()
    return viewer


def _display(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "::", "") else host
