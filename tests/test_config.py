"""Configuration: defaults, presets, overrides and errors that name the field."""

import math
from pathlib import Path

import pytest

from sim.config import (
    Config,
    ConfigError,
    live_keys,
    load_config,
    parse_override,
    preset_names,
)


def test_defaults_are_swarmlabs():
    cfg = Config()
    assert (cfg.sim.dt, cfg.sim.end_time, cfg.sim.seed, cfg.sim.sample_period) == (
        0.01,
        120.0,
        5,
        0.1,
    )
    s = cfg.swarm
    assert (s.nb_agents, s.r, s.max_neig, s.r_coll, s.d_ref, s.v_ref) == (5, 150, 10, 0.5, 25, 6)
    assert (s.max_v, s.max_a, s.u_ref, s.mode) == (7, 10, (1, 0, 0), "migration")
    assert (s.init_corner, s.init_edge) == ((-10, 150, -50), 20)
    v = cfg.vasarhelyi
    assert (v.p_rep, v.r0_fric, v.c_fric, v.v_fric, v.p_fric, v.a_fric) == (
        0.03,
        85.3,
        0.05,
        0.63,
        3.2,
        4.16,
    )
    assert (v.r0_shill, v.v_shill, v.p_shill, v.a_shill) == (0.3, 13.6, 3.55, 3.02)
    o = cfg.olfati_saber
    assert (o.c_vm, o.a, o.b, o.delta, o.k, o.r0, o.lambda_, o.c_pm_obs) == (
        3,
        1,
        5,
        0.2,
        2,
        10,
        1,
        5,
    )
    assert cfg.map.enabled and cfg.map.generator == "shifted_grid" and cfg.map.nb_blocks == 4
    assert not cfg.quirks.olfati_saturation  # Q1 faithful


def test_every_preset_loads_and_paper_presets_match_the_use_case():
    names = preset_names()
    files = sorted(p.stem for p in (Path(__file__).parents[1] / "presets").glob("*.toml"))
    assert preset_names("all") == files
    assert sorted(names + preset_names("mission")) == files
    for name in names:
        load_config(name)
    for name, algorithm in (
        ("paper_vasarhelyi", "vasarhelyi"),
        ("paper_olfati_saber", "olfati_saber"),
    ):
        cfg = load_config(name)
        assert cfg.swarm.algorithm == algorithm
        assert (cfg.swarm.nb_agents, cfg.sim.end_time, cfg.swarm.max_neig, cfg.swarm.r) == (
            25,
            100,
            10,
            150,
        )
        assert cfg.swarm.dynamics == "point_mass" and cfg.map.enabled and cfg.sim.seed == 5


def test_overrides_from_strings_and_mapping():
    cfg = load_config(
        "paper_vasarhelyi",
        [
            "swarm.nb_agents=7",
            "swarm.u_ref=[0, 2, 0]",
            "swarm.algorithm=olfati_saber",
            "swarm.max_v=none",
        ],
    )
    assert cfg.swarm.nb_agents == 7 and cfg.swarm.u_ref == (0, 1, 0)
    assert cfg.swarm.algorithm == "olfati_saber" and cfg.swarm.max_v is None
    assert load_config(None, {"sim.end_time": 5}).sim.n_steps == 500
    assert parse_override("map.enabled=false") == ("map.enabled", False)


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ("swarm.nb_agents=1000000000", "swarm.nb_agents"),
        ("swarm.nb_agents=0", "swarm.nb_agents"),
        ("sim.end_time=-1", "sim.end_time"),
        ("sim.dt=nan", "sim.dt"),
        ("swarm.nb_agent=3", "swarm.nb_agent"),
        ("swarm.d_ref='far'", "swarm.d_ref"),
        ("swarm.u_ref=[0, 0, 0]", "swarm.u_ref"),
        ("swarm.algorithm=boidz", "swarm.algorithm"),
        ("swarm.dynamics=rocket", "swarm.dynamics"),
        ("sim.sample_period=0.015", "sample_period"),
        ("map.generator=hexagons", "map.generator"),
    ],
)
def test_bad_values_name_the_field(override, field):
    with pytest.raises(ConfigError) as err:
        load_config(None, [override])
    assert field in str(err.value)


def test_unknown_key_suggests_the_close_one():
    with pytest.raises(ConfigError, match="did you mean 'nb_agents'"):
        load_config(None, ["swarm.nb_agent=3"])


def test_olfati_saber_has_no_goal_mode():
    with pytest.raises(ConfigError, match=r"swarm\.mode"):
        load_config(
            None,
            {"swarm.algorithm": "olfati_saber", "swarm.mode": "goal", "swarm.x_goal": [1, 2, 3]},
        )


def test_unknown_preset_and_malformed_file(tmp_path):
    with pytest.raises(ConfigError, match=r"unknown preset .nope.*paper_vasarhelyi"):
        load_config("nope")
    bad = tmp_path / "bad.toml"
    bad.write_text("[swarm\nnb_agents = 3")
    with pytest.raises(ConfigError, match=r"not valid TOML"):
        load_config(bad)
    good = tmp_path / "mine.toml"
    good.write_text("[swarm]\nnb_agents = 3\n")
    assert load_config(good).swarm.nb_agents == 3


def test_live_keys_are_declared():
    keys = set(live_keys())
    assert {"swarm.v_ref", "swarm.d_ref", "swarm.u_ref", "vasarhelyi.p_rep"} <= keys
    assert "swarm.nb_agents" not in keys and "map.density" not in keys
    assert "swarm.dynamics" not in keys and "sim.seed" not in keys


def test_config_round_trips_through_json():
    cfg = load_config("classroom")
    again = Config.model_validate_json(cfg.model_dump_json())
    assert again == cfg
    assert math.isclose(sum(c * c for c in again.swarm.u_ref), 1.0)
