"""Measure what streaming the viewer costs the server, beyond the simulation itself.

Runs a live session of N point masses (no map) at real time with the viewer attached, and one
websocket client in a separate process that receives every frame (as a browser would, without
drawing). CPU time is read per thread from /proc (Linux): the simulation thread's share is the
simulation; the other Python threads (frame loop, viser's event loop and its workers) are the
viewer; native threads that Python did not start (BLAS workers used by the metrics) are shown
apart. Prints one table row per N.

    python -m server.viewer.bench --agents 200 1000 --seconds 10
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from server.live import LiveSession
from server.viewer.viewer import Viewer
from sim.config import load_config

CLIENT = """
import asyncio, sys, time, websockets
async def main(url, seconds):
    frames = size = 0
    async with websockets.connect(url, subprotocols=["viser-v1.1.1"], max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=end - time.monotonic())
            except asyncio.TimeoutError:
                break
            frames += 1
            size += len(msg)
    print(frames, size)
asyncio.run(main(sys.argv[1], float(sys.argv[2])))
"""


def thread_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of every thread of this process, by native thread id."""
    ticks = os.sysconf("SC_CLK_TCK")
    out = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[int(task.name)] = (int(fields[11]) + int(fields[12])) / ticks
    return out


def measure(n_agents: int, seconds: float) -> dict[str, float]:
    """Run N agents with the viewer and one client for ``seconds``; CPU shares in % of a core."""
    config = load_config(
        None, {"swarm.nb_agents": n_agents, "map.enabled": False, "sim.end_time": 3600}
    )
    session = LiveSession(config, speed=1.0)
    session.start()
    viewer = Viewer(session, port=0)
    viewer.start()
    time.sleep(3.0)  # warm-up: numba, first scene, plots
    ws_url = viewer.url.replace("http", "ws")
    client = subprocess.Popen(
        [sys.executable, "-c", CLIENT, ws_url, str(seconds + 1.0)],
        stdout=subprocess.PIPE,
        text=True,
    )
    time.sleep(1.0)  # connected and past the initial scene
    sim_tid = next(t.native_id for t in threading.enumerate() if t.name == "swarm-sim")
    main_tid = threading.main_thread().native_id
    before, wall0, sim0 = thread_cpu(), time.perf_counter(), session.status()["time"]
    time.sleep(seconds)
    after, wall1, sim1 = thread_cpu(), time.perf_counter(), session.status()["time"]
    python_tids = {t.native_id for t in threading.enumerate()} - {sim_tid, main_tid}
    frames, size = (int(v) for v in client.communicate(timeout=30)[0].split())
    viewer.stop()
    session.stop()
    wall = wall1 - wall0
    used = {t: after[t] - before.get(t, 0.0) for t in after}
    viewer_cpu = sum(used[t] for t in python_tids if t in used)
    sim = used[sim_tid]
    native = sum(used.values()) - viewer_cpu - sim - used.get(main_tid, 0.0)
    return {
        "agents": n_agents,
        "sim_speed": (sim1 - sim0) / wall,
        "sim_cpu": 100 * sim / wall,
        "viewer_cpu": 100 * viewer_cpu / wall,
        "native_cpu": 100 * native / wall,
        "client_fps": frames / (seconds + 1.0),
        "client_kBps": size / 1000 / (seconds + 1.0),
    }


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[200, 1000])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    print(
        "agents  sim speed  sim thread CPU  viewer threads CPU  native threads CPU  "
        "client frames/s  client kB/s"
    )
    for n in args.agents:
        r = measure(n, args.seconds)
        print(
            f"{r['agents']:6d}  {r['sim_speed']:8.2f}x  {r['sim_cpu']:13.1f}%  "
            f"{r['viewer_cpu']:17.1f}%  {r['native_cpu']:17.1f}%  {r['client_fps']:15.1f}  "
            f"{r['client_kBps']:11.0f}"
        )


if __name__ == "__main__":
    main()
