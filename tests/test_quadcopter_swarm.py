"""Quadcopter swarms: the paper's use case, the start (Q19), records (Q4), presets."""

from __future__ import annotations

import numpy as np
import pytest

from sim.config import load_config
from sim.simulation import Simulation


def run(preset=None, **overrides):
    simulation = Simulation(load_config(preset, overrides))
    z0 = simulation.state.pos[:, 2].copy()
    record = simulation.run()
    return simulation, record, z0


@pytest.mark.parametrize("algorithm", ["vasarhelyi", "olfati_saber"])
def test_default_start_holds_altitude_and_swarmlab_start_sinks(algorithm):
    """Q19: SwarmLab's zero-thrust start sinks the swarm (spec §26.5); ours hovers."""
    base = {
        "swarm.dynamics": "quadcopter",
        "swarm.algorithm": algorithm,
        "sim.end_time": 10.0,
    }
    hover, rec_hover, z0 = run(**base)
    sink, _, _ = run(**base, **{"quadcopter.start": "swarmlab"})
    drop_hover = hover.state.pos[:, 2] - z0
    drop_sink = sink.state.pos[:, 2] - z0
    assert abs(drop_hover.mean()) < 1.0
    # No fall at the start: within the first second nobody sinks faster than 1.5 m/s.
    first_second = rec_hover.vel[rec_hover.time <= 1.0]
    assert first_second[..., 2].max() < 1.5
    if algorithm == "vasarhelyi":
        # Spec §26.5: drops of 48-54 m after 10 s (the command follows the fall).
        assert drop_sink.min() > 45.0 and drop_sink.max() < 57.0
    else:
        assert drop_sink.mean() > 15.0
    assert drop_sink.mean() > 10 * abs(drop_hover.mean())


def test_velocities_are_recorded_as_ned():
    """Q4 fixed: the record holds the quadcopters' NED velocities at every sample."""
    sim, rec, _ = run("quad_collective_flight", **{"sim.end_time": 3.0})
    assert rec.vel.shape == rec.pos.shape
    assert np.abs(rec.vel[-1]).max() > 0.5
    np.testing.assert_allclose(rec.vel[-1], sim.state.vel)
    order = rec.series["order"][1:]  # undefined at rest (t = 0)
    assert np.isfinite(order).all() and (np.abs(order) <= 1).all()


@pytest.mark.parametrize("algorithm", ["vasarhelyi", "olfati_saber"])
def test_quadcopter_forest_first_20_s(algorithm):
    sim, _, z0 = run("quad_forest", **{"swarm.algorithm": algorithm, "sim.end_time": 20.0})
    assert sim.totals["agent_collision_steps"] == 0
    assert sim.totals["obstacle_collision_steps"] == 0
    assert abs((sim.state.pos[:, 2] - z0).mean()) < 3.0
    assert sim.state.pos[:, 0].mean() > 40.0  # migrating north


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["vasarhelyi", "olfati_saber"])
def test_quadcopter_forest_full_use_case(algorithm):
    """The paper's use case (25 agents, 100 s, forest) flown by quadcopters."""
    sim, _, z0 = run("quad_forest", **{"swarm.algorithm": algorithm})
    assert sim.state.step == 10_000
    assert sim.totals["agent_collision_steps"] == 0
    assert sim.totals["obstacle_collision_steps"] == 0
    assert abs((sim.state.pos[:, 2] - z0).mean()) < 5.0
    assert sim.state.pos[:, 0].mean() > 150.0


def test_quadcopter_presets_are_quadcopters():
    for name, n, end in (("quad_collective_flight", 5, 30.0), ("quad_forest", 25, 100.0)):
        cfg = load_config(name)
        assert cfg.swarm.dynamics == "quadcopter"
        assert (cfg.swarm.nb_agents, cfg.sim.end_time) == (n, end)
        assert cfg.quadcopter.start == "hover"
