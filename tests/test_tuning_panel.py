"""The presenter's "Tune the swarm" folder: goals in words over the live algorithm's settings, a
short study of the live configuration, and the best trial replacing the live swarm (with the
live duration) when it ends; one tuning at a time, Stop, failures in words; also from a
browser."""

from __future__ import annotations

import math
import os
import re
import shutil
import threading
from collections.abc import Iterator, Sequence
from typing import Any

import pytest
import viser

from server.live import LiveSession
from server.studies.manager import StudyManager
from server.studies.objective import parse_objective
from server.studies.spec import parse_spec
from server.viewer.controls import config_value
from server.viewer.tuning_panel import (
    GOALS,
    LENGTHS,
    Length,
    Refused,
    SpeedMeter,
    TuningPanel,
    base_data,
    duration_words,
    failure_text,
    param_ranges,
    plan_trials,
    plan_tuning,
    time_left,
    tune_spec,
    write_base,
)
from sim.config import load_config, preset_names, read_preset, validate_config
from tests.helpers import CHROMIUM, launch_chromium, open_viewer_page, wait_for
from tests.study_helpers import InlineExecutor

SNAKE = re.compile(r"\b[a-z]+_[a-z0-9_]+\b")
SPEC = re.compile(r"spec\s*§", re.IGNORECASE)
TINY = Length(seconds=10.0, flight=2.0, min_trials=4, max_trials=4)
"""Four trials of two-second flights."""


def plain(text: str) -> list[str]:
    return SNAKE.findall(text) + SPEC.findall(text)


class FakeExecutor:
    """Scores without simulating: a run's mean speed is its reference speed, so the fastest
    candidate is the best (``reverse``: the one nearest the base's ``v_ref``, trial 0). With a
    ``gate``, every batch waits for it; with ``turns``, each batch takes one of its turns;
    ``error`` makes every batch from ``fail_from`` on fail."""

    workers = 1

    def __init__(
        self,
        *,
        gate: threading.Event | None = None,
        turns: threading.Semaphore | None = None,
        error: Exception | None = None,
        fail_from: int = 1,
        reverse: float | None = None,
    ) -> None:
        self.gate, self.turns, self.error, self.reverse = gate, turns, error, reverse
        self.fail_from = fail_from
        self.batches = 0

    def run(self, configs: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        self.batches += 1
        if self.gate is not None:
            assert self.gate.wait(60), "the test never opened the gate"
        if self.turns is not None:
            assert self.turns.acquire(timeout=60), "the test gave no turn"
        if self.error is not None and self.batches >= self.fail_from:
            raise self.error
        for index, config in enumerate(configs):
            v_ref = config["swarm"]["v_ref"]
            speed = -abs(v_ref - self.reverse) if self.reverse is not None else v_ref
            yield (
                index,
                {
                    "status": "done",
                    "summary": {
                        "speed_mean": {"mean": speed},
                        "order": {"mean": 0.9},
                        "union": {"min": 1.0},
                    },
                    "totals": {"agent_collision_steps": 0.0, "obstacle_collision_steps": 0.0},
                    "phi": {},
                    "n_agents": config["swarm"]["nb_agents"],
                    "wall_seconds": 0.0,
                    "where": "fake",
                },
            )

    def close(self) -> None:
        pass


def small_config(**changes: Any):
    values = {"swarm.nb_agents": 5, "map.enabled": False, "sim.end_time": 60, **changes}
    return load_config(None, values)


@pytest.fixture
def live():
    """A live session with its thread, paused: a restart to a preset is then taken at once
    (playing, its first step could compile kernels for longer than a command may wait)."""
    session = LiveSession(small_config(**{"swarm.v_ref": 2.0}), speed=math.inf, playing=False)
    session.start()
    yield session
    session.stop()


@pytest.fixture
def gui():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server.gui
    server.stop()


def restart(session, config):
    """Restart ``session`` with ``config`` and wait until its published state shows it."""
    session.reset(config)
    assert wait_for(lambda: session.config == config)


def make_panel(gui, session, manager, notes):
    panel = TuningPanel(
        gui,
        session,
        lambda client, message, **kw: notes.append((kw.get("title"), message)),
        lengths={"Tiny": TINY},
    )
    panel.share(manager, workers=1)
    return panel


# ------------------------------------------------------------------------------ the goals


@pytest.mark.parametrize("preset", ["classroom", "paper_vasarhelyi", "paper_olfati_saber"])
def test_every_goal_turns_two_to_four_settings_around_the_live_values(preset, tmp_path):
    config = load_config(preset)
    base = write_base(config, tmp_path)
    algorithm = config.swarm.algorithm
    for goal in GOALS:
        ranges = param_ranges(goal, config)
        assert 2 <= len(ranges) <= 4, (preset, goal.title, ranges)
        for key, rng in ranges.items():
            assert key.split(".")[0] in ("swarm", algorithm), key
            value = config_value(config, key)
            assert rng.low <= value <= rng.high, (key, rng, value)
            assert not rng.log or rng.low > 0
        spec = tune_spec(goal, config, base, trials=10, flight=20.0, batch=2)
        assert spec.overrides == {"sim.end_time": 20.0} and spec.seeds == [config.sim.seed]
        assert parse_spec(spec.model_dump(mode="json"), kind="tune") == spec
        assert spec.config_for({"sim.end_time": config.sim.end_time}) == config  # the live one


def test_every_goal_keeps_the_order_and_the_union_of_the_current_swarm():
    config = load_config("classroom")
    for goal in GOALS:
        objective = parse_objective(goal.objective(config))
        assert set(objective.keep) >= {"order.mean", "union.min"}, goal.title
        assert "below the current swarm's" in goal.score and not plain(goal.score)
    faster = parse_objective(GOALS[0].objective(config))

    def flown(order: float, speed: float) -> dict:
        return {
            "status": "done",
            "summary": {
                "order": {"mean": order},
                "union": {"min": 1.0},
                "speed_mean": {"mean": speed},
            },
            "totals": {"agent_collision_steps": 0.0, "obstacle_collision_steps": 0.0},
        }

    kept = faster.with_reference([flown(0.82, 3.5)])
    assert kept.value(flown(0.24, 7.0)) < kept.value(flown(0.82, 3.5))  # a crowd scores less


def test_goals_and_their_settings_are_described_in_words(live, gui, tmp_path):
    panel = make_panel(gui, live, StudyManager(tmp_path, InlineExecutor), [])
    assert list(panel.goals) == [
        "Faster without collisions",
        "Tighter and orderly",
        "Safer around obstacles",
    ]
    for goal in GOALS:
        for preset in ("classroom", "paper_olfati_saber"):
            restart(live, load_config(preset))
            text = panel.describe(goal)
            assert not plain(text), text
        assert not plain(goal.title) and not plain(goal.description)
    restart(live, load_config("classroom"))
    assert "Reference speed" in panel.describe(GOALS[0])
    assert "Reference distance" in panel.describe(GOALS[1])
    assert "Obstacle margin" in panel.describe(GOALS[2])


def test_safer_around_obstacles_is_refused_in_open_sky(live, gui, tmp_path):
    notes = []
    panel = make_panel(gui, live, StudyManager(tmp_path, InlineExecutor), notes)
    panel.goal.value = "Safer around obstacles"
    assert panel.start() is None
    assert "open sky" in notes[-1][1] and not plain(notes[-1][1])
    assert not panel.running and live.status()["generation"] == 0
    obstacle_knobs = [k for k in param_ranges(GOALS[0], live.config) if "shill" in k]
    assert obstacle_knobs == []  # nor is an obstacle setting tried without obstacles
    restart(live, load_config("lesson_alignment_on"))  # walls only: no closest approach
    assert panel.start() is None
    assert "between walls" in notes[-1][1] and not panel.running


def test_the_base_file_gives_the_live_configuration_back(tmp_path):
    for name in preset_names("swarm"):
        config = load_config(name)
        assert validate_config(read_preset(write_base(config, tmp_path))) == config, name
    changed = small_config(**{"swarm.v_ref": 3.3, "swarm.r": None, "realism.comm_range": 50.0})
    with pytest.raises(Refused, match="Neighbourhood radius is switched off") as err:
        base_data(changed)
    assert not plain(str(err.value))
    changed = small_config(**{"swarm.v_ref": 3.3, "realism.comm_range": 50.0})
    assert validate_config(read_preset(write_base(changed, tmp_path))) == changed


def test_before_start_the_panel_says_how_long_at_the_measured_speed(live, gui, tmp_path):
    measured = [0.5]  # computing seconds per simulated second, as the live swarm measures
    panel = TuningPanel(
        gui,
        live,
        lambda *args, **kw: None,
        workers=1,
        lengths={"About 1 minute": Length(60.0, 20.0, 2, 40)},
        speed=lambda: measured[0],
    )
    try:
        # 20 s flights at 0.5 s/s, 1.25 times that with the recording: 12.5 s each; 4 fit
        assert panel.estimate.content == (
            "4 test flights of 20 s: about 1 min on this computer, at the speed the live "
            "swarm computes now."
        )
        measured[0] = 1.5  # a loaded machine: only the 2 trials of the least fit, 83 s
        for _ in range(15):  # the refreshes while no tuning runs
            panel.show_estimate()
        assert panel.estimate.content.startswith("2 test flights of 20 s: about 1 min 20 s")
    finally:
        panel.close()
    unmeasured = TuningPanel(gui, live, lambda *args, **kw: None, speed=lambda: math.nan)
    try:
        assert "a guess" in unmeasured.estimate.content and not plain(unmeasured.estimate.content)
    finally:
        unmeasured.close()


def test_the_plan_adds_the_start_up_and_one_batch_after_another():
    length = Length(60.0, 20.0, 2, 40)
    one = plan_tuning(length, 20.0, 0.5, 1)
    assert (one.trials, one.seconds, one.measured) == (4, 8.0 + 4 * 12.5, True)
    two = plan_tuning(length, 20.0, 0.5, 2)
    assert (two.trials, two.seconds) == (8, 8.0 + 4 * 12.5)  # twice the trials, same time
    guess = plan_tuning(length, 20.0, math.nan, 1)
    assert not guess.measured and guess.trials == plan_trials(length, 20.0, 0.1, 1)
    assert time_left(one, 20.0, 0) == one.seconds - 20.0  # no trial yet: the plan
    assert time_left(one, 30.0, 2) == 30.0  # 15 s a trial so far, two to go
    assert time_left(one, 30.0, 2, first=(20.0, 1)) == 20.0  # 10 s a trial after the start-up
    assert [duration_words(x) for x in (3, 44, 58, 83, 128, 900)] == [
        "about 5 s",
        "about 45 s",
        "about 1 min",
        "about 1 min 20 s",
        "about 2 min 10 s",
        "about 15 min",
    ]


def test_a_running_tuning_shows_trials_done_and_time_left(live, gui, tmp_path):
    now = [100.0]
    turns = threading.Semaphore(0)
    manager = StudyManager(tmp_path, lambda: FakeExecutor(turns=turns))
    panel = TuningPanel(
        gui,
        live,
        lambda *args, **kw: None,
        workers=1,
        lengths={"Tiny": TINY},
        clock=lambda: now[0],
        speed=lambda: 0.5,
    )
    panel.share(manager, workers=1)
    try:
        assert panel.start() is not None  # 4 flights of 2 s, 1.25 s each, after 8 s: 13 s
        assert panel.status.content.endswith("(2 s flights) · about 15 s left.")
        now[0] = 104.0
        assert wait_for(lambda: panel.status.content.endswith("about 10 s left."))
        now[0] = 110.0
        turns.release()  # trial 0 lands, 10 s after the start
        assert wait_for(lambda: panel.status.content.startswith("**Trial 1 of 4** flown"))
        assert "· about 30 s left ·" in panel.status.content  # its own pace: 10 s a trial
        assert panel.progress.value == 25.0
        now[0] = 114.0
        turns.release()  # the second trial took 4 s: the start-up is left out now
        assert wait_for(lambda: panel.status.content.startswith("**Trial 2 of 4** flown"))
        assert "· about 10 s left ·" in panel.status.content  # 4 s each for the last two
        for _ in range(2):
            turns.release()
        assert wait_for(lambda: not panel.running, 60)
    finally:
        panel.close()


def test_the_speed_is_the_median_of_the_live_measurements_corrected_by_the_last_tuning():
    readings = iter([math.nan, 0.04, 0.4, 0.05, 0.03])  # one slow batch among fast ones
    meter = SpeedMeter(lambda: next(readings), window=4)
    assert math.isnan(meter.rtf())  # not flown yet
    assert [meter.rtf() for _ in range(4)] == [0.04, pytest.approx(0.22), 0.05, 0.045]
    plan = plan_tuning(Length(60.0, 20.0, 2, 40), 20.0, 0.04, 1)  # 1 s a flight
    meter.learn(plan, elapsed=8.0 + 10 * 2.0, done=10, workers=1)  # they took 2 s each
    assert meter.factor == 2.0
    meter.learn(plan, elapsed=100.0, done=1, workers=1)  # one trial: startup, not pace
    assert meter.factor == 2.0


def test_after_a_tuning_the_estimate_uses_how_long_its_flights_took(live, gui, tmp_path):
    now = [0.0]
    panel = TuningPanel(
        gui,
        live,
        lambda *args, **kw: None,
        workers=1,
        lengths={"Tiny": TINY},
        clock=lambda: now[0],
        speed=lambda: 0.5,
    )
    panel.share(StudyManager(tmp_path, FakeExecutor), workers=1)
    try:
        before = panel.plan()  # 4 flights of 1.25 s after 8 s
        assert before.seconds == 13.0
        assert panel.start() is not None
        now[0] = 28.0  # they took 5 s each
        assert wait_for(lambda: not panel.running, 60)
        assert panel.plan().seconds == 8.0 + 4 * 5.0
        assert "about 30 s" in panel.estimate_text(panel.plan())
    finally:
        panel.close()


def test_the_length_sets_the_number_of_trials():
    minute, three = LENGTHS["About 1 minute"], LENGTHS["About 3 minutes"]
    assert minute.flight <= three.flight <= 30
    fast = plan_trials(minute, 20.0, 0.01, 2)  # 0.25 s of computing per flight
    assert fast == minute.max_trials
    slow = plan_trials(minute, 20.0, 2.0, 1)  # a flight takes 50 s
    assert slow == minute.min_trials
    middle = plan_trials(three, 30.0, 0.1, 2)
    assert three.min_trials < middle < three.max_trials
    assert plan_trials(three, 30.0, 0.1, 4) > middle  # more workers, more trials
    assert plan_trials(minute, 20.0, math.nan, 1) == plan_trials(minute, 20.0, 0.1, 1)


# ------------------------------------------------------------------------------ a tuning


def test_a_finished_tuning_restarts_the_live_swarm_with_the_best_trial(live, gui, tmp_path):
    notes = []
    manager = StudyManager(tmp_path, InlineExecutor)
    panel = make_panel(gui, live, manager, notes)
    before = live.config
    study_id = panel.start()
    assert study_id is not None and panel.running
    assert wait_for(lambda: not panel.running, 300)
    entry = manager.entry(study_id)
    assert entry.state == "done" and entry.spec.trials == TINY.max_trials
    detail = manager.detail(entry)
    assert detail["title"].startswith("Viewer: Faster without collisions")  # the dashboard's
    assert detail["trials"][0]["params"] == {k: config_value(before, k) for k in entry.spec.params}
    best = detail["best"]
    assert best["trial"] != 0  # a slow swarm (2 m/s): faster candidates beat it
    assert wait_for(lambda: live.status()["generation"] == 1)
    config = live.config
    for key, value in best["params"].items():
        assert config_value(config, key) == pytest.approx(value)
    assert config.sim.end_time == before.sim.end_time == 60  # the live duration, not 2 s
    assert config.sim.seed == before.sim.seed and config.swarm.nb_agents == 5
    text = panel.status.content
    assert text.startswith("**The tuned swarm flies:** Reference speed 2 → ")
    assert "m/s" in text and f"trial {best['trial']} of 4" in text and not plain(text)
    assert notes[-1][0] == "Tuned" and "Reference speed" in notes[-1][1]


def test_when_no_candidate_beats_the_current_swarm_it_stays(live, gui, tmp_path):
    notes = []
    manager = StudyManager(tmp_path, lambda: FakeExecutor(reverse=2.0))
    panel = make_panel(gui, live, manager, notes)
    assert panel.start() is not None
    assert wait_for(lambda: not panel.running, 60)
    assert "beat the current swarm" in panel.status.content and not plain(panel.status.content)
    assert live.status()["generation"] == 0 and live.config.swarm.v_ref == 2.0


def test_start_while_a_tuning_runs_is_refused_and_stop_stops_it(live, gui, tmp_path):
    notes = []
    gate = threading.Event()
    executor = FakeExecutor(gate=gate)
    manager = StudyManager(tmp_path, lambda: executor)
    panel = make_panel(gui, live, manager, notes)
    study_id = panel.start()
    assert study_id is not None and not panel.stop_button.disabled
    assert panel.start_button.disabled  # one tuning at a time
    assert wait_for(lambda: executor.batches == 1)  # trial 0 is flying
    assert panel.start() is None
    assert notes[-1] == ("Refused", "A tuning is already running: wait for it, or press Stop.")
    assert panel.stop()
    assert "Stopping" in panel.status.content and panel.stop_button.disabled
    gate.set()  # the flights in progress end
    assert wait_for(lambda: not panel.running, 60)
    assert not panel.start_button.disabled
    assert manager.entry(study_id).state == "cancelled"
    assert executor.batches == 1  # no batch after Stop
    assert panel.status.content == "Stopped after 1 of 4 trials; the live swarm is unchanged."
    assert live.status()["generation"] == 0
    assert not panel.stop()  # nothing runs now
    assert notes[-1] == ("Refused", "No tuning is running.")


def test_a_tuning_running_from_the_dashboard_is_not_doubled(live, gui, tmp_path):
    notes = []
    gate = threading.Event()
    manager = StudyManager(tmp_path, lambda: FakeExecutor(gate=gate))
    panel = make_panel(gui, live, manager, notes)
    other = tune_spec(GOALS[0], live.config, write_base(live.config, tmp_path), 4, 2.0, 1)
    manager.submit(other)  # as POST /api/studies would
    assert panel.start() is None
    assert "dashboard" in notes[-1][1] and not panel.running
    gate.set()
    manager.close()


def test_a_failed_tuning_says_so_in_words(live, gui, tmp_path):
    notes = []
    manager = StudyManager(tmp_path, lambda: FakeExecutor(error=RuntimeError("worker lost")))
    panel = make_panel(gui, live, manager, notes)
    assert panel.start() is not None
    assert wait_for(lambda: not panel.running, 60)
    assert panel.status.content == "Tuning could not start: worker lost."
    assert notes[-1] == ("Tuning failed", "Tuning could not start: worker lost.")
    assert live.status()["generation"] == 0
    assert panel.start() is not None  # a new tuning may start
    assert wait_for(lambda: not panel.running, 60)


CMAES_MISSING = (
    "Tuning could not start: the CMA-ES sampler needs the 'cmaes' package (pip install cmaes)."
)


def test_a_missing_package_is_said_in_the_status_and_a_notification(live, gui, tmp_path):
    notes = []
    missing = ModuleNotFoundError("No module named 'cmaes'", name="cmaes")  # a fresh install
    manager = StudyManager(tmp_path, lambda: FakeExecutor(error=missing))
    panel = make_panel(gui, live, manager, notes)
    assert panel.start() is not None
    assert wait_for(lambda: not panel.running, 60)
    assert panel.status.content == CMAES_MISSING and panel.status.visible
    assert notes[-1] == ("Tuning failed", CMAES_MISSING)
    assert not panel.start_button.disabled and not panel.progress.visible


def test_a_tuning_failing_halfway_says_how_far_it_got(live, gui, tmp_path):
    notes = []
    broken = FakeExecutor(error=MemoryError(), fail_from=2)  # trial 0 flies, then it fails
    panel = make_panel(gui, live, StudyManager(tmp_path, lambda: broken), notes)
    assert panel.start() is not None
    assert wait_for(lambda: not panel.running, 60)
    assert panel.status.content == (
        "The tuning stopped after 1 of 4 trials: the computer ran out of memory (try the "
        "shorter length, or fewer drones)."
    )


def test_a_tuning_that_fails_as_it_starts_says_so_in_words(live, gui, tmp_path):
    class ReadOnly(StudyManager):
        def submit(self, spec):
            raise PermissionError(13, "Permission denied", str(self.root / "x"))

    notes = []
    panel = make_panel(gui, live, ReadOnly(tmp_path, FakeExecutor), notes)
    assert panel.start() is None and not panel.running
    expected = "Tuning could not start: the folder of the tunings cannot be written."
    assert panel.status.content == expected and notes[-1] == ("Tuning failed", expected)

    def no_optuna():
        raise ModuleNotFoundError("No module named 'optuna'", name="optuna")

    panel.manager = no_optuna
    assert panel.start() is None
    assert panel.status.content == (
        "Tuning could not start: tuning needs the 'optuna' package (pip install optuna)."
    )


@pytest.mark.parametrize(
    ("error", "words"),
    [
        (ModuleNotFoundError("No module named 'cmaes'"), CMAES_MISSING),
        ("ModuleNotFoundError: No module named 'cmaes'", CMAES_MISSING),  # a study's error
        (
            "ImportError: No module named 'ray.util'",
            "Tuning could not start: a Ray cluster needs the 'ray' package (pip install ray).",
        ),
        (
            "BrokenProcessPool: A process in the process pool was terminated abruptly",
            "Tuning could not start: a worker process stopped unexpectedly (the computer may "
            "be short of memory).",
        ),
        (OSError(28, "No space left on device"), "Tuning could not start: the disk is full."),
        (KeyError(), "Tuning could not start: an unexpected error (KeyError)."),
        (
            ValueError("swarm.v_ref: Input should be greater than 0"),
            "Tuning could not start: Reference speed: Input should be greater than 0.",
        ),
    ],
)
def test_failures_are_mapped_to_plain_sentences(error, words):
    assert failure_text(error) == words
    assert not plain(words.replace("pip install", ""))


def test_on_its_own_the_panel_runs_worker_processes_beside_the_store(live, gui, tmp_path):
    class Store:
        path = tmp_path / "runs.sqlite3"

    notes = []
    tiny = Length(seconds=5.0, flight=1.0, min_trials=2, max_trials=2)
    panel = TuningPanel(
        gui,
        live,
        lambda client, message, **kw: notes.append((kw.get("title"), message)),
        store=Store(),
        workers=1,
        lengths={"Tiny": tiny},
    )
    try:
        study_id = panel.start()
        assert study_id is not None
        assert panel.manager().root == tmp_path / "runs-viewer-studies"
        assert wait_for(lambda: not panel.running, 180)  # a worker process starts first
        entry = panel.manager().entry(study_id)
        assert entry.state == "done", entry.error
        assert notes[-1][0] in ("Tuned", "Tuning done"), notes
        where = panel.manager().detail(entry)["trials"][0]["where"]
        assert not where.endswith(f":{os.getpid()}")  # flown by a worker process
    finally:
        panel.close()


def test_shared_with_the_api_the_tuning_is_on_the_studies_page(live, gui, tmp_path):
    from fastapi.testclient import TestClient

    from server.api import create_app
    from server.api.studies import manager_of
    from server.settings import Settings

    app = create_app(Settings(db_path=tmp_path / "runs.sqlite3", workers=1))
    app.state.studies = StudyManager(tmp_path / "runs-studies", FakeExecutor)
    panel = make_panel(gui, live, manager_of(app), [])  # as swarmlab serve shares it
    with TestClient(app) as client:
        study_id = panel.start()
        assert wait_for(lambda: not panel.running, 60)
        listed = client.get("/api/studies").json()["items"]
        assert [item["id"] for item in listed] == [study_id]
        assert listed[0]["title"].startswith("Viewer: Faster without collisions")
        detail = client.get(f"/api/studies/{study_id}").json()
        assert detail["state"] == "done" and len(detail["trials"]) == TINY.max_trials
        assert detail["best_preset"]["sim"]["end_time"] == TINY.flight  # the short flights
    assert live.status()["generation"] == 1 and live.config.sim.end_time == 60


# ------------------------------------------------------------------------------ in a browser


@pytest.mark.browser
@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason="needs Debian's chromium")
def test_a_tuning_starts_from_the_presenters_panel_and_replaces_the_swarm(viewer, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    panel = viewer.gui.tuning
    panel.share(StudyManager(tmp_path, FakeExecutor), workers=1)
    panel.lengths["About 1 minute"] = TINY
    generation = viewer.session.status()["generation"]
    with sync_api.sync_playwright() as p:
        chromium = launch_chromium(p)
        try:
            page = open_viewer_page(chromium, viewer.url)
            page.get_by_text("Tune the swarm", exact=True).click(timeout=30_000)
            page.get_by_text("Score: mean speed", exact=False).wait_for(timeout=30_000)
            page.get_by_role("button", name="Start tuning").click(timeout=30_000)
            assert wait_for(lambda: viewer.session.status()["generation"] == generation + 1, 60)
            page.get_by_text("The tuned swarm flies", exact=False).first.wait_for(timeout=30_000)
            assert viewer.session.config.sim.end_time == 60
        finally:
            chromium.close()
