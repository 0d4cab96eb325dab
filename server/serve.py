"""``swarmlab serve``: the live simulation, its 3D viewer and the REST API, in one process.

The live simulation steps in its own thread; the viewer (viser, ``server.viewer``, when
installed) listens on the viewer port; uvicorn serves the API and the dashboard on the API
port. Ctrl-C or SIGTERM: uvicorn stops taking requests, the viewer stops, the run manager
interrupts running runs, the store closes, then the simulation stops.

Both ports follow one access model (``server.access``). Bound to anything but loopback, the
server is never open: with no token given, one is generated and printed once with the
presenter's and the audience's links.
"""

from __future__ import annotations

import argparse
import logging
import math
import signal
from types import FrameType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from server.access import AccessPolicy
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
    serve.add_argument(
        "--token",
        help="the presenter's token (default SWARMLAB_API_TOKEN; generated when the host is "
        "not loopback)",
    )
    serve.add_argument(
        "--audience",
        choices=("anyone", "code", "nobody"),
        help="who may watch without the token (default: anyone on loopback, code when exposed)",
    )
    serve.add_argument(
        "--join-code", help="the audience's join code (default: generated for --audience code)"
    )
    serve.set_defaults(func=run_serve)


def settings_from_args(args: argparse.Namespace) -> Settings:
    """Settings from ``SWARMLAB_*`` variables, with the command line's values on top, and the
    secrets an exposed server needs generated when none was given."""
    from pydantic import SecretStr

    from server.access import is_loopback, new_join_code, new_token
    from server.settings import Settings

    given = {
        "host": args.host,
        "viewer_port": args.viewer_port,
        "api_port": args.api_port,
        "api_token": args.token,
        "audience": args.audience,
        "join_code": args.join_code,
    }
    settings = Settings(**{k: v for k, v in given.items() if v is not None})
    generated: dict[str, Any] = {}
    exposed = not is_loopback(settings.host)
    if exposed and settings.api_token is None:
        generated["api_token"] = SecretStr(new_token())
    audience = settings.audience or ("code" if exposed else "anyone")
    if audience == "code" and settings.join_code is None:
        generated["join_code"] = SecretStr(new_join_code())
    return settings.model_copy(update=generated) if generated else settings


def run_serve(args: argparse.Namespace) -> int:
    """Run until Ctrl-C or SIGTERM; return the exit status."""
    import uvicorn  # imported here: the other sub-commands start faster without the servers

    from server.access import AccessPolicy
    from server.api import create_app
    from server.api.logs import configure_logging
    from server.api.studies import manager_of
    from server.live import LiveSession
    from server.warm import prepare
    from sim.config import load_config

    settings = settings_from_args(args)
    configure_logging(settings.log_format, settings.log_level)
    policy = AccessPolicy.from_settings(settings)
    config = load_config(args.preset)
    prepare(args.preset, lambda line: print(line, flush=True))  # before the page opens
    session = LiveSession(config, speed=1.0, playing=True)
    app = create_app(settings, live=session, policy=policy)
    viewer = _start_viewer(session, settings, app.state.store, policy)
    app.state.viewer = viewer
    if viewer is not None:  # the viewer's tunings also show on the dashboard's Studies page
        viewer.gui.tuning.share(manager_of(app), workers=settings.workers)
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
    viewer_port = viewer.gate.port if viewer is not None else None
    print(access_banner(settings, policy, viewer_port), flush=True)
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


def _start_viewer(
    session: LiveSession, settings: Settings, store: Any, policy: AccessPolicy
) -> Any:
    try:
        from server.viewer import Viewer
    except ImportError:
        log.warning("3D viewer not available (server.viewer is missing)")
        return None
    from server.viewer.sandbox import SandboxLimits

    limits = SandboxLimits(
        max_sandboxes=settings.max_sandboxes,
        max_agents=settings.sandbox_agents,
        idle_pause=settings.sandbox_idle_pause,
        idle_close=settings.sandbox_idle_close,
    )
    viewer = Viewer(
        session,
        host=settings.host,
        port=settings.viewer_port,
        store=store,
        policy=policy,
        sandbox_limits=limits,
    )
    viewer.start()
    return viewer


def access_banner(settings: Settings, policy: AccessPolicy, viewer_port: int | None) -> str:
    """The links to print at start: the presenter's (with the token, once) and the audience's."""
    from server.links import display_host, join_link, presenter_link

    host = display_host(settings.host)
    api = f"http://{host}:{settings.api_port}"
    viewer = f"http://{host}:{viewer_port}" if viewer_port is not None else None
    lines = []
    if policy.open:
        lines.append(f"Serving on {settings.host} for this computer only (no token needed).")
    else:
        lines.append(f"Serving on {settings.host}; the token below controls the simulation.")
    rows = [
        ("3D viewer (presenter)", presenter_link(viewer, policy) if viewer else None),
        ("Dashboard and REST API", presenter_link(api, policy)),
        ("API documentation", presenter_link(api, policy, "/docs")),  # the presenter's
        ("Audience join link", join_link(viewer, policy) if viewer else None),
    ]
    width = max(len(label) for label, _ in rows) + 2
    lines += [f"  {label + ':':<{width}}{url}" for label, url in rows if url]
    if policy.audience == "code" and not policy.open:
        lines.append(f"  Join code: {policy.join_code}")
    return "\n".join(lines)
