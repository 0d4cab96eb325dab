"""The record of a run: sampled metric series and trajectories as arrays."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt


class RunTiming:
    """Simulated time and real-time factor of a record with ``config``, ``steps`` and
    ``wall_seconds`` (swarm runs and single-drone missions alike)."""

    config: dict[str, Any]
    steps: int
    wall_seconds: float

    @property
    def sim_seconds(self) -> float:
        """Simulated time covered [s]."""
        return self.steps * float(self.config["sim"]["dt"])

    @property
    def rtf(self) -> float:
        """Real-time factor: wall time / simulated time (lower is faster; SwarmLab's sense)."""
        return self.wall_seconds / self.sim_seconds if self.sim_seconds > 0 else float("nan")


@dataclass
class RunRecord(RunTiming):
    """Everything a finished (or cancelled) run produced.

    Attributes:
        config: the fully resolved configuration (``Config.model_dump(mode="json")``).
        time: (T,) sample times [s].
        series: metric and debugging series by name, each (T,) (see ``sim.metrics``).
        pos: (T, N, 3) positions, NED [m] (empty (0, N, 3) when trajectories are off).
        vel: (T, N, 3) velocities, NED [m/s] (same).
        colours: (N,) colour index 0..15 of each agent (SwarmLab's jet map draw).
        totals: run-wide figures over every step, not only samples: ``agent_collision_steps``
            (sum over steps of colliding pairs), ``obstacle_collision_steps``,
            ``min_agent_distance`` [m] (nearest pair ever), ``min_obstacle_distance`` [m].
        status: "done" or "cancelled".
        steps: steps simulated; ``wall_seconds``: wall time of the loop [s].
        version: package version that produced the run.
    """

    config: dict[str, Any]
    time: npt.NDArray[np.float64]
    series: dict[str, npt.NDArray[np.float64]]
    pos: npt.NDArray[np.float64]
    vel: npt.NDArray[np.float64]
    colours: npt.NDArray[np.int64]
    totals: dict[str, float] = field(default_factory=dict)
    status: str = "done"
    steps: int = 0
    wall_seconds: float = 0.0
    version: str = ""

    def summary(self) -> dict[str, dict[str, float]]:
        """Per series: min, mean and final value (NaN samples ignored; NaN if all are)."""
        out = {}
        for name, values in self.series.items():
            finite = values[np.isfinite(values)]
            out[name] = {
                "min": float(finite.min()) if finite.size else float("nan"),
                "mean": float(finite.mean()) if finite.size else float("nan"),
                "final": float(values[-1]) if values.size else float("nan"),
            }
        return out

    def to_dataframe(self) -> Any:
        """The series as a pandas DataFrame indexed by time (needs pandas installed)."""
        try:
            import pandas as pd
        except ImportError as err:  # pragma: no cover - depends on the environment
            raise ImportError("to_dataframe needs pandas: pip install pandas") from err
        frame = pd.DataFrame(self.series, index=pd.Index(self.time, name="time"))
        return frame
