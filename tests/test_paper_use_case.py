"""The paper's use case (Sec. IV): 25 point masses, 100 s through the forest, both algorithms."""

import numpy as np
import pytest

from server.cli import main
from server.reproduce import findings, markdown_table
from sim import Simulation, load_config

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def runs():
    return {
        name: Simulation(load_config(f"paper_{name}")).run()
        for name in ("vasarhelyi", "olfati_saber")
    }


@pytest.mark.parametrize("name", ["vasarhelyi", "olfati_saber"])
def test_no_inter_agent_collision_over_every_step(runs, name):
    record = runs[name]
    assert record.steps == 10_000
    assert record.totals["agent_collision_steps"] == 0
    assert record.totals["min_agent_distance"] > 1.0  # 2 r_coll
    assert np.all(record.series["safety_agents"] == 1.0)
    assert record.totals["obstacle_collision_steps"] == 0


def test_every_finding_of_the_paper_holds(runs):
    rows = findings(runs["olfati_saber"], runs["vasarhelyi"])
    assert len(rows) == 7
    assert all(row.holds for row in rows), markdown_table(rows)


def test_findings_can_fail(runs):
    # swapped roles: the speed, crossing and order statements must then be refused
    rows = findings(runs["vasarhelyi"], runs["olfati_saber"])
    assert not all(row.holds for row in rows)


def test_reproduce_command(tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "fig7_comparison.png").exists()
    assert (tmp_path / "vasarhelyi" / "speed.png").exists()
    assert capsys.readouterr().out.count("| yes |") == 7
