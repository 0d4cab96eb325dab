"""The registry of swarm algorithms, picked by name.

An algorithm is a pure function ``law(inp: AlgorithmInput) -> (N, 3) velocity command`` (NED,
m/s) registered with :func:`register_algorithm`. Adding one is one new module; see
docs/adding-an-algorithm.md for a complete example.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel

if TYPE_CHECKING:
    from sim.neighbours import Neighbours
    from sim.world import World


class SwarmView(Protocol):
    """The swarm parameters the built-in laws read. At run time ``AlgorithmInput.swarm`` is
    the whole ``swarm`` section (``sim.config.SwarmParams``), every field of it."""

    @property
    def d_ref(self) -> float: ...
    @property
    def v_ref(self) -> float: ...
    @property
    def u_ref(self) -> tuple[float, float, float]: ...
    @property
    def mode(self) -> str: ...
    @property
    def x_goal(self) -> tuple[float, float, float] | None: ...
    @property
    def r(self) -> float | None: ...
    @property
    def max_v(self) -> float | None: ...
    @property
    def max_a(self) -> float | None: ...
    @property
    def c_r(self) -> float: ...


class QuirkView(Protocol):
    """The quirk settings the built-in laws read. At run time ``AlgorithmInput.quirks`` is the
    whole ``quirks`` section (``sim.config.QuirkParams``)."""

    @property
    def friction(self) -> str: ...
    @property
    def olfati_saturation(self) -> bool: ...
    @property
    def olfati_velocity_matching(self) -> str: ...
    @property
    def olfati_arena_ramp(self) -> str: ...
    @property
    def olfati_z_up_geometry(self) -> bool: ...


@dataclass(frozen=True)
class AlgorithmInput:
    """What a swarm algorithm sees at one step (all agents read the same snapshot).

    Attributes:
        pos: (N, 3) positions, NED [m].
        vel: (N, 3) velocities, NED [m/s].
        neighbours: the directed neighbour sets of this step (spec §5).
        world: obstacles and arena.
        swarm: the swarm parameters (d_ref, v_ref, u_ref, r, max_v, max_a, ...).
        params: the algorithm's own parameter model (None if it has none).
        quirks: how SwarmLab's quirks are treated.
        dt: step [s].
        rng: generator for the optional velocity noise.
    """

    pos: npt.NDArray[np.float64]
    vel: npt.NDArray[np.float64]
    neighbours: Neighbours
    world: World
    swarm: SwarmView
    params: Any
    quirks: QuirkView
    dt: float
    rng: np.random.Generator


Law = Callable[[AlgorithmInput], npt.NDArray[np.float64]]


@dataclass(frozen=True)
class AlgorithmSpec:
    """A registered algorithm.

    Attributes:
        name: the name used in ``swarm.algorithm``.
        law: the command function.
        params_model: its parameter model, or None.
        section: the Config section holding its parameters for built-ins; plug-ins keep
            theirs in ``plugins.<name>``.
        modes: navigation modes it supports (``swarm.mode``).
        description: one line for listings.
    """

    name: str
    law: Law
    params_model: type[BaseModel] | None
    section: str | None
    modes: tuple[str, ...]
    description: str


_ALGORITHMS: dict[str, AlgorithmSpec] = {}


def register_algorithm(
    name: str,
    *,
    params_model: type[BaseModel] | None = None,
    modes: tuple[str, ...] = ("migration", "goal", "self_propulsion"),
    description: str = "",
    section: str | None = None,
) -> Callable[[Law], Law]:
    """Decorator registering ``law`` under ``name`` (re-registering a name replaces it)."""

    def decorate(law: Law) -> Law:
        doc = description or (law.__doc__ or "").strip().splitlines()[0:1]
        text = doc if isinstance(doc, str) else (doc[0] if doc else name)
        _ALGORITHMS[name] = AlgorithmSpec(name, law, params_model, section, modes, text)
        return law

    return decorate


def get_algorithm(name: str) -> AlgorithmSpec:
    """The algorithm registered as ``name``; the error lists the known names."""
    try:
        return _ALGORITHMS[name]
    except KeyError:
        raise ValueError(
            f"unknown algorithm {name!r}; known: {', '.join(known_algorithms())}"
        ) from None


def known_algorithms() -> list[str]:
    """Registered algorithm names, sorted."""
    return sorted(_ALGORITHMS)
