"""What a class reads for the configuration: each key's title and unit, choice values in words.

The titles and units are those the config models declare (``sim._params.param``); the words
for choice values (registry names, ``Literal`` options) are this module's, and any other value
is humanised. The viewer's panels and messages, and through ``GET /api/labels`` the
dashboard, use them, so that a setting has one name wherever it is shown.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache
from typing import Any

from pydantic import BaseModel

from sim._params import title_of, unit_of
from sim.config import Config

OPTION_WORDS: dict[str, str] = {
    # registries
    "point_mass": "Point mass",
    "quadcopter": "Quadcopter",
    "fixed_wing": "Fixed wing",
    "vasarhelyi": "Vasarhelyi",
    "olfati_saber": "Olfati-Saber",
    # navigation modes
    "migration": "Migration",
    "goal": "Goal",
    "self_propulsion": "Self-propulsion",
    # cylinder layouts
    "shifted_grid": "Shifted grid (SwarmLab's city)",
    "grid": "Regular grid",
    "random_forest": "Random forest",
    "list": "Listed cylinders",
    # quirks
    "anti_alignment": "Anti-alignment (as SwarmLab codes it)",
    "alignment": "Alignment",
    "fixed": "Corrected",
    "swarmlab": "As in SwarmLab",
    # missions
    "controller": "Controller test",
    "path_follower": "Path follower",
    "path_manager": "Path manager",
    "path_planner": "Path planner",
    "fillet": "Lines with fillets",
    "dubins": "Dubins curves",
    "straight_rrt": "Straight lines through the city (RRT)",
    "line": "Line",
    "orbit": "Orbit",
    "cylinder": "Cylinders",
    "box": "Boxes",
    # tuning samplers
    "cmaes": "CMA-ES",
    "tpe": "TPE",
    "nsga2": "NSGA-II",
    "random": "Random",
}
"""Choice values (registry names, ``Literal`` options) in words; others are humanised."""

_UNIT_POWERS = str.maketrans({"2": "²", "3": "³", "4": "⁴", "6": "⁶", "8": "⁸"})


@dataclass(frozen=True)
class Label:
    """A config key for a person: its ``title`` ("Reference speed") and ``unit`` ("m/s")."""

    title: str
    unit: str


def humanise(name: str) -> str:
    """``"random_forest"`` as ``"Random forest"``."""
    words = str(name).strip("_").replace("_", " ")
    return words[:1].upper() + words[1:]


def option_word(value: Any) -> str:
    """A choice value in words (``"point_mass"``: ``"Point mass"``)."""
    return OPTION_WORDS.get(str(value)) or humanise(str(value))


def pretty_unit(unit: str) -> str:
    """``"m/s^2"`` as ``"m/s²"``."""
    return re.sub(r"\^(\d)", lambda m: m.group(1).translate(_UNIT_POWERS), unit)


@cache
def key_labels() -> dict[str, Label]:
    """The label of every dotted key of Config and MissionConfig (``"swarm.v_ref"``: ...)."""
    from sim.mission.config import MissionConfig

    out: dict[str, Label] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for name, info in model.model_fields.items():
            kind = info.annotation
            if isinstance(kind, type) and issubclass(kind, BaseModel):
                walk(kind, f"{prefix}{name}.")
            else:
                label = Label(title_of(model, name), pretty_unit(unit_of(model, name)))
                out.setdefault(f"{prefix}{name}", label)

    walk(Config, "")
    walk(MissionConfig, "")
    return out


@cache
def key_titles() -> dict[str, str]:
    """The title of every dotted key of Config and MissionConfig."""
    return {key: label.title for key, label in key_labels().items()}
