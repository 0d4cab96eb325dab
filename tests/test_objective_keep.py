"""A weighted objective's ``keep``: keys held at the base's (trial 0's) level, every unit below
it costing its weight; in a study the base's runs give the level, also to later batches and to
a resumed study."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import pytest

from server.studies.objective import Keep, Weighted, parse_objective, with_reference
from server.studies.spec import TuneSpec, parse_spec
from server.studies.tune import run_tune
from tests.study_helpers import tune_data


def run(order: float, speed: float, status: str = "done") -> dict[str, Any]:
    """A run's result with that mean order and mean speed."""
    return {
        "status": status,
        "summary": {"order": {"mean": order}, "speed_mean": {"mean": speed}},
        "totals": {},
    }


FAST = {"name": "fast", "weights": {"speed_mean.mean": 1.0}, "keep": {"order.mean": 50.0}}


def test_keep_is_parsed_and_checked():
    objective = parse_objective(FAST)
    assert objective == Weighted("fast", {"speed_mean.mean": 1.0}, {"order.mean": Keep(50.0)})
    table = {"order.mean": {"weight": 50, "margin": 0.03}}
    assert parse_objective({**FAST, "keep": table}).keep == {"order.mean": Keep(50.0, 0.03)}
    assert parse_objective({"weights": {"order.mean": 1}}).keep == {}  # as before
    for keep, message in [
        ({"order.avg": 1.0}, "unknown statistic"),
        ({"order.mean": 0.0}, "keep.order.mean: must be above 0"),
        ({"order.mean": "a lot"}, "keep.order.mean: must be a number"),
        ({"order.mean": {"weight": 1, "slack": 1}}, "keep.order.mean.slack: unknown field"),
        ({"order.mean": {"weight": 1, "margin": -0.1}}, "keep.order.mean.margin: must be at"),
        ({"order.mean": {"margin": 0.1}}, "keep.order.mean.weight: must be a number"),
        ([1], "keep: give a table"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_objective({**FAST, "keep": keep})
    with pytest.raises(ValueError, match="kept: unknown field"):
        parse_objective({**FAST, "kept": {}})


def test_each_unit_below_the_base_costs_the_keep_weight():
    objective = parse_objective(FAST)
    assert objective.value(run(0.3, 7.0)) == 7.0  # no base yet: nothing kept
    kept = with_reference([objective], [run(0.8, 3.0), run(0.6, 3.0)])[0]
    assert kept.reference == {"order.mean": pytest.approx(0.7)}  # the mean over the seeds
    assert kept.value(run(0.8, 4.0)) == 4.0  # above the base: free
    assert kept.value(run(0.5, 4.0)) == pytest.approx(4.0 - 50 * 0.2)
    assert math.isnan(kept.value(run(0.8, 4.0, status="diverged")))
    lenient = with_reference(
        [parse_objective({**FAST, "keep": {"order.mean": {"weight": 50, "margin": 0.1}}})],
        [run(0.7, 3.0)],
    )[0]
    assert lenient.value(run(0.65, 4.0)) == 4.0  # within the margin: free
    assert lenient.value(run(0.5, 4.0)) == pytest.approx(4.0 - 50 * 0.1)
    diverged = with_reference([objective], [run(0.8, 3.0, status="diverged")])[0]
    assert diverged.reference is None  # a base that diverged keeps nothing


class CrowdExecutor:
    """Scores without simulating: a run's mean speed is its reference speed, and past 3 m/s
    the flock turns into a crowd (its order falls by 0.3 per m/s)."""

    workers = 1

    def run(self, configs: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        for index, config in enumerate(configs):
            v_ref = config["swarm"]["v_ref"]
            result = run(0.8 - 0.3 * max(0.0, v_ref - 3.0), v_ref)
            yield index, {**result, "phi": {}, "wall_seconds": 0.0, "where": "fake"}

    def close(self) -> None:
        pass


def crowd_spec(objective: dict[str, Any], trials: int) -> TuneSpec:
    data = tune_data(
        objective=objective,
        overrides={"sim.end_time": 2.0, "swarm.nb_agents": 5, "swarm.v_ref": 2.0},
        params={"swarm.v_ref": [1.0, 5.0]},
        seeds=[1],
        trials=trials,
        batch=4,
    )
    spec = parse_spec(data, kind="tune")
    assert isinstance(spec, TuneSpec)
    return spec


def best_v_ref(study) -> float:
    return study.best_trial.params["swarm.v_ref"]


def test_a_study_keeping_order_stops_where_the_flock_would_become_a_crowd(tmp_path):
    free = run_tune(crowd_spec({**FAST, "keep": {}}, 12), tmp_path / "free", CrowdExecutor())
    assert best_v_ref(free) > 4.0  # speed at any price
    kept = run_tune(crowd_spec(FAST, 12), tmp_path / "kept", CrowdExecutor())
    assert 2.0 < best_v_ref(kept) <= 3.0 + 0.1  # faster, while the order holds
    for trial in kept.trials:  # every batch (trial 0 flew in the first) pays its shortfall
        v_ref = trial.params["swarm.v_ref"]
        shortfall = 0.3 * max(0.0, v_ref - 3.0)
        assert trial.values[0] == pytest.approx(v_ref - 50 * shortfall)


def test_a_resumed_study_keeps_the_base_of_its_first_run(tmp_path):
    out = tmp_path / "study"
    run_tune(crowd_spec(FAST, 4), out, CrowdExecutor())  # one batch, with trial 0
    grown = run_tune(crowd_spec(FAST, 12), out, CrowdExecutor())  # batches without it
    whole = run_tune(crowd_spec(FAST, 12), tmp_path / "whole", CrowdExecutor())
    assert [t.values for t in grown.trials] == [t.values for t in whole.trials]
    assert [t.params for t in grown.trials] == [t.params for t in whole.trials]
