"""The paper's use case (Sec. IV): 25 point masses, 100 s through the forest, both algorithms."""

import numpy as np
import pytest

from sim import Simulation, load_config

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    return {name: Simulation(load_config(f"paper_{name}")).run()
            for name in ("vasarhelyi", "olfati_saber")}


@pytest.mark.parametrize("name", ["vasarhelyi", "olfati_saber"])
def test_no_inter_agent_collision_over_every_step(runs, name):
    record = runs[name]
    assert record.steps == 10_000
    assert record.totals["agent_collision_steps"] == 0
    assert record.totals["min_agent_distance"] > 1.0  # 2 r_coll
    assert np.all(record.series["safety_agents"] == 1.0)
    assert record.totals["obstacle_collision_steps"] == 0


def test_olfati_saber_crosses_the_forest_faster(runs):
    final_north = {name: r.pos[-1, :, 0].mean() for name, r in runs.items()}
    assert final_north["olfati_saber"] > final_north["vasarhelyi"] + 100.0


def test_olfati_saber_tracks_the_reference_speed(runs):
    mean_speed = {name: np.nanmean(r.series["speed_mean"]) for name, r in runs.items()}
    assert abs(mean_speed["olfati_saber"] - 6.0) < abs(mean_speed["vasarhelyi"] - 6.0)


def test_olfati_saber_order_is_higher_at_the_end_in_free_space(runs):
    assert runs["olfati_saber"].series["order"][-1] > runs["vasarhelyi"].series["order"][-1]


def window(record, name, start, end):
    keep = (record.time >= start) & (record.time <= end)
    return np.nanmean(record.series[name][keep])


def test_vasarhelyi_keeps_the_reference_distance_better(runs):
    gap = {n: abs(np.nanmean(r.series["dist_nbr_mean"]) - 25.0) for n, r in runs.items()}
    assert gap["vasarhelyi"] < gap["olfati_saber"]


def test_vasarhelyi_slows_down_among_the_obstacles(runs):
    assert window(runs["vasarhelyi"], "speed_mean", 5, 60) < 0.75 * 6.0


def test_olfati_saber_order_is_lower_among_the_obstacles(runs):
    among = {n: window(r, "order", 5, 60) for n, r in runs.items()}
    assert among["olfati_saber"] < among["vasarhelyi"]
