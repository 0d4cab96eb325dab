"""``/api/live``: the live simulation shown by the 3D viewer: read, steer, save as a run."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from server.api.columnar import columns, json_response, to_json_list
from server.api.columnar import window as time_window
from server.api.deps import LiveDep, SettingsDep, StoreDep
from server.api.errors import (
    RETRY_AFTER,
    STORE_FULL,
    StrictJSONRoute,
    config_error,
    error_response,
    series_names,
)
from server.api.guard import published
from server.api.limits import refuse_metrics_past_limit
from server.api.schemas import (
    ColumnarSeries,
    LiveAgents,
    LiveConfig,
    LiveParamsUpdate,
    LiveRestart,
    LiveStatus,
    RunAccepted,
    SeriesNames,
    validate_strict,
)
from server.runs import check_limits
from sim.config import ConfigError, apply_overrides

router = APIRouter(
    prefix="/api/live",
    tags=["live"],
    route_class=StrictJSONRoute,
    responses={404: error_response("This server has no live simulation")},
)

BUSY = {
    503: error_response(
        "The simulation thread did not take the control: it is compiling a kernel (answered "
        "after 1 s), or it did not take it within 10 s",
        headers=RETRY_AFTER,
    )
}

MAX_STEPS_PER_REQUEST = 10_000
"""Most steps one ``POST /api/live/step`` asks for (they run in batches, between which the
other controls are served)."""

T = TypeVar("T")


def _control(action: Callable[[], T]) -> T:
    """Run a control of the live session; 503 when its simulation thread does not take it."""
    try:
        return action()
    except TimeoutError as err:
        raise HTTPException(503, str(err), headers={"Retry-After": "1"}) from None


@router.get("", response_model=LiveStatus)
@published
def live_status(live: LiveDep) -> dict[str, Any]:
    """Playing or paused, time, speed, error, the latest metric sample and the config (all
    from one published state; never waits for the simulation)."""
    state = live.state()
    return {
        **state.status(),
        "metrics": state.snapshot.metrics,
        "config": state.snapshot.config.model_dump(mode="json"),
        "second_metrics": None if state.second is None else state.second.metrics,
    }


@router.get("/agents", response_model=LiveAgents)
def live_agents(live: LiveDep) -> Response:
    """Positions and velocities of every agent now (NED)."""
    snapshot = live.snapshot()
    return json_response(
        {
            "time": snapshot.time,
            "pos": to_json_list(snapshot.pos),
            "vel": to_json_list(snapshot.vel),
            "colliding": snapshot.colliding.tolist(),
        }
    )


@router.get("/metrics", response_model=ColumnarSeries)
def live_metrics(
    live: LiveDep,
    settings: SettingsDep,
    series: Annotated[
        SeriesNames | None,
        Query(description="Series to return (repeat or comma-separate; default: all)"),
    ] = None,
    max_points: Annotated[int | None, Query(ge=2, le=1_000_000)] = None,
    swarm: Annotated[
        Literal["first", "second"],
        Query(description="Which swarm's series when two fly side by side (compare)"),
    ] = "first",
) -> Response:
    """The series recorded since the last reset, columnar as ``/api/runs/{id}/metrics`` (as
    last published; never waits for the simulation); 413 past the response limit, naming the
    largest ``max_points`` that fits."""
    names = series_names(series)
    state = live.state()
    record = state.record
    if swarm == "second":
        if state.second_record is None:
            raise HTTPException(404, "swarm: one swarm flies (no compare.algorithm is set)")
        record = state.second_record
    data = {"time": record.time, **record.series}
    index = time_window(record.time, max_points=max_points)
    other_way = "or save the live run (POST /api/live/save) and export it"
    refuse_metrics_past_limit(len(index), len(names), settings.max_response_bytes, other_way)
    return json_response(columns(data, names, index))


@router.post("/play", response_model=LiveStatus, responses=BUSY)
def live_play(live: LiveDep) -> dict[str, Any]:
    """Resume stepping."""
    _control(live.play)
    return live_status(live)


@router.post("/pause", response_model=LiveStatus, responses=BUSY)
def live_pause(live: LiveDep) -> dict[str, Any]:
    """Stop stepping (steps requested and not taken are dropped); the state is kept."""
    _control(live.pause)
    return live_status(live)


@router.post("/step", response_model=LiveStatus, responses=BUSY)
def live_step(
    live: LiveDep, n: Annotated[int, Query(ge=1, le=MAX_STEPS_PER_REQUEST)] = 1
) -> dict[str, Any]:
    """Advance ``n`` steps (meant for a paused simulation): they run in batches after the
    answer; ``step`` in ``GET /api/live`` counts them."""
    _control(lambda: live.step(n))
    return live_status(live)


@router.post("/reset", response_model=LiveStatus, responses=BUSY)
def live_reset(live: LiveDep) -> dict[str, Any]:
    """Start over from t = 0 with the current configuration."""
    _control(live.reset)
    return live_status(live)


@router.patch(
    "/params",
    response_model=LiveConfig,
    responses={
        **BUSY,
        422: {
            "description": "Refused changes: an unknown or non-live key, a value of the wrong "
            "type or out of range, or values that do not fit the rest of the configuration"
        },
    },
)
def live_params(body: LiveParamsUpdate, live: LiveDep) -> dict[str, Any]:
    """Change live parameters (``swarm.v_ref``, ``swarm.d_ref``...) between two steps."""
    try:
        validate_strict(apply_overrides(live.config.model_dump(mode="python"), body.changes))
        config = _control(lambda: live.set_params(body.changes))
    except ConfigError as err:
        raise config_error(
            err, overrides=body.changes, loc=("body", "changes"), overrides_loc=("body", "changes")
        ) from None
    return {"config": config.model_dump(mode="json")}


@router.post(
    "/restart",
    response_model=LiveConfig,
    responses={
        **BUSY,
        422: {
            "description": "Refused changes: an unknown key, a value of the wrong type or out "
            "of range, fields that do not fit together, a swarm past this server's limits or "
            "one that cannot be built"
        },
    },
)
def live_restart(body: LiveRestart, live: LiveDep, settings: SettingsDep) -> dict[str, Any]:
    """Restart from t = 0 with changes to any field (agents, map, seed...).

    422 naming the reason when the changes are invalid, past the server's limits or the swarm
    cannot be built (agents that cannot be placed): the running simulation is then untouched.
    """
    try:
        config = validate_strict(
            apply_overrides(live.config.model_dump(mode="python"), body.overrides)
        )
        check_limits(config, settings)
        _control(lambda: live.reset(config))
    except ConfigError as err:
        raise config_error(err, overrides=body.overrides, loc=("body", "overrides")) from None
    return {"config": config.model_dump(mode="json")}


@router.post(
    "/save",
    status_code=201,
    response_model=RunAccepted,
    responses={201: {"description": "Stored as a done run"}, 507: STORE_FULL},
)
async def live_save(request: Request, live: LiveDep, store: StoreDep) -> RunAccepted:
    """Store what the live simulation recorded since its last reset as a ``done`` run (as
    last published, with the configuration it ran with; never waits for the simulation)."""
    record = live.record()
    run_id = await run_in_threadpool(store.save_record, record)
    return RunAccepted(id=run_id, status="done", url=str(request.url_for("get_run", run_id=run_id)))
