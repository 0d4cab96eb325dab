"""Fixtures shared by several test modules."""

import pytest

from server.live import LiveSession
from server.viewer import Viewer
from sim.config import load_config


@pytest.fixture(scope="session", autouse=True)
def _testserver_is_a_known_host():
    """Starlette's TestClient sends ``Host: testserver``; the API accepts it as a named host
    (every other name but loopback is refused, as in production)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SWARMLAB_ALLOWED_HOSTS", '["testserver"]')
        yield


@pytest.fixture(scope="session", autouse=True)
def _data_folder_of_the_tests(tmp_path_factory):
    """The platform's data folder (where the run store and saved lessons go by default) is a
    temporary one: no test writes into the user's own."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_DATA_HOME", str(tmp_path_factory.mktemp("data-home")))
        yield


@pytest.fixture
def viewer():
    """A viewer on a free port over a live session of 12 point masses in open sky (speed 5x)."""
    config = load_config(None, {"swarm.nb_agents": 12, "map.enabled": False, "sim.end_time": 60})
    session = LiveSession(config, speed=5.0)
    session.start()
    view = Viewer(session, port=0)
    view.start()
    yield view
    view.stop()
    session.stop()
