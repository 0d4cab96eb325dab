"""Every integer parameter has an upper bound that 64 bits hold; every float is finite.

The fields are found by walking the configuration models (``Config`` and ``MissionConfig``,
their sections and the sections' sections), so that a field added later is checked too.
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable, Iterator
from typing import Any

import annotated_types
import pytest
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from sim.algorithms import register_algorithm, registry
from sim.config import INT64_MAX, Config, ConfigError, validate_config
from sim.mission.config import MissionConfig, validate_mission

ROOTS: dict[type[BaseModel], Callable[[dict[str, Any]], Any]] = {
    Config: validate_config,
    MissionConfig: validate_mission,
}


def _leaves(annotation: Any) -> Iterator[Any]:
    """The plain types inside ``annotation`` (``tuple[float, int] | None``: float, int, None)."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Annotated:
        yield from _leaves(args[0])
    elif args:
        for arg in args:
            yield from _leaves(arg)
    else:
        yield annotation


def _section(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    return None


def walk(
    model: type[BaseModel], prefix: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], FieldInfo]]:
    """Every (path, field) of ``model`` and of the models its fields hold, depth first."""
    for name, info in model.model_fields.items():
        path = (*prefix, name)
        section = _section(info.annotation)
        if section is not None:
            yield from walk(section, path)
        else:
            yield path, info


def fields_of(kind: type) -> list[tuple[type[BaseModel], tuple[str, ...], FieldInfo]]:
    """(root model, path, field) of every field whose type holds ``kind``."""
    found = []
    for root in ROOTS:
        for path, info in walk(root):
            if kind in set(_leaves(info.annotation)):
                found.append((root, path, info))
    return found


def nested(path: tuple[str, ...], value: Any) -> dict[str, Any]:
    """``{"a": {"b": value}}`` for the path ``("a", "b")``."""
    data: Any = value
    for part in reversed(path):
        data = {part: data}
    return data


def upper_bound(info: FieldInfo) -> int | None:
    """The largest integer ``info`` accepts (its ``le``, or ``lt`` - 1), None when unbounded."""
    for meta in info.metadata:
        if isinstance(meta, annotated_types.Le):
            return int(meta.le)
        if isinstance(meta, annotated_types.Lt):
            return int(meta.lt) - 1
    return None


def dotted(path: tuple[str, ...]) -> str:
    return ".".join(path)


def ids(fields: list[tuple[type[BaseModel], tuple[str, ...], FieldInfo]]) -> list[str]:
    """Test ids: ``Config:swarm.max_neig``."""
    return [f"{root.__name__}:{dotted(path)}" for root, path, _ in fields]


INT_FIELDS = fields_of(int)
FLOAT_FIELDS = fields_of(float)


def test_the_walk_finds_the_fields_of_nested_sections():
    ints = {dotted(path) for _, path, _ in INT_FIELDS}
    assert {"swarm.max_neig", "sim.seed", "quadcopter.n_substeps"} <= ints
    assert "mission.rrt_max_iterations" in ints
    floats = {dotted(path) for _, path, _ in FLOAT_FIELDS}
    assert {"swarm.r_coll", "quadcopter.battery.Q0", "wind.gust_speed"} <= floats


@pytest.mark.parametrize(("root", "path", "info"), INT_FIELDS, ids=ids(INT_FIELDS))
def test_every_integer_takes_its_bound_and_refuses_one_more(root, path, info):
    bound = upper_bound(info)
    assert bound is not None, f"{dotted(path)} has no upper bound"
    assert bound <= INT64_MAX
    validate = ROOTS[root]
    validate(nested(path, bound))
    with pytest.raises(ConfigError) as refused:
        validate(nested(path, bound + 1))
    assert str(refused.value).startswith(f"{dotted(path)}: "), refused.value


def test_the_neighbour_cap_is_at_most_the_largest_swarm():
    with pytest.raises(ConfigError, match=r"swarm\.max_neig: .*less than or equal to 50000"):
        validate_config({"swarm": {"max_neig": 2**64}})


@pytest.fixture
def modelless_plugin(monkeypatch) -> str:
    """An algorithm registered, for this test only, without a parameter model: nothing but
    the configuration checks its parameters."""
    monkeypatch.setattr(registry, "_ALGORITHMS", dict(registry._ALGORITHMS))
    register_algorithm("bare_plugin")(lambda inp: inp.vel * 0.0)
    return "bare_plugin"


def test_a_plugin_integer_past_64_bits_is_refused_naming_it(modelless_plugin):
    fits = validate_config({"plugins": {modelless_plugin: {"k": [INT64_MAX, -INT64_MAX - 1]}}})
    assert fits.plugins[modelless_plugin]["k"][0] == INT64_MAX
    with pytest.raises(ConfigError, match=r"^plugins\.bare_plugin\.k\.1: an integer must"):
        validate_config({"plugins": {modelless_plugin: {"k": [1, INT64_MAX + 1]}}})


def test_a_plugin_number_that_is_not_finite_is_refused_naming_it(modelless_plugin):
    with pytest.raises(ConfigError, match=r"^plugins\.bare_plugin\.gain: .*finite"):
        validate_config({"plugins": {modelless_plugin: {"gain": math.inf}}})


def poisoned(annotation: Any, bad: float) -> Any:
    """A value of type ``annotation`` (a float, or tuples and lists of floats) whose every
    float is ``bad``."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return poisoned(args[0], bad)
    if origin in (typing.Union, types.UnionType):
        return poisoned(next(a for a in args if a is not type(None)), bad)
    if origin is tuple:
        items = args[:1] * 3 if args[-1:] == (Ellipsis,) else args
        return [poisoned(item, bad) for item in items]
    if origin is list:
        return [poisoned(args[0], bad)]
    assert annotation is float, annotation
    return bad


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan], ids=["inf", "-inf", "nan"])
@pytest.mark.parametrize(("root", "path", "info"), FLOAT_FIELDS, ids=ids(FLOAT_FIELDS))
def test_every_float_refuses_what_is_not_finite(root, path, info, bad):
    with pytest.raises(ConfigError) as refused:
        ROOTS[root](nested(path, poisoned(info.annotation, bad)))
    field, _, reason = str(refused.value).splitlines()[0].partition(": ")
    assert field.split(".")[: len(path)] == list(path), refused.value
    assert "finite number" in reason, refused.value
