"""The live session: a simulation thread driven by queued commands."""

import math
import time

import pytest

from server.live import LiveSession
from sim.config import ConfigError, load_config
from tests.helpers import wait_for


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
    time.sleep(0.1)
    assert session.status()["step"] == frozen
    session.step(3)
    assert wait_for(lambda: session.status()["step"] == frozen + 3)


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


def test_real_time_pacing():
    live = LiveSession(load_config("swarmlab_default"), speed=1.0)
    live.start()
    try:
        time.sleep(0.5)
        t = live.status()["time"]
        assert 0.1 < t < 1.5  # paced near real time, not as fast as possible
    finally:
        live.stop()


def test_speed_is_bounded():
    with pytest.raises(ValueError, match="speed"):
        LiveSession(load_config("swarmlab_default"), speed=-1)
