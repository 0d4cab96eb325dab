"""SwarmLab's offline analysis plots (spec §17.4), the paper's Fig. 7 and Fig. 8, as PNG.

Every figure is built from a :class:`~sim.record.RunRecord` (or benchmark rows). The same data
is available as JSON through :func:`analysis_data`. matplotlib is needed (the ``plot`` extra).
Top views put east on the horizontal axis and north on the vertical one, as SwarmLab does.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sim.config import Config, ConfigError, validate_config
from sim.maps import world_of
from sim.record import RunRecord

ALGORITHM_COLOURS = {"olfati_saber": "#d62728", "vasarhelyi": "#1f77b4"}
"""The paper's colours: Olfati-Saber red, Vasarhelyi blue."""

PERFORMANCE_SERIES = ("safety_agents", "order", "union", "connectivity", "safety_obstacles")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ConfigError("plots need matplotlib: pip install 'swarmlab-py[plot]'") from err
    return plt


def references(config: Config) -> dict[str, float | None]:
    """Reference and threshold lines of the plots: d_ref, 2 r_coll, r, v_ref, max_v, max_a."""
    s = config.swarm
    return {
        "d_ref": s.d_ref,
        "collision_distance": 2 * s.r_coll,
        "r": s.r,
        "v_ref": s.v_ref,
        "max_v": s.max_v,
        "max_a": s.max_a,
    }


def analysis_step(samples: int, max_points: int) -> int:
    """Every how many of ``samples`` the analysis keeps one, to keep at most ``max_points``."""
    return max(1, int(np.ceil(samples / max_points)))


def analysis_data(
    record: RunRecord,
    *,
    max_points: int = 2000,
    positions: npt.NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """The data behind the analysis plots, JSON-ready (NaN becomes None).

    Keys: ``time``, ``series`` (by name), ``references``, ``trajectories`` (per agent, lists of
    [east, north] at most ``max_points`` samples), ``cylinders`` ([north, east, radius]).
    ``positions`` are the frames kept, ``record.pos[::analysis_step(...)]`` (NED, m), when
    they were read apart (a stored run's, frame by frame); default: from ``record``.
    """
    config = validate_config(record.config)
    step = analysis_step(len(record.time), max_points)
    world = world_of(config)
    kept = record.pos[::step] if positions is None else positions
    trajectories = [np.round(kept[:, i, 1::-1], 3).tolist() for i in range(kept.shape[1])]
    return {
        "time": _clean(record.time[::step]),
        "series": {name: _clean(values[::step]) for name, values in record.series.items()},
        "references": references(config),
        "trajectories": trajectories,
        "cylinders": world.cylinders.tolist(),
    }


def _clean(values: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in values]


# ------------------------------------------------------------------------------------ panels


def _top_view(
    ax: Any, record: RunRecord, colour: str | None, *, label: str | None = None, alpha: float = 0.8
) -> None:
    config = validate_config(record.config)
    for north, east, radius in world_of(config).cylinders:
        ax.add_patch(_circle(east, north, radius))
    cmap = _pyplot().get_cmap("jet")
    for i in range(record.pos.shape[1]):
        c = colour or cmap(record.colours[i] / 15)
        ax.plot(
            record.pos[:, i, 1],
            record.pos[:, i, 0],
            color=c,
            lw=0.8,
            alpha=alpha,
            label=label if i == 0 else None,
        )
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")


def _circle(east: float, north: float, radius: float) -> Any:
    from matplotlib.patches import Circle

    return Circle((east, north), radius, color="0.8", zorder=0)


def _band(ax: Any, record: RunRecord, prefix: str, colour: str, label: str) -> None:
    t = record.time
    low, mean, high = (record.series[f"{prefix}_{k}"] for k in ("min", "mean", "max"))
    ax.fill_between(t, low, high, color=colour, alpha=0.2, lw=0)
    ax.plot(t, mean, color=colour, lw=1.5, label=f"{label} mean")
    ax.plot(t, low, color=colour, lw=0.6, ls="--")
    ax.plot(t, high, color=colour, lw=0.6, ls="--")


def _line(ax: Any, value: float | None, text: str, style: str) -> None:
    if value is not None and np.isfinite(value):
        ax.axhline(value, color="k", ls=style, lw=1, label=text)


def _label(record: RunRecord) -> str:
    return str(record.config["swarm"]["algorithm"])


def _colour(record: RunRecord) -> str:
    return ALGORITHM_COLOURS.get(_label(record), "#2ca02c")


# ------------------------------------------------------------------------------------ figures


def plot_analysis(record: RunRecord, out_dir: Path) -> list[Path]:
    """SwarmLab's offline plots of one run into ``out_dir``; returns the PNG paths.

    trajectories.png (top view over the cylinders), distances.png (inter-agent distance
    min/mean/max with d_ref, 2 r_coll and r), speed.png (with v_ref and max_v), accel.png (with
    max_a), metrics.png (the five performance metrics), obstacles.png (minimum distance to an
    obstacle surface).
    """
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    ref = references(validate_config(record.config))
    colour, label, paths = _colour(record), _label(record), []

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)

    if record.pos.shape[0]:
        fig, ax = plt.subplots(figsize=(5, 5))
        _top_view(ax, record, None)
        ax.set_title(f"Trajectories ({label})")
        save(fig, "trajectories.png")
    for name, prefix, unit, lines in (
        (
            "distances.png",
            "dist_nbr",
            "inter-agent distance [m]",
            [
                (ref["d_ref"], "d_ref", "--"),
                (ref["collision_distance"], "2 r_coll", "-."),
                (ref["r"], "r", ":"),
            ],
        ),
        (
            "speed.png",
            "speed",
            "speed [m/s]",
            [(ref["v_ref"], "v_ref", "--"), (ref["max_v"], "max_v", "-.")],
        ),
        ("accel.png", "accel", "acceleration [m/s²]", [(ref["max_a"], "max_a", "-.")]),
    ):
        fig, ax = plt.subplots(figsize=(8, 3))
        _band(ax, record, prefix, colour, label)
        for value, text, style in lines:
            _line(ax, value, text, style)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(unit)
        ax.legend(loc="best", fontsize=8)
        save(fig, name)
    fig, axes = plt.subplots(len(PERFORMANCE_SERIES), 1, figsize=(8, 8), sharex=True)
    for ax, name in zip(axes, PERFORMANCE_SERIES, strict=True):
        ax.plot(record.time, record.series[name], color=colour)
        ax.set_ylabel(name.replace("_", " "), fontsize=8)
    axes[-1].set_xlabel("time [s]")
    save(fig, "metrics.png")
    fig, ax = plt.subplots(figsize=(8, 3))
    ax.plot(record.time, record.series["dist_obs_min"], color=colour)
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("min distance to obstacles [m]")
    save(fig, "obstacles.png")
    return paths


def overlay_run(
    record: RunRecord,
    colour: str,
    label: str,
    ax_traj: Any,
    ax_dist: Any,
    ax_speed: Any,
    ax_order: Any,
) -> None:
    """Draw one run of a comparison in ``colour``: its top view, the bands of its neighbour
    distances and speeds, its order (solid) and connectivity (dashed) over time."""
    _top_view(ax_traj, record, colour, label=label, alpha=0.6)
    _band(ax_dist, record, "dist_nbr", colour, label)
    _band(ax_speed, record, "speed", colour, label)
    ax_order.plot(record.time, record.series["order"], color=colour, label=f"{label} order")
    ax_order.plot(
        record.time,
        record.series["connectivity"],
        color=colour,
        ls="--",
        label=f"{label} connectivity",
    )


def plot_comparison(first: RunRecord, second: RunRecord, path: Path) -> Path:
    """The paper's Fig. 7 for two runs: (a) trajectories, (b) inter-agent distances,
    (c) speeds, (d) order and connectivity, (e) a zoom on the obstacle crossing."""
    plt = _pyplot()
    for record in (first, second):
        if not record.pos.shape[0]:
            raise ConfigError("compare: both runs need their trajectories")
    fig = plt.figure(figsize=(13, 9))
    grid = fig.add_gridspec(3, 3)
    ax_traj, ax_zoom = fig.add_subplot(grid[:2, 0]), fig.add_subplot(grid[2, 0])
    ax_dist, ax_speed = fig.add_subplot(grid[0, 1:]), fig.add_subplot(grid[1, 1:])
    ax_order = fig.add_subplot(grid[2, 1:])
    ref = references(validate_config(first.config))
    for record in (first, second):
        colour, label = _colour(record), _label(record)
        overlay_run(record, colour, label, ax_traj, ax_dist, ax_speed, ax_order)
        _top_view(ax_zoom, record, colour, alpha=0.6)
    _line(ax_dist, ref["d_ref"], "d_ref", "--")
    _line(ax_dist, ref["collision_distance"], "2 r_coll", "-.")
    _line(ax_dist, ref["r"], "r", ":")
    _line(ax_speed, ref["v_ref"], "v_ref", "--")
    _line(ax_speed, ref["max_v"], "max_v", "-.")
    _zoom_on_crossing(ax_zoom, first)
    for ax, title in (
        (ax_traj, "(a) trajectories"),
        (ax_dist, "(b) inter-agent distance [m]"),
        (ax_speed, "(c) speed [m/s]"),
        (ax_order, "(d) order and connectivity"),
        (ax_zoom, "(e) obstacle crossing"),
    ):
        ax.set_title(title, fontsize=10)
    for ax in (ax_dist, ax_speed, ax_order):
        ax.legend(loc="best", fontsize=7)
    ax_order.set_xlabel("time [s]")
    ax_traj.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _zoom_on_crossing(ax: Any, record: RunRecord) -> None:
    """Frame the cylinder the swarm passed closest to, with 45 m around it."""
    cylinders = world_of(validate_config(record.config)).cylinders
    if not len(cylinders):
        return
    flat = record.pos[:, :, :2].reshape(-1, 2)
    gaps = (
        np.hypot(flat[:, None, 0] - cylinders[None, :, 0], flat[:, None, 1] - cylinders[None, :, 1])
        - cylinders[None, :, 2]
    )
    north, east, radius = cylinders[int(np.argmin(gaps.min(axis=0)))]
    half = radius + 45.0
    ax.set_xlim(east - half, east + half)
    ax.set_ylim(north - half, north + half)


def plot_bench(rows: Sequence[dict[str, Any]], path: Path, *, machine: str = "") -> Path:
    """The paper's Fig. 8: real-time factor against N, log-log, one line per algorithm and
    dynamics."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    keys = sorted({(r["algorithm"], r["dynamics"]) for r in rows})
    for algorithm, dynamics in keys:
        chosen = sorted(
            (r for r in rows if (r["algorithm"], r["dynamics"]) == (algorithm, dynamics)),
            key=lambda r: r["agents"],
        )
        ax.plot(
            [r["agents"] for r in chosen],
            [r["rtf"] for r in chosen],
            marker="o",
            color=ALGORITHM_COLOURS.get(algorithm),
            ls="-" if dynamics == "point_mass" else "--",
            label=f"{algorithm}, {dynamics}",
        )
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="real time")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("number of agents")
    ax.set_ylabel("real-time factor (wall / simulated)")
    ax.set_title(machine, fontsize=7)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
