"""The audience's panel: the running lesson in words, and the class's parts at once."""

import asyncio
import contextlib

import msgspec
import pytest
import zstandard
from websockets.asyncio.client import connect

from server.access import AccessPolicy
from server.viewer.audience import WATCHING, WHAT_TO_WATCH, lesson_text
from sim.config import load_config
from tests.helpers import running_viewer, wait_for

TOKEN = "presenter-secret"
CODE = "ABC234"
PROTOCOL = "viser-v1.1.1"


@pytest.fixture
def lesson():
    """A viewer running the repulsion lesson, its audience admitted by join code."""
    config = load_config("lesson_repulsion", {"swarm.nb_agents": 8})
    with running_viewer(config, AccessPolicy(TOKEN, "code", CODE)) as viewer:
        yield viewer


def test_every_lesson_says_what_to_watch():
    from server.viewer.lessons import lessons

    for found in lessons():
        assert load_config(found.preset).watch, found.preset


def test_the_lesson_text_has_the_title_the_description_and_what_to_watch():
    config = load_config("lesson_repulsion")
    text = lesson_text(config)
    assert text.startswith(f"### {config.title}\n\n{config.description}\n\n")
    assert text.endswith(f"**{WHAT_TO_WATCH}:** {config.watch}")
    assert lesson_text(load_config(None, {"title": ""})) == ""


def test_the_audience_panel_shows_the_running_lessons_title(lesson):
    panels = lesson.audience_panels
    title = lesson.session.config.title
    assert wait_for(lambda: title in panels.lesson.content)
    assert panels.lesson_folder.visible
    assert WHAT_TO_WATCH in panels.lesson.content


def _texts(frame: bytes) -> list[str]:
    """The markdown contents added or updated in one window viser sent."""
    size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + size])
    found = []
    for message in msgspec.msgpack.decode(inner)["messages"]:
        props = message.get("props") or message.get("updates") or {}
        if isinstance(props, dict) and isinstance(props.get("_markdown"), str):
            found.append(props["_markdown"])
    return found


async def _texts_without_a_camera(url: str, headers: dict[str, str], want: str) -> list[str]:
    """Connect as a browser that never reports its camera and read, for at most 20 s, until a
    markdown text holding ``want`` arrived; every text seen."""
    seen: list[str] = []
    async with connect(url, subprotocols=[PROTOCOL], additional_headers=headers) as socket:
        end = asyncio.get_running_loop().time() + 20.0
        while not any(want in text for text in seen):
            left = end - asyncio.get_running_loop().time()
            if left <= 0:
                break
            with contextlib.suppress(TimeoutError):
                frame = await asyncio.wait_for(socket.recv(), left)
                if isinstance(frame, bytes):
                    seen.extend(_texts(frame))
    return seen


def test_the_class_panel_reaches_a_browser_before_it_reports_a_camera(lesson):
    title = lesson.session.config.title
    assert wait_for(lambda: title in lesson.audience_panels.lesson.content)
    url = lesson.url.replace("http://", "ws://") + "/"
    headers = {"Origin": lesson.url, "Cookie": f"swarmlab_join={CODE}"}
    seen = asyncio.run(_texts_without_a_camera(url, headers, title))
    assert any(title in text for text in seen)
    assert any(text.startswith(WATCHING) for text in seen)
    assert lesson.audience.server.get_clients() == {}  # viser never counted it as connected
