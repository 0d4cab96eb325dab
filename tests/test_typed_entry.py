"""A number typed into a box applies once, when confirmed (server side, no browser).

The browser's script (``server/viewer/typed_entry.js``) sends a confirmed text through the
panel's hidden channel; these tests write that message into the channel as the browser would.
tests/test_viewer_browser.py types into the boxes of a real page, key by key.
"""

import itertools
import json

import pytest

from server.viewer.typed_entry import CHANNEL_LABEL, Refused, box_id, parse_number
from tests.helpers import wait_for

SENT = itertools.count(1)
"""The browser numbers its messages, so that the same text confirmed twice is a change."""


def confirm(controls, key, text):
    """What the browser sends when ``text`` typed into ``key``'s box is confirmed."""
    box = box_id(controls.controls[key].box)
    controls._typed._channel.value = json.dumps({"box": box, "text": text, "n": next(SENT)})


def test_a_typed_text_is_read_as_a_person_means_it():
    assert parse_number(" 7.5 ", integer=False) == 7.5
    assert parse_number("1e3", integer=True) == 1000 and parse_number("30.0", integer=True) == 30
    assert parse_number("-2", integer=False) == -2.0
    for text, words in (
        ("abc", '"abc" is not a number'),
        ("2,5", '"2,5" is not a number'),
        ("inf", '"inf" is not a number'),
        ("", "the box was left empty"),
        ("2.5", "2.5 is not a whole number"),
    ):
        with pytest.raises(Refused, match=words):
            parse_number(text, integer=True)
    with pytest.raises(Refused) as refused:
        parse_number("x" * 500, integer=False)
    assert len(str(refused.value)) < 60  # a long text is quoted short


def test_a_confirmed_value_in_range_applies_once(viewer, monkeypatch):
    controls = viewer.gui.controls
    changes = []
    set_params = viewer.session.set_params

    def recorded(change):
        changes.append(change)
        return set_params(change)

    monkeypatch.setattr(viewer.session, "set_params", recorded)
    confirm(controls, "swarm.v_ref", "7.5")
    assert changes == [{"swarm.v_ref": 7.5}]
    assert wait_for(lambda: viewer.session.snapshot().config.swarm.v_ref == 7.5)
    assert controls.controls["swarm.v_ref"].box.value == 7.5  # every browser shows it


@pytest.mark.parametrize(
    ("key", "text", "words"),
    [
        ("swarm.v_ref", "25", "Reference speed: 25 m/s is out of range; it must be from 0 to 20"),
        ("swarm.v_ref", "20.5", "Reference speed: 20.5 m/s is out of range"),
        ("swarm.v_ref", "1e9", "Reference speed: 1e+09 m/s is out of range"),
        ("swarm.v_ref", "abc", 'Reference speed: "abc" is not a number. It stays at'),
        ("swarm.d_ref", "", "Reference distance: the box was left empty. It stays at"),
        ("swarm.nb_agents", "2.5", "Number of drones: 2.5 is not a whole number. It stays at 12."),
    ],
)
def test_a_refused_text_leaves_the_setting_as_it_was_and_says_why(viewer, key, text, words):
    controls = viewer.gui.controls
    section, name = key.split(".")
    before = getattr(getattr(viewer.session.config, section), name)
    confirm(controls, key, text)
    assert words in controls.last_notice
    assert key in controls.last_error
    assert getattr(getattr(viewer.session.config, section), name) == before
    assert controls.pending == {}
    assert controls.controls[key].box.value == before


def test_a_restart_only_value_waits_for_apply_and_restart(viewer):
    controls = viewer.gui.controls
    confirm(controls, "swarm.nb_agents", "20")
    assert controls.pending == {"swarm.nb_agents": 20}
    assert viewer.session.config.swarm.nb_agents == 12


def test_the_migration_knob_takes_degrees(viewer):
    confirm(viewer.gui.controls, "swarm.u_ref", "270")  # SwarmLab's knob: east
    assert wait_for(lambda: viewer.session.snapshot().config.swarm.u_ref[1] == pytest.approx(1.0))


def test_a_message_the_server_cannot_read_is_ignored(viewer):
    controls = viewer.gui.controls
    channel = controls._typed._channel
    assert channel.label == CHANNEL_LABEL
    before = viewer.session.config.swarm.v_ref
    for junk in ("", "not json", "[1, 2]", '{"box": [1]}', '{"box": "nope", "text": "3"}', "7"):
        channel.value = junk
    box = box_id(controls.controls["swarm.v_ref"].box)
    channel.value = json.dumps({"box": box, "text": 3})  # not a text
    assert viewer.session.config.swarm.v_ref == before and controls.last_notice is None
