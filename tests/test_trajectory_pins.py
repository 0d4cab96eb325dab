"""Every preset and the pinned variants give today's bits (see tests/trajectory_pins.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim.parallel import set_threads, thread_setting
from tests.trajectory_pins import PINS, digest, fly, pin_of, this_platform, variants

DOCUMENT = json.loads(PINS.read_text())
ROWS = [pytest.param(name, preset, overrides, id=name) for name, preset, overrides in variants()]
LARGE = ("scaling_1024", "300 agents")
"""Swarms large enough for the kernels' threads (from 128 agents)."""


def test_every_variant_is_pinned():
    assert sorted(DOCUMENT["pins"]) == sorted(name for name, _, _ in variants())


def same_platform() -> None:
    if DOCUMENT["platform"] != this_platform():
        pytest.skip(f"pinned on {DOCUMENT['platform']}, this is {this_platform()}")


@pytest.mark.parametrize(("name", "preset", "overrides"), ROWS)
def test_a_pinned_run_gives_its_bits(name, preset, overrides):
    same_platform()
    check(name, pin_of(fly(preset, overrides)))


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("name", LARGE)
def test_the_bits_do_not_depend_on_the_threads(name, threads):
    """The thread policy picks the kernels' threads as a run goes; pinned, 1 or 2, the same."""
    same_platform()
    preset, overrides = next((p, o) for n, p, o in variants() if n == name)
    with thread_setting():
        set_threads(threads)
        check(name, pin_of(fly(preset, overrides)))


def check(name: str, pin: dict) -> None:
    expected = DOCUMENT["pins"][name]
    assert pin["steps"] == expected["steps"]
    assert pin["totals"] == expected["totals"]
    changed = [k for k, v in pin["arrays"].items() if expected["arrays"].get(k) != v]
    assert changed == [], f"{name}: these arrays changed bits"


def test_a_digest_sees_one_bit():
    values = np.linspace(0.0, 1.0, 7)
    nudged = values.copy()
    nudged[3] = np.nextafter(nudged[3], 2.0)
    assert digest(values) != digest(nudged)
    assert digest(values) != digest(values.reshape(7, 1))
