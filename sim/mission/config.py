"""Configuration of a single-drone mission (spec §14, §18.2, §19): models, presets, overrides.

A :class:`MissionConfig` is its own top-level model, built like :class:`sim.config.Config`:
defaults, then a preset TOML file (one with a ``[mission]`` table), then dotted overrides
(``mission.wind_level=50``). Every error names the field (``mission.waypoints: ...``).

Sections: ``sim`` (time and seed), ``mission`` (drone, guidance level, path type, waypoints,
start, wind levels), ``map`` (the city, :class:`sim.config.MapParams`; its width defaults to
SwarmLab's 4000 m for the fixed wing and 300 m for the quadcopter), ``wind`` (the wind model,
:class:`sim.wind.WindParams`), ``quadcopter`` and ``fixed_wing`` (the drones).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from sim._params import FrozenModel, param
from sim.config import (
    ConfigError,
    MapParams,
    TimeParams,
    apply_overrides,
    format_validation_error,
    parse_override,
    read_preset,
)
from sim.mission.guidance.follower import FollowerParams
from sim.vehicles.fixed_wing.params import FixedWingParams
from sim.vehicles.quadcopter.params import QuadcopterParams
from sim.wind import WindParams

Vector3 = tuple[float, float, float]

QUAD_CRUISE_SPEED = 5.0
"""SwarmLab's path speed of the quadcopter (its Va0) [m/s]."""

WING_MAP_WIDTH = 4000.0
"""SwarmLab's map width for the fixed wing [m] (the quadcopter's is MapParams' 300 m)."""


class MissionSimParams(TimeParams):
    """Time keeping of a mission: ``round(end_time / dt)`` steps; a sample every
    ``sample_period``."""

    end_time: float = param(
        100.0,
        "Simulated duration (GUI Drone's default)",
        title="Duration",
        unit="s",
        gt=0,
        le=86_400,
    )
    seed: int = param(
        5, "Random seed (start position, RRT, wind)", title="Random seed", ge=0, le=2**32 - 1
    )


class MissionParams(FrozenModel):
    """What to fly, and how (SwarmLab's GUI Drone, spec §18.2, and example scripts, §19).

    Waypoints are rows (north, east, down [m]) with an optional course χ [deg] (needed for
    Dubins paths) and an optional airspeed [m/s] (default ``airspeed``). When ``waypoints`` is
    not given, the path type's SwarmLab set is used (§14.2).
    """

    drone: Literal["quadcopter", "fixed_wing"] = param(
        "quadcopter", "Drone type", title="Drone type"
    )
    guidance: Literal["controller", "path_follower", "path_manager", "path_planner"] = param(
        "controller",
        "Guidance level: test commands, a fixed path, waypoints through a manager, or a planner",
        title="Guidance",
    )
    path: Literal["fillet", "dubins", "straight_rrt"] = param(
        "dubins",
        "Path type: lines with fillets, Dubins curves (fixed wing), or an RRT through the city "
        "(planner only)",
        title="Path type",
    )
    waypoints: list[tuple[float, ...]] | None = param(
        None,
        "Waypoints (n, e, d [m], χ [deg], Va [m/s]); None: SwarmLab's set for the path",
        title="Waypoints",
    )
    follower_path: Literal["line", "orbit"] = param(
        "line", "Path of the follower: SwarmLab's fixed line or orbit", title="Follower path"
    )
    line_origin: Vector3 = param(
        (0.0, 0.0, -100.0), "Follower line: a point, NED", title="Point of the line", unit="m"
    )
    line_direction: Vector3 = param(
        (0.5, 1.0, 0.0), "Follower line: direction, NED", title="Direction of the line"
    )
    orbit_centre: Vector3 = param(
        (1.0, 1.0, -100.0), "Follower orbit: centre, NED", title="Orbit centre", unit="m"
    )
    orbit_radius: float = param(
        400.0, "Follower orbit: radius", title="Orbit radius", unit="m", gt=0
    )
    orbit_turn: Literal[1, -1] = param(
        1, "Follower orbit: +1 clockwise, -1 counter-clockwise", title="Orbit direction"
    )
    airspeed: float | None = param(
        None,
        "Path speed (None: 35 m/s fixed wing, 5 m/s quadcopter)",
        title="Path speed",
        toggle="Own path speed",
        unit="m/s",
        gt=0,
    )
    start_position: Vector3 | None = param(
        None,
        "Start, NED (None: SwarmLab's, i.e. random in 300×300×100 m for the controller, "
        "(0, 0, -100) follower, (0, 0, -70) manager, (0, 0, -30) planner)",
        title="Start position",
        unit="m",
    )
    start_course: float | None = param(
        None,
        "Initial heading (None: along the first leg of the path)",
        title="Start heading",
        toggle="Own start heading",
        unit="deg",
    )
    wind_level: float = param(
        0.0, "Steady + turbulent wind level", title="Wind", unit="%", ge=0, le=100, live=True
    )
    gust_level: float = param(0.0, "Gust level", title="Gusts", unit="%", ge=0, le=100, live=True)
    building_shape: Literal["cylinder", "box"] = param(
        "cylinder",
        "Footprint of the city's buildings for the RRT and drawing",
        title="Building shape",
    )
    rrt_altitude: float = param(
        100.0, "Altitude of the RRT path", title="Planner altitude", unit="m"
    )
    rrt_segment_length: float | None = param(
        None,
        "Longest RRT edge (None: map width / 40, SwarmLab's 100 m)",
        title="Longest planner edge",
        toggle="Own longest planner edge",
        unit="m",
        gt=0,
    )
    rrt_clearance: float | None = param(
        None,
        "Distance the RRT path keeps from buildings (None: turn radius + 10 m)",
        title="Planner clearance",
        toggle="Own planner clearance",
        unit="m",
        ge=0,
    )
    rrt_max_iterations: int = param(
        20_000, "RRT samples before giving up", title="Planner samples", ge=1, le=10**6
    )
    wing_test_airspeed: float = param(
        35.0,
        "Q20: airspeed of the fixed-wing test command (SwarmLab: 0)",
        title="Airspeed of the test command",
        unit="m/s",
        ge=0,
    )
    follower: FollowerParams = FollowerParams()

    @field_validator("waypoints")
    @classmethod
    def _waypoint_rows(
        cls, value: list[tuple[float, ...]] | None
    ) -> list[tuple[float, ...]] | None:
        if value is None:
            return None
        if len(value) < 2:
            raise ValueError(f"needs at least 2 waypoints (got {len(value)})")
        for k, row in enumerate(value):
            if not 3 <= len(row) <= 5:
                raise ValueError(
                    f"waypoint {k}: expected 3 to 5 numbers (n, e, d, χ, Va), got {row}"
                )
            if len(row) == 5 and row[4] <= 0:
                raise ValueError(f"waypoint {k}: the airspeed must be positive")
        return value

    @field_validator("line_direction")
    @classmethod
    def _direction(cls, value: Vector3) -> Vector3:
        if math.hypot(value[0], value[1]) < 1e-9:
            raise ValueError("needs a non-zero horizontal component")
        return value


class MissionConfig(FrozenModel):
    """A complete, validated single-drone mission."""

    title: str = Field("", description="Short name shown in listings", max_length=200)
    description: str = Field("", description="What the mission shows", max_length=4000)
    sim: MissionSimParams = MissionSimParams()
    mission: MissionParams = MissionParams()
    map: MapParams = MapParams()
    wind: WindParams = WindParams()
    quadcopter: QuadcopterParams = QuadcopterParams()
    fixed_wing: FixedWingParams = FixedWingParams()

    @model_validator(mode="before")
    @classmethod
    def _wing_map_width(cls, data: Any) -> Any:
        if isinstance(data, Mapping):
            mission = data.get("mission")
            drone = mission.get("drone") if isinstance(mission, Mapping) else None
            map_data = data.get("map", {})
            if drone == "fixed_wing" and isinstance(map_data, Mapping) and "width" not in map_data:
                data = {**data, "map": {**map_data, "width": WING_MAP_WIDTH}}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> MissionConfig:
        m = self.mission
        if m.path == "dubins" and m.guidance in ("path_manager", "path_planner"):
            if m.drone != "fixed_wing":
                raise ValueError("mission.path: 'dubins' needs mission.drone = 'fixed_wing'")
            if m.waypoints is not None and any(len(w) < 4 for w in m.waypoints):
                raise ValueError("mission.waypoints: Dubins paths need a course χ at every one")
        if m.path == "straight_rrt" and m.guidance == "path_manager":
            raise ValueError(
                "mission.path: 'straight_rrt' is a planner; use mission.guidance = 'path_planner'"
            )
        if m.guidance == "path_planner" and m.path == "straight_rrt" and not self.map.enabled:
            raise ValueError("map.enabled: the 'straight_rrt' planner needs the city map")
        return self


# --------------------------------------------------------------------------------------------
# Presets


def _has_mission_table(text: str) -> bool:
    try:
        return isinstance(tomllib.loads(text).get("mission"), dict)
    except tomllib.TOMLDecodeError:
        return False


def _preset_source(name_or_path: str | Path) -> str | Path:
    name = str(name_or_path)
    shipped = resources.files("presets").joinpath(f"{name}.toml")
    if "/" not in name and not name.endswith(".toml") and shipped.is_file():
        return Path(str(shipped))
    return name_or_path


def is_mission_preset(name_or_path: str | Path) -> bool:
    """Whether a shipped preset name or a TOML path describes a mission (has ``[mission]``)."""
    source = _preset_source(name_or_path)
    path = Path(source)
    if not path.is_file():
        return False
    try:
        return _has_mission_table(path.read_text("utf-8"))
    except (OSError, UnicodeDecodeError):
        return False


def validate_mission(data: Mapping[str, Any]) -> MissionConfig:
    """A MissionConfig from plain data, raising ConfigError naming each bad field."""
    try:
        return MissionConfig.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(format_validation_error(err)) from None


def load_mission(
    preset: str | Path | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
) -> MissionConfig:
    """Defaults, then a mission preset (name or TOML path), then dotted overrides.

    ``overrides`` is a mapping ``{"mission.wind_level": 50}`` or strings
    ``"mission.wind_level=50"``.
    """
    data = read_preset(_preset_source(preset)) if preset is not None else {}
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = dict(parse_override(item) for item in overrides)
    if overrides:
        data = apply_overrides(data, overrides)
    return validate_mission(data)
