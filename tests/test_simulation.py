"""The simulation loop: determinism, invariants, live changes, records."""

import re
import threading

import numpy as np
import pytest

from sim import ConfigError, Simulation, SimulationDiverged, load_config
from sim.config import preset_names
from sim.metrics import METRIC_NAMES

ALGORITHMS = ("vasarhelyi", "olfati_saber")


def short(preset="swarmlab_default", **overrides):
    return load_config(preset, {"sim.end_time": 2.0, **overrides})


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_same_seed_same_run_bit_for_bit(algorithm):
    a = Simulation(short("paper_vasarhelyi", **{"swarm.algorithm": algorithm})).run()
    b = Simulation(short("paper_vasarhelyi", **{"swarm.algorithm": algorithm})).run()
    np.testing.assert_array_equal(a.pos, b.pos)
    np.testing.assert_array_equal(a.vel, b.vel)
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(a.series[name], b.series[name])


def test_other_seed_other_start():
    a = Simulation(short(**{"sim.seed": 5})).state.pos
    b = Simulation(short(**{"sim.seed": 6})).state.pos
    assert not np.allclose(a, b)


def test_paper_presets_start_at_swarmlabs_positions():
    expected = [
        (-5.560, 167.415, -45.866),
        (8.372, 159.768, -37.765),
        (5.318, 160.368, -44.064),
        (-6.246, 151.615, -35.231),
        (-1.174, 153.166, -32.401),
    ]
    for preset in ("paper_vasarhelyi", "paper_olfati_saber"):
        sim = Simulation(load_config(preset))
        np.testing.assert_allclose(sim.state.pos[:5], expected, atol=1e-3)
        assert np.all(sim.state.vel == 0)
        assert len(sim.world.cylinders) == 14


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("n", [1, 2, 1000])
def test_no_nan_for_small_and_large_swarms(algorithm, n):
    cfg = load_config(
        None,
        {
            "swarm.nb_agents": n,
            "swarm.algorithm": algorithm,
            "sim.end_time": 0.5,
            "sim.sample_period": 0.1,
        },
    )
    record = Simulation(cfg).run()
    assert np.isfinite(record.pos).all() and np.isfinite(record.vel).all()
    for name in ("safety_agents", "union", "connectivity", "speed_max", "accel_max"):
        assert np.isfinite(record.series[name]).all(), name
    assert record.pos.shape == (6, n, 3)


@pytest.mark.parametrize("preset", preset_names())
def test_every_preset_runs_a_few_steps(preset):
    sim = Simulation(load_config(preset))
    sim.step(5)
    assert sim.state.step == 5
    assert np.isfinite(sim.state.pos).all()


def test_record_times_and_shapes():
    record = Simulation(short(**{"sim.sample_period": 0.5})).run()
    np.testing.assert_allclose(record.time, [0, 0.5, 1.0, 1.5, 2.0], atol=1e-12)
    assert record.steps == 200 and record.status == "done"
    assert record.pos.shape == (5, 5, 3) and record.vel.shape == (5, 5, 3)
    assert set(record.series) == set(METRIC_NAMES)
    summary = record.summary()
    assert summary["speed_max"]["final"] == record.series["speed_max"][-1]
    assert record.version and record.rtf > 0


def test_no_trajectory_when_disabled():
    record = Simulation(short(**{"sim.record_trajectory": False})).run()
    assert record.pos.shape == (0, 5, 3) and len(record.time) == 21


def test_isolated_point_mass_reaches_migration_speed_at_max_a():
    sim = Simulation(
        load_config(None, {"swarm.nb_agents": 1, "map.enabled": False, "sim.end_time": 1.0})
    )
    sim.step(10)
    np.testing.assert_allclose(sim.state.vel[0], [1.0, 0, 0], atol=1e-12)  # 10 x dt max_a
    sim.step(90)
    np.testing.assert_allclose(sim.state.vel[0], [6.0, 0, 0], atol=1e-12)  # v_ref


def test_isolated_point_mass_at_rest_stays_at_rest_without_migration():
    sim = Simulation(
        load_config(
            None, {"swarm.nb_agents": 1, "map.enabled": False, "swarm.mode": "self_propulsion"}
        )
    )
    start = sim.state.pos.copy()
    sim.step(50)
    np.testing.assert_array_equal(sim.state.pos, start)


def test_live_change_applies_between_steps_and_restart_keys_are_refused():
    sim = Simulation(short())
    sim.step(3)
    sim.set_params({"swarm.v_ref": 2.5, "vasarhelyi.p_rep": 0.05})
    assert sim.config.swarm.v_ref == 6.0  # not yet
    sim.step(1)
    assert sim.config.swarm.v_ref == 2.5 and sim.config.vasarhelyi.p_rep == 0.05
    with pytest.raises(ConfigError, match="needs a reset"):
        sim.set_params({"swarm.nb_agents": 10})
    with pytest.raises(ConfigError, match=r"swarm\.d_ref"):
        sim.set_params({"swarm.d_ref": -3})
    assert sim.config.swarm.d_ref == 25.0


def test_switching_algorithm_live():
    sim = Simulation(short())
    sim.step(5)
    sim.set_params({"swarm.algorithm": "olfati_saber"})
    sim.step(5)
    assert sim.config.swarm.algorithm == "olfati_saber" and np.isfinite(sim.state.pos).all()


def test_reset_with_new_agent_count():
    sim = Simulation(short())
    sim.step(10)
    sim.reset(short(**{"swarm.nb_agents": 12}))
    assert sim.state.step == 0 and sim.state.pos.shape == (12, 3)
    sim.step(2)


def test_progress_and_cancel():
    seen = []
    stop = threading.Event()

    def progress(fraction, sim):
        seen.append(fraction)
        if fraction >= 0.5:
            stop.set()

    record = Simulation(short()).run(progress=progress, cancel=stop)
    assert record.status == "cancelled"
    assert 0.5 <= seen[-1] < 0.6 and record.steps < 200


def test_divergence_is_reported_not_propagated_as_nan():
    cfg = load_config(
        "open_sky",
        {
            "swarm.algorithm": "olfati_saber",
            "olfati_saber.a": 1e9,
            "olfati_saber.b": 1e9,
            "swarm.nb_agents": 5,
        },
    )
    with pytest.raises(SimulationDiverged, match="diverged"):
        Simulation(cfg).run()


@pytest.mark.parametrize(
    ("value", "shown"), [(np.nan, "not finite"), (np.inf, "not finite"), (2e4, "2e+04 m/s")]
)
def test_a_runaway_or_non_finite_command_names_the_agent(value, shown):
    simulation = Simulation(load_config("open_sky", {"swarm.nb_agents": 5}))
    command = np.zeros((5, 3))
    simulation._check_finite(command, simulation.state)  # at rest: fine
    command[3, 1] = value
    with pytest.raises(SimulationDiverged, match=re.escape(f"agent 3 is {shown}")):
        simulation._check_finite(command, simulation.state)


def test_largest_square_norm():
    from sim.simulation import largest_square_norm

    assert largest_square_norm(np.array([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]])) == 25.0
    assert largest_square_norm(np.zeros((0, 3))) == 0.0
    assert np.isnan(largest_square_norm(np.array([[1e200, 0.0, 0.0]])))  # square overflows


def test_trajectory_memory_limit_is_explicit():
    cfg = load_config(
        None, {"swarm.nb_agents": 50_000, "sim.end_time": 86_400, "sim.sample_period": 0.01}
    )
    with pytest.raises(ConfigError, match=r"sim\.sample_period"):
        Simulation(cfg)


def test_collision_counters_see_every_step():
    # two agents 0.8 m apart (closer than 2 r_coll) in open sky
    cfg = load_config(
        None,
        {
            "swarm.nb_agents": 2,
            "map.enabled": False,
            "swarm.init_edge": 0.0,
            "swarm.mode": "self_propulsion",
            "sim.end_time": 0.05,
        },
    )
    sim = Simulation(cfg)
    sim.state.pos[1] += [0.8, 0, 0]
    sim.run()
    assert sim.totals["agent_collision_steps"] >= 1
    assert sim.totals["min_agent_distance"] == pytest.approx(0.8, abs=0.01)


def test_part_times_are_off_unless_asked():
    cfg = load_config("classroom", {"sim.end_time": 0.3})
    plain = Simulation(cfg)
    plain.run()
    assert set(plain.step_part_seconds().values()) == {0.0}
    timed = Simulation(cfg, time_parts=True)
    record = timed.run()
    parts = timed.step_part_seconds()
    assert parts["law"] > 0 and parts["neighbours"] > 0
    assert sum(parts.values()) <= record.wall_seconds
    np.testing.assert_array_equal(timed.state.pos, plain.state.pos)  # timing changes nothing
    timed.reset()
    assert set(timed.step_part_seconds().values()) == {0.0}


def test_a_record_without_copies_is_read_only_views_equal_to_the_copies():
    simulation = Simulation(load_config("paper_vasarhelyi", {"sim.end_time": 1}))
    simulation.step(30)
    views, copies = simulation.record(copy=False, config={"live": True}), simulation.record()
    assert views.config == {"live": True} and copies.config["swarm"]["nb_agents"] == 25
    for view, copy in ((views.pos, copies.pos), (views.time, copies.time)):
        assert np.array_equal(view, copy, equal_nan=True) and len(view) > 1
        assert not view.flags.writeable and copy.flags.writeable
        assert not np.shares_memory(view, copy)
    simulation.step(30)  # rows written later do not change the views taken before
    assert np.array_equal(views.pos, copies.pos)
