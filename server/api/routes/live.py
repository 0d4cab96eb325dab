"""``/api/live``: the live simulation shown by the 3D viewer: read, steer, save as a run."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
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
from server.api.limits import Slots, refuse_metrics_past_limit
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
from server.live import LiveSession
from server.runs import check_limits
from sim.config import Config, ConfigError, apply_overrides

router = APIRouter(
    prefix="/api/live",
    tags=["live"],
    route_class=StrictJSONRoute,
    responses={404: error_response("This server has no live simulation")},
)

MAX_LIVE_CONTROLS = 4
"""Most live controls in progress at once (play, pause, step, reset, params, restart); one more
is a 429 with ``Retry-After`` at once. A control waits for the simulation thread in a pool
thread: without the bound, a flood of them would hold every pool thread and starve the other
routes that run there (a run's status, the listing)."""

BUSY = {
    503: error_response(
        "The simulation thread did not take the control: it is compiling a kernel (answered "
        "after 1 s), or it did not take it within 10 s",
        headers=RETRY_AFTER,
    ),
    429: error_response(
        f"{MAX_LIVE_CONTROLS} live controls are in progress (MAX_LIVE_CONTROLS)",
        headers=RETRY_AFTER,
    ),
}

MAX_STEPS_PER_REQUEST = 10_000
"""Most steps one ``POST /api/live/step`` asks for (they run in batches, between which the
other controls are served)."""

T = TypeVar("T")


async def get_live_controls(request: Request) -> Slots:
    """The app's slots of live controls, made on first use (dependencies run on the event
    loop, one at a time: no two are made)."""
    state = request.app.state
    if getattr(state, "live_controls", None) is None:
        state.live_controls = Slots(MAX_LIVE_CONTROLS)
    return state.live_controls


ControlsDep = Annotated[Slots, Depends(get_live_controls)]


async def _control(controls: Slots, action: Callable[[], T]) -> T:
    """Run ``action`` (a control of the live session) in the thread pool holding a slot of
    ``controls``; 429 at once when all are taken, 503 when the simulation thread does not
    take it."""
    refusal = (
        f"{MAX_LIVE_CONTROLS} live controls are in progress (MAX_LIVE_CONTROLS): retry once "
        "one has answered"
    )
    with controls.take(refusal):
        try:
            return await run_in_threadpool(action)
        except TimeoutError as err:
            raise HTTPException(503, str(err), headers={"Retry-After": "1"}) from None


def _then_status(live: LiveSession, control: Callable[[], object]) -> Callable[[], dict[str, Any]]:
    """``control``, then the status it left (both in the thread that runs this)."""

    def run() -> dict[str, Any]:
        control()
        return live_status(live)

    return run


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
async def live_play(live: LiveDep, controls: ControlsDep) -> dict[str, Any]:
    """Resume stepping."""
    return await _control(controls, _then_status(live, live.play))


@router.post("/pause", response_model=LiveStatus, responses=BUSY)
async def live_pause(live: LiveDep, controls: ControlsDep) -> dict[str, Any]:
    """Stop stepping (steps requested and not taken are dropped); the state is kept."""
    return await _control(controls, _then_status(live, live.pause))


@router.post("/step", response_model=LiveStatus, responses=BUSY)
async def live_step(
    live: LiveDep,
    controls: ControlsDep,
    n: Annotated[int, Query(ge=1, le=MAX_STEPS_PER_REQUEST)] = 1,
) -> dict[str, Any]:
    """Advance ``n`` steps (meant for a paused simulation): they run in batches after the
    answer; ``step`` in ``GET /api/live`` counts them."""
    return await _control(controls, _then_status(live, lambda: live.step(n)))


@router.post("/reset", response_model=LiveStatus, responses=BUSY)
async def live_reset(live: LiveDep, controls: ControlsDep) -> dict[str, Any]:
    """Start over from t = 0 with the current configuration."""
    return await _control(controls, _then_status(live, live.reset))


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
async def live_params(
    body: LiveParamsUpdate, live: LiveDep, controls: ControlsDep
) -> dict[str, Any]:
    """Change live parameters (``swarm.v_ref``, ``swarm.d_ref``...) between two steps."""

    def change() -> Config:
        validate_strict(apply_overrides(live.config.model_dump(mode="python"), body.changes))
        return live.set_params(body.changes)

    try:
        config = await _control(controls, change)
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
async def live_restart(
    body: LiveRestart, live: LiveDep, settings: SettingsDep, controls: ControlsDep
) -> dict[str, Any]:
    """Restart from t = 0 with changes to any field (agents, map, seed...).

    422 naming the reason when the changes are invalid, past the server's limits or the swarm
    cannot be built (agents that cannot be placed): the running simulation is then untouched.
    """

    def restart() -> Config:
        config = validate_strict(
            apply_overrides(live.config.model_dump(mode="python"), body.overrides)
        )
        check_limits(config, settings)
        live.reset(config)  # builds the new swarm in this (pool) thread first
        return config

    try:
        config = await _control(controls, restart)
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
