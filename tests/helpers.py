"""Small builders shared by the tests."""

from __future__ import annotations

import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from sim.algorithms import AlgorithmInput
from sim.config import Config, load_config
from sim.neighbours import select_neighbours
from sim.world import World


def make_input(
    pos: Any,
    vel: Any = None,
    *,
    overrides: dict[str, Any] | None = None,
    world: World | None = None,
    dt: float = 0.01,
    algorithm: str = "vasarhelyi",
) -> tuple[AlgorithmInput, Config]:
    """An AlgorithmInput for agents at ``pos`` (N, 3) with the defaults plus ``overrides``."""
    pos = np.asarray(pos, dtype=float)
    vel = np.zeros_like(pos) if vel is None else np.asarray(vel, dtype=float)
    config = load_config(
        None, {"swarm.nb_agents": len(pos), "swarm.algorithm": algorithm, **(overrides or {})}
    )
    nbrs = select_neighbours(pos, config.swarm.r, config.swarm.max_neig)
    inp = AlgorithmInput(
        pos=pos,
        vel=vel,
        neighbours=nbrs,
        world=world or World.empty(),
        swarm=config.swarm,
        params=config.algorithm_params(),
        quirks=config.quirks,
        dt=dt,
        rng=np.random.default_rng(0),
    )
    return inp, config


def cylinders(*rows: tuple[float, float, float]) -> World:
    """A world holding only the given cylinders (north, east, radius)."""
    return World(np.array(rows, dtype=float), np.full(len(rows), 100.0), np.zeros((0, 4)), None)


def wait_for(predicate: Any, timeout: float = 15.0, poll: float = 0.02) -> bool:
    """Poll ``predicate()`` until it is true (True) or ``timeout`` seconds pass (False)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll)
    return False


@contextmanager
def running_viewer(config: Config, policy: Any = None) -> Iterator[Any]:
    """A viewer on free ports over a live session of ``config`` at real time (``policy``: who
    may do what; default: open on loopback), both stopped afterwards."""
    from server.live import LiveSession
    from server.viewer import Viewer

    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0, policy=policy)
    viewer.start()
    try:
        yield viewer
    finally:
        viewer.stop()
        session.stop()


def play_for(live: Any, move_clock: Any, seconds: float, *, step: float = 0.1) -> None:
    """Move a playing session's fake wall clock ``seconds`` forward, ``step`` at a time, and
    after each move wait until the session has stepped to its pace (a session drops a backlog
    larger than ``server.live.MAX_LAG`` instead of catching up, so one long jump is a stall)."""
    moves = round(seconds / step)
    for _ in range(moves):
        due = live.status()["time"] + step * live.status()["speed"]
        move_clock(step)
        assert wait_for(lambda due=due: live.status()["time"] >= due - 1e-9), f"not at {due} s"


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args: Any, **kwargs: Any) -> None:
        return None


def http_get(url: str, headers: dict[str, str] | None = None) -> tuple[int, Any]:
    """(status, headers) of a GET that follows no redirect."""
    opener = urllib.request.build_opener(_NoRedirect)
    try:
        with opener.open(urllib.request.Request(url, headers=headers or {})) as answer:
            return answer.status, answer.headers
    except urllib.error.HTTPError as err:
        return err.code, err.headers


CHROMIUM = "/usr/bin/chromium"
"""Debian's Chromium (the browser tests skip without it)."""
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
]
"""Software WebGL, and nothing sent beyond the loopback range by the browser itself."""
PAGE_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
"""For pages without WebGL (the dashboard): no GPU, nothing sent beyond the loopback range."""


def launch_chromium(playwright: Any, *, webgl: bool = True) -> Any:
    """A headless Debian Chromium of ``playwright`` (a sync_playwright() context), with
    software WebGL (the viewer) or without a GPU at all (``webgl=False``: the dashboard)."""
    args = CHROMIUM_ARGS if webgl else PAGE_ARGS
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)


def open_viewer_page(browser: Any, url: str, *, width: int = 1280, height: int = 800) -> Any:
    """A page of ``browser`` on the viewer at ``url``, once its panel shows (the Pause
    button), in front (headless: frames, and so click checks, run in front only)."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.get_by_role("button", name="Pause").wait_for(timeout=60_000)
    page.bring_to_front()
    return page
