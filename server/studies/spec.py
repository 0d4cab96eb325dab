"""Study files: what a sweep or a tuning runs, read from TOML (or JSON over REST) and checked.

Both kinds name a ``base`` (a preset or a TOML file) with dotted ``overrides``, and the
``seeds`` every configuration runs on. A sweep adds ``grid`` (dotted key -> list of values,
every combination) or ``points`` (a list of tables of dotted keys), and the ``metric`` its
figure shows. A tuning adds ``params`` (dotted key -> ``[low, high]`` or ``{low, high, log,
int}``), the ``objective`` (see :mod:`server.studies.objective`), ``trials``, ``sampler``,
``sampler_seed`` and ``batch``.

Every problem is a :class:`SpecError` whose lines start with the field: ``params."swarm.d_ref":
low must be below high``; a key that the configuration refuses names the key under the
spec's field (``grid."swarm.nb_agent": unknown key (did you mean 'nb_agents'?)``).
"""

from __future__ import annotations

import itertools
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from sim.config import Config, ConfigError, apply_overrides, load_config, read_preset
from sim.mission import is_mission_preset

MAX_RUNS = 100_000
"""Most runs one study may ask for (configurations x seeds, or trials x seeds)."""


class SpecError(ConfigError):
    """A study file problem; each line starts with the dotted field (``trials: ...``)."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ParamRange(_Model):
    """The range of one tuned parameter: ``low <= value <= high``, sampled on a log scale with
    ``log`` (both bounds > 0), as an integer with ``int``."""

    low: float = Field(allow_inf_nan=False)
    high: float = Field(allow_inf_nan=False)
    log: bool = False
    int: bool = False

    @model_validator(mode="before")
    @classmethod
    def _from_pair(cls, value: Any) -> Any:
        if isinstance(value, list | tuple):
            if len(value) != 2:
                raise ValueError("give [low, high] or {low = ..., high = ..., log = true}")
            return {"low": value[0], "high": value[1]}
        return value

    @model_validator(mode="after")
    def _ordered(self) -> ParamRange:
        if not self.low < self.high:
            raise ValueError(f"low ({self.low:g}) must be below high ({self.high:g})")
        if self.log and self.low <= 0:
            raise ValueError("a log scale needs low > 0")
        return self


class StudySpec(_Model):
    """What every study has: the base configuration and the seeds."""

    base: str = Field(min_length=1, max_length=1000, description="Preset name or TOML path")
    overrides: dict[str, Any] = Field(default_factory=dict, description="Dotted key -> value")
    seeds: list[int] = Field(default=[1], min_length=1, max_length=1000)
    title: str = Field("", max_length=200)

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, seeds: list[int]) -> list[int]:
        if any(not 0 <= s <= 2**32 - 1 for s in seeds):
            raise ValueError("each seed must be in 0..4294967295")
        if len(set(seeds)) != len(seeds):
            raise ValueError("seeds must differ")
        return seeds

    def base_data(self) -> dict[str, Any]:
        """The base preset's data with the overrides applied (nested tables, as a preset)."""
        return apply_overrides(read_preset(self.base), self.overrides)

    def config_for(self, values: Mapping[str, Any], seed: int | None = None) -> Config:
        """The validated configuration of the base with ``values`` (dotted keys) and ``seed``."""
        changes = dict(values)
        if seed is not None:
            changes["sim.seed"] = seed
        return load_config(self.base, {**self.overrides, **changes})


class SweepSpec(StudySpec):
    """A sweep: every configuration of ``grid`` (or each of ``points``) on every seed."""

    kind: Literal["sweep"] = "sweep"
    grid: dict[str, list[Any]] | None = None
    points: list[dict[str, Any]] | None = None
    metric: str = Field("order.mean", description="Summary shown by the figure")

    @field_validator("metric")
    @classmethod
    def _metric(cls, metric: str) -> str:
        from server.cli import SUMMARY_SERIES
        from server.studies.objective import check_key

        if metric == "vasarhelyi2018":
            return metric
        check_key(metric)
        head = metric.rpartition(".")[0]
        if head != "totals" and head not in SUMMARY_SERIES:
            raise ValueError(
                f"{metric!r}: results.csv summarises {', '.join(SUMMARY_SERIES)}, totals.* "
                "and vasarhelyi2018"
            )
        return metric

    @model_validator(mode="after")
    def _one_design(self) -> SweepSpec:
        if (self.grid is None) == (self.points is None):
            raise ValueError("give exactly one of grid (key -> values) or points (list of tables)")
        design = self.grid if self.grid is not None else {}
        for key, values in design.items():
            if not values:
                raise ValueError(f'grid."{key}": needs at least one value')
        if self.points is not None and not self.points:
            raise ValueError("points: needs at least one point")
        return self

    def swept_keys(self) -> list[str]:
        """The swept dotted keys, in the spec's order."""
        if self.grid is not None:
            return list(self.grid)
        keys: list[str] = []
        for point in self.points or ():
            keys += [k for k in point if k not in keys]
        return keys

    def configurations(self) -> list[dict[str, Any]]:
        """Every swept configuration as dotted key -> value."""
        if self.grid is not None:
            keys = list(self.grid)
            combos = itertools.product(*self.grid.values())
            return [dict(zip(keys, combo, strict=True)) for combo in combos]
        return [dict(point) for point in self.points or ()]


class TuneSpec(StudySpec):
    """A tuning: ``trials`` candidates of ``params`` chosen by ``sampler``, each scored by the
    objective(s), averaged over ``seeds``; evaluated ``batch`` at a time."""

    kind: Literal["tune"] = "tune"
    params: dict[str, ParamRange] = Field(min_length=1, max_length=100)
    objective: Any = "vasarhelyi2018"
    trials: int = Field(32, ge=1, le=100_000)
    sampler: Literal["cmaes", "tpe", "nsga2", "random"] = "cmaes"
    sampler_seed: int = Field(0, ge=0, le=2**32 - 1)
    batch: int = Field(
        4, ge=1, le=1024, description="Trials asked at once (fixes the trials for a seed)"
    )

    @field_validator("objective")
    @classmethod
    def _objective(cls, value: Any) -> Any:
        from server.studies.objective import parse_objectives

        parse_objectives(value)  # raises ValueError naming the problem
        return value

    @model_validator(mode="after")
    def _sampler_fits(self) -> TuneSpec:
        n = len(self.objectives())
        if n > 1 and self.sampler not in ("nsga2", "tpe", "random"):
            raise ValueError(f"sampler: {self.sampler} takes one objective; use nsga2 for {n}")
        if n == 1 and self.sampler == "nsga2":
            raise ValueError("sampler: nsga2 is for several objectives (give a list)")
        return self

    def objectives(self) -> list[Any]:
        """The parsed objectives (one, or several for a Pareto front)."""
        from server.studies.objective import parse_objectives

        return parse_objectives(self.objective)


def spec_difference(stored: Mapping[str, Any], given: Mapping[str, Any]) -> str:
    """Which fields of two specs (as JSON data) differ: ``params, base differ``, or ""."""
    fields = [k for k in {**stored, **given} if stored.get(k) != given.get(k)]
    if not fields:
        return ""
    return f"{', '.join(fields)} {'differs' if len(fields) == 1 else 'differ'}"


def _field(loc: tuple[Any, ...]) -> str:
    parts = []
    for part in loc:
        text = str(part)
        parts.append(f'"{text}"' if "." in text else text)
    return ".".join(parts)


def _validation_message(err: ValidationError) -> str:
    lines = []
    for problem in err.errors():
        loc = tuple(problem["loc"])
        msg = problem["msg"].removeprefix("Value error, ")
        if problem["type"] == "extra_forbidden":
            msg = "unknown field"
        lines.append(f"{_field(loc)}: {msg}" if loc else msg)
    return "\n".join(lines)


def check_spec(spec: StudySpec) -> None:
    """Every configuration the study will run must validate; problems name the spec field."""
    try:
        read_preset(spec.base)
    except ConfigError as err:
        raise SpecError(f"base: {err}") from None
    if is_mission_preset(spec.base):
        raise SpecError(
            f"base: {spec.base} is a single-drone mission; a study runs a swarm preset "
            "(swarmlab presets lists them) or a swarm TOML file"
        )
    try:
        spec.config_for({})
    except ConfigError as err:
        raise SpecError(_prefixed("overrides", err, spec.overrides)) from None
    if isinstance(spec, SweepSpec):
        where = "grid" if spec.grid is not None else "points"
        for i, values in enumerate(spec.configurations()):
            try:
                spec.config_for(values)
            except ConfigError as err:
                prefix = where if where == "grid" else f"points.{i}"
                raise SpecError(_prefixed(prefix, err, values)) from None
        n_runs = len(spec.configurations()) * len(spec.seeds)
        if n_runs > MAX_RUNS:
            raise SpecError(f"{where}: {n_runs} runs, more than {MAX_RUNS}")
    elif isinstance(spec, TuneSpec):
        for name, corner in (("low", "low"), ("high", "high")):
            values = {k: _value(r, corner) for k, r in spec.params.items()}
            try:
                spec.config_for(values)
            except ConfigError as err:
                raise SpecError(_prefixed("params", err, values, suffix=f" (at {name})")) from None
        _check_whole_numbers(spec)
        if spec.trials * len(spec.seeds) > MAX_RUNS:
            raise SpecError(f"trials: {spec.trials * len(spec.seeds)} runs, more than {MAX_RUNS}")


def _check_whole_numbers(spec: TuneSpec) -> None:
    """A float range (no ``int = true``) on a key that takes whole numbers passes at its
    corners (10.0 is a valid 10) but fails at the first sampled value: try one inside."""
    corner = {k: _value(r, "low") for k, r in spec.params.items()}
    for key, rng in spec.params.items():
        if rng.int:
            continue
        inside = _fractional(rng)
        try:
            spec.config_for({**corner, key: inside})
        except ConfigError as err:
            if "integer" in str(err):
                raise SpecError(
                    f'params."{key}": takes whole numbers; give '
                    f'"{key}" = {{ low = {rng.low:g}, high = {rng.high:g}, int = true }}'
                ) from None
            values = {**corner, key: inside}
            raise SpecError(_prefixed("params", err, values, suffix=f" (at {inside:g})")) from None


def _fractional(rng: ParamRange) -> float:
    """A value inside a float range with a fractional part."""
    middle = (rng.low + rng.high) / 2
    return middle if not middle.is_integer() else middle + min(0.5, (rng.high - rng.low) / 4)


def _value(rng: ParamRange, corner: str) -> float | int:
    value = rng.low if corner == "low" else rng.high
    return round(value) if rng.int else value


def _related(path: str, key: str) -> bool:
    """Whether an error's dotted ``path`` is ``key``, inside it, or a section holding it."""
    return path == key or path.startswith(f"{key}.") or key.startswith(f"{path}.")


def _prefixed(field: str, err: ConfigError, keys: Mapping[str, Any], *, suffix: str = "") -> str:
    """ConfigError lines ``path: msg`` as ``field."key": msg`` where a key of ``keys`` is
    the path or holds it, else ``field: path: msg``."""
    lines = []
    for line in str(err).splitlines():
        path, sep, msg = line.partition(": ")
        key = next((k for k in keys if _related(path, k)), None)
        if sep and key is not None:
            lines.append(f'{field}."{key}": {msg}{suffix}')
        else:
            lines.append(f"{field}: {line}{suffix}")
    return "\n".join(lines)


def parse_spec(data: Mapping[str, Any], *, kind: Literal["sweep", "tune"]) -> SweepSpec | TuneSpec:
    """A checked spec from plain data (a TOML file's tables or a REST body)."""
    model: type[SweepSpec] | type[TuneSpec] = SweepSpec if kind == "sweep" else TuneSpec
    payload = dict(data)
    if payload.get("kind", kind) != kind:
        raise SpecError(f"kind: expected {kind!r}, got {payload['kind']!r}")
    try:
        spec = model.model_validate(payload)
    except ValidationError as err:
        raise SpecError(_validation_message(err)) from None
    check_spec(spec)
    return spec


def load_spec(path: str | Path, *, kind: Literal["sweep", "tune"]) -> SweepSpec | TuneSpec:
    """Read and check a study file (TOML)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text("utf-8"))
    except OSError as err:
        raise SpecError(f"{path}: cannot read ({err.strerror or err})") from None
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: not valid TOML ({err})") from None
    return parse_spec(data, kind=kind)
