"""The panel's goals run headless (``python -m server.viewer.goal_check``): each goal's study
on the classroom demo makes a swarm a class would call better — its aim improves while the
order and the union hold — and the command prints the table of docs/tuning.md."""

from __future__ import annotations

import pytest

from server.viewer.goal_check import CHECK_PRESETS, check_goal, goal_named, main
from server.viewer.tuning_panel import GOALS

ORDER_TOLERANCE = 0.035
"""How far the tuned swarm's mean order may fall below the current swarm's (the goals let it
fall 0.03 for free)."""

UNION_TOLERANCE = 0.03
"""How far its smallest union may fall: about one drone of the classroom's 40 astray."""


@pytest.mark.slow
@pytest.mark.parametrize("goal", GOALS, ids=lambda goal: goal.title)
def test_each_goal_improves_its_aim_on_the_classroom_keeping_order_and_union(goal, tmp_path):
    """16 trials of 10 s flights (without the goals' keep, "Faster without collisions" made
    a crowd of order 0.37 at 6.4 m/s here), checked on a flight of the same length."""
    check = check_goal(goal, "classroom", tmp_path, trials=16, flight=10.0, check_seconds=10.0)
    before, after = check.before, check.after
    assert before is not None and after is not None, check.refused
    assert check.best != 0, "no candidate beat the current swarm"
    assert goal.aim.improved(before.aim, after.aim), check.row()
    assert after.order >= before.order - ORDER_TOLERANCE, check.row()
    assert after.union >= before.union - UNION_TOLERANCE, check.row()
    assert after.contact <= before.contact, check.row()


def test_a_goal_that_does_not_fit_the_preset_is_a_row_saying_why(tmp_path):
    safer = goal_named("safer around obstacles")
    check = check_goal(safer, "lesson_repulsion", tmp_path)  # open sky: refused at once
    assert "open sky" in check.refused and check.row().startswith("| lesson_repulsion |")
    assert not (tmp_path / "lesson_repulsion-safer-around-obstacles").exists()


def test_the_command_names_the_goals_it_knows(capsys):
    with pytest.raises(SystemExit):
        main(["--goal", "Faster"])
    assert '"Faster without collisions"' in capsys.readouterr().err
    assert CHECK_PRESETS[0] == "classroom" and "lesson_obstacles" in CHECK_PRESETS
