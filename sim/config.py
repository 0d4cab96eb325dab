"""Configuration of a run: pydantic models with SwarmLab's defaults, presets and overrides.

A :class:`Config` is built from defaults (spec §20), then a preset TOML file, then dotted
``key=value`` overrides (``swarm.nb_agents=25``). Every error names the field that is wrong.

Sections (``Config`` fields): ``sim`` (time), ``swarm`` (agents, neighbours, migration,
initial cube), ``vasarhelyi`` and ``olfati_saber`` (algorithm gains), ``map`` (obstacles),
``quadcopter`` (quadcopter body, autopilot and battery), ``quirks`` (how SwarmLab's known
quirks, spec §22, are treated), ``course`` (an endless course, off by default; an
addition, see ``sim.course``), ``realism`` (delays, GPS error, packet loss and the like, off
by default; an addition, see ``sim.realism``), ``plugins`` (parameters of algorithms
registered outside this package).
"""

from __future__ import annotations

import difflib
import functools
import math
import tomllib
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from sim._params import FrozenModel, is_live, param
from sim.algorithms import get_algorithm, known_algorithms
from sim.algorithms.olfati_saber import OlfatiSaberParams
from sim.algorithms.vasarhelyi import VasarhelyiParams
from sim.compare import CompareParams, second_swarm_data
from sim.course import CourseParams
from sim.dynamics import known_dynamics
from sim.realism import RealismParams
from sim.vehicles.quadcopter.params import QuadcopterParams

Vector3 = tuple[float, float, float]

MAX_AGENTS = 50_000
"""Largest swarm accepted (memory for the neighbour arrays and records stays a few GB)."""


INT64_MAX = 2**63 - 1
"""Largest integer the store (SQLite), the viewer (msgpack) and numpy hold: the ceiling of
every integer of a configuration (each field has its own, lower bound)."""


class ConfigError(ValueError):
    """A configuration problem; the message names the field (``swarm.nb_agents: ...``)."""


MIN_DT = 1e-6
"""Shortest step accepted [s]: with end_time <= 86,400 s and sample_period <= 3600 s it keeps
``end_time / dt`` and ``sample_period / dt`` below 1e11, so counting steps never overflows."""


class TimeParams(FrozenModel):
    """Time keeping (spec §4.1). The loop runs ``round(end_time / dt)`` steps of ``dt``."""

    dt: float = param(0.01, "Simulation step", title="Time step", unit="s", ge=MIN_DT, le=0.1)
    end_time: float = param(
        120.0, "Simulated duration", title="Duration", unit="s", gt=0, le=86_400
    )
    seed: int = param(
        5,
        "Random seed (initial positions, noise, random maps)",
        title="Random seed",
        ge=0,
        le=2**32 - 1,
    )
    sample_period: float = param(
        0.1, "Period of recorded samples", title="Sample period", unit="s", gt=0, le=3600
    )

    @model_validator(mode="after")
    def _sample_period_is_whole_steps(self) -> TimeParams:
        ratio = self.sample_period / self.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"sample_period ({self.sample_period} s) must be a whole number of steps "
                f"of dt ({self.dt} s)"
            )
        if self.end_time < self.dt:
            raise ValueError("end_time must be at least one step dt")
        return self

    @property
    def n_steps(self) -> int:
        """Number of steps of the run."""
        return round(self.end_time / self.dt)

    @property
    def steps_per_sample(self) -> int:
        """Steps between two recorded samples."""
        return round(self.sample_period / self.dt)


class SimParams(TimeParams):
    """Time keeping of a swarm run, and whether trajectories are recorded."""

    record_trajectory: bool = param(
        True, "Keep positions and velocities at every sample", title="Record trajectories"
    )


class SwarmParams(FrozenModel):
    """The swarm: agents, algorithm, neighbour rule, migration and initial cube (spec §20.2)."""

    nb_agents: int = param(5, "Number of agents", title="Number of drones", ge=1, le=MAX_AGENTS)
    algorithm: str = param(
        "vasarhelyi", "Swarm algorithm, by registered name", title="Flocking algorithm", live=True
    )
    dynamics: str = param("point_mass", "Agent dynamics, by registered name", title="Drone model")
    r: float | None = param(
        150.0,
        "Metric neighbourhood radius (None: unlimited)",
        title="Neighbourhood radius",
        toggle="Limit the neighbourhood radius",
        unit="m",
        gt=0,
        live=True,
    )
    max_neig: int | None = param(
        10,
        f"Topological cap nn: nearest neighbours kept, at most {MAX_AGENTS:,} (the largest "
        "swarm; None: unlimited)",
        title="Most neighbours per drone",
        toggle="Limit the number of neighbours",
        ge=1,
        le=MAX_AGENTS,
        live=True,
    )
    r_coll: float = param(
        0.5,
        "Collision radius of an agent (pairs collide below 2 r_coll)",
        title="Collision radius",
        gui_range=(0.1, 5.0),
        unit="m",
        gt=0,
        live=True,
    )
    d_ref: float = param(
        25.0,
        "Reference inter-agent distance",
        title="Reference distance",
        gui_range=(1.0, 100.0),
        unit="m",
        gt=0,
        le=1000,
        live=True,
    )
    v_ref: float = param(
        6.0,
        "Reference (migration) speed",
        title="Reference speed",
        gui_range=(0.0, 20.0),
        unit="m/s",
        ge=0,
        le=100,
        live=True,
    )
    u_ref: Vector3 = param(
        (1.0, 0.0, 0.0),
        "Migration direction, NED (normalised on load)",
        title="Migration direction",
        live=True,
    )
    mode: Literal["migration", "goal", "self_propulsion"] = param(
        "migration",
        "Navigation term: migration along u_ref, goal x_goal, or self-propulsion",
        title="Navigation",
        live=True,
    )
    x_goal: Vector3 | None = param(
        None, "Goal point for mode 'goal', NED", title="Goal point", unit="m", live=True
    )
    max_v: float | None = param(
        7.0,
        "Speed cap (None: no cap)",
        title="Speed limit",
        toggle="Limit the speed",
        gui_range=(0.5, 30.0),
        unit="m/s",
        gt=0,
        live=True,
    )
    max_a: float | None = param(
        10.0,
        "Acceleration cap (None: no cap)",
        title="Acceleration limit",
        toggle="Limit the acceleration",
        gui_range=(0.5, 30.0),
        unit="m/s^2",
        gt=0,
        live=True,
    )
    c_r: float = param(
        0.0,
        "Std of additive Gaussian velocity noise (0: none)",
        title="Velocity noise",
        unit="m/s",
        ge=0,
        live=True,
    )
    init_corner: Vector3 = param(
        (-10.0, 150.0, -50.0),
        "Corner P0 of the initial cube, NED",
        title="Corner of the start cube",
        unit="m",
    )
    init_edge: float = param(
        20.0,
        "Edge P of the initial cube",
        title="Edge of the start cube",
        unit="m",
        ge=0,
        le=100_000,
    )
    init_rng: Literal["matlab", "numpy"] = param(
        "matlab",
        "Initial positions from MATLAB's Mersenne Twister stream (SwarmLab's exact starts) "
        "or numpy's default generator",
        title="Start positions from",
    )
    min_spacing: float = param(
        0.0,
        "Minimum initial distance between agents (numpy generator only)",
        title="Smallest start spacing",
        unit="m",
        ge=0,
    )

    @field_validator("u_ref")
    @classmethod
    def _normalise_u_ref(cls, value: Vector3) -> Vector3:
        norm = math.sqrt(sum(c * c for c in value))
        if not math.isfinite(norm) or norm < 1e-9:
            raise ValueError("u_ref must be a finite, non-zero vector")
        return (value[0] / norm, value[1] / norm, value[2] / norm)

    @model_validator(mode="after")
    def _consistent(self) -> SwarmParams:
        if self.mode == "goal" and self.x_goal is None:
            raise ValueError("mode 'goal' needs x_goal")
        if self.min_spacing > 0 and self.init_rng == "matlab":
            raise ValueError("min_spacing needs init_rng = 'numpy' (SwarmLab enforces none)")
        return self


Cylinder = tuple[float, float, float]
Sphere = tuple[float, float, float, float]


MAX_FOREST_TRUNKS = 4_000
"""Most trunks a random forest may need (about 10 s to plant on 2 cores; every step checks
each drone against every trunk)."""


class MapParams(FrozenModel):
    """Obstacles and arena (spec §8). Cylinders are vertical and infinitely tall."""

    enabled: bool = param(
        True, "Cylinder map on (SwarmLab's ACTIVE_ENVIRONMENT)", title="Cylinder obstacles"
    )
    generator: Literal["shifted_grid", "grid", "random_forest", "list"] = param(
        "shifted_grid",
        "Cylinder layout: SwarmLab's shifted grid, its regular grid, a seeded random forest, "
        "or the explicit list 'cylinders'",
        title="Cylinder layout",
    )
    width: float = param(
        300.0, "Side of the square map", title="Map size", unit="m", gt=0, le=100_000
    )
    max_height: float = param(
        100.0, "Building height (drawing only)", title="Building height", unit="m", gt=0
    )
    nb_blocks: int = param(4, "Buildings per row (grids)", title="Buildings per row", ge=1, le=100)
    street_width_perc: float = param(
        0.5, "Street share of a block (grids)", title="Street share of a block", gt=0, lt=1
    )
    bl_corner: tuple[float, float] = param(
        (0.0, 0.0),
        "South-west corner of the map (north, east)",
        title="South-west corner",
        unit="m",
    )
    density: float = param(
        0.17,
        "Random forest: fraction of the map area covered by trunks",
        title="Forest density",
        gt=0,
        le=0.6,
    )
    radius_min: float = param(
        3.0, "Random forest: smallest trunk radius", title="Smallest trunk radius", unit="m", gt=0
    )
    radius_max: float = param(
        10.0, "Random forest: largest trunk radius", title="Largest trunk radius", unit="m", gt=0
    )
    min_gap: float = param(
        8.0,
        "Random forest: smallest free gap between two trunks",
        title="Smallest gap between trunks",
        unit="m",
        ge=0,
    )
    seed: int | None = param(
        None,
        "Seed of the random forest (None: sim.seed)",
        title="Forest seed",
        toggle="Own seed for the forest",
        ge=0,
        le=2**32 - 1,
    )
    start_clearance: float = param(
        10.0,
        "Random forest: no trunk within this distance of the initial cube",
        title="Free space around the start",
        unit="m",
        ge=0,
    )
    cylinders: list[Cylinder] = param(
        [],
        "Explicit cylinders (north, east, radius) for generator 'list'",
        title="Listed cylinders",
        unit="m",
    )
    spheres_enabled: bool = param(False, "Spherical obstacles on", title="Sphere obstacles")
    spheres: list[Sphere] = param(
        [(-70.0, 50.0, 5.0, 50.0), (70.0, 50.0, 5.0, 50.0), (0.0, 200.0, 5.0, 50.0)],
        "Spheres (north, east, down, radius)",
        title="Listed spheres",
        unit="m",
    )
    arena_enabled: bool = param(False, "Cubic arena walls on", title="Arena walls")
    arena: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = param(
        ((-100.0, 100.0), (-100.0, 100.0), (-100.0, 100.0)),
        "Arena bounds per NED axis (low, high)",
        title="Arena bounds",
        unit="m",
    )

    def forest_trunks(self) -> float:
        """Trunks a random forest of these parameters holds, about: the covered area over
        a trunk's mean area (radii uniform between radius_min and radius_max)."""
        low, high = self.radius_min, self.radius_max
        mean_square = (low * low + low * high + high * high) / 3.0
        area = self.density * self.width * self.width
        return area / (math.pi * mean_square) if mean_square > 0 else math.inf

    @model_validator(mode="after")
    def _consistent(self) -> MapParams:
        if self.radius_min > self.radius_max:
            raise ValueError("radius_min must not exceed radius_max")
        if self.generator == "random_forest" and self.forest_trunks() > MAX_FOREST_TRUNKS:
            raise ValueError(
                f"a random forest of about {self.forest_trunks():,.0f} trunks (density "
                f"{self.density:g}, width {self.width:g} m, radius_min {self.radius_min:g} m, "
                f"radius_max {self.radius_max:g} m); the most is {MAX_FOREST_TRUNKS:,}: raise "
                "radius_min and radius_max, or lower density or width"
            )
        for low, high in self.arena:
            if not low < high:
                raise ValueError("arena bounds must satisfy low < high on every axis")
        for shape in (*self.cylinders, *self.spheres):
            if shape[-1] <= 0:
                raise ValueError("obstacles need a positive radius")
        return self


class QuirkParams(FrozenModel):
    """How SwarmLab's quirks (spec §22) are treated. Defaults reproduce the paper's results.

    The full table, with the reason for each default, is in docs/quirks.md.
    """

    olfati_saturation: bool = param(
        False,
        "Q1: cap Olfati-Saber commands by max_v and max_a (SwarmLab never does)",
        title="Speed limits also for Olfati-Saber",
        live=True,
    )
    friction: Literal["anti_alignment", "alignment"] = param(
        "anti_alignment",
        "Q2: Vasarhelyi friction pushes away from neighbours' velocities as coded "
        "('anti_alignment') or toward them ('alignment')",
        title="Friction direction (Vasarhelyi)",
        live=True,
    )
    olfati_velocity_matching: Literal["fixed", "swarmlab"] = param(
        "fixed",
        "Q3: Olfati-Saber velocity matching (migration off) as c_vm (v_j - v_i), or SwarmLab's "
        "linear-indexing bug",
        title="Velocity matching (Olfati-Saber)",
        live=True,
    )
    metric_neighbourhood: Literal["fixed", "swarmlab"] = param(
        "fixed",
        "Q6: nearest-nn cut of the metrics' graph applied per agent, or SwarmLab's column bug",
        title="Neighbour cut of the metrics",
        live=True,
    )
    olfati_arena_ramp: Literal["fixed", "swarmlab"] = param(
        "fixed",
        "Q8: Olfati-Saber lower arena ramp uses (x - x_low) or SwarmLab's (x + x_low)",
        title="Arena ramp (Olfati-Saber)",
        live=True,
    )
    olfati_z_up_geometry: bool = param(
        False,
        "Q9: read sphere centres and arena z-bounds as 'up' in Olfati-Saber, as SwarmLab does",
        title="Sphere and arena heights read as up (Olfati-Saber)",
        live=True,
    )


class Config(FrozenModel):
    """A complete, validated run description."""

    title: str = Field("", description="Short name shown in listings", max_length=200)
    description: str = Field("", description="What the scenario shows", max_length=4000)
    watch: str = Field(
        "", description="What to watch while it runs, shown to the audience", max_length=1000
    )
    sim: SimParams = SimParams()
    swarm: SwarmParams = SwarmParams()
    vasarhelyi: VasarhelyiParams = VasarhelyiParams()
    olfati_saber: OlfatiSaberParams = OlfatiSaberParams()
    map: MapParams = MapParams()
    quadcopter: QuadcopterParams = QuadcopterParams()
    quirks: QuirkParams = QuirkParams()
    course: CourseParams = CourseParams()
    realism: RealismParams = RealismParams()
    compare: CompareParams = CompareParams()
    plugins: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="Parameters of algorithms registered outside this package, by name",
    )

    @model_validator(mode="after")
    def _known_plugins(self) -> Config:
        if self.swarm.algorithm not in known_algorithms():
            raise ValueError(
                f"swarm.algorithm: unknown algorithm {self.swarm.algorithm!r}; "
                f"known: {', '.join(known_algorithms())}"
            )
        if self.swarm.dynamics not in known_dynamics():
            raise ValueError(
                f"swarm.dynamics: unknown dynamics {self.swarm.dynamics!r}; "
                f"known: {', '.join(known_dynamics())}"
            )
        spec = get_algorithm(self.swarm.algorithm)
        if self.swarm.mode not in spec.modes:
            raise ValueError(
                f"swarm.mode: {self.swarm.algorithm} does not support mode "
                f"{self.swarm.mode!r}; supported: {', '.join(spec.modes)}"
            )
        other = self.compare.algorithm
        if other is not None:
            if other not in known_algorithms():
                raise ValueError(
                    f"compare.algorithm: unknown algorithm {other!r}; "
                    f"known: {', '.join(known_algorithms())}"
                )
            if other == self.swarm.algorithm:
                raise ValueError(
                    f"compare.algorithm: the first swarm already flies {other!r}; "
                    "name another algorithm"
                )
            if self.swarm.mode not in get_algorithm(other).modes:
                raise ValueError(
                    f"compare.algorithm: {other} does not support mode {self.swarm.mode!r}"
                )
        if self.course.enabled and self.swarm.mode != "migration":
            raise ValueError(
                "course.enabled: the course steers u_ref; needs swarm.mode 'migration'"
            )
        problem = self.course.problem(self.map)
        if problem is not None:
            raise ValueError(problem)
        for name, values in self.plugins.items():
            if name not in known_algorithms():
                raise ValueError(f"plugins.{name}: no algorithm of that name is registered")
            unfit = _unfit_number(values, f"plugins.{name}")
            if unfit is not None:
                raise ValueError(unfit)
            model = get_algorithm(name).params_model
            if model is not None:
                try:
                    model.model_validate(values)
                except ValidationError as err:
                    raise ValueError(f"plugins.{name}: {format_validation_error(err)}") from err
        return self

    def second_swarm(self) -> Config | None:
        """The configuration of the swarm compared with this one (``sim.compare``): the same
        with ``compare.algorithm`` flying; None when no comparison is set."""
        if self.compare.algorithm is None:
            return None
        data = second_swarm_data(self.model_dump(mode="json"), self.compare.algorithm)
        return validate_config(data)

    def algorithm_params(self, name: str | None = None) -> BaseModel | None:
        """The parameter model of algorithm ``name`` (default: the selected one)."""
        spec = get_algorithm(name or self.swarm.algorithm)
        if spec.section is not None:
            return getattr(self, spec.section)
        if spec.params_model is None:
            return None
        return spec.params_model.model_validate(self.plugins.get(spec.name, {}))


def _unfit_number(value: Any, path: str) -> str | None:
    """``"dotted.path: reason"`` of the first number in ``value`` (nested mappings and lists)
    that is not finite or, an integer, that 64 bits cannot hold; else None. Plug-in
    parameters are kept as given, whatever their model."""
    if isinstance(value, float) and not math.isfinite(value):
        return f"{path}: Input should be a finite number"
    if isinstance(value, int) and not isinstance(value, bool):
        fits = -INT64_MAX - 1 <= value <= INT64_MAX
        return None if fits else f"{path}: an integer must lie within ±{INT64_MAX:,}"
    if isinstance(value, Mapping):
        items: Iterable[tuple[Any, Any]] = value.items()
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        unfit = _unfit_number(item, f"{path}.{key}")
        if unfit is not None:
            return unfit
    return None


# --------------------------------------------------------------------------------------------
# Errors, overrides and presets


def format_validation_error(err: ValidationError, *, prefix: str = "") -> str:
    """One line per problem, each starting with the dotted field path."""
    lines = []
    for problem in err.errors():
        loc = ".".join(str(part) for part in problem["loc"] if part != "__root__")
        msg = problem["msg"].removeprefix("Value error, ")
        if problem["type"] == "extra_forbidden":
            msg = "unknown key" + _suggestion(prefix, problem["loc"])
        path = ".".join(p for p in (prefix, loc) if p)
        lines.append(f"{path}: {msg}" if path else msg)
    return "\n".join(lines)


def _suggestion(prefix: str, loc: tuple[Any, ...]) -> str:
    model: type[BaseModel] = Config
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        annotation = getattr(field, "annotation", None)
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return ""
        model = annotation
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1)
    return (
        f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(model.model_fields)})"
    )


def validate_config(data: Mapping[str, Any]) -> Config:
    """Build a Config from plain data, raising :class:`ConfigError` naming each bad field."""
    try:
        return Config.model_validate(dict(data))
    except ValidationError as err:
        raise ConfigError(format_validation_error(err)) from None


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``"swarm.nb_agents=25"`` into a key and a value read as TOML (else a string)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {text!r}: expected dotted.key=value")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    if raw.lower() in ("none", "null"):
        value = None
    return key, value


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``data`` with each dotted key set (``{"sim.end_time": 5}``)."""
    result = _deep_copy(data)
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise ConfigError(f"{key}: malformed key")
        node = result
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{key}: {part!r} is not a section")
            node = child
        node[parts[-1]] = value
    return result


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def preset_names(kind: Literal["swarm", "mission", "all"] = "swarm") -> list[str]:
    """Names of the presets shipped in the ``presets`` package (read once: package data).

    ``kind``: swarm runs (this module's Config), single-drone missions (files with a
    ``[mission]`` table, see ``sim.mission``), or both.
    """
    return list(_preset_names(kind))


@functools.cache
def _preset_names(kind: str) -> tuple[str, ...]:
    folder = resources.files("presets")
    names = sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )
    if kind == "all":
        return tuple(names)
    return tuple(n for n in names if ("mission" in read_preset(n)) == (kind == "mission"))


def read_preset(name_or_path: str | Path) -> dict[str, Any]:
    """The raw data of a shipped preset (by name) or of any TOML file (by path)."""
    text, origin = _preset_text(name_or_path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{origin}: not valid TOML ({err})") from None


def _preset_text(name_or_path: str | Path) -> tuple[str, str]:
    name = str(name_or_path)
    if name in preset_names("all"):
        return resources.files("presets").joinpath(f"{name}.toml").read_text("utf-8"), name
    path = Path(name)
    if path.suffix == ".toml" or path.exists():
        try:
            return path.read_text("utf-8"), str(path)
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"{path}: cannot read ({err})") from None
    raise ConfigError(
        f"unknown preset {name!r}; known presets: {', '.join(preset_names('all'))} "
        "(or give a path to a .toml file)"
    )


def load_config(
    preset: str | Path | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
) -> Config:
    """Defaults, then a preset (name or TOML path), then dotted overrides.

    ``overrides`` is a mapping ``{"swarm.nb_agents": 25}`` or strings ``"swarm.nb_agents=25"``.
    """
    data = read_preset(preset) if preset is not None else {}
    if "mission" in data:
        raise ConfigError(
            f"{preset}: a single-drone mission, not a swarm run (see sim.mission.load_mission)"
        )
    if overrides is not None and not isinstance(overrides, Mapping):
        overrides = dict(parse_override(item) for item in overrides)
    if overrides:
        data = apply_overrides(data, overrides)
    return validate_config(data)


def live_keys() -> list[str]:
    """Dotted keys that may change during a run (declared with ``live=True``)."""
    keys = []
    for section, field in Config.model_fields.items():
        model = field.annotation
        if isinstance(model, type) and issubclass(model, BaseModel):
            keys += [f"{section}.{name}" for name in model.model_fields if is_live(model, name)]
    return keys
