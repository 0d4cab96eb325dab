"""Shared building blocks for the parameter models.

Every parameter is a pydantic field with a SwarmLab default, a unit, bounds and a one-line
description. ``live=True`` declares that the field may change while a simulation runs (the
viewer and the REST API apply such changes between two steps); any other field needs a new run.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class FrozenModel(BaseModel):
    """Base of every parameter model: immutable, and unknown keys are an error."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def param(
    default: Any,
    description: str,
    *,
    unit: str = "",
    live: bool = False,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
) -> Any:
    """A field with its unit and live flag kept in the JSON schema (``x-unit``, ``x-live``)."""
    extra = {"x-unit": unit, "x-live": live}
    return Field(
        default, description=description, ge=ge, gt=gt, le=le, lt=lt, json_schema_extra=extra
    )


def is_live(model: type[BaseModel], name: str) -> bool:
    """Whether field ``name`` of ``model`` was declared changeable during a run."""
    extra = model.model_fields[name].json_schema_extra
    return bool(isinstance(extra, dict) and extra.get("x-live"))


def unit_of(model: type[BaseModel], name: str) -> str:
    """The unit declared for field ``name`` of ``model`` ('' when dimensionless)."""
    extra = model.model_fields[name].json_schema_extra
    return str(extra.get("x-unit", "")) if isinstance(extra, dict) else ""
