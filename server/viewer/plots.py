"""Live plots (uPlot): the paper's run-time and offline plots (spec §17.2, §17.4, §17.7).

Performance (order, safety, union, connectivity), inter-agent distance over the neighbour pairs
with d_ref and 2 r_coll, speed with v_ref and max_v, acceleration with max_a, and the state of
one drone of the swarm (position and velocity, NED with altitude up). For a single-drone
mission, SwarmLab's drone state plotter: position, velocity, acceleration, air data, attitude,
rates, wind and actuators, true and commanded. Titles and legends are words ("reference
distance", "speed limit", "north (commanded)"), as a class reads them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
import viser.uplot as up

from server.viewer.colours import algorithm_hex
from server.viewer.controls import option_word
from sim.config import Config

FloatArray = npt.NDArray[np.float64]

WINDOW = 600
"""Samples shown (the latest ones)."""

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")

REFERENCE_DISTANCE = "reference distance"
COLLISION_DISTANCE = "collision distance"
"""Twice the collision radius: two drones closer than this collide."""
REFERENCE_SPEED = "reference speed"
SPEED_LIMIT = "speed limit"
ACCEL_LIMIT = "acceleration limit"
COMMANDED = " (commanded)"

SECOND_PREFIX = "second."
"""Prefix of the second swarm's series when two swarms fly side by side (``sim.compare``)."""

SIDE_BY_SIDE: tuple[tuple[str, str], ...] = (
    ("Order", "order"),
    ("Safety between drones", "safety_agents"),
    ("Union", "union"),
    ("Mean speed [m/s]", "speed_mean"),
    ("Largest acceleration [m/s²]", "accel_max"),
    ("Closest neighbour [m]", "dist_nbr_min"),
)
"""The side-by-side charts: (title, series), one line per swarm in its algorithm's colour."""


def second_swarm_series(metrics: Mapping[str, float]) -> dict[str, float]:
    """The second swarm's metrics under their side-by-side names (``second.order``...)."""
    return {SECOND_PREFIX + name: value for name, value in metrics.items()}


def _series(labels: tuple[str, ...], dashed: tuple[str, ...] = ()) -> tuple[up.Series, ...]:
    out = [up.Series(label="t [s]")]
    for k, label in enumerate(labels):
        style = up.Series(label=label, stroke=COLOURS[k % len(COLOURS)], width=2)
        if label in dashed:
            style = up.Series(label=label, stroke="#777777", width=1, dash=[6, 4])
        out.append(style)
    return tuple(out)


class MetricHistory:
    """Metric samples of the live run, appended as the snapshots bring new ones."""

    def __init__(self) -> None:
        self.time: list[float] = []
        self.values: dict[str, list[float]] = {}

    def clear(self) -> None:
        """Forget every sample (new run)."""
        self.time.clear()
        self.values.clear()

    def add(self, time: float, metrics: Mapping[str, float], period: float) -> None:
        """Keep ``metrics`` if at least one sample ``period`` [s] passed since the last one."""
        if not metrics or (self.time and time < self.time[-1] + 0.999 * period):
            return
        self.time.append(time)
        for name, value in metrics.items():
            self.values.setdefault(name, []).append(value)
        if len(self.time) > 4 * WINDOW:
            del self.time[:-WINDOW]
            for values in self.values.values():
                del values[:-WINDOW]

    def arrays(self) -> tuple[FloatArray, dict[str, FloatArray]]:
        """The latest ``WINDOW`` samples as arrays."""
        t = np.asarray(self.time[-WINDOW:])
        return t, {k: np.asarray(v[-WINDOW:]) for k, v in self.values.items()}


class Plots:
    """The uPlot charts of the Plots tab; ``update`` resends their data."""

    def __init__(self, gui: viser.GuiApi) -> None:
        empty = np.zeros(0)
        x_scale = {"x": up.Scale(time=False, auto=True)}
        legend = up.Legend(show=True)
        self.side_by_side = SideBySidePlots(gui)

        def chart(title: str, labels: tuple[str, ...], dashed: tuple[str, ...] = ()) -> Any:
            return gui.add_uplot(
                data=tuple(empty for _ in range(len(labels) + 1)),
                series=_series(labels, dashed),
                title=title,
                aspect=1.6,
                scales=x_scale,
                legend=legend,
            )

        self.performance = chart(
            "Performance",
            ("order", "safety (drones)", "safety (obstacles)", "union", "connectivity"),
        )
        self.distance = chart(
            "Distance between neighbours [m]",
            ("min", "mean", "max", REFERENCE_DISTANCE, COLLISION_DISTANCE),
            (REFERENCE_DISTANCE, COLLISION_DISTANCE),
        )
        self.speed = chart(
            "Speed [m/s]",
            ("min", "mean", "max", REFERENCE_SPEED, SPEED_LIMIT),
            (REFERENCE_SPEED, SPEED_LIMIT),
        )
        self.accel = chart(
            "Acceleration [m/s²]", ("min", "mean", "max", ACCEL_LIMIT), (ACCEL_LIMIT,)
        )

    def update(self, t: FloatArray, series: Mapping[str, FloatArray], config: Config) -> None:
        """Show ``series`` (by metric name, each like ``t``) with ``config``'s reference lines."""
        swarm = config.swarm
        nan = np.full(len(t), np.nan)
        self.side_by_side.update(t, series, config)

        def get(name: str) -> FloatArray:
            return series.get(name, nan)

        def const(value: float | None) -> FloatArray:
            return np.full(len(t), np.nan if value is None else float(value))

        self.performance.data = (
            t,
            get("order"),
            get("safety_agents"),
            get("safety_obstacles"),
            get("union"),
            get("connectivity"),
        )
        self.distance.data = (
            t,
            get("dist_nbr_min"),
            get("dist_nbr_mean"),
            get("dist_nbr_max"),
            const(swarm.d_ref),
            const(2 * swarm.r_coll),
        )
        self.speed.data = (
            t,
            get("speed_min"),
            get("speed_mean"),
            get("speed_max"),
            const(swarm.v_ref),
            const(swarm.max_v),
        )
        self.accel.data = (
            t,
            get("accel_min"),
            get("accel_mean"),
            get("accel_max"),
            const(swarm.max_a),
        )


class SideBySidePlots:
    """Charts of two swarms side by side (``sim.compare``), one line per algorithm; hidden
    while one swarm flies. Made again when the pair of algorithms changes (their names are
    the legends)."""

    def __init__(self, gui: viser.GuiApi) -> None:
        self._gui = gui
        self.folder = gui.add_folder("Side by side", visible=False)
        self.charts: dict[str, Any] = {}
        self.algorithms: tuple[str, str] | None = None

    def update(self, t: FloatArray, series: Mapping[str, FloatArray], config: Config) -> None:
        """Show the charts of ``series`` (the second swarm's under ``second.``) when
        ``config`` compares two algorithms; else hide them."""
        second = config.compare.algorithm
        if second is None or not any(name.startswith(SECOND_PREFIX) for name in series):
            self.folder.visible = False
            return
        pair = (config.swarm.algorithm, second)
        if pair != self.algorithms:
            self._build(pair)
        nan = np.full(len(t), np.nan)
        for title, name in SIDE_BY_SIDE:
            self.charts[title].data = (
                t,
                series.get(name, nan),
                series.get(SECOND_PREFIX + name, nan),
            )
        self.folder.visible = True

    def _build(self, pair: tuple[str, str]) -> None:
        for handle in self.charts.values():
            handle.remove()
        empty = np.zeros(0)
        lines = tuple(
            up.Series(label=option_word(name), stroke=algorithm_hex(name, k), width=2)
            for k, name in enumerate(pair)
        )
        with self.folder:
            self.charts = {
                title: self._gui.add_uplot(
                    data=(empty, empty, empty),
                    series=(up.Series(label="t [s]"), *lines),
                    title=title,
                    aspect=1.6,
                    scales={"x": up.Scale(time=False, auto=True)},
                    legend=up.Legend(show=True),
                )
                for title, _ in SIDE_BY_SIDE
            }
        self.algorithms = pair


class DroneInspector:
    """State plots of one drone (spec §17.7): position (north, east, altitude) and velocity."""

    def __init__(self, gui: viser.GuiApi) -> None:
        empty = tuple(np.zeros(0) for _ in range(4))
        x_scale = {"x": up.Scale(time=False, auto=True)}
        self.position = gui.add_uplot(
            data=empty,
            series=_series(("north", "east", "altitude")),
            title="Selected drone: position [m]",
            aspect=1.6,
            scales=x_scale,
        )
        self.velocity = gui.add_uplot(
            data=(*empty, np.zeros(0)),
            series=_series(("north", "east", "up", "speed")),
            title="Selected drone: velocity [m/s]",
            aspect=1.6,
            scales=x_scale,
        )
        self.clear()

    def clear(self) -> None:
        """Forget the history (new drone, new run)."""
        self._t: list[float] = []
        self._pos: list[FloatArray] = []
        self._vel: list[FloatArray] = []

    def add(self, time: float, pos: FloatArray, vel: FloatArray) -> None:
        """Append one state of the drone (NED [m], [m/s]); time going back starts over."""
        if self._t and time <= self._t[-1]:
            if time < self._t[-1]:
                self.clear()
            else:
                return
        self._t.append(time)
        self._pos.append(pos.copy())
        self._vel.append(vel.copy())
        if len(self._t) > 4 * WINDOW:
            del self._t[:-WINDOW], self._pos[:-WINDOW], self._vel[:-WINDOW]

    def show_history(self, t: FloatArray, pos: FloatArray, vel: FloatArray) -> None:
        """Show a whole history at once (a replay): t (T,), pos and vel (T, 3) NED."""
        self._send(t[-WINDOW:], pos[-WINDOW:], vel[-WINDOW:])

    def update(self) -> None:
        """Resend the live history."""
        if self._t:
            self._send(
                np.asarray(self._t[-WINDOW:]),
                np.asarray(self._pos[-WINDOW:]),
                np.asarray(self._vel[-WINDOW:]),
            )

    def _send(self, t: FloatArray, pos: FloatArray, vel: FloatArray) -> None:
        self.position.data = (t, pos[:, 0], pos[:, 1], -pos[:, 2])
        speed = np.linalg.norm(vel, axis=1)
        self.velocity.data = (t, vel[:, 0], vel[:, 1], -vel[:, 2], speed)


DEG = 180.0 / np.pi
MISSION_POINTS = 500
"""Most samples sent per mission chart (longer histories are decimated evenly)."""


@dataclass(frozen=True)
class Trace:
    """One line of a mission chart: ``scale`` times record column ``column``."""

    label: str
    column: str
    colour: int
    scale: float = 1.0
    commanded: bool = False


def _traces(*rows: tuple[str, str, float], commanded: bool = False) -> tuple[Trace, ...]:
    return tuple(
        Trace(label, col, k, scale, commanded) for k, (label, col, scale) in enumerate(rows)
    )


def mission_charts(drone: str) -> list[tuple[str, tuple[Trace, ...]]]:
    """SwarmLab's drone state plotter (spec §17.7) for ``drone``: (title, traces) per chart.

    Commanded traces are dashed in the colour of their true trace.
    """
    wing = drone == "fixed_wing"
    cmd = COMMANDED
    velocity = _traces(("north", "vn", 1.0), ("east", "ve", 1.0), ("up", "vd", -1.0))
    if not wing:
        velocity += _traces(
            ("north" + cmd, "vn_c", 1.0), ("east" + cmd, "ve_c", 1.0), ("up" + cmd, "vd_c", -1.0),
            commanded=True,
        )  # fmt: skip
    heading = ("course χ", "chi") if wing else ("yaw ψ", "psi")
    attitude = (
        Trace("roll φ", "phi", 0, DEG),
        Trace("roll φ" + cmd, "phi_c", 0, DEG, True),
        Trace("pitch θ", "theta", 1, DEG),
        Trace("pitch θ" + cmd, "theta_c", 1, DEG, True),
        Trace(heading[0], heading[1], 2, DEG),
        Trace(heading[0] + cmd, f"{heading[1]}_c", 2, DEG, True),
    )
    airspeed = (Trace("airspeed", "Va", 0),) + (
        (Trace("airspeed" + cmd, "Va_c", 0, 1.0, True),) if wing else ()
    )
    charts = [
        (
            "Position [m]",
            (
                *_traces(("north", "pn", 1.0), ("east", "pe", 1.0), ("altitude", "h", 1.0)),
                Trace("altitude" + cmd, "h_c", 2, 1.0, True),
            ),
        ),
        ("Velocity [m/s]", velocity),
        (
            "Acceleration [m/s²]",
            _traces(("north", "an", 1.0), ("east", "ae", 1.0), ("down", "ad", 1.0)),
        ),
        ("Air data: airspeed [m/s]", airspeed),
        (
            "Air data: α, β [deg]",
            _traces(("angle of attack α", "alpha", DEG), ("sideslip β", "beta", DEG)),
        ),
        ("Attitude [deg]", attitude),
        (
            "Angle rates [deg/s]",
            _traces(("roll rate", "p", DEG), ("pitch rate", "q", DEG), ("yaw rate", "r", DEG)),
        ),
        (
            "Wind at the drone [m/s]",
            _traces(("north", "wn", 1.0), ("east", "we", 1.0), ("down", "wd", 1.0)),
        ),
    ]
    if wing:
        charts += [
            ("Actuators: surfaces [deg]",
             _traces(("elevator", "delta_e", DEG), ("aileron", "delta_a", DEG),
                     ("rudder", "delta_r", DEG))),
            ("Actuators: throttle [0, 1]", _traces(("throttle", "delta_t", 1.0))),
        ]  # fmt: skip
    else:
        motors = tuple((f"motor {i}", f"delta_{i}", 1.0) for i in range(1, 5))
        charts.append(("Actuators: motors [0, 1]", _traces(*motors)))
    return charts


def _trace_series(traces: tuple[Trace, ...]) -> tuple[up.Series, ...]:
    out = [up.Series(label="t [s]")]
    for trace in traces:
        colour = COLOURS[trace.colour % len(COLOURS)]
        dash = [6, 4] if trace.commanded else None
        out.append(up.Series(label=trace.label, stroke=colour, width=1 if dash else 2, dash=dash))
    return tuple(out)


class MissionPlots:
    """The state plots of a mission's drone, in ``folder``, up to the replay's current sample.

    Args:
        gui: the GUI API; folder: the (empty) folder the charts go into.
    """

    def __init__(self, gui: viser.GuiApi, folder: viser.GuiFolderHandle) -> None:
        self._gui = gui
        self._folder = folder
        self._drone: str | None = None
        self.charts: dict[str, Any] = {}
        self._time = np.zeros(0)
        self._data: dict[str, list[FloatArray]] = {}
        self._shown = -1

    def build(self, drone: str, time: FloatArray, states: Mapping[str, FloatArray]) -> None:
        """Show a new mission: its charts (made again when the drone type changes) and data."""
        specs = mission_charts(drone)
        if drone != self._drone:
            for handle in self.charts.values():
                handle.remove()
            self.charts = {}
            empty = np.zeros(0)
            with self._folder:
                for title, traces in specs:
                    self.charts[title] = self._gui.add_uplot(
                        data=tuple(empty for _ in range(len(traces) + 1)),
                        series=_trace_series(traces),
                        title=title,
                        aspect=1.6,
                        scales={"x": up.Scale(time=False, auto=True)},
                        legend=up.Legend(show=True),
                    )
            self._drone = drone
        nan = np.full(len(time), np.nan)
        self._time = np.asarray(time, dtype=np.float64)
        self._data = {
            title: [t.scale * np.asarray(states.get(t.column, nan)) for t in traces]
            for title, traces in specs
        }
        self._shown = -1

    def show(self, k: int) -> None:
        """Send the samples 0..k (decimated to at most ``MISSION_POINTS``)."""
        if k == self._shown or not self._data:
            return
        self._shown = k
        index = np.unique(np.linspace(0, k, min(k + 1, MISSION_POINTS)).round().astype(int))
        t = self._time[index]
        for title, columns in self._data.items():
            self.charts[title].data = (t, *(c[index] for c in columns))
