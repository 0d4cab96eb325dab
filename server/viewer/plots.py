"""Live plots (uPlot): the paper's run-time and offline plots (spec §17.2, §17.4, §17.7).

Performance (order, safety, union, connectivity), inter-agent distance over the neighbour pairs
with d_ref and 2 r_coll, speed with v_ref and max_v, acceleration with max_a, and the state of
one drone (position and velocity, NED with altitude up).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import viser
import viser.uplot as up

from sim.config import Config

FloatArray = npt.NDArray[np.float64]

WINDOW = 600
"""Samples shown (the latest ones)."""

COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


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
            "Performance", ("order", "safety agents", "safety obstacles", "union", "connectivity")
        )
        self.distance = chart(
            "Inter-agent distance [m]",
            ("min", "mean", "max", "d_ref", "2 r_coll"),
            ("d_ref", "2 r_coll"),
        )
        self.speed = chart(
            "Speed [m/s]", ("min", "mean", "max", "v_ref", "max_v"), ("v_ref", "max_v")
        )
        self.accel = chart("Acceleration [m/s²]", ("min", "mean", "max", "max_a"), ("max_a",))

    def update(self, t: FloatArray, series: Mapping[str, FloatArray], config: Config) -> None:
        """Show ``series`` (by metric name, each like ``t``) with ``config``'s reference lines."""
        swarm = config.swarm
        nan = np.full(len(t), np.nan)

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
            series=_series(("v_n", "v_e", "v_up", "speed")),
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
