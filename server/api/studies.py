"""``/api/studies``: start, follow and delete tuning studies, and fly their best configuration
live or as a stored run (presenter only).

A study is the body of a ``swarmlab tune`` file as JSON; it runs in the background (one at a
time, on the server's worker processes) and its folder sits beside the run store
(``<db name>-studies/ID``). Every configuration a study would run must fit the server's run
limits, and a study may hold at most :data:`MAX_RUNS` runs (trials x seeds). :func:`install`
adds the router to an app and stops the running study when the app shuts down.
"""

from __future__ import annotations

import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError

from server.api.deps import LiveDep, ManagerDep, SettingsDep
from server.api.errors import RETRY_AFTER, STORE_FULL, StrictJSONRoute, error_response
from server.api.guard import authorize
from server.api.study_schemas import (
    StudyAccepted,
    StudyApplied,
    StudyBestRun,
    StudyList,
    StudyPublic,
)
from server.runs import QueueFull, check_limits
from server.settings import Settings
from server.studies.executors import LocalExecutor
from server.studies.manager import Entry, StudyManager, StudyQueueFull
from server.studies.spec import SpecError, TuneSpec, check_spec
from sim.config import Config, ConfigError, preset_names

MAX_RUNS = 2000
"""Most runs (trials x seeds) of a study started over REST."""

NO_STUDY = {404: error_response("No study with this id")}
NO_BEST = {
    404: error_response("No study with this id, or no live simulation on this server"),
    409: error_response("The study has no finished trial yet"),
    422: error_response("The best configuration is past this server's limits"),
    503: error_response("The live simulation did not take the restart", headers=RETRY_AFTER),
}
NO_BEST_RUN = {
    202: {
        "description": "Queued: follow the run at `url` (also the Location header), then "
        "replay it with `POST open_in_viewer_url`",
        "headers": {"Location": {"description": "The run's URL", "schema": {"type": "string"}}},
    },
    404: error_response("No study with this id"),
    409: NO_BEST[409],
    422: NO_BEST[422],
    429: error_response("The run queue is full", headers=RETRY_AFTER),
    507: STORE_FULL,
}
TITLE_LENGTH: int = next(
    rule.max_length for rule in Config.model_fields["title"].metadata if hasattr(rule, "max_length")
)
"""Longest run title (``Config.title``'s limit)."""

router = APIRouter(prefix="/api/studies", tags=["studies"], route_class=StrictJSONRoute)
_create_lock = threading.Lock()


def manager_of(app: FastAPI) -> StudyManager:
    """The app's study manager, made on first use."""
    with _create_lock:
        manager = getattr(app.state, "studies", None)
        if manager is None:
            settings: Settings = app.state.settings
            root = settings.db_path.parent / f"{settings.db_path.stem}-studies"
            manager = StudyManager(root, lambda: LocalExecutor(settings.workers))
            app.state.studies = manager
        return manager


def install(app: FastAPI) -> None:
    """Serve ``/api/studies`` on ``app`` (presenter only) and stop its studies at shutdown."""
    app.include_router(router, dependencies=[Depends(authorize)])
    inner = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(app_: FastAPI) -> AsyncIterator[Any]:
        async with inner(app_) as state:
            try:
                yield state
            finally:
                manager = getattr(app_.state, "studies", None)
                if manager is not None:
                    await run_in_threadpool(manager.close)

    app.router.lifespan_context = lifespan


def spec_error(err: ConfigError) -> RequestValidationError:
    """A SpecError (lines ``field: reason``, quoted dotted keys kept whole) as a 422."""
    errors = []
    for line in str(err).splitlines():
        field, sep, msg = line.partition(": ")
        loc = ["body", *_parts(field)] if sep else ["body"]
        errors.append({"loc": loc, "msg": msg if sep else line, "type": "config_error"})
    return RequestValidationError(errors)


def _parts(field: str) -> list[str]:
    """``params."swarm.d_ref"`` -> ["params", "swarm.d_ref"]."""
    parts, current, quoted = [], "", False
    for char in field:
        if char == '"':
            quoted = not quoted
        elif char == "." and not quoted:
            parts.append(current)
            current = ""
        else:
            current += char
    return [*parts, current]


def checked(spec: TuneSpec, settings: Settings) -> TuneSpec:
    """The spec, checked as ``swarmlab tune`` checks it and within the server's limits; its
    base is a preset (a REST client names no file of the server)."""
    if spec.base not in preset_names():
        raise SpecError(f"base: unknown preset {spec.base!r}; known: {', '.join(preset_names())}")
    check_spec(spec)
    if spec.trials * len(spec.seeds) > MAX_RUNS:
        raise SpecError(f"trials: {spec.trials} x {len(spec.seeds)} seeds exceed {MAX_RUNS} runs")
    for where, values in (
        ("overrides", {}),
        ("params", {k: r.low for k, r in spec.params.items()}),
        ("params", {k: r.high for k, r in spec.params.items()}),
    ):
        try:
            check_limits(spec.config_for(values), settings)
        except ConfigError as err:
            lines = (f"{where}: {line}" for line in str(err).splitlines())
            raise SpecError("\n".join(lines)) from None
    return spec


@router.post(
    "",
    status_code=202,
    response_model=StudyAccepted,
    responses={
        202: {"description": "Queued: follow it at `url` (also the Location header)"},
        422: {
            "description": "A bad spec, each problem with its field: malformed JSON, an "
            "unknown field or key, a value of the wrong type or out of range, fields that do "
            "not fit together (a range whose low is not below its high, a sampler for the "
            "wrong number of objectives), a base that is not a preset, or a study past this "
            "server's limits (agents, duration, steps, samples, runs)"
        },
        429: error_response("Too many studies wait already", headers=RETRY_AFTER),
    },
)
def create_study(spec: TuneSpec, request: Request, response: Response) -> StudyAccepted:
    """Queue a tuning study (the body of a ``swarmlab tune`` file, as JSON)."""
    settings: Settings = request.app.state.settings
    try:
        checked(spec, settings)
    except ConfigError as err:
        raise spec_error(err) from None
    try:
        study_id = manager_of(request.app).submit(spec)
    except StudyQueueFull as err:
        raise HTTPException(429, str(err), headers={"Retry-After": "30"}) from None
    url = str(request.url_for("get_study", study_id=study_id))
    response.headers["Location"] = url
    return StudyAccepted(id=study_id, state="queued", url=url)


def _with_url(request: Request, item: dict[str, Any]) -> dict[str, Any]:
    return {**item, "url": str(request.url_for("get_study", study_id=item["id"]))}


@router.get("", response_model=StudyList)
def list_studies(request: Request) -> dict[str, Any]:
    """Every study, newest first: state, progress and best value."""
    return {"items": [_with_url(request, item) for item in manager_of(request.app).list()]}


@router.get("/{study_id}", response_model=StudyPublic, responses=NO_STUDY)
def get_study(study_id: str, request: Request) -> dict[str, Any]:
    """State, progress, spec, every finished trial, the best trial(s) and its preset, the
    Pareto front and the parameters' importance."""
    manager = manager_of(request.app)
    entry = manager.entry(study_id)
    if entry is None:
        raise HTTPException(404, f"no study {study_id!r}")
    return _with_url(request, manager.detail(entry))


@router.delete("/{study_id}", status_code=204, responses=NO_STUDY)
def delete_study(study_id: str, request: Request) -> Response:
    """Delete a study (a running one stops after its current batch of trials)."""
    if not manager_of(request.app).delete(study_id):
        raise HTTPException(404, f"no study {study_id!r}")
    return Response(status_code=204)


def _best_of(request: Request, study_id: str) -> tuple[Entry, dict[str, Any]]:
    """The study and its best trial: 404 for an unknown study, 409 before a trial ends."""
    manager = manager_of(request.app)
    entry = manager.entry(study_id)
    if entry is None:
        raise HTTPException(404, f"no study {study_id!r}")
    best = manager.detail(entry)["best"]
    if best is None:
        raise HTTPException(409, f"study {study_id!r} has no finished trial yet")
    return entry, best


@router.post("/{study_id}/apply", response_model=StudyApplied, responses=NO_BEST)
def apply_best(
    study_id: str, request: Request, live: LiveDep, settings: SettingsDep
) -> dict[str, Any]:
    """Restart the live session from t = 0 with the study's best configuration: its base, its
    overrides and the best trial's parameters (on the base's seed)."""
    entry, best = _best_of(request, study_id)
    try:
        config = entry.spec.config_for(best["params"])
        check_limits(config, settings)
        live.reset(config)
    except ConfigError as err:  # a server whose limits changed since the study ran
        raise HTTPException(422, str(err)) from None
    except TimeoutError as err:
        raise HTTPException(503, str(err), headers={"Retry-After": "1"}) from None
    return {
        "trial": best["trial"],
        "config": config.model_dump(mode="json"),
        "viewer_url": settings.resolved_viewer_url,
    }


def best_title(base_title: str, study_id: str, trial: int) -> str:
    """``<base title> · best of study ID, trial N``, the base title shortened to fit."""
    suffix = f" · best of study {study_id}, trial {trial}"
    room = TITLE_LENGTH - len(suffix)
    if len(base_title) > room:
        base_title = base_title[: room - 1] + "…"
    return base_title + suffix


def best_config(entry: Entry, best: dict[str, Any]) -> Config:
    """The study's best configuration (base, overrides, the best trial's parameters, on the
    base's seed) titled as the best of the study."""
    config = entry.spec.config_for(best["params"])
    title = best_title(config.title or entry.spec.base, entry.id, best["trial"])
    return entry.spec.config_for({**best["params"], "title": title})


@router.post(
    "/{study_id}/best-run", status_code=202, response_model=StudyBestRun, responses=NO_BEST_RUN
)
def best_run(
    study_id: str,
    request: Request,
    response: Response,
    runs: ManagerDep,
    settings: SettingsDep,
) -> dict[str, Any]:
    """Queue the study's best configuration as a stored run: its base, its overrides and the
    best trial's parameters on the base's seed, titled ``<base title> · best of study ID,
    trial N``. The run keeps the base as its preset and the overrides and parameters as its
    overrides; once it is done, ``POST open_in_viewer_url`` replays it in the 3D viewer."""
    entry, best = _best_of(request, study_id)
    try:
        config = best_config(entry, best)
        check_limits(config, settings)
    except ConfigError as err:  # a server whose limits changed since the study ran
        raise HTTPException(422, str(err)) from None
    overrides = {**entry.spec.overrides, **best["params"]}
    try:
        run_id = runs.submit(config, preset=entry.spec.base, overrides=overrides)
    except QueueFull as err:
        raise HTTPException(429, str(err), headers={"Retry-After": str(err.retry_after)}) from None
    url = str(request.url_for("get_run", run_id=run_id))
    response.headers["Location"] = url
    return {
        "id": run_id,
        "status": "queued",
        "trial": best["trial"],
        "title": config.title,
        "url": url,
        "page_url": f"{request.base_url}#/runs/{run_id}",
        "open_in_viewer_url": str(request.url_for("open_in_viewer", run_id=run_id)),
        "viewer_url": settings.resolved_viewer_url,
    }
