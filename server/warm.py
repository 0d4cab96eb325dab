"""``swarmlab warm``: compile the engine's kernels once, before they are needed.

The numba kernels compile on first use and are cached on disk beside the package, so a fresh
install pays the compilation in its first runs: tens of seconds on two cores, spread over the
first live demo, the first lesson with obstacles, the first quadcopters. ``swarmlab warm``
pays it at once, for example the evening before a lesson: it flies every swarm preset for a
few tenths of a second (at most :data:`MOST_AGENTS` drones: a kernel is the same at any swarm
size), the same with realism on, the scaling preset once at full size (its neighbour grid and
connectivity solver only run for large swarms), and every single-drone mission for a moment.
Nothing is written but numba's cache.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from typing import Any

from server.compiling import WATCH
from sim.config import load_config, preset_names
from sim.mission import load_mission
from sim.mission.run import run_mission
from sim.simulation import Simulation

MOST_AGENTS = 64
"""Largest swarm flown per preset (but :data:`FULL_SIZE`)."""
FULL_SIZE = "scaling_1024"
"""The preset flown at its own size, for the paths of large swarms."""
FLIGHT = 0.3
"""Simulated time of each warm-up flight [s] (three metric samples at the default period)."""
REALISM = {
    "realism.delay": 0.2,
    "realism.gps_sigma": 1.0,
    "realism.packet_loss": 0.1,
    "realism.comm_range": 100.0,
    "realism.inertia_tau": 0.3,
}
"""Every realism model switched on, for their kernels."""


def flights() -> Iterator[tuple[str, Callable[[], Any]]]:
    """(label, fly) for every warm-up flight, in order."""
    short = {"sim.end_time": FLIGHT, "sim.sample_period": 0.1}
    for name in preset_names():
        size = load_config(name).swarm.nb_agents
        agents = {} if name == FULL_SIZE else {"swarm.nb_agents": min(size, MOST_AGENTS)}
        config = load_config(name, {**short, **agents})
        yield name, lambda config=config: Simulation(config).run()
    realism = load_config("paper_vasarhelyi", {**short, **REALISM})
    yield "paper_vasarhelyi with realism", lambda: Simulation(realism).run()
    for name in preset_names("mission"):
        mission = load_mission(name, {"sim.end_time": 1.0})
        yield name, lambda mission=mission: run_mission(mission)


def warm(report: Callable[[str, float], None] = lambda label, seconds: None) -> float:
    """Fly every warm-up flight; ``report(label, wall seconds)`` after each. Returns the
    total wall time [s]."""
    start = time.perf_counter()
    for label, fly in flights():
        began = time.perf_counter()
        fly()
        report(label, time.perf_counter() - began)
    return time.perf_counter() - start


def prepare(preset: str, out: Callable[[str], None] = print) -> float:
    """Fly ``preset`` (a name or a TOML path, and the swarm it is compared with, if any) for
    :data:`FLIGHT` s, so that its kernels are compiled, or loaded from the cache, before a live
    session opens on it; ``out`` gets a line before and one after. Returns the wall time [s]."""
    out(f"Preparing the engine for {preset} (a first start on this machine compiles its")
    out("  kernels: tens of seconds on 2 cores; later starts load them from the cache)...")
    start, compiled = time.perf_counter(), WATCH.finished
    short = load_config(preset, {"sim.end_time": FLIGHT})
    for swarm in filter(None, (short, short.second_swarm())):
        Simulation(swarm).run()
    seconds = time.perf_counter() - start
    compiled = WATCH.finished - compiled
    how = f"{compiled} kernels compiled" if compiled else "kernels loaded from the cache"
    out(f"  ready in {seconds:.0f} s ({how})")
    return seconds


def add_warm_parser(sub: Any) -> None:
    """The ``warm`` sub-command."""
    parser = sub.add_parser(
        "warm", help="compile the kernels now (once after installing), not during a lesson"
    )
    parser.set_defaults(func=_cmd_warm)


def _cmd_warm(args: argparse.Namespace) -> int:
    total = warm(lambda label, seconds: print(f"{label:<32}{seconds:7.1f} s", flush=True))
    print(f"kernels compiled and cached in {total:.0f} s; later runs start at once")
    return 0
