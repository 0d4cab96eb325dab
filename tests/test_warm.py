"""``swarmlab warm``: every swarm preset, realism and every mission is flown once, briefly."""

import pytest

from server.cli import main
from server.warm import FLIGHT, FULL_SIZE, MOST_AGENTS, flights, prepare
from sim.config import load_config, preset_names
from sim.simulation import Simulation


def test_every_preset_and_mission_is_flown(capsys):
    labels = [label for label, _ in flights()]
    assert labels[: len(preset_names())] == preset_names()
    assert "paper_vasarhelyi with realism" in labels
    assert labels[-len(preset_names("mission")) :] == preset_names("mission")
    assert load_config(FULL_SIZE).swarm.nb_agents > MOST_AGENTS  # the large-swarm paths
    assert main(["warm"]) == 0
    printed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in printed[: len(preset_names())]] == preset_names()
    assert printed[-1].startswith("kernels compiled and cached in")


def test_prepare_flies_the_opening_preset_and_says_how_its_kernels_came(tmp_path):
    lines: list[str] = []
    preset = tmp_path / "tiny_side_by_side.toml"
    preset.write_text('[swarm]\nnb_agents = 3\n[compare]\nalgorithm = "olfati_saber"\n')
    flown = []
    real_run = Simulation.run

    def run(simulation, *args, **kwargs):
        flown.append((simulation.config.swarm.algorithm, simulation.config.sim.end_time))
        return real_run(simulation, *args, **kwargs)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(Simulation, "run", run)
        prepare(str(preset), lines.append)
    assert flown == [("vasarhelyi", FLIGHT), ("olfati_saber", FLIGHT)]  # both swarms
    assert lines[0].startswith(f"Preparing the engine for {preset}")
    assert lines[-1].startswith("  ready in ")
    assert "kernels compiled" in lines[-1] or "loaded from the cache" in lines[-1]
