"""Request and response bodies, split by purpose (``*Create`` in, ``*Public`` out).

Floats in responses are :data:`Finite`: NaN and infinities (an undefined metric, an unlimited
speed) are sent as ``null``, since JSON has no such numbers.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator, model_validator

from sim.config import Config, preset_names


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

Overrides = Annotated[
    dict[Annotated[str, Field(min_length=1, max_length=200)], Any],
    Field(
        max_length=500,
        description='Dotted keys and values, e.g. {"sim.end_time": 5, "swarm.nb_agents": 10}',
    ),
]


class RunCreate(BaseModel):
    """A run to start: a preset with overrides, or a full config (with optional overrides)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"preset": "paper_vasarhelyi", "overrides": {"sim.end_time": 5}}]
        },
    )

    preset: str | None = Field(
        None, max_length=200, description="Name of a shipped preset (GET /api/presets)"
    )
    overrides: Overrides = {}
    config: Config | None = Field(
        None, description="A complete configuration (the same model as the presets)"
    )

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, value: str | None) -> str | None:
        if value is not None and value not in preset_names():
            raise ValueError(f"unknown preset {value!r}; known: {', '.join(preset_names())}")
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
    """Liveness and load."""

    status: Literal["ok"]
    version: str
    schema_version: int
    queued: int
    running: int
    workers: int
    workers_alive: int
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


class LiveAgents(BaseModel):
    """Positions and velocities of the live swarm, NED."""

    time: float
    pos: list[tuple[Finite, Finite, Finite]] = Field(description="(N, 3) [m]")
    vel: list[tuple[Finite, Finite, Finite]] = Field(description="(N, 3) [m/s]")
    colliding: list[bool]


class LiveParamsUpdate(BaseModel):
    """Live changes (``sim.config.live_keys()``), applied between two steps."""

    model_config = ConfigDict(extra="forbid")

    changes: Overrides


class LiveRestart(BaseModel):
    """Changes to any field; the live simulation restarts from t = 0 with them."""

    model_config = ConfigDict(extra="forbid")

    overrides: Overrides = {}


class LiveConfig(BaseModel):
    """The configuration that is (or will be, after the next step) in force."""

    config: dict[str, Any]


ColumnarSeries = dict[str, list[Finite]]
"""``{"time": [...], "order": [...], ...}``: one list per series, aligned on ``time``."""


class Trajectory(BaseModel):
    """Sampled positions and velocities of a run, NED."""

    time: list[Finite] = Field(description="(T,) [s]")
    pos: list[list[tuple[Finite, Finite, Finite]]] = Field(description="(T, N, 3) [m]")
    vel: list[list[tuple[Finite, Finite, Finite]]] = Field(description="(T, N, 3) [m/s]")
    colours: list[int] = Field(description="(N,) colour index 0..15 of each agent")
