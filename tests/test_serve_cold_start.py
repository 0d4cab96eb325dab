"""The first ``swarmlab serve`` on a machine (no compiled kernel cached): once the classroom swarm
moves, it flies at real time, never racing to make up for the compiling (it used to fly about
3x real time for 25 s)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from tests.test_api_server import free_port

START = 600.0
"""Longest wait for the swarm to move on a cold cache [s of wall time]."""
WATCH = 20.0
"""How long the pace is watched once the swarm moves [s of wall time]."""
WINDOW = 2.0
"""Shortest stretch of wall time over which the pace is compared [s]."""
FASTEST = 1.3
"""Most simulated seconds per wall second over any such stretch."""


def live_time(port: int) -> float | None:
    """The live simulation's time [s], None while the API does not answer."""
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/live", timeout=5) as answer:
            return float(json.load(answer)["time"])
    except OSError:
        return None


@pytest.mark.slow
def test_the_first_serve_on_a_cold_cache_never_races(tmp_path: Path) -> None:
    api, viewer = free_port(), free_port()
    env = {
        **os.environ,
        "NUMBA_CACHE_DIR": str(tmp_path / "numba-cache"),  # nothing compiled yet
        "SWARMLAB_DB_PATH": str(tmp_path / "runs.sqlite3"),
    }
    command = [sys.executable, "-m", "server.cli", "serve", "classroom"]
    command += ["--api-port", str(api), "--viewer-port", str(viewer)]
    log = (tmp_path / "serve.log").open("wb")
    server = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + START
        while (now := live_time(api)) is None or now <= 0.0:
            assert server.poll() is None, (tmp_path / "serve.log").read_text()
            assert time.monotonic() < end, "the swarm did not move"
            time.sleep(0.1)
        samples = [(time.monotonic(), now)]
        while samples[-1][0] - samples[0][0] < WATCH:
            time.sleep(0.1)
            sim = live_time(api)
            if sim is not None:
                samples.append((time.monotonic(), sim))
    finally:
        server.terminate()
        server.wait(30)
        log.close()
    printed = (tmp_path / "serve.log").read_text()
    assert "Preparing the engine for classroom" in printed and "ready in" in printed
    fastest = max(
        (later[1] - earlier[1]) / (later[0] - earlier[0])
        for k, earlier in enumerate(samples)
        for later in samples[k + 1 :]
        if later[0] - earlier[0] >= WINDOW
    )
    assert fastest <= FASTEST, f"flew {fastest:.2f} s per wall second after it moved"
