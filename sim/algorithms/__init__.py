"""Swarm algorithms: the registry and the two built-ins (Vasarhelyi, Olfati-Saber)."""

from sim.algorithms import olfati_saber, vasarhelyi  # noqa: F401  (registers built-ins)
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
    "get_algorithm",
    "known_algorithms",
    "register_algorithm",
]
