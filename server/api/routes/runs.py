"""``/api/runs``: submit, list, read, export, cancel and delete runs."""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any, Literal

import anyio
import numpy as np
from fastapi import APIRouter, HTTPException, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import StreamingResponse

from server.api.columnar import (
    columns,
    frames_within,
    json_response,
    to_json_list,
    trajectory_json_bytes,
)
from server.api.columnar import window as time_window
from server.api.deps import HeavyReadsDep, ManagerDep, SettingsDep, StoreDep
from server.api.errors import (
    RETRY_AFTER,
    STORE_FULL,
    StrictJSONRoute,
    config_error,
    error_response,
    series_names,
)
from server.api.guard import published
from server.api.limits import (
    analysis_json_bytes,
    csv_bytes,
    largest_fitting,
    refuse_metrics_past_limit,
    refuse_past_limit,
)
from server.api.schemas import (
    ColumnarSeries,
    RunAccepted,
    RunCreate,
    RunList,
    RunPublic,
    RunStatus,
    RunSummary,
    SeriesNames,
    Trajectory,
    validate_strict,
)
from server.export import write_run_folder
from server.links import display_host
from server.run_names import run_name
from server.runs import QueueFull, check_limits
from server.settings import Settings
from server.store import FINAL_STATUSES, READ_BUFFER_BYTES, BlobFile
from sim.config import Config, ConfigError, apply_overrides, read_preset, validate_config
from sim.maps import world_of
from sim.metrics import METRIC_NAMES

NO_RUN = {404: error_response("No run with this id")}
NO_RESULTS = {
    404: error_response(
        "No run with this id, or the run (failed, cancelled or interrupted) kept no results"
    ),
    409: error_response("The run is queued or running: its results come at its end"),
}

router = APIRouter(prefix="/api/runs", tags=["runs"], route_class=StrictJSONRoute)

MAX_ANALYSIS_POINTS = 100_000
"""Largest ``max_points`` of ``/analysis``."""
DEFAULT_ANALYSIS_POINTS = 2000
"""``max_points`` of ``/analysis`` when none is asked for (fewer if they do not fit)."""

TimeBound = Annotated[float | None, Query(allow_inf_nan=False, description="[s]")]

EXPORT_FILES = {
    "csv": ("metrics.csv", "text/csv"),
    "npz": ("trajectory.npz", "application/octet-stream"),
    "json": ("config.json", "application/json"),
}


def resolve_config(body: RunCreate, settings: Settings) -> Config:
    """The config a request describes, within the server's limits (422 naming the field).

    Every value is read strictly (:func:`~server.api.schemas.validate_strict`): a value of the
    wrong JSON type is refused, never coerced.
    """
    try:
        if body.config is not None:
            config = body.config
            if body.overrides:
                data = apply_overrides(config.model_dump(mode="python"), body.overrides)
                config = validate_strict(data)
        else:
            base = read_preset(body.preset) if body.preset is not None else {}
            config = validate_strict(apply_overrides(base, body.overrides))
        check_limits(config, settings)
    except ConfigError as err:
        raise config_error(err, overrides=body.overrides) from None
    return config


def _public(request: Request, run: dict[str, Any], manager: ManagerDep) -> dict[str, Any]:
    url = str(request.url_for("get_run", run_id=run["id"]))
    out = {**run, "url": url}
    if run["status"] == "running":
        out["progress"] = manager.progress(run["id"]) or run["progress"]
    return out


SUBMIT_LIMITER = anyio.CapacityLimiter(2)
"""Threads queueing runs at once: further POSTs wait without a thread, so that a flood of them
leaves the thread pool (and the GIL) to the reads."""


@router.post(
    "",
    status_code=202,
    response_model=RunAccepted,
    responses={
        202: {
            "description": "Queued: follow it at `url` (also the Location header)",
            "headers": {"Location": {"description": "The run's URL", "schema": {"type": "string"}}},
        },
        422: {
            "description": "Refused input: malformed JSON, an unknown preset or key, a value "
            "of the wrong type or out of range, fields that do not fit together (a sample "
            "period that is not a whole number of steps...) or a run past this server's "
            "limits (agents, duration, steps, samples)"
        },
        429: error_response("The run queue is full", headers=RETRY_AFTER),
        507: STORE_FULL,
    },
)
async def create_run(
    body: RunCreate,
    request: Request,
    response: Response,
    manager: ManagerDep,
    settings: SettingsDep,
) -> RunAccepted:
    """Queue a run from a preset plus overrides, or from a full config; it runs in a worker.

    429 with ``Retry-After`` when the queue is full; 507 when the store's results fill its
    quota.
    """

    def submit() -> str:
        config = resolve_config(body, settings)
        return manager.submit(config, preset=body.preset, overrides=body.overrides)

    try:
        run_id = await anyio.to_thread.run_sync(submit, limiter=SUBMIT_LIMITER)
    except QueueFull as err:
        raise HTTPException(429, str(err), headers={"Retry-After": str(err.retry_after)}) from None
    url = str(request.url_for("get_run", run_id=run_id))
    response.headers["Location"] = url
    return RunAccepted(id=run_id, status="queued", url=url)


@router.get("", response_model=RunList)
@published
def list_runs(
    request: Request,
    store: StoreDep,
    manager: ManagerDep,
    status: RunStatus | None = None,
    algorithm: Annotated[str | None, Query(max_length=100)] = None,
    preset: Annotated[str | None, Query(max_length=200)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=10_000_000)] = 0,
) -> dict[str, Any]:
    """Runs newest first, filtered by status, algorithm and preset, one page at a time."""
    rows, total = store.list(
        status=status, algorithm=algorithm, preset=preset, limit=limit, offset=offset
    )
    items = [RunSummary.model_validate(_public(request, row, manager)) for row in rows]
    return {"items": items, "total": total, "limit": limit, "offset": offset}


def _get(store: StoreDep, run_id: str) -> dict[str, Any]:
    run = store.get(run_id)
    if run is None:
        raise HTTPException(404, f"no run {run_id!r}")
    return run


def _require_results(run: dict[str, Any]) -> None:
    if run["status"] in ("queued", "running"):
        raise HTTPException(409, f"run {run['id']} is {run['status']}; results come at its end")


@router.get("/{run_id}", response_model=RunPublic, responses=NO_RUN)
@published
async def get_run(
    run_id: str, request: Request, store: StoreDep, manager: ManagerDep, settings: SettingsDep
) -> dict[str, Any]:
    """Status, progress, resolved config and seed, version, timings and metric summaries."""
    # On the event loop: one row by its key (about 0.1 ms; WAL, so never behind a writer).
    # In the thread pool it took two hand-offs between threads (the endpoint, then its
    # answer's validation), each a wake-up that waits for a core on a busy machine.
    run = _public(request, _get(store, run_id), manager)
    sim_seconds, wall = run["sim_seconds"], run["wall_seconds"]
    run["real_time_factor"] = wall / sim_seconds if sim_seconds and wall is not None else None
    run["metrics_url"] = str(request.url_for("get_metrics", run_id=run_id))
    run["trajectory_url"] = str(request.url_for("get_trajectory", run_id=run_id))
    run["viewer_url"] = viewer_link(settings, request)
    run["analysis_url"] = str(request.url_for("get_analysis", run_id=run_id))
    return run


TOO_LARGE = error_response(
    "The answer would pass SWARMLAB_MAX_RESPONSE_BYTES; the detail names the largest "
    "value of the parameter that fits"
)
BUSY = error_response("SWARMLAB_MAX_HEAVY_READS large reads are in progress", headers=RETRY_AFTER)


@router.get(
    "/{run_id}/metrics",
    response_model=ColumnarSeries,
    responses={
        **NO_RESULTS,
        413: TOO_LARGE,
        422: {"description": "A bad query: an unknown series, t_max below t_min..."},
        429: BUSY,
    },
)
@published
def get_metrics(
    run_id: str,
    store: StoreDep,
    settings: SettingsDep,
    heavy_reads: HeavyReadsDep,
    series: Annotated[
        SeriesNames | None,
        Query(description="Series to return (repeat or comma-separate; default: all)"),
    ] = None,
    t_min: TimeBound = None,
    t_max: Annotated[
        float | None, Query(allow_inf_nan=False, description="[s], not below t_min")
    ] = None,
    max_points: Annotated[int | None, Query(ge=2, le=1_000_000)] = None,
) -> Response:
    """Metric time series, columnar: ``{"time": [...], "order": [...], ...}``; NaN is null.

    413 when the answer would pass the response limit (the detail names the largest
    ``max_points`` that fits); 429 when it is large and the heavy reads are all taken.
    """
    names = series_names(series)
    if t_min is not None and t_max is not None and t_min > t_max:
        raise RequestValidationError(
            [{"loc": ("query", "t_max"), "msg": "t_max must not be below t_min", "type": "value"}]
        )
    run = _get(store, run_id)
    _require_results(run)
    data = store.series(run_id)
    if data is None:
        raise HTTPException(404, f"run {run_id} has no series ({run['status']}: {run['error']})")
    index = time_window(data["time"], t_min=t_min, t_max=t_max, max_points=max_points)
    size = refuse_metrics_past_limit(
        len(index),
        len(names),
        settings.max_response_bytes,
        f"ask for fewer series, or download them whole with GET /api/runs/{run_id}/export"
        "?format=csv",
    )
    with heavy_reads.hold(size, f"the metrics of run {run_id}"):
        return json_response(columns(data, names, index))


@router.get(
    "/{run_id}/trajectory",
    response_model=Trajectory,
    responses={
        **NO_RESULTS,
        413: error_response(
            "The answer would pass SWARMLAB_MAX_RESPONSE_BYTES; the detail names the largest "
            "max_frames that fits and the NPZ export"
        ),
        429: BUSY,
    },
)
def get_trajectory(
    run_id: str,
    store: StoreDep,
    settings: SettingsDep,
    heavy_reads: HeavyReadsDep,
    max_frames: Annotated[int | None, Query(ge=2, le=1_000_000)] = None,
    t_min: TimeBound = None,
    t_max: TimeBound = None,
) -> Response:
    """Sampled positions and velocities (NED), thinned to ``max_frames`` samples on request.

    413 when the answer would pass the server's response limit: the detail names the largest
    ``max_frames`` that fits and the NPZ export, which has no limit. 429 when it is large and
    the heavy reads are all taken.
    """
    run = _get(store, run_id)
    _require_results(run)
    trajectory = store.open_trajectory(run_id)
    if trajectory is None:
        raise HTTPException(404, f"run {run_id} has no trajectory ({run['status']})")
    with trajectory:
        time = trajectory.time[: trajectory.frames]
        index = time_window(time, t_min=t_min, t_max=t_max, max_points=max_frames)
        _check_response_size(run_id, len(index), trajectory.agents, settings.max_response_bytes)
        size = trajectory_json_bytes(len(index), trajectory.agents)
        with heavy_reads.hold(size, f"the trajectory of run {run_id}"):
            return json_response(
                {
                    "time": to_json_list(time[index]),
                    "pos": to_json_list(trajectory.frames_of("pos", index)),
                    "vel": to_json_list(trajectory.frames_of("vel", index)),
                    "colours": trajectory.colours.tolist(),
                }
            )


def _check_response_size(run_id: str, frames: int, agents: int, limit: int) -> None:
    """413 when a trajectory answer of ``frames`` x ``agents`` may pass ``limit`` bytes."""
    size = trajectory_json_bytes(frames, agents)
    if size <= limit:
        return
    fit = frames_within(limit, agents)
    ask = f"ask for max_frames={fit} or fewer, or" if fit >= 2 else "even 2 frames do not fit;"
    raise HTTPException(
        413,
        f"the trajectory of {frames} frames x {agents} agents may take up to {size:,} bytes "
        f"of JSON, past this server's limit of {limit:,} bytes (SWARMLAB_MAX_RESPONSE_BYTES); "
        f"{ask} download it whole with "
        f"GET /api/runs/{run_id}/export?format=npz",
    )


@router.get(
    "/{run_id}/analysis",
    response_model=dict[str, Any],
    responses={
        200: {"description": "Series, reference lines, top-view trajectories and cylinders"},
        **NO_RESULTS,
        413: TOO_LARGE,
        429: BUSY,
    },
)
def get_analysis(
    run_id: str,
    store: StoreDep,
    settings: SettingsDep,
    heavy_reads: HeavyReadsDep,
    max_points: Annotated[int | None, Query(ge=2, le=MAX_ANALYSIS_POINTS)] = None,
) -> Response:
    """The data of SwarmLab's offline analysis plots (``swarmlab plot``): series, reference
    lines (d_ref, 2 r_coll, r, v_ref, max_v, max_a), top-view trajectories [east, north] and
    cylinders; NaN is null. Without ``max_points``: 2000 points, or as many as fit the
    response limit.

    413 when the answer would pass the response limit (the detail names the largest
    ``max_points`` that fits); 429 when it is large and the heavy reads are all taken.
    """
    from server.figures import analysis_data, analysis_step

    run = _get(store, run_id)
    _require_results(run)
    trajectory = store.open_trajectory(run_id)
    if trajectory is None:
        raise HTTPException(404, f"run {run_id} has no results ({run['status']})")
    with trajectory:
        samples, frames, agents = len(trajectory.time), trajectory.frames, trajectory.agents
        cylinders = len(world_of(validate_config(run["config"])).cylinders)

        def size_of(points: int) -> int:
            step = analysis_step(samples, points)
            kept, kept_frames = -(-samples // step), -(-frames // step)
            return analysis_json_bytes(kept, kept_frames, agents, len(METRIC_NAMES), cylinders)

        limit = settings.max_response_bytes
        fit = largest_fitting(size_of, limit, 2, MAX_ANALYSIS_POINTS)
        if max_points is None:
            max_points = min(DEFAULT_ANALYSIS_POINTS, fit or 2)
        size = size_of(max_points)
        refuse_past_limit(
            f"the analysis of {samples} samples x {agents} agents",
            size,
            limit,
            "max_points",
            fit,
            f"download the trajectory with GET /api/runs/{run_id}/export?format=npz",
        )
        with heavy_reads.hold(size, f"the analysis of run {run_id}"):
            record = _record(store, run_id, with_trajectory=False)  # frames: those kept only
            step = analysis_step(len(record.time), max_points)
            positions = trajectory.frames_of("pos", np.arange(0, frames, step))
            return json_response(analysis_data(record, max_points=max_points, positions=positions))


@router.post(
    "/{run_id}/open-in-viewer",
    responses={
        404: NO_RESULTS[404],
        409: error_response(
            "This server runs no 3D viewer, the run is queued or running, or it kept no trajectory"
        ),
    },
)
def open_in_viewer(
    run_id: str, request: Request, store: StoreDep, settings: SettingsDep
) -> dict[str, str]:
    """Replay run ``run_id`` in this server's 3D viewer (every open browser switches to it);
    returns the viewer's URL."""
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        raise HTTPException(409, "this server runs no 3D viewer (start it with 'swarmlab serve')")
    record = _record(store, run_id)
    if not record.pos.shape[0]:
        raise HTTPException(409, f"run {run_id} kept no trajectory (sim.record_trajectory off)")
    from server.viewer import Replay

    viewer.open_replay(Replay(record, run_name(store.get(run_id) or {}, run_id)))
    return {"viewer_url": viewer_link(settings, request)}


WILDCARD_HOSTS = ("0.0.0.0", "::", "")
"""Bind addresses that mean every interface."""


def viewer_link(settings: Settings, request: Request) -> str:
    """The viewer's URL for a link handed to the browser that made ``request``:
    ``viewer_url`` if set, else the viewer's port on the host the server is bound to, or for
    a server bound to every interface, on the host the request came to (the name or address
    that browser reached the API by; checked against ``SWARMLAB_ALLOWED_HOSTS``)."""
    if settings.viewer_url:
        return settings.viewer_url
    host = settings.host
    if host in WILDCARD_HOSTS:
        host = request.url.hostname or display_host(host)
    if ":" in host:  # an IPv6 address
        host = f"[{host}]"
    return f"http://{host}:{settings.viewer_port}/"


def _record(store: StoreDep, run_id: str, *, with_trajectory: bool = True) -> Any:
    run = _get(store, run_id)
    _require_results(run)
    try:
        return store.load_record(run_id, with_trajectory=with_trajectory)
    except KeyError:
        raise HTTPException(404, f"run {run_id} has no results ({run['status']})") from None


@router.get(
    "/{run_id}/export",
    response_class=Response,
    responses={
        200: {
            "description": "The file, as an attachment: metrics.csv (format=csv), "
            "trajectory.npz (format=npz) or config.json (format=json)",
            "content": {
                "text/csv": {"schema": {"type": "string"}},
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
                "application/json": {"schema": {"type": "object"}},
            },
            "headers": {
                "Content-Disposition": {
                    "description": 'attachment; filename="<id>-<file>"',
                    "schema": {"type": "string"},
                }
            },
        },
        **NO_RESULTS,
        429: BUSY,
    },
)
def export_run(
    run_id: str,
    store: StoreDep,
    heavy_reads: HeavyReadsDep,
    format: Literal["csv", "npz", "json"] = "csv",
) -> Response:
    """The files of ``swarmlab run --out``: metrics.csv, trajectory.npz or config.json.

    The NPZ is the stored trajectory blob, streamed in chunks (any size, little memory, no
    decoding: it takes no heavy-read slot). A large CSV is built holding one (429 when they
    are all taken). Exports have no response limit.
    """
    name, media = EXPORT_FILES[format]
    disposition = f'attachment; filename="{run_id}-{name}"'
    if format == "npz":
        file = _trajectory_file(store, run_id)
        headers = {"Content-Disposition": disposition, "Content-Length": str(file.size)}
        return StreamingResponse(_chunks(file), media_type=media, headers=headers)
    record = _record(store, run_id, with_trajectory=False)
    size = csv_bytes(len(record.time), len(record.series)) if format == "csv" else 0
    with (
        heavy_reads.hold(size, f"the {name} of run {run_id}"),
        tempfile.TemporaryDirectory(prefix="swarmlab-export-") as folder,
    ):
        write_run_folder(record, Path(folder))
        content = (Path(folder) / name).read_bytes()
    return Response(content, media_type=media, headers={"Content-Disposition": disposition})


def _trajectory_file(store: StoreDep, run_id: str) -> BlobFile:
    """The stored trajectory npz of a finished run (404 when it has none)."""
    run = _get(store, run_id)
    _require_results(run)
    file = store.open_trajectory_file(run_id)
    if file is None:
        raise HTTPException(404, f"run {run_id} has no results ({run['status']})")
    return file


def _chunks(file: BlobFile) -> Iterator[bytes]:
    """The file's bytes in chunks of READ_BUFFER_BYTES; the file is closed at the end."""
    with file:
        while chunk := file.read(READ_BUFFER_BYTES):
            yield chunk


@router.delete(
    "/{run_id}",
    status_code=204,
    responses={
        200: {"model": RunAccepted, "description": "The queued run is cancelled (and kept)"},
        202: {
            "model": RunAccepted,
            "description": "The running run is being cancelled (status cancelling)",
        },
        204: {"description": "The finished run is deleted"},
        **NO_RUN,
        507: STORE_FULL,
    },
)
def delete_run(run_id: str, request: Request, store: StoreDep, manager: ManagerDep) -> Response:
    """Cancel a queued (200) or running (202) run; delete a finished one (204)."""
    run = _get(store, run_id)
    url = str(request.url_for("get_run", run_id=run_id))
    if run["status"] not in FINAL_STATUSES:
        outcome = manager.cancel(run_id)
        if outcome is not None:
            code = 200 if outcome == "cancelled" else 202
            return json_response({"id": run_id, "status": outcome, "url": url}, status_code=code)
    store.delete(run_id)
    return Response(status_code=204)
