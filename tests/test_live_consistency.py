"""The live session stays true and its reads never wait: reads and saves while the simulation
thread is busy, the bound on the controls in progress, step requests in batches, refused
restarts, config and status right after a change, pacing after a reset (injected clock); and
the API benchmark's command line."""

from __future__ import annotations

import math
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from fastapi import HTTPException
from fastapi.testclient import TestClient

import server.live
from server.api import create_app
from server.api import flood_bench as bench
from server.api.limits import Slots
from server.api.routes import live as live_routes
from server.live import LiveSession
from server.settings import Settings
from sim.config import Config, ConfigError, load_config
from sim.simulation import Simulation
from tests.helpers import play_for, wait_for

UNPLACEABLE = {"swarm.nb_agents": 1000, "swarm.min_spacing": 3.0, "swarm.init_rng": "numpy"}
"""Valid overrides whose agents cannot be placed (ConfigError when the Simulation is built)."""


def small_config(**overrides: object) -> Config:
    """SwarmLab's default example: 5 agents (dt = 0.01 s), 30 s unless overridden."""
    return load_config("swarmlab_default", {"sim.end_time": 30, **overrides})


class FakeClock:
    """A wall clock [s] that moves only when told: by ``advance`` or by ``tick`` per read."""

    def __init__(self, tick: float = 0.0) -> None:
        self._lock = threading.Lock()
        self._now = 0.0
        self._tick = tick

    def __call__(self) -> float:
        with self._lock:
            self._now += self._tick
            return self._now

    def advance(self, seconds: float) -> None:
        with self._lock:
            self._now += seconds


class Gate:
    """Holds the simulation thread inside a step while closed."""

    def __init__(self) -> None:
        self._open = threading.Event()
        self._open.set()
        self.holding = threading.Event()

    def close(self) -> None:
        self._open.clear()

    def open(self) -> None:
        self._open.set()

    def pass_through(self) -> None:
        if not self._open.is_set():
            self.holding.set()
            self._open.wait(60.0)


@pytest.fixture
def gate(monkeypatch):
    """A gate in every step of the simulations the live sessions build."""
    gate = Gate()

    class GatedSimulation(Simulation):
        def step(self, n: int = 1):
            gate.pass_through()
            return super().step(n)

    monkeypatch.setattr(server.live, "Simulation", GatedSimulation)
    yield gate
    gate.open()


@pytest.fixture
def paused():
    """A started, paused session of 5 agents, as fast as possible."""
    live = LiveSession(small_config(), speed=math.inf, playing=False)
    live.start()
    yield live
    live.stop()


def api(tmp_path: Path, live: LiveSession) -> TestClient:
    return TestClient(create_app(Settings(db_path=tmp_path / "runs.sqlite3"), live=live))


# ------------------------------------------------------------------ reads never wait


def test_reads_and_save_answer_while_the_simulation_thread_is_busy(gate, tmp_path):
    live = LiveSession(small_config(**{"sim.end_time": 200}), speed=math.inf, playing=False)
    live.start()
    try:
        with api(tmp_path, live) as client:
            gate.close()
            assert client.post("/api/live/step", params={"n": 10_000}).status_code == 200
            assert gate.holding.wait(30.0)  # the simulation thread is inside a step now
            metrics = client.get("/api/live/metrics", params={"series": "order"})
            assert metrics.status_code == 200 and len(metrics.json()["time"]) == 1
            saved = client.post("/api/live/save")
            assert saved.status_code == 201
            run = client.get(f"/api/runs/{saved.json()['id']}").json()
            assert run["steps"] == 0 and run["config"]["swarm"]["nb_agents"] == 5
            assert client.get("/api/live").json()["step"] == 0
            gate.open()
            paused = client.post("/api/live/pause").json()
            assert paused["step"] < 10_000  # served between two batches of the request
            assert client.get("/api/live").json()["step"] == paused["step"]
    finally:
        gate.open()
        live.stop()


def test_a_step_request_runs_in_batches_that_let_pause_in():
    clock = FakeClock(tick=1.0)  # 1 s per read: every batch is a single step
    config = small_config(**{"sim.end_time": 200})  # 20,000 steps
    live = LiveSession(config, speed=math.inf, playing=False, clock=clock)
    live.start()
    try:
        live.step(10_000)
        live.pause()
        taken = live.status()["step"]
        assert taken < 10_000 and live.record().steps == taken
        live.set_speed(2.0)  # another round trip: the dropped steps stay dropped
        assert live.status()["step"] == taken
    finally:
        live.stop()


def test_published_samples_are_read_only_views_that_stay_true(paused):
    paused.step(25)
    assert wait_for(lambda: paused.status()["step"] == 25)
    record = paused.record()
    assert len(record.time) == 3 and record.pos.shape == (3, 5, 3)
    with pytest.raises(ValueError, match="read-only"):
        record.series["order"][0] = 0.0
    first = record.series["order"].copy()
    paused.step(100)
    assert wait_for(lambda: paused.status()["step"] == 125)
    np.testing.assert_array_equal(record.series["order"], first)
    assert len(paused.record().time) == 13


def test_live_controls_past_the_bound_are_429_at_once(gate, paused, tmp_path, monkeypatch):
    monkeypatch.setattr(server.live, "COMMAND_TIMEOUT", 60.0)  # the held ones wait it out
    with api(tmp_path, paused) as client:
        gate.close()
        assert client.post("/api/live/step", params={"n": 10_000}).status_code == 200
        assert gate.holding.wait(30.0)  # the simulation thread is held inside a step
        controls = client.app.state.live_controls
        held: list[int] = []
        waiting = [
            threading.Thread(target=lambda: held.append(client.post("/api/live/pause").status_code))
            for _ in range(live_routes.MAX_LIVE_CONTROLS)
        ]
        for thread in waiting:
            thread.start()
        try:
            assert wait_for(lambda: controls.busy == live_routes.MAX_LIVE_CONTROLS)
            refused = client.post("/api/live/play")
            assert refused.status_code == 429 and int(refused.headers["Retry-After"]) >= 1
            assert "MAX_LIVE_CONTROLS" in refused.json()["detail"]
            assert client.patch("/api/live/params", json={"changes": {}}).status_code == 429
            assert client.get("/api/live").status_code == 200  # reads are not controls
            assert client.get("/api/runs").status_code == 200
        finally:
            gate.open()
            for thread in waiting:
                thread.join(30.0)
        assert held == [200] * live_routes.MAX_LIVE_CONTROLS
        assert controls.busy == 0
        assert client.post("/api/live/play").json()["playing"] is True  # the slots are free


def test_slots_refuse_one_more_holder_and_free_on_errors():
    slots = Slots(1)
    with slots.take("busy"):
        with pytest.raises(HTTPException) as refused, slots.take("one too many"):
            pass
        assert refused.value.status_code == 429 and refused.value.detail == "one too many"
        assert refused.value.headers == {"Retry-After": "1"}
    with pytest.raises(RuntimeError), slots.take("busy"):
        raise RuntimeError("the holder failed")
    assert slots.busy == 0
    with slots.take("busy"):
        assert slots.busy == 1


# ------------------------------------------------------------------ restarts


def test_a_restart_that_cannot_be_built_is_a_422_and_changes_nothing(paused, tmp_path):
    with api(tmp_path, paused) as client:
        client.post("/api/live/step", params={"n": 20})
        assert wait_for(lambda: client.get("/api/live").json()["step"] == 20)
        before = client.get("/api/live").json()
        refused = client.post("/api/live/restart", json={"overrides": UNPLACEABLE})
        assert refused.status_code == 422
        detail = refused.json()["detail"][0]
        assert detail["field"] == "overrides.swarm.min_spacing" and "1000 agents" in detail["msg"]
        after = client.get("/api/live").json()
        assert after["config"] == before["config"] and after["nb_agents"] == 5
        assert (after["generation"], after["step"]) == (before["generation"], 20)
        assert np.asarray(client.get("/api/live/agents").json()["pos"]).shape == (5, 3)
        run_id = client.post("/api/live/save").json()["id"]
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["config"] == before["config"] and run["nb_agents"] == 5
        trajectory = client.get(f"/api/runs/{run_id}/trajectory").json()
        assert np.asarray(trajectory["pos"]).shape == (3, 5, 3)


def test_restart_with_raises_config_error_when_the_swarm_cannot_be_built(paused):
    before = paused.config
    with pytest.raises(ConfigError, match=r"swarm\.min_spacing: 1000 agents"):
        paused.restart_with(UNPLACEABLE)
    assert paused.config is before and paused.status()["generation"] == 0
    assert paused.snapshot().pos.shape == (5, 3)


# ------------------------------------------------------------------ config and status stay true


def test_config_is_true_right_after_set_params_while_paused(paused):
    config = paused.set_params({"swarm.v_ref": 2.0})
    assert config.swarm.v_ref == 2.0
    assert paused.config.swarm.v_ref == 2.0 and paused.snapshot().config.swarm.v_ref == 2.0
    assert paused.record().config["swarm"]["v_ref"] == 2.0


def test_config_and_status_are_true_right_after_restarts(paused):
    paused.restart_with({"swarm.nb_agents": 9})
    paused.restart_with({"sim.seed": 3})  # builds on the first restart, not on a stale config
    assert paused.config.swarm.nb_agents == 9 and paused.config.sim.seed == 3
    status = paused.status()
    assert (status["nb_agents"], status["generation"], status["step"]) == (9, 2, 0)
    assert paused.snapshot().pos.shape == (9, 3) and paused.record().pos.shape == (1, 9, 3)
    paused.reset(small_config(**{"swarm.nb_agents": 4}))
    assert paused.status()["nb_agents"] == 4 and paused.snapshot().pos.shape == (4, 3)


def test_play_and_pause_are_true_when_they_return(paused):
    paused.play()
    assert paused.status()["playing"] is True
    paused.pause()
    assert paused.status()["playing"] is False


# ------------------------------------------------------------------ pacing


@pytest.mark.parametrize(
    "restart",
    [lambda live: live.reset(), lambda live: live.restart_with({"sim.seed": 2})],
    ids=["reset", "restart"],
)
def test_a_reset_while_playing_does_not_fast_forward(restart):
    clock = FakeClock()
    live = LiveSession(small_config(), speed=1.0, playing=True, clock=clock)
    live.start()
    try:
        play_for(live, clock.advance, 2.0)
        assert live.status()["time"] == pytest.approx(2.0, abs=0.011)  # paced: no further
        restart(live)
        assert live.status()["time"] == 0.0
        play_for(live, clock.advance, 0.5)
        live.pause()
        assert live.status()["time"] == pytest.approx(0.5, abs=0.011)  # not 2.5: caught up
    finally:
        live.stop()


# ------------------------------------------------------------------ the API benchmark


def test_bench_table_format():
    rows = [bench.Row("GET x", [0.001, 0.002, 0.003], failures=1), bench.Row("POST y", [])]
    assert bench.format_table(rows).splitlines() == [
        "| scenario | requests | p50 ms | p99 ms |",
        "|---|---:|---:|---:|",
        "| GET x | 3 (+1 failed) | 2.0 | 3.0 |",
        "| POST y | 0 | nan | nan |",
    ]


def test_bench_arguments_are_checked():
    args = bench.parse_args(["--posts", "5", "--concurrency", "2", "--stored", "3"])
    assert (args.posts, args.concurrency, args.stored, args.running) == (5, 2, 3, 2)
    assert (args.target, args.live_posts, args.live_concurrency) == ("serve", 200, 200)
    assert bench.parse_args(["--target", "api"]).live_posts == 0  # no live session there
    for wrong in (["--concurrency", "0"], ["--live-concurrency", "0"], ["--live-posts", "-1"]):
        with pytest.raises(SystemExit):
            bench.parse_args(wrong)


def test_bench_flood_codes_format():
    codes = {"POST /api/runs": Counter({"202": 3, "429": 1})}
    assert bench.format_codes(codes) == ["POST /api/runs status codes: 202: 3, 429: 1"]


def bench_rows(out: list[str], count: int) -> list[list[str]]:
    """The first ``count`` rows of the printed table, split into cells."""
    assert out[0] == "| scenario | requests | p50 ms | p99 ms |"
    return [line.split(" | ") for line in out[2 : 2 + count]]


def test_bench_runs_the_api_alone_on_a_tiny_load(capsys):
    argv = ["--target", "api", "--posts", "5", "--concurrency", "2", "--stored", "3"]
    assert bench.main([*argv, "--running", "1", "--reads", "5", "--max-seconds", "30"]) == 0
    out = capsys.readouterr().out.splitlines()
    rows = bench_rows(out, 4)
    assert [row[0] for row in rows] == [
        "| GET /api/runs/{id} (api, 3 stored, 1 running)",
        "| GET /api/runs (api, 3 stored, 1 running)",
        "| GET /api/runs/{id} (api, 3 stored, 1 running, during POST /api/runs 5 x 2)",
        "| POST /api/runs (5 x 2, accepted)",
    ]
    assert [row[1] for row in rows[:2]] == ["5", "5"] and rows[3][1] == "5"
    assert out[6:] == ["POST /api/runs status codes: 202: 5"]


@pytest.mark.slow
def test_bench_runs_swarmlab_serve_with_a_live_flood(capsys):
    argv = ["--posts", "3", "--concurrency", "2", "--stored", "2", "--running", "0"]
    argv += ["--live-posts", "2", "--live-concurrency", "1", "--reads", "5", "--max-seconds", "60"]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out.splitlines()
    rows = bench_rows(out, 6)
    during = "serve, 2 stored, 0 running, during"
    assert [row[0] for row in rows] == [
        "| GET /api/runs/{id} (serve, 2 stored, 0 running)",
        "| GET /api/runs (serve, 2 stored, 0 running)",
        f"| GET /api/runs/{{id}} ({during} POST /api/runs 3 x 2)",
        "| POST /api/runs (3 x 2, accepted)",
        f"| GET /api/runs/{{id}} ({during} POST /api/live/step?n=10000 2 x 1)",
        "| POST /api/live/step?n=10000 (2 x 1, accepted)",
    ]
    assert [row[1] for row in rows[:2]] == ["5", "5"] and rows[5][1] == "2"  # one at a time
    assert out[8:] == [
        "POST /api/runs status codes: 202: 3",
        "POST /api/live/step?n=10000 status codes: 200: 2",
    ]
