"""Missions: configuration errors, presets, records and folders (spec §14, §17.7, §19)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from server.mission_cli import run_mission_command, write_folder
from sim.config import ConfigError, preset_names
from sim.mission import is_mission_preset, load_mission, run_mission
from sim.mission.record import COMMON_COLUMNS, QUAD_COLUMNS, WING_COLUMNS

PRESETS = ["mission_controller", "mission_follower", "mission_manager", "mission_planner"]


def test_presets_are_mission_presets():
    assert preset_names("mission") == sorted(PRESETS)
    for name in PRESETS:
        assert is_mission_preset(name)
    assert not is_mission_preset("paper_vasarhelyi")
    assert not is_mission_preset("no_such_preset")


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"fixed_wing.mass": -1.0}, "fixed_wing.mass"),
        ({"quadcopter.mass": -1.0}, "quadcopter.mass"),
        ({"mission.waypoints": []}, "mission.waypoints"),
        ({"mission.guidance": "autopilot"}, "mission.guidance"),
        ({"mission.waypoints": [[0, 0], [1, 1, 1]]}, "mission.waypoints"),
        ({"mission.wind_level": 120}, "mission.wind_level"),
        ({"mission.path": "dubins", "mission.guidance": "path_manager"}, "mission.path"),
        ({"mission.speed": 3}, "mission.speed"),
    ],
)
def test_bad_inputs_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as err:
        load_mission(None, overrides)
    assert str(err.value).startswith(field), str(err.value)


def test_map_width_follows_the_drone():
    assert load_mission(None, {"mission.drone": "fixed_wing"}).map.width == 4000.0
    assert load_mission(None).map.width == 300.0
    assert load_mission(None, {"mission.drone": "fixed_wing", "map.width": 900}).map.width == 900


def test_unflyable_waypoints_fail_with_a_config_error():
    config = load_mission("mission_manager", {
        "sim.end_time": 0.1, "mission.waypoints": [[0, 0, -70, 0], [100, 0, -70, 0]]})  # fmt: skip
    with pytest.raises(ConfigError, match=r"mission: .*apart"):
        run_mission(config)


@pytest.mark.parametrize("preset", PRESETS)
def test_every_mission_preset_runs_and_records_its_columns(preset):
    config = load_mission(preset, {"sim.end_time": 2.0})
    record = run_mission(config)
    drone = config.mission.drone
    extra = WING_COLUMNS if drone == "fixed_wing" else QUAD_COLUMNS
    assert tuple(record.states) == COMMON_COLUMNS + extra
    assert len(record.time) == 21 and record.time[-1] == pytest.approx(2.0)
    assert record.steps == 200 and record.status == "done"
    for name in ("pn", "pe", "h", "vn", "an", "Va", "alpha", "phi", "p", "phi_c", "theta_c"):
        assert np.isfinite(record.states[name]).all(), name
    if drone == "fixed_wing":
        assert np.all((record.states["delta_t"] >= 0) & (record.states["delta_t"] <= 1))
    if config.mission.guidance in ("path_manager", "path_planner"):
        assert record.plans and len(record.plans[0].waypoints) >= 2


def test_controller_commands_alternate_and_the_quad_follows():
    record = run_mission(load_mission("mission_controller", {"sim.end_time": 6.0}))
    ve_c, ve, t = record.states["ve_c"], record.states["ve"], record.time
    assert set(ve_c[t < 3 - 1e-9]) == {6.0} and set(ve_c[(t >= 3) & (t < 6 - 1e-9)]) == {-6.0}
    assert ve[np.argmin(abs(t - 2.9))] > 4.0
    h = record.states["h"]
    assert abs(h[-1] - h[0]) < 1.0  # hover start: no drop


def test_wing_controller_q20_choice():
    wing = {"mission.drone": "fixed_wing", "sim.end_time": 1.0,
            "mission.start_position": [0, 0, -100]}  # fmt: skip
    assert set(run_mission(load_mission(None, wing)).states["Va_c"]) == {35.0}
    zero = run_mission(load_mission(None, {**wing, "mission.wing_test_airspeed": 0}))
    assert set(zero.states["Va_c"]) == {0.0}


def test_wind_changes_the_flight_and_stays_real():
    base = {"sim.end_time": 3.0}
    calm = run_mission(load_mission("mission_follower", base))
    windy = run_mission(load_mission("mission_follower", {**base, "mission.wind_level": 100,
                                                          "mission.gust_level": 100}))  # fmt: skip
    assert np.isfinite(windy.states["Va"]).all()
    assert np.all(calm.states["wn"] == 0) and np.abs(windy.states["wn"]).max() > 1.0
    assert not np.allclose(calm.states["pn"], windy.states["pn"])


def test_same_seed_same_run_and_cancel():
    cfg = load_mission("mission_planner", {"sim.end_time": 1.0})
    a, b = run_mission(cfg), run_mission(cfg)
    for name in a.states:
        np.testing.assert_array_equal(a.states[name], b.states[name])
    calls = []
    cancelled = run_mission(cfg, progress=lambda d, n: calls.append((d, n)), cancel=lambda: True)
    assert cancelled.status == "cancelled" and len(cancelled.time) == 1 and calls == [(0, 100)]


def test_write_folder_and_command(tmp_path, capsys):
    record = run_mission(load_mission("mission_manager", {"sim.end_time": 0.5}))
    files = write_folder(record, tmp_path / "run")
    assert sorted(p.name for p in files) == ["config.json", "paths.json", "states.csv"]
    with (tmp_path / "run" / "states.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["time", *record.states] and len(rows) == len(record.time) + 1
    assert float(rows[-1][0]) == pytest.approx(0.5)
    paths = json.loads((tmp_path / "run" / "paths.json").read_text())
    assert len(paths["plans"][0]["waypoints"]) == 5 and paths["buildings"]
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["config"]["mission"]["path"] == "dubins" and meta["steps"] == 50
    code = run_mission_command("mission_follower", ["sim.end_time=0.5"], tmp_path / "cli", True)
    out = capsys.readouterr().out
    assert code == 0 and "fixed_wing / path_follower" in out and "states.csv" in out
    assert json.loads((tmp_path / "cli" / "provenance.json").read_text())["git"] is not None
    assert math.isfinite(record.rtf)


@pytest.mark.slow
def test_planner_mission_flies_clear_of_the_buildings():
    record = run_mission(load_mission("mission_planner"))
    s = record.states
    cyl = record.buildings
    gap = np.hypot(s["pn"][:, None] - cyl[:, 0], s["pe"][:, None] - cyl[:, 1]) - cyl[:, 2]
    assert gap.min() > 0
    assert s["h"][-1] == pytest.approx(100.0, abs=5.0)


@pytest.mark.slow
def test_dubins_mission_reaches_its_last_waypoint():
    record = run_mission(load_mission("mission_manager"))
    s = record.states
    dist = np.hypot(s["pn"] - 2000.0, s["pe"] - 4000.0)
    assert dist.min() < 100.0
    assert np.abs(s["h"][s["h"] > 0] - 70).max() < 5.0
