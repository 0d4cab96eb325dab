"""The documented plug-in (Reynolds' boids) registers, runs and matches its documentation."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from sim import ConfigError, Simulation, load_config
from sim.algorithms import get_algorithm, known_algorithms

DOCS = Path(__file__).parents[1] / "docs"


@pytest.fixture(scope="module")
def boids():
    spec = importlib.util.spec_from_file_location("boids", DOCS / "examples" / "boids.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_guide_shows_the_whole_example():
    guide = (DOCS / "adding-an-algorithm.md").read_text()
    assert (DOCS / "examples" / "boids.py").read_text().strip() in guide


def test_boids_flock_migrates_without_collisions(boids):
    assert "boids" in known_algorithms() and get_algorithm("boids").params_model is not None
    cfg = load_config(
        "open_sky",
        {
            "swarm.algorithm": "boids",
            "swarm.nb_agents": 20,
            "sim.end_time": 20,
            "plugins.boids.cohesion": 0.02,
        },
    )
    record = Simulation(cfg).run()
    assert record.totals["agent_collision_steps"] == 0
    assert record.series["order"][-1] > 0.9
    assert record.series["speed_mean"][-1] == pytest.approx(6.0, abs=0.5)
    assert np.isfinite(record.pos).all()


def test_plugin_parameters_are_validated(boids):
    with pytest.raises(ConfigError, match=r"plugins\.boids"):
        load_config(None, {"swarm.algorithm": "boids", "plugins.boids.cohesion": -1})
    with pytest.raises(ConfigError, match=r"plugins\.nobody"):
        load_config(None, {"plugins.nobody.x": 1})


def test_cli_loads_the_plugin_file(capsys):
    code = main(
        [
            "run",
            "open_sky",
            "--plugin",
            str(DOCS / "examples" / "boids.py"),
            "--set",
            "swarm.algorithm=boids",
            "--set",
            "sim.end_time=1",
            "--quiet",
        ]
    )
    assert code == 0
    assert "boids / point_mass" in capsys.readouterr().out
    assert main(["run", "open_sky", "--plugin", "missing_file.py"]) == 2
