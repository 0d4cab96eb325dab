"""A stored run's name for a person, as the dashboard gives it (``web/app.js``, ``runName``):
its title (or its preset's name in words) and the settings it changed, with the words and
units of ``server.labels`` ("Lesson: repulsion · Reference distance 20 m")."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from server.labels import humanise, key_labels, option_word

_IDENTIFIER = re.compile(r"^[a-z][a-z0-9_]*$")


def setting(key: str, value: Any) -> str:
    """One changed setting in words: ``"Duration 30 s"``, ``"Flocking algorithm Olfati-Saber"``."""
    label = key_labels().get(key)
    title = label.title if label is not None else humanise(key.split(".")[-1])
    unit = label.unit if label is not None else ""

    def measured(text: str) -> str:
        return f"{text} {unit}" if unit else text

    def number(v: Any) -> str:
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    if isinstance(value, bool):
        text = "on" if value else "off"
    elif value is None:
        text = "off"
    elif isinstance(value, int | float):
        text = measured(number(value))
    elif isinstance(value, str):
        text = option_word(value)
    elif isinstance(value, list | tuple):
        text = measured(", ".join(number(v) for v in value))
    else:
        text = str(value)
    return f"{title} {text}"


def run_name(run: Mapping[str, Any], fallback: str) -> str:
    """The name of a stored run (a row of ``RunStore.get``): its title, else its preset in
    words, else ``fallback``, then the settings its overrides changed."""
    base = str(run.get("title") or run.get("preset") or fallback)
    if _IDENTIFIER.match(base):
        base = humanise(base)
    changes = [setting(key, value) for key, value in (run.get("overrides") or {}).items()]
    return f"{base} · {', '.join(changes)}" if changes else base
