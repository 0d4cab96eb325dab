"""Failed credential checks per client address (server.access.FailureLimiter): the same
limit on both ports, one count for both, with an injected clock."""

import asyncio

import pytest
import websockets
from fastapi.testclient import TestClient
from websockets.asyncio.client import connect

from server.access import (
    FAILURE_BURST,
    FAILURE_REFILL,
    AccessPolicy,
    Credentials,
    FailureLimiter,
)
from server.api import create_app
from server.live import LiveSession
from server.settings import Settings
from server.viewer import Viewer
from sim.config import load_config
from tests.helpers import http_get

TOKEN = "presenter-secret"
CODE = "ABC234"
REMOTE = "192.0.2.7"
WRONG = Credentials(join="WRONG9")


class Clock:
    """A clock that moves only when told [s]."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def limited_policy(clock: Clock, **limiter) -> AccessPolicy:
    """Token and join code in force, failures timed by ``clock``; the test client's host
    name is allowed."""
    failures = FailureLimiter(clock=clock, **limiter)
    return AccessPolicy(TOKEN, "code", CODE, frozenset({"testserver"}), failures)


def test_an_address_is_held_back_after_its_burst_of_failures_and_regains_one_per_refill():
    clock = Clock()
    policy = limited_policy(clock)
    for _ in range(FAILURE_BURST):
        assert policy.decide(WRONG, REMOTE).status == 403
    held = policy.decide(WRONG, REMOTE)
    assert (held.status, held.retry_after) == (429, round(FAILURE_REFILL))
    assert policy.decide(Credentials(join=CODE), REMOTE).status == 429  # a right code too
    assert policy.decide(Credentials(token=TOKEN), REMOTE).status == 429
    assert policy.decide(WRONG, "192.0.2.8").status == 403  # another address
    assert policy.decide(WRONG).status == 403  # no address given: not counted
    clock.now += FAILURE_REFILL / 2
    assert policy.decide(WRONG, REMOTE).retry_after == round(FAILURE_REFILL / 2)
    clock.now += FAILURE_REFILL / 2
    assert policy.decide(Credentials(join=CODE), REMOTE).role == "audience"  # one regained
    assert policy.decide(WRONG, REMOTE).status == 403  # and spent on this guess
    assert policy.decide(WRONG, REMOTE).status == 429


def test_successes_and_missing_credentials_count_nothing():
    clock = Clock()
    policy = limited_policy(clock)
    for _ in range(5 * FAILURE_BURST):
        assert policy.decide(Credentials(join=CODE), REMOTE).role == "audience"
        assert policy.decide(Credentials(), REMOTE).status == 401
    anyone = AccessPolicy(TOKEN, "anyone", failures=FailureLimiter(clock=clock))
    for _ in range(5 * FAILURE_BURST):  # a join code is not checked: no guess
        assert anyone.decide(WRONG, REMOTE).role == "audience"
    assert AccessPolicy.open_local().decide(WRONG, REMOTE).role == "presenter"


def test_loopback_addresses_are_never_held_back():
    policy = limited_policy(Clock())
    for address in ("127.0.0.1", "::1", "127.0.0.2"):
        for _ in range(3 * FAILURE_BURST):
            assert policy.decide(Credentials(token="guess"), address).status == 403


def test_ipv6_addresses_count_per_64_network_and_memory_is_bounded():
    limiter = FailureLimiter(clock=Clock(), max_clients=3)
    for _ in range(FAILURE_BURST):
        limiter.record_failure("2001:db8:1:2::1")
    assert limiter.retry_after("2001:db8:1:2:ffff::9") > 0  # the same /64
    assert limiter.retry_after("2001:db8:1:3::1") == 0
    for n in range(3):
        limiter.record_failure(f"198.51.100.{n}")
    assert limiter.retry_after("2001:db8:1:2::1") == 0  # the oldest was forgotten


@pytest.fixture
def api(tmp_path):
    """An API guarded by token and join code, its policy's clock, and a client that comes
    from a remote address."""
    clock = Clock()
    policy = limited_policy(clock)
    settings = Settings(
        db_path=tmp_path / "runs.sqlite3",
        api_token=TOKEN,
        audience="code",
        join_code=CODE,
        workers=1,
    )
    with TestClient(create_app(settings, policy=policy), client=(REMOTE, 50000)) as client:
        yield client, clock


def test_the_api_answers_429_with_retry_after_once_an_address_failed_too_often(api):
    client, clock = api
    wrong = {"Cookie": "swarmlab_join=WRONG9"}
    for _ in range(FAILURE_BURST - 1):
        assert client.get("/api/runs", headers=wrong).status_code == 403
    assert client.get("/?join=WRONG9", follow_redirects=False).status_code == 403
    held = client.get("/api/runs", headers=wrong)
    assert held.status_code == 429 and held.headers["Retry-After"] == str(round(FAILURE_REFILL))
    assert "too many wrong" in held.json()["detail"]
    assert client.get("/?join=" + CODE, follow_redirects=False).status_code == 429
    assert client.get("/api/access", headers={"Cookie": f"swarmlab_join={CODE}"}).status_code == 429
    presenter = {"Authorization": f"Bearer {TOKEN}"}
    assert client.get("/api/presets", headers=presenter).status_code == 429
    assert client.get("/api/health").status_code == 200  # needs no credential
    clock.now += FAILURE_REFILL
    assert client.get("/api/runs", headers={"Cookie": f"swarmlab_join={CODE}"}).status_code == 200
    assert client.get("/api/presets", headers=presenter).status_code == 200


def test_the_api_documents_the_429(api):
    client, _ = api
    presenter = {"Authorization": f"Bearer {TOKEN}"}  # the documentation is the presenter's
    document = client.get("/openapi.json", headers=presenter).json()
    refusal = document["paths"]["/api/runs/{run_id}"]["get"]["responses"]["429"]
    assert "Retry-After" in refusal["headers"]
    queue_full = document["paths"]["/api/runs"]["post"]["responses"]["429"]["description"]
    assert queue_full.startswith("The run queue is full; or: Too many wrong")
    assert "429" in document["paths"]["/api/access"]["get"]["responses"]


def test_a_loopback_presenter_is_never_held_back(tmp_path):
    settings = Settings(db_path=tmp_path / "runs.sqlite3", api_token=TOKEN, workers=1)
    with TestClient(create_app(settings), client=("127.0.0.1", 50000)) as client:
        for _ in range(3 * FAILURE_BURST):
            assert (
                client.get("/api/presets", headers={"Cookie": "swarmlab_token=x"}).status_code
                == 403
            )
        presenter = {"Authorization": f"Bearer {TOKEN}"}
        assert client.get("/api/presets", headers=presenter).status_code == 200


@pytest.fixture
def viewer_and_api(tmp_path):
    """A viewer and an API sharing one policy (as ``swarmlab serve`` runs them), whose limiter
    holds back loopback addresses too, so that the tests' connections count."""
    clock = Clock()
    policy = limited_policy(clock, exempt=lambda address: False)
    config = load_config(None, {"swarm.nb_agents": 4, "map.enabled": False, "sim.end_time": 600})
    session = LiveSession(config)
    session.start()
    viewer = Viewer(session, port=0, policy=policy)
    viewer.start()
    settings = Settings(db_path=tmp_path / "runs.sqlite3", api_token=TOKEN, workers=1)
    app = create_app(settings, policy=policy)
    with TestClient(app, client=("127.0.0.1", 50000)) as api_client:
        yield viewer, api_client, clock
    viewer.stop()
    session.stop()


async def _handshake(url, cookie):
    headers = {"Cookie": cookie}
    async with connect(url, subprotocols=["viser-v1.1.1"], additional_headers=headers) as ws:
        return await asyncio.wait_for(ws.recv(), 20)


def test_the_viewer_port_and_the_api_count_failures_together(viewer_and_api):
    viewer, api_client, clock = viewer_and_api
    ws_url = viewer.url.replace("http://", "ws://") + "/"
    for _ in range(FAILURE_BURST // 2):
        assert http_get(viewer.url + "/?join=WRONG9")[0] == 403
    for _ in range(FAILURE_BURST - FAILURE_BURST // 2):
        assert (
            api_client.get("/api/runs", headers={"Cookie": "swarmlab_join=WRONG9"}).status_code
            == 403
        )
    status, headers = http_get(viewer.url + "/?join=" + CODE)
    assert status == 429 and headers["Retry-After"] == str(round(FAILURE_REFILL))
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        asyncio.run(_handshake(ws_url, f"swarmlab_join={CODE}"))
    assert refused.value.response.status_code == 429
    clock.now += FAILURE_REFILL
    assert http_get(viewer.url, {"Cookie": f"swarmlab_join={CODE}"})[0] == 200
    assert asyncio.run(_handshake(ws_url, f"swarmlab_token={TOKEN}"))
