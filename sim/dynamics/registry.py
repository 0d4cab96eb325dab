"""The registry of agent dynamics, picked by name.

A dynamics model turns a velocity command (N, 3) into the next state:
``step(state, command, dt, config) -> state``, and builds the initial state from positions:
``init(pos, config) -> state``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from sim.state import SwarmState

if TYPE_CHECKING:
    from sim.realism.params import RealismParams
    from sim.vehicles.quadcopter.params import QuadcopterParams


class DynamicsConfig(Protocol):
    """The configuration sections the built-in dynamics read. At run time ``config`` is the
    whole run configuration (``sim.config.Config``)."""

    @property
    def quadcopter(self) -> QuadcopterParams: ...
    @property
    def realism(self) -> RealismParams: ...


StepFn = Callable[[SwarmState, npt.NDArray[np.float64], float, DynamicsConfig], SwarmState]
InitFn = Callable[[npt.NDArray[np.float64], DynamicsConfig], SwarmState]


@dataclass(frozen=True)
class DynamicsSpec:
    """A registered dynamics model (name, initial state, step, one-line description)."""

    name: str
    init: InitFn
    step: StepFn
    description: str


_DYNAMICS: dict[str, DynamicsSpec] = {}


def register_dynamics(spec: DynamicsSpec) -> DynamicsSpec:
    """Register ``spec`` under its name (re-registering replaces it)."""
    _DYNAMICS[spec.name] = spec
    return spec


def get_dynamics(name: str) -> DynamicsSpec:
    """The dynamics registered as ``name``; the error lists the known names."""
    try:
        return _DYNAMICS[name]
    except KeyError:
        raise ValueError(
            f"unknown dynamics {name!r}; known: {', '.join(known_dynamics())}"
        ) from None


def known_dynamics() -> list[str]:
    """Registered dynamics names, sorted."""
    return sorted(_DYNAMICS)
