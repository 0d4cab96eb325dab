"""Request and response bodies, split by purpose (``*Create`` in, ``*Public`` out).

Floats in responses are :data:`Finite`: NaN and infinities (an undefined metric, an unlimited
speed) are sent as ``null``, since JSON has no such numbers.

Request bodies are read strictly, as their JSON schema says: a number is a JSON number, a
boolean ``true`` or ``false`` (``"0.1"`` or ``0`` for them is a 422, never coerced). The schema
of an overrides mapping lists every dotted key with the schema of its value.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from functools import cache
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationError,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from sim.config import Config, ConfigError, format_validation_error, live_keys, preset_names
from sim.metrics import METRIC_NAMES


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _epoch_to_datetime(value: Any) -> Any:
    if isinstance(value, int | float):
        return datetime.fromtimestamp(value, UTC)
    return value


Finite = Annotated[float | None, BeforeValidator(_finite_or_none)]
"""A float that is ``null`` when it is not finite."""

Timestamp = Annotated[datetime, BeforeValidator(_epoch_to_datetime)]

RunStatus = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]

MAX_OVERRIDES = 500
"""Most keys in one overrides mapping."""


def validate_strict(data: Mapping[str, Any]) -> Config:
    """A Config from plain data, read as JSON in pydantic's strict mode: no value is coerced
    (``"0.1"`` is not a number, ``0`` not a boolean). :class:`ConfigError` naming each field."""
    try:
        return Config.model_validate_json(json.dumps(data), strict=True)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err)) from None


def _inline(node: Any, defs: Mapping[str, Any]) -> Any:
    """``node`` with every local ``$ref`` replaced by the definition it names."""
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/"):
            rest = {k: v for k, v in node.items() if k != "$ref"}
            return {**_inline(defs[ref.rsplit("/", 1)[-1]], defs), **_inline(rest, defs)}
        return {k: _inline(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


@cache
def override_schemas() -> dict[str, dict[str, Any]]:
    """Every dotted key of a Config (``sim.dt``, ``quadcopter.battery.Q0``, and the sections
    themselves) with the JSON schema of its value."""
    schema = Config.model_json_schema()
    defs = schema.get("$defs", {})
    keys: dict[str, dict[str, Any]] = {}

    def visit(properties: Mapping[str, Any], prefix: str) -> None:
        for name, prop in properties.items():
            key = f"{prefix}{name}"
            ref = prop.get("$ref")
            if isinstance(ref, str):
                section = defs[ref.rsplit("/", 1)[-1]]
                keys[key] = {
                    "type": "object",
                    "description": f"The whole section {key}, its keys as in a configuration",
                }
                visit(section.get("properties", {}), f"{key}.")
            else:
                keys[key] = {k: v for k, v in _inline(prop, defs).items() if k != "default"}

    visit(schema["properties"], "")
    return keys


def overrides_schema(keys: Iterable[str] | None = None, *, plugins: bool = True) -> dict[str, Any]:
    """The JSON schema of an overrides mapping limited to ``keys`` (default: every key)."""
    known = override_schemas()
    names = list(known) if keys is None else list(keys)
    schema: dict[str, Any] = {
        "type": "object",
        "properties": {name: known[name] for name in names},
        "additionalProperties": False,
        "propertyNames": {"minLength": 1, "maxLength": 200},
        "maxProperties": MAX_OVERRIDES,
    }
    if plugins:
        schema["patternProperties"] = {
            r"^plugins\.[^.]+$": {
                "type": "object",
                "description": "The parameters of a plug-in algorithm (plugins.<algorithm>)",
            },
            r"^plugins\.[^.]+\..+$": {
                "description": "One parameter of a plug-in algorithm; the algorithm's model "
                "validates it"
            },
        }
    return schema


def _overrides(keys: Iterable[str] | None, description: str, *, plugins: bool = True) -> Any:
    return Annotated[
        dict[Annotated[str, Field(min_length=1, max_length=200)], Any],
        Field(max_length=MAX_OVERRIDES, description=description),
        WithJsonSchema({**overrides_schema(keys, plugins=plugins), "description": description}),
    ]


Overrides = _overrides(
    None,
    'Dotted keys and values, e.g. {"sim.end_time": 5, "swarm.nb_agents": 10}: any field of a '
    "configuration (`config`), or a whole section; validated together with the rest of the "
    "configuration and this server's limits",
)
LiveChanges = _overrides(
    live_keys(),
    'Dotted keys of live parameters and values, e.g. {"swarm.v_ref": 4}; the other fields need '
    "POST /api/live/restart",
    plugins=False,
)

PresetName = Annotated[str, WithJsonSchema({"type": "string", "enum": preset_names()})]
"""A shipped preset's name (a str, checked by the route: others are refused with a message)."""

SeriesColumn = Literal["time", *METRIC_NAMES]  # type: ignore[valid-type]

_NAME = "(?:" + "|".join(sorted(METRIC_NAMES, key=len, reverse=True)) + ")"
SERIES_PATTERN = f"^[ ,]*(?:{_NAME}(?: *,[ ,]*{_NAME})*)?[ ,]*$"
"""One ``series`` query value: metric names separated by commas (spaces around them and
empty items are ignored; nothing at all means every series)."""

SeriesNames = list[
    Annotated[
        str,
        WithJsonSchema(
            {
                "type": "string",
                "pattern": SERIES_PATTERN,
                "description": "Metric names, comma-separated: " + ", ".join(METRIC_NAMES),
            }
        ),
    ]
]
"""The ``series`` query parameter: repeated, each value one or several names."""


class RunCreate(BaseModel):
    """A run to start: a preset with overrides, or a full config (with optional overrides)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 5}}]
        },
    )

    preset: PresetName | None = Field(
        None, max_length=200, description="Name of a shipped preset (GET /api/presets)"
    )
    overrides: Overrides = {}
    config: Config | None = Field(
        None,
        description="A complete configuration (the same model as the presets); its fields "
        "are validated together and against this server's limits",
    )

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, value: str | None) -> str | None:
        if value is not None and value not in preset_names():
            raise ValueError(f"unknown preset {value!r}; known: {', '.join(preset_names())}")
        return value

    @field_validator("config", mode="before")
    @classmethod
    def _strict_config(cls, value: Any) -> Any:
        if isinstance(value, dict):
            return Config.model_validate_json(json.dumps(value), strict=True)
        return value

    @model_validator(mode="after")
    def _one_source(self) -> RunCreate:
        if self.preset is not None and self.config is not None:
            raise ValueError("give either preset or config, not both")
        return self


class RunAccepted(BaseModel):
    """Answer to a new run or a cancel: where to follow it."""

    id: str
    status: Literal["queued", "running", "done", "cancelled", "cancelling"]
    url: str


class MetricSummary(BaseModel):
    """Minimum, mean and final value of a series (NaN samples ignored)."""

    min: Finite
    mean: Finite
    final: Finite


class RunSummary(BaseModel):
    """One run in a listing."""

    id: str
    status: RunStatus
    source: Literal["rest", "live"]
    preset: str | None
    title: str
    algorithm: str
    dynamics: str
    nb_agents: int
    end_time: float
    seed: int
    progress: Finite = Field(description="Fraction of the run done, 0..1")
    error: str | None = Field(description="Why the run failed or was interrupted")
    created_at: Timestamp
    started_at: Timestamp | None
    finished_at: Timestamp | None
    wall_seconds: Finite
    overrides: dict[str, Any] = Field({}, description="The changes to the preset it came from")
    url: str


class RunPublic(RunSummary):
    """Everything about one run, without its series (see ``metrics`` and ``trajectory``)."""

    config: dict[str, Any] = Field(description="The resolved configuration")
    version: str | None = Field(description="Package version that ran it")
    steps: int | None
    sim_seconds: Finite
    real_time_factor: Finite = Field(description="Wall time / simulated time (lower is faster)")
    summary: dict[str, MetricSummary] | None
    totals: dict[str, Finite] | None = Field(description="Run-wide collision counts and minima")
    metrics_url: str
    trajectory_url: str
    viewer_url: str = Field(description="The run in the 3D viewer")


class RunList(BaseModel):
    """One page of runs, newest first."""

    items: list[RunSummary]
    total: int = Field(description="Runs matching the filters")
    limit: int
    offset: int


class PresetSummary(BaseModel):
    """A shipped scenario."""

    name: str
    title: str
    description: str
    algorithm: str
    nb_agents: int
    end_time: float


class PresetPublic(PresetSummary):
    """A scenario's file content and the configuration it resolves to."""

    data: dict[str, Any] = Field(description="The preset file as written (TOML as JSON)")
    config: dict[str, Any] = Field(description="Defaults plus the preset")


class Access(BaseModel):
    """What the caller may do (the access model, see the README)."""

    role: Literal["presenter", "audience"] | None = Field(
        description="The caller's role; null when refused"
    )
    audience: Literal["anyone", "code", "nobody"] = Field(
        description="Who may watch without the token"
    )
    open: bool = Field(description="No token in force: the local user is the presenter")
    reason: str = Field(description="Why the caller was refused, else empty")


class Health(BaseModel):
    """Liveness and load; ``degraded`` while the store cannot be written or a dispatcher
    thread is gone."""

    status: Literal["ok", "degraded"]
    version: str
    schema_version: int
    queued: int
    running: int
    workers: int
    workers_alive: int
    dispatchers_alive: int
    store_error: str | None = Field(
        None, description="The store's last failed write (file, what, why) until one succeeds"
    )
    live: bool


class LiveStatus(BaseModel):
    """The live simulation: controls, latest metric sample, configuration."""

    playing: bool
    time: float
    step: int
    end_time: float
    speed: Finite = Field(description="Simulated s per wall s (null: as fast as possible)")
    rtf: Finite = Field(description="Measured wall time / simulated time")
    error: str | None
    finished: bool
    generation: int = Field(description="Incremented by every reset")
    nb_agents: int
    metrics: dict[str, Finite]
    config: dict[str, Any]
    compare: str | None = Field(
        None, description="The second swarm's algorithm when two fly side by side, else null"
    )
    second_metrics: dict[str, Finite] | None = Field(
        None, description="The second swarm's latest metric sample (null with one swarm)"
    )


Vector = Annotated[list[Finite], Field(min_length=3, max_length=3)]
"""Three coordinates (north, east, down), ``null`` where not finite."""


class LiveAgents(BaseModel):
    """Positions and velocities of the live swarm, NED."""

    time: float
    pos: list[Vector] = Field(description="(N, 3) [m]")
    vel: list[Vector] = Field(description="(N, 3) [m/s]")
    colliding: list[bool]


class LiveParamsUpdate(BaseModel):
    """Live changes (``sim.config.live_keys()``), applied between two steps."""

    model_config = ConfigDict(extra="forbid")

    changes: LiveChanges


class LiveRestart(BaseModel):
    """Changes to any field; the live simulation restarts from t = 0 with them."""

    model_config = ConfigDict(extra="forbid")

    overrides: Overrides = {}


class LiveConfig(BaseModel):
    """The configuration that is (or will be, after the next step) in force."""

    config: dict[str, Any]


ColumnarSeries = dict[SeriesColumn, list[Finite]]
"""``{"time": [...], "order": [...], ...}``: one list per series, aligned on ``time``."""


class Trajectory(BaseModel):
    """Sampled positions and velocities of a run, NED."""

    time: list[Finite] = Field(description="(T,) [s]")
    pos: list[list[Vector]] = Field(description="(T, N, 3) [m]")
    vel: list[list[Vector]] = Field(description="(T, N, 3) [m/s]")
    colours: list[int] = Field(description="(N,) colour index 0..15 of each agent")


class ErrorBody(BaseModel):
    """The body of every error answer but a 422."""

    detail: str = Field(description="What was refused and why, in plain words")


class ValidationProblem(BaseModel):
    """One problem of a request refused with 422."""

    loc: list[str | int] = Field(
        description="Where: the request part (body, query, path), then the path inside it"
    )
    field: str = Field(
        description="The dotted path inside the request part ('' for the whole body)"
    )
    msg: str = Field(description="The reason")
    type: str = Field(description="A machine-readable kind of problem")


class ValidationErrorBody(BaseModel):
    """The body of a 422: every problem found in the request."""

    detail: list[ValidationProblem]
