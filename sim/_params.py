"""Shared building blocks for the parameter models.

Every parameter is a pydantic field with a SwarmLab default, a unit, bounds, a short plain
title (the viewer's label: "Reference speed") and a one-line description (its hint).
``live=True`` declares that the field may change while a simulation runs (the viewer and the
REST API apply such changes between two steps); any other field needs a new run.

Two keys serve the viewer only and change nothing in validation: ``toggle``, the label of the
checkbox that switches an optional number on ("Limit the neighbourhood radius"), and
``gui_range``, the range of the viewer's slider and number box when it is narrower than the
field's bounds (see ``server.viewer.controls``).
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class FrozenModel(BaseModel):
    """Base of every parameter model: immutable, unknown keys are an error, and every float
    (in tuples and lists too) is finite: NaN and the infinities, which JSON cannot carry and
    ``1e309`` becomes, are refused. A field with no limit takes None for "unlimited"."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False
    )


def param(
    default: Any,
    description: str,
    *,
    title: str | None = None,
    unit: str = "",
    live: bool = False,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    toggle: str | None = None,
    gui_range: tuple[float, float] | None = None,
) -> Any:
    """A field with its title, unit and live flag (``x-unit``, ``x-live`` in the JSON schema).

    Args:
        title: a few plain words naming the parameter (the pydantic field title).
        toggle: for an optional number, the label of its on/off checkbox (``x-toggle``).
        gui_range: (low, high) of the viewer's slider, inside the bounds (``x-gui-range``);
            the viewer refuses values outside it.
    """
    extra: dict[str, Any] = {"x-unit": unit, "x-live": live}
    if toggle is not None:
        extra["x-toggle"] = toggle
    if gui_range is not None:
        low, high = (float(v) for v in gui_range)
        inside = (
            math.isfinite(low)
            and math.isfinite(high)
            and low < high
            and (ge is None or low >= ge)
            and (gt is None or low > gt)
            and (le is None or high <= le)
            and (lt is None or high < lt)
        )
        if not inside:
            raise ValueError(f"gui_range {gui_range} must lie inside the field's bounds")
        extra["x-gui-range"] = [low, high]
    return Field(
        default,
        title=title,
        description=description,
        ge=ge,
        gt=gt,
        le=le,
        lt=lt,
        json_schema_extra=extra,
    )


def _extra(model: type[BaseModel], name: str) -> dict[str, Any]:
    extra = model.model_fields[name].json_schema_extra
    return extra if isinstance(extra, dict) else {}


def is_param(model: type[BaseModel], name: str) -> bool:
    """Whether field ``name`` of ``model`` was made with :func:`param`."""
    return "x-live" in _extra(model, name)


def is_live(model: type[BaseModel], name: str) -> bool:
    """Whether field ``name`` of ``model`` was declared changeable during a run."""
    return bool(_extra(model, name).get("x-live"))


def unit_of(model: type[BaseModel], name: str) -> str:
    """The unit declared for field ``name`` of ``model`` ('' when dimensionless)."""
    return str(_extra(model, name).get("x-unit", ""))


def title_of(model: type[BaseModel], name: str) -> str:
    """The plain title of field ``name`` of ``model`` (its name in words when it has none)."""
    title = model.model_fields[name].title
    if title:
        return title
    words = name.strip("_").replace("_", " ")
    return words[:1].upper() + words[1:]


def toggle_of(model: type[BaseModel], name: str) -> str:
    """The label of the on/off checkbox of optional field ``name``."""
    toggle = _extra(model, name).get("x-toggle")
    return str(toggle) if toggle else f"Set the {title_of(model, name).lower()}"


def gui_range_of(model: type[BaseModel], name: str) -> tuple[float, float] | None:
    """The viewer's range of field ``name`` when declared (``gui_range``), else None."""
    value = _extra(model, name).get("x-gui-range")
    return None if value is None else (float(value[0]), float(value[1]))
