"""``swarmlab warm``: every swarm preset, realism and every mission is flown once, briefly."""

from server.cli import main
from server.warm import FULL_SIZE, MOST_AGENTS, flights
from sim.config import load_config, preset_names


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
