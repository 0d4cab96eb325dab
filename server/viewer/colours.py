"""Colours of the drones: SwarmLab's per-agent jet palette, a speed map, collisions in red."""

from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

ColourMode = Literal["per agent", "by speed"]
COLOUR_MODES: tuple[ColourMode, ...] = ("per agent", "by speed")

COLLISION_RED = np.array([230, 20, 20], dtype=np.uint8)
SELECTED = np.array([255, 200, 0], dtype=np.uint8)

Rgb = npt.NDArray[np.uint8]


def jet(values: npt.ArrayLike) -> Rgb:
    """(N,) values in [0, 1] to (N, 3) uint8 colours of MATLAB's jet map."""
    v = np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0)
    rgb = np.clip(1.5 - np.abs(4.0 * v[:, None] - np.array([3.0, 2.0, 1.0])), 0.0, 1.0)
    return (rgb * 255).astype(np.uint8)


def agent_colours(indices: npt.ArrayLike, n_colours: int = 16) -> Rgb:
    """SwarmLab's per-agent colours: index 0..n_colours-1 into a jet map of that size."""
    idx = np.asarray(indices, dtype=np.float64)
    return jet(idx / max(n_colours - 1, 1))


def drone_colours(
    mode: ColourMode,
    palette: Rgb,
    speed: npt.NDArray[np.float64],
    max_speed: float,
    colliding: npt.NDArray[np.bool_] | None,
) -> Rgb:
    """(N, 3) colours for ``mode``; agents in ``colliding`` are red when it is given.

    Args:
        palette: (N, 3) per-agent colours.
        speed: (N,) speeds [m/s]; ``max_speed`` [m/s] is the top of the speed map.
    """
    colours = palette.copy() if mode == "per agent" else jet(speed / max(max_speed, 1e-9))
    if colliding is not None:
        colours[colliding] = COLLISION_RED
    return colours


ALGORITHM_COLOURS: dict[str, tuple[tuple[int, int, int], str]] = {
    "vasarhelyi": ((31, 119, 180), "blue"),
    "olfati_saber": ((255, 127, 14), "orange"),
}
"""Each algorithm's colour and its name when two swarms fly side by side (scene and plots)."""
OTHER_ALGORITHMS = (((44, 160, 44), "green"), ((148, 103, 189), "purple"))
"""The first and second swarm's colours for an algorithm without a colour of its own."""


def algorithm_colour(name: str, group: int = 0) -> tuple[tuple[int, int, int], str]:
    """The colour (RGB 0-255) and its name of swarm ``group`` (0 or 1) flying ``name``."""
    return ALGORITHM_COLOURS.get(name, OTHER_ALGORITHMS[group % len(OTHER_ALGORITHMS)])


def algorithm_hex(name: str, group: int = 0) -> str:
    """The colour of :func:`algorithm_colour` as ``#rrggbb`` (for the plots)."""
    return "#{:02x}{:02x}{:02x}".format(*algorithm_colour(name, group)[0])


def group_colours(groups: npt.NDArray[np.int64], names: tuple[str, ...]) -> Rgb:
    """(N, 3) colours of drones by the algorithm of their swarm (``groups`` index ``names``)."""
    table = np.array([algorithm_colour(name, k)[0] for k, name in enumerate(names)])
    return table.astype(np.uint8)[groups]
