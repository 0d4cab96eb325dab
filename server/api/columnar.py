"""Columnar JSON for series and trajectories: time windows, down-sampling, NaN as null."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
from fastapi import Response

from sim.metrics import METRIC_NAMES

JSON_NUMBER_BYTES = 25
"""Most bytes a number takes in this API's JSON, its comma included: a float64's shortest
repr is at most 24 characters (``-1.2345678901234567e-308``), an int64's 20, ``null`` 4."""

JSON_OBJECT_BYTES = 64
"""Bound on the keys and brackets of a trajectory object [bytes]."""


def window(
    time: npt.NDArray[np.float64],
    *,
    t_min: float | None = None,
    t_max: float | None = None,
    max_points: int | None = None,
) -> npt.NDArray[np.intp]:
    """Indices of the samples with ``t_min <= t <= t_max``, thinned to at most ``max_points``.

    Thinning keeps every k-th sample (k = ceil(n / max_points)) from the first one of the
    window, plus the last one, so the window's ends are always present.
    """
    keep = np.ones(time.shape, dtype=bool)
    if t_min is not None:
        keep &= time >= t_min
    if t_max is not None:
        keep &= time <= t_max
    index = np.flatnonzero(keep)
    if max_points is not None and len(index) > max_points:
        stride = math.ceil(len(index) / max_points)
        thinned = index[::stride]
        if thinned[-1] != index[-1]:
            thinned = np.append(thinned[: max_points - 1], index[-1])
        index = thinned
    return index


def to_json_list(values: npt.NDArray[Any]) -> list[Any]:
    """``values.tolist()`` with every non-finite entry as None."""
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        values = np.where(np.isfinite(values), values, None)
    return values.tolist()


def columns(
    data: Mapping[str, npt.NDArray[np.float64]], names: list[str], index: npt.NDArray[np.intp]
) -> dict[str, list[Any]]:
    """``{"time": [...], name: [...]}`` for ``names``, at ``index``."""
    out = {"time": to_json_list(data["time"][index])}
    for name in names:
        out[name] = to_json_list(data[name][index])
    return out


def unknown_series(names: list[str]) -> list[str]:
    """The names that are not metric series."""
    return [name for name in names if name not in METRIC_NAMES]


def split_names(values: list[str] | None) -> list[str]:
    """Series names from repeated and/or comma-separated query values (default: all)."""
    if not values:
        return list(METRIC_NAMES)
    names = [part.strip() for value in values for part in value.split(",") if part.strip()]
    return names or list(METRIC_NAMES)


def trajectory_json_bytes(frames: int, agents: int) -> int:
    """An upper bound on the size of a trajectory response [bytes] of ``frames`` samples of
    ``agents`` agents: per frame its time and two (agents, 3) arrays, then the colours."""
    vector = 3 * JSON_NUMBER_BYTES + 3  # "[x,y,z],"
    frame = JSON_NUMBER_BYTES + 2 * (agents * vector + 3)
    return frames * frame + agents * JSON_NUMBER_BYTES + JSON_OBJECT_BYTES


def frames_within(limit: int, agents: int) -> int:
    """The most frames of ``agents`` agents whose trajectory response fits ``limit`` bytes."""
    fixed = trajectory_json_bytes(0, agents)
    return max(0, (limit - fixed) // (trajectory_json_bytes(1, agents) - fixed))


def json_response(content: Any, *, status_code: int = 200) -> Response:
    """A JSON response from content already free of NaN (faster than validating a model)."""
    body = json.dumps(content, allow_nan=False, separators=(",", ":"))
    return Response(body, status_code=status_code, media_type="application/json")
