"""Swarm algorithms: the registry, the two built-ins and the helpers plug-ins need.

A plug-in is one module: a parameter model (``FrozenModel`` with ``param`` fields) and a law
registered with ``register_algorithm`` (see docs/adding-an-algorithm.md).
"""

from sim._params import FrozenModel, param
from sim.algorithms import olfati_saber, vasarhelyi  # noqa: F401  (registers built-ins)
from sim.algorithms.common import add_noise, navigation_velocity, saturate
from sim.algorithms.registry import (
    AlgorithmInput,
    AlgorithmSpec,
    get_algorithm,
    known_algorithms,
    register_algorithm,
)

__all__ = [
    "AlgorithmInput",
    "AlgorithmSpec",
    "FrozenModel",
    "add_noise",
    "get_algorithm",
    "known_algorithms",
    "navigation_velocity",
    "param",
    "register_algorithm",
    "saturate",
]
