"""The engine against a literal per-agent reading of the spec, on the paper's use case."""

import numpy as np
import pytest

from sim import Simulation, load_config
from sim.world import surface_distances
from tests import oracle

STEPS = 100  # 1 s per window; the reading is slow (loops over agents and neighbours)


@pytest.mark.parametrize(
    ("preset", "step", "reach"),
    [
        ("paper_vasarhelyi", oracle.vasarhelyi_step, 30.0),
        ("paper_olfati_saber", oracle.olfati_step, 10.0),
    ],
)
@pytest.mark.parametrize("start", [0.0, 20.0])
def test_matches_the_literal_reading(preset, step, reach, start):
    """From t = 0 (rest) and from t = 20 s (among the cylinders) the trajectories agree.

    The bound is the 1e-7 m the original is matched to: among the cylinders Vasarhelyi is
    chaotic, and rounding differences (summation order) grow from 1e-13 m to about 1e-8 m
    within the second.
    """
    sim = Simulation(load_config(preset))
    sim.step(round(start / 0.01))
    if start > 0:  # the window must exercise the obstacle terms
        assert surface_distances(sim.world, sim.state.pos).min() < reach
    expected = oracle.run(step, sim.state.pos, sim.state.vel, sim.world.cylinders, STEPS)
    got = []
    for _ in range(STEPS):
        sim.step()
        got.append(sim.state.pos.copy())
    np.testing.assert_allclose(np.array(got), expected, rtol=0, atol=1e-7)
