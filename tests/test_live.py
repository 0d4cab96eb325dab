"""The live session: a simulation thread driven by queued commands."""

import math
import threading

import numba
import pytest

from server.compiling import WATCH, EngineCompiling
from server.live import MAX_LAG, LiveSession
from sim.config import ConfigError, load_config
from tests.helpers import play_for, wait_for


@pytest.fixture
def session():
    live = LiveSession(load_config("swarmlab_default", {"sim.end_time": 30}), speed=math.inf)
    live.start()
    yield live
    live.stop()


def test_plays_pauses_and_steps(session):
    assert wait_for(lambda: session.status()["time"] > 0.5)
    session.pause()
    assert wait_for(lambda: not session.status()["playing"])
    frozen = session.status()["step"]
    session.step(3)
    assert wait_for(lambda: session.status()["step"] == frozen + 3)
    session.set_speed(math.inf)  # a command round trip: the thread has looped since
    assert session.status()["step"] == frozen + 3  # paused: only the requested steps


def test_live_parameter_reaches_the_engine(session):
    session.set_params({"swarm.v_ref": 2.0})
    assert wait_for(lambda: session.snapshot().config.swarm.v_ref == 2.0)
    with pytest.raises(ConfigError, match=r"swarm\.v_ref"):
        session.set_params({"swarm.v_ref": -1})
    with pytest.raises(ConfigError, match="needs a reset"):
        session.set_params({"swarm.nb_agents": 9})
    assert session.snapshot().config.swarm.v_ref == 2.0


def test_restart_with_new_agent_count(session):
    session.restart_with({"swarm.nb_agents": 9})
    assert wait_for(lambda: session.snapshot().pos.shape == (9, 3))
    assert session.status()["generation"] == 1


def test_finishes_at_end_time_and_records():
    live = LiveSession(load_config("swarmlab_default", {"sim.end_time": 1}), speed=math.inf)
    live.start()
    try:
        assert wait_for(lambda: live.status()["finished"])
        record = live.record()
        assert record.status == "done" and record.time[-1] == pytest.approx(1.0)
    finally:
        live.stop()


def test_divergence_pauses_with_the_reason():
    config = load_config(
        "open_sky",
        {
            "swarm.algorithm": "olfati_saber",
            "olfati_saber.b": 1e9,
            "olfati_saber.a": 1e9,
            "swarm.nb_agents": 5,
        },
    )
    live = LiveSession(config, speed=math.inf)
    messages = []
    live.on_event(messages.append)
    live.start()
    try:
        assert wait_for(lambda: live.status()["error"] is not None)
        assert "diverged" in live.status()["error"] and not live.status()["playing"]
        assert any("paused" in m for m in messages)
    finally:
        live.stop()


class FakeClock:
    """A wall clock that moves only when the test says so [s]."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def move(self, seconds: float) -> None:
        self.now += seconds


def test_real_time_pacing_follows_the_wall_clock():
    clock = FakeClock()
    live = LiveSession(load_config("swarmlab_default"), speed=2.0, clock=clock)
    live.start()
    try:
        dt = live.config.sim.dt
        play_for(live, clock.move, 0.5, step=0.05)  # half a wall second at 2x: 1 s simulated
        live.set_speed(2.0)  # a command round trip: the thread has looped since
        assert live.status()["time"] == pytest.approx(1.0, abs=dt / 2)  # and no further
    finally:
        live.stop()


def test_reset_paces_from_the_reset():
    clock = FakeClock()
    live = LiveSession(load_config("swarmlab_default"), speed=1.0, clock=clock)
    live.start()
    try:
        dt = live.config.sim.dt
        play_for(live, clock.move, 3.0)
        live.reset()
        play_for(live, clock.move, 0.5)  # after the reset, half a second is due, not 3.5
        live.set_speed(1.0)
        assert live.status()["time"] == pytest.approx(0.5, abs=dt / 2)
    finally:
        live.stop()


def test_a_stall_is_not_caught_up_by_racing():
    """After a stall (a kernel compiling: 5 s without a step) the swarm goes on at real time
    from where it stands instead of flying the missed 5 s at full speed."""
    clock = FakeClock()
    live = LiveSession(load_config("swarmlab_default"), speed=1.0, clock=clock)
    live.start()
    try:
        dt = live.config.sim.dt
        play_for(live, clock.move, 1.0)
        clock.move(5.0)  # the stall
        for _ in range(2):  # two command round trips: the thread has played a batch between
            live.set_params({})
        play_for(live, clock.move, 0.5)
        live.set_speed(1.0)  # a command round trip: the thread has looped since
        assert live.status()["time"] == pytest.approx(1.5, abs=dt / 2)  # not 6.5
        clock.move(0.9 * MAX_LAG)  # a short hiccup is still made up
        assert wait_for(lambda: live.status()["time"] >= 1.5 + 0.9 * MAX_LAG - dt)
    finally:
        live.stop()


def test_numba_compilations_are_counted():
    before = WATCH.finished
    numba.njit(lambda x: x + 1)(1)  # a new function: compiled, not loaded from the cache
    assert WATCH.finished > before and not WATCH.compiling(threading.get_ident())


def test_a_control_behind_a_compiling_kernel_answers_at_once(session):
    """While the simulation thread compiles (here: a step that says it compiles and waits),
    a control is refused with EngineCompiling after COMPILE_GRACE, not COMMAND_TIMEOUT; a
    compilation in another thread holds nothing back."""
    compiling, release = threading.Event(), threading.Event()
    take_step = session._take_step

    def a_step_that_compiles() -> bool:
        WATCH.on_start(None)
        compiling.set()
        try:
            release.wait(30)
        finally:
            WATCH.on_end(None)
        return take_step()

    session._take_step = a_step_that_compiles  # the session plays: its next step compiles
    try:
        assert compiling.wait(10)
        with pytest.raises(EngineCompiling, match="compiling a kernel"):
            session.set_params({"swarm.v_ref": 3.0})
    finally:
        release.set()
    session._take_step = take_step
    assert session.set_params({"swarm.v_ref": 3.0}).swarm.v_ref == 3.0  # taken once compiled
    WATCH.on_start(None)  # this (the caller's) thread compiling
    try:
        assert session.set_params({"swarm.v_ref": 2.0}).swarm.v_ref == 2.0
    finally:
        WATCH.on_end(None)


def test_speed_is_bounded():
    with pytest.raises(ValueError, match="speed"):
        LiveSession(load_config("swarmlab_default"), speed=-1)
