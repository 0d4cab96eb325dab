"""Each goal of the viewer's "Tune the swarm" panel run headless on a preset: the panel's own
study (:func:`server.viewer.tuning_panel.goal_spec`) on worker processes, then the current
swarm and the tuned one (the best trial, as the panel would restart the live swarm with it)
each flown once more for a check flight on the live seed, and compared on the goal's aim,
the order, the collisions and the union. It prints the table of docs/tuning.md.

    python -m server.viewer.goal_check --goal "Faster without collisions" --preset classroom
    python -m server.viewer.goal_check --all --out goal-checks
"""

from __future__ import annotations

import argparse
import re
import shutil
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.studies.executors import LocalExecutor
from server.studies.objective import summary_value
from server.studies.tune import best_trials, run_tune
from server.viewer.tuning_panel import GOALS, Goal, Refused, changes_text, goal_spec
from sim.config import Config, load_config, preset_names

CHECK_PRESETS = ("classroom", *(name for name in preset_names() if name.startswith("lesson_")))
"""The presets of the table: the classroom demo and every lesson."""

TRIALS = 24
"""Trials of a check's study (trial 0, the current swarm, included)."""

FLIGHT = 20.0
"""Simulated length of the study's flights [s] ("About 1 minute"'s)."""

CHECK_SECONDS = 60.0
"""Simulated length of the check flights of the current and the tuned swarm [s]."""


@dataclass(frozen=True)
class Flight:
    """What a class sees of one flight: the goal's ``aim``, the mean ``order``, the smallest
    ``union`` and the ``contact`` time [s] (drones touching each other or an obstacle)."""

    aim: float
    order: float
    union: float
    contact: float

    @classmethod
    def of(cls, result: dict[str, Any], goal: Goal, dt: float) -> Flight:
        """The flight of ``result`` (:func:`server.studies.evaluate.run_one`'s), its steps
        ``dt`` [s] long."""
        steps = summary_value(result, "totals.agent_collision_steps") + summary_value(
            result, "totals.obstacle_collision_steps"
        )
        return cls(
            aim=summary_value(result, goal.aim.key),
            order=summary_value(result, "order.mean"),
            union=summary_value(result, "union.min"),
            contact=steps * dt,
        )


@dataclass(frozen=True)
class GoalCheck:
    """One goal on one preset: the study's ``trials`` and ``best`` trial, the check flights
    ``before`` (the current swarm) and ``after`` (the tuned one), what changed in words;
    ``refused`` is the panel's refusal instead (then nothing flew)."""

    preset: str
    goal: Goal
    trials: int = 0
    best: int = 0
    before: Flight | None = None
    after: Flight | None = None
    changes: str = ""
    refused: str = ""

    def row(self) -> str:
        """The check as a row of the table (:data:`HEADER`)."""
        if self.before is None or self.after is None:
            return f"| {self.preset} | {self.goal.title} | {self.refused} | | | | | |"
        b, a, aim = self.before, self.after, self.goal.aim
        unit = f" {aim.unit}" if aim.unit else ""
        changes = self.changes if self.best else "none (no candidate beat the current swarm)"
        return (
            f"| {self.preset} | {self.goal.title} | {self.best} of {self.trials} "
            f"| {aim.words}: {b.aim:.3g} → {a.aim:.3g}{unit} "
            f"| {b.order:.2f} → {a.order:.2f} | {b.contact:.3g} → {a.contact:.3g} "
            f"| {b.union:.2f} → {a.union:.2f} | {changes} |"
        )


HEADER = (
    "| preset | goal | best trial | the goal's aim | order (mean) | contact [s] "
    "| union (min) | what changed |\n|---|---|---|---|---|---|---|---|"
)


def check_goal(
    goal: Goal,
    preset: str,
    out: Path,
    *,
    trials: int = TRIALS,
    flight: float = FLIGHT,
    check_seconds: float = CHECK_SECONDS,
    workers: int = 1,
) -> GoalCheck:
    """Tune ``goal`` on ``preset`` as the panel does (``trials`` flights of ``flight`` s on
    the preset's seed, a batch per worker; the study in ``out/PRESET-GOAL``, replaced if
    there), then fly the current and
    the tuned swarm for ``check_seconds`` each."""
    config = load_config(preset)
    try:
        flight = min(flight, config.sim.end_time)
        spec = goal_spec(goal, config, out / "bases", trials, flight, workers)
    except Refused as err:
        return GoalCheck(preset, goal, refused=str(err))
    folder = out / f"{preset}-{_slug(goal.title)}"
    shutil.rmtree(folder, ignore_errors=True)  # a check starts afresh (a new base file)
    executor = LocalExecutor(workers, warm_up=config.model_dump(mode="json"))
    try:
        study = run_tune(spec, folder, executor)
        if not best_trials(spec, study):
            return GoalCheck(preset, goal, trials=trials, refused="no trial finished")
        best = best_trials(spec, study)[0]
        current = spec.config_for({"sim.end_time": check_seconds})
        tuned = spec.config_for({**best.params, "sim.end_time": check_seconds})
        flown = dict(executor.run([_data(current), _data(tuned)]))
    finally:
        executor.close()
    dt = config.sim.dt
    return GoalCheck(
        preset,
        goal,
        trials=trials,
        best=best.number,
        before=Flight.of(flown[0], goal, dt),
        after=Flight.of(flown[1], goal, dt),
        changes=changes_text(current, tuned, list(spec.params)),
    )


def _data(config: Config) -> dict[str, Any]:
    return config.model_dump(mode="json")


def _slug(title: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-")


def goal_named(title: str) -> Goal:
    """The goal of that title; ValueError naming the known ones."""
    for goal in GOALS:
        if goal.title.lower() == title.lower():
            return goal
    known = ", ".join(f'"{goal.title}"' for goal in GOALS)
    raise ValueError(f"--goal: unknown goal {title!r}; known: {known}")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the checks the arguments ask for and print their table."""
    parser = argparse.ArgumentParser(
        prog="python -m server.viewer.goal_check", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--goal", action="append", help="a goal's title (repeatable)")
    parser.add_argument("--preset", action="append", help="a swarm preset (repeatable)")
    parser.add_argument(
        "--all", action="store_true", help="every goal on " + ", ".join(CHECK_PRESETS)
    )
    parser.add_argument("--trials", type=int, default=TRIALS)
    parser.add_argument("--flight", type=float, default=FLIGHT, help="study flights [s]")
    parser.add_argument("--check-seconds", type=float, default=CHECK_SECONDS)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--out", type=Path, help="where the studies go (default: a temporary folder)"
    )
    args = parser.parse_args(argv)
    try:
        goals = list(GOALS) if args.all or not args.goal else [goal_named(t) for t in args.goal]
    except ValueError as err:
        parser.error(str(err))
    presets = list(CHECK_PRESETS) if args.all or not args.preset else args.preset
    out = args.out or Path(tempfile.mkdtemp(prefix="swarmlab-goal-check-"))
    print(HEADER, flush=True)
    for preset in presets:
        for goal in goals:
            check = check_goal(
                goal,
                preset,
                out,
                trials=args.trials,
                flight=args.flight,
                check_seconds=args.check_seconds,
                workers=args.workers,
            )
            print(check.row(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
