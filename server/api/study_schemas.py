"""Bodies of ``/api/studies``: the answer to a new study, its summary and its detail.

The request body is the study file itself (:class:`server.studies.spec.TuneSpec`, as JSON).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

StudyState = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]


class StudyAccepted(BaseModel):
    """Answer to a new study: where to follow it."""

    id: str
    state: StudyState
    url: str


class StudySummary(BaseModel):
    """A study in the list: state, progress and best value so far."""

    id: str
    url: str
    title: str
    state: StudyState
    sampler: str
    objectives: list[str] = Field(description="Names of the objective values (maximised)")
    trials_done: int
    trials_total: int
    best_value: float | None = Field(description="Best value of the first objective so far")
    created: float = Field(description="Unix time [s]")
    error: str | None


class StudyTrial(BaseModel):
    """One finished trial: its objective values (None when it failed) and parameters."""

    trial: int
    state: str
    values: dict[str, float] | None
    params: dict[str, float]
    wall_seconds: float | None = Field(description="Simulation time of its runs [s]")
    where: str | None = Field(description="host:pid of the workers that ran it")


class StudyList(BaseModel):
    """Every study, newest first."""

    items: list[StudySummary]


class StudyPublic(StudySummary):
    """A study with its spec, trials, best trial(s) and the parameters' importance."""

    spec: dict[str, Any]
    trials: list[StudyTrial]
    best: StudyTrial | None
    pareto: list[StudyTrial] = Field(description="The Pareto front (several objectives)")
    importance: dict[str, float] = Field(
        description="Each parameter's importance for the first objective (PED-ANOVA)"
    )
    best_preset: dict[str, Any] | None = Field(
        description="The best trial as a preset (what best.toml holds)"
    )


class StudyApplied(BaseModel):
    """The live session now runs the study's best configuration, from t = 0."""

    trial: int = Field(description="The best trial, whose parameters are in force")
    config: dict[str, Any] = Field(description="The configuration the live session restarted with")
    viewer_url: str = Field(description="The live session in the 3D viewer")


class StudyBestRun(BaseModel):
    """The study's best configuration, queued as a stored run: follow it at ``url``, then
    replay it in the viewer with ``open_in_viewer_url``."""

    id: str = Field(description="The new run's id")
    status: Literal["queued"]
    trial: int = Field(description="The best trial, whose parameters the run has")
    title: str = Field(description="The run's title: '<base title> · best of study ID, trial N'")
    url: str = Field(description="The run (GET /api/runs/{id}); also the Location header")
    page_url: str = Field(description="The run's page in the dashboard")
    open_in_viewer_url: str = Field(
        description="POST here once the run is done to replay it in the 3D viewer"
    )
    viewer_url: str = Field(description="The 3D viewer")
