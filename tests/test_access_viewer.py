"""The viewer's side of the access model: the gate on the public port, the private viser
servers behind it, and what a presenter's and an audience's browser see and can do."""

import asyncio
import contextlib
import logging
import shutil
import socket
import threading
from types import SimpleNamespace

import msgspec
import pytest
import viser._tunnel
import viser._viser
import websockets
from websockets.asyncio.client import connect

from server.access import AccessPolicy
from server.live import LiveSession
from server.viewer import Viewer, gate
from sim.config import load_config
from tests.helpers import CHROMIUM, http_get, launch_chromium, running_viewer, wait_for

TOKEN = "presenter-secret"
CODE = "ABC234"
PROTOCOL = "viser-v1.1.1"


@pytest.fixture
def guarded():
    """A viewer with a token in force and an audience admitted by join code."""
    config = load_config(None, {"swarm.nb_agents": 12, "map.enabled": False, "sim.end_time": 600})
    with running_viewer(config, AccessPolicy(TOKEN, "code", CODE)) as viewer:
        yield viewer


def test_the_page_needs_a_credential_and_trades_a_url_token_for_a_cookie(guarded):
    url = guarded.url
    assert http_get(url)[0] == 401
    assert http_get(url + "/?join=WRONG9")[0] == 403
    assert http_get(url + "/?token=guess")[0] == 403
    status, headers = http_get(url + "/?token=" + TOKEN)
    assert status == 303 and headers["Location"] == "/"
    assert headers["Set-Cookie"].startswith(f"swarmlab_token={TOKEN};")
    assert http_get(url, {"Cookie": f"swarmlab_token={TOKEN}"})[0] == 200
    assert http_get(url, {"Cookie": f"swarmlab_join={CODE}"})[0] == 200
    assert http_get(url, {"Host": "evil.example", "Cookie": f"swarmlab_join={CODE}"})[0] == 400


async def _first_message(url, headers):
    async with connect(url, subprotocols=[PROTOCOL], additional_headers=headers) as socket:
        return await asyncio.wait_for(socket.recv(), 20)


def ws_url(viewer):
    return viewer.url.replace("http://", "ws://") + "/"


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({}, 401),
        ({"Cookie": "swarmlab_join=WRONG9"}, 403),
        ({"Cookie": f"swarmlab_token={TOKEN}", "Origin": "http://evil.example"}, 403),
    ],
)
def test_a_websocket_without_credential_or_from_a_foreign_origin_is_refused(
    guarded, headers, status
):
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        asyncio.run(_first_message(ws_url(guarded), headers))
    assert refused.value.response.status_code == status


def private_url(stage):
    return f"ws://127.0.0.1:{stage.server.get_port()}/"


@pytest.mark.parametrize("role", ["presenter", "audience"])
def test_the_private_viser_ports_refuse_a_connection_without_the_gate_secret_at_its_handshake(
    guarded, role
):
    stage = getattr(guarded, role)
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        asyncio.run(_first_message(private_url(stage), {}))  # no frame can be sent at all
    assert refused.value.response.status_code == 403
    wrong = {gate.GATE_HEADER: "guess"}
    with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
        asyncio.run(_first_message(private_url(stage), wrong))
    assert refused.value.response.status_code == 403
    page = f"http://127.0.0.1:{stage.server.get_port()}/"
    assert http_get(page)[0] == 403


def client_message(kind, **fields):
    """A message as viser's browser client encodes it (msgpack with its type name)."""
    return msgspec.msgpack.encode({"type": kind, **fields})


CAMERA = client_message(  # viser counts a client as connected from its first camera report
    "ViewerCameraMessage",
    wxyz=[1.0, 0.0, 0.0, 0.0],
    position=[0.0, -50.0, 30.0],
    fov=1.0,
    near=0.01,
    far=1000.0,
    image_height=600,
    image_width=800,
    look_at=[0.0, 0.0, 0.0],
    up_direction=[0.0, 0.0, 1.0],
)


async def _send_as(url, headers, message, done):
    """Connect, report a camera, send ``message``, and stay, reading as a browser does, until
    ``done()`` or 5 s pass (frames left unread would hold the client's own close 10 s)."""
    async with connect(url, subprotocols=[PROTOCOL], additional_headers=headers) as socket:
        await asyncio.wait_for(socket.recv(), 20)  # admitted and served
        await socket.send(CAMERA)
        await socket.send(message)
        end = asyncio.get_running_loop().time() + 5.0
        while not done() and asyncio.get_running_loop().time() < end:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(socket.recv(), 0.05)


def test_a_forged_control_message_from_the_audience_has_no_effect(guarded):
    session = guarded.session
    uuid = guarded.gui.controls.controls["swarm.v_ref"].handles[0]._impl.uuid
    before = session.config.swarm.v_ref

    def forged(value):
        return client_message("GuiUpdateMessage", uuid=uuid, updates={"value": value})

    audience = {"Origin": guarded.url, "Cookie": f"swarmlab_join={CODE}"}
    changed = lambda: session.config.swarm.v_ref != before  # noqa: E731
    asyncio.run(_send_as(ws_url(guarded), audience, forged(before + 2.0), changed))
    assert session.config.swarm.v_ref == before
    presenter = {"Origin": guarded.url, "Cookie": f"swarmlab_token={TOKEN}"}
    asyncio.run(_send_as(ws_url(guarded), presenter, forged(before + 1.0), changed))
    assert wait_for(lambda: session.config.swarm.v_ref == before + 1.0)  # the same, as presenter


async def _leave_unread(url, headers, arrived, released):
    """Connect, report a camera, run ``arrived()`` (in a thread), then send a close frame and
    read nothing more, so the TCP connection stays (a browser that left the network): whether
    ``released()`` turned true within 5 s, while websockets' close timeouts are 10 s."""
    async with connect(
        url, subprotocols=[PROTOCOL], additional_headers=headers, close_timeout=None
    ) as socket:
        await asyncio.wait_for(socket.recv(), 20)
        await socket.send(CAMERA)
        await asyncio.to_thread(arrived)
        socket.transport.pause_reading()  # the gate's answer to the close is never read
        closing = asyncio.create_task(socket.close(1001))
        try:
            return await asyncio.to_thread(wait_for, released, 5.0)
        finally:
            socket.transport.abort()
            await closing


def test_the_gate_relays_camera_and_gui_input_and_drops_the_rest_logging_each_type_once(caplog):
    messages = gate.ClientMessages()
    assert messages.admits("audience", CAMERA)
    assert messages.admits("presenter", client_message("GuiUpdateMessage", uuid="u", updates={}))
    upload = client_message("FileTransferStartUpload")
    with caplog.at_level(logging.INFO, logger=gate.__name__):
        for message in (upload, upload, upload, "a text frame", b"\xc1", msgspec.msgpack.encode(7)):
            assert not messages.admits("audience", message)
    assert messages.dropped == {
        ("audience", "FileTransferStartUpload"),
        ("audience", "text frame"),
        ("audience", "undecodable"),
    }
    assert caplog.text.count("FileTransferStartUpload") == 1
    for n in range(200):  # type names are the client's: their record is bounded
        assert not messages.admits("presenter", client_message(f"Made{n}"))
    assert len(messages.dropped) == gate.MAX_LOGGED_DROPS


@pytest.fixture
def share_service(monkeypatch):
    """viser's public share service moved to a loopback listener that counts (and closes) the
    connections it gets; every tunnel viser starts is recorded, in a thread (not a process)."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.05)
    connections: list[tuple[str, int]] = []
    stop = threading.Event()

    def accept():
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                peer, address = listener.accept()
                connections.append(address)
                peer.close()

    thread = threading.Thread(target=accept, daemon=True)
    thread.start()
    address = f"127.0.0.1:{listener.getsockname()[1]}"
    tunnels: list[str] = []

    class LoopbackTunnel(viser._tunnel.ViserTunnel):
        def __init__(self, share_domain: str, local_port: int) -> None:
            tunnels.append(share_domain)
            super().__init__(address, local_port)

    monkeypatch.setattr(viser._tunnel, "_is_multiprocess_ok", lambda: False)
    monkeypatch.setattr(viser._viser, "ViserTunnel", LoopbackTunnel)
    yield SimpleNamespace(tunnels=tunnels, connections=connections)
    stop.set()
    thread.join()
    listener.close()


SHARE_REQUEST = client_message("ShareUrlRequest")


def assert_no_tunnel(viewer, share_service):
    assert share_service.tunnels == [] and share_service.connections == []
    assert all(stage.server._share_tunnel is None for stage in viewer.stages)


async def _send_first(url, headers, messages, done):
    """Connect, send ``messages``, then a camera report, and read as a browser does until
    ``done()`` or 5 s pass: whether ``done()`` turned true while connected."""
    async with connect(url, subprotocols=[PROTOCOL], additional_headers=headers) as socket:
        await asyncio.wait_for(socket.recv(), 20)
        for message in messages:
            await socket.send(message)
        await socket.send(CAMERA)
        end = asyncio.get_running_loop().time() + 5.0
        while not done() and asyncio.get_running_loop().time() < end:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(socket.recv(), 0.05)
        return done()


@pytest.mark.parametrize("role", ["presenter", "audience"])
def test_a_share_request_straight_to_a_private_viser_server_starts_nothing(
    guarded, share_service, caplog, role
):
    refused = lambda: "refused a share-URL request" in caplog.text  # noqa: E731
    secret = {gate.GATE_HEADER: guarded.gate._secret}  # as if it came through the gate
    with caplog.at_level(logging.WARNING, logger=gate.__name__):
        asyncio.run(_send_as(private_url(getattr(guarded, role)), secret, SHARE_REQUEST, refused))
        assert refused()
    assert_no_tunnel(guarded, share_service)


@pytest.mark.parametrize("role", ["presenter", "audience"])
def test_a_forged_share_request_through_the_gate_is_dropped_and_the_connection_stays_usable(
    guarded, share_service, caplog, role
):
    """The issue's case: 30 requests (28 used to open a tunnel). Each is dropped, logged
    once; the camera report after them still arrives (viser counts the browser)."""
    cookie = f"swarmlab_token={TOKEN}" if role == "presenter" else f"swarmlab_join={CODE}"
    server = getattr(guarded, role).server
    counted = lambda: len(server.get_clients()) == 1  # noqa: E731
    headers = {"Origin": guarded.url, "Cookie": cookie}
    with caplog.at_level(logging.INFO, logger=gate.__name__):
        sent = _send_first(ws_url(guarded), headers, [SHARE_REQUEST] * 30, counted)
        assert asyncio.run(sent)
    assert (role, "ShareUrlRequest") in guarded.gate.messages.dropped
    assert caplog.text.count("ShareUrlRequest") == 1
    assert_no_tunnel(guarded, share_service)


def test_a_browser_that_leaves_frees_its_viser_client_and_sandbox_at_its_close_frame(
    guarded, monkeypatch
):
    monkeypatch.setattr(gate, "UPSTREAM_CLOSE_TIMEOUT", 60.0)  # no timeout of the gate helps
    audience = guarded.audience.server
    guarded.classroom.sandbox_switch.value = True

    def open_sandbox():
        assert wait_for(lambda: len(audience.get_clients()) == 1)
        (client,) = audience.get_clients().values()
        guarded.open_sandbox(client)
        assert guarded.sandboxes.get(client.client_id) is not None

    def released():
        return not audience.get_clients() and not guarded.sandboxes.sandboxes()

    headers = {"Origin": guarded.url, "Cookie": f"swarmlab_join={CODE}"}
    assert asyncio.run(_leave_unread(ws_url(guarded), headers, open_sandbox, released))


def test_an_exposed_viewer_needs_a_policy():
    config = load_config(None, {"swarm.nb_agents": 2, "map.enabled": False})
    with pytest.raises(ValueError, match="access policy"):
        Viewer(LiveSession(config), host="0.0.0.0", port=0)


@pytest.mark.slow  # about 20 s; tests/test_sandbox_browser.py checks the audience page too
@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_an_audience_page_shows_no_controls_and_the_presenter_page_does(guarded):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            audience = browser.new_context().new_page()
            audience.goto(f"{guarded.url}/?join={CODE}")
            audience.get_by_text("You are watching", exact=False).wait_for(timeout=30_000)
            assert audience.url.endswith("/")  # the code left the address bar for a cookie
            for name in ("Reset", "Pause", "Apply and restart", "Save live run to the store"):
                assert audience.get_by_role("button", name=name).count() == 0, name
            audience.close()  # one rendering page at a time on a small machine
            presenter = browser.new_context().new_page()
            presenter.goto(f"{guarded.url}/?token={TOKEN}")
            presenter.get_by_role("button", name="Reset").wait_for(timeout=30_000)
            presenter.get_by_role("button", name="Pause").click()
            assert wait_for(lambda: not guarded.session.status()["playing"])
        finally:
            browser.close()
    assert guarded.gate.messages.dropped == set()  # the gate passed all a real browser sent


def test_the_class_panel_shows_the_join_link_and_counts_the_audience(guarded):
    panel = guarded.classroom
    assert panel.viewers.content.startswith("**0 viewers**")
    audience = {"Origin": guarded.url, "Cookie": f"swarmlab_join={CODE}"}
    counted = lambda: panel.viewers.content.startswith("**1 viewer**")  # noqa: E731
    asyncio.run(_send_as(ws_url(guarded), audience, CAMERA, counted))
    assert counted() or wait_for(counted)


def test_a_qr_code_is_whole_modules_with_a_quiet_zone():
    from server.viewer.classroom import PIXELS_PER_MODULE, QUIET_ZONE, qr_image

    image = qr_image("http://192.168.1.20:8080/?join=ABC234")
    size = image.shape[0]
    assert image.shape == (size, size, 3) and size % PIXELS_PER_MODULE == 0
    border = QUIET_ZONE * PIXELS_PER_MODULE
    assert (image[:border] == 255).all() and (image[:, -border:] == 255).all()
    modules = image[border:-border:PIXELS_PER_MODULE, border:-border:PIXELS_PER_MODULE, 0]
    assert (modules[:7, 0] == 0).all()  # the finder pattern's dark edge, top left


def test_a_share_request_to_a_recording_server_starts_nothing(share_service, caplog):
    """The short-lived viser server that draws an exported recording refuses it too."""
    from server.viewer.recording import _recording_server

    server = _recording_server()
    try:
        refused = lambda: "refused a share-URL request" in caplog.text  # noqa: E731
        url = f"ws://127.0.0.1:{server.get_port()}/"
        with caplog.at_level(logging.WARNING, logger=gate.__name__):
            asyncio.run(_send_as(url, {}, SHARE_REQUEST, refused))
            assert refused()
        assert share_service.tunnels == [] and share_service.connections == []
        assert server._share_tunnel is None
    finally:
        server.stop()
