"""swarmlab tune: trial 0 is the base, a seed fixes the trials, best.toml reproduces the best
fitness, bad specs name the field, an interrupted study resumes without repeating trials."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from server.studies.evaluate import run_one
from server.studies.objective import Vasarhelyi2018, order_parameters
from server.studies.spec import SpecError, TuneSpec, parse_spec
from server.studies.tune import base_values, best_trials, run_tune
from sim.config import load_config
from sim.version import __version__ as sim_version
from tests.study_helpers import InlineExecutor, tune_data


def _spec(**changes) -> TuneSpec:
    spec = parse_spec(tune_data(**changes), kind="tune")
    assert isinstance(spec, TuneSpec)
    return spec


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "trials.csv").open(encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _fitness(config_source, overrides: dict, seeds: list[int]) -> float:
    config = load_config(config_source, overrides)
    fitness = Vasarhelyi2018().for_base(load_config("paper_vasarhelyi").swarm.v_ref)
    values = []
    for seed in seeds:
        data = config.model_dump(mode="json")
        data["sim"]["seed"] = seed
        values.append(fitness.value(run_one(data)))
    return float(np.mean(values))


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tune")
    run_tune(_spec(), out, InlineExecutor())
    return out


def test_trial_0_is_the_base_configuration_evaluated_the_same_way(study_dir):
    spec = _spec()
    rows = _rows(study_dir)
    assert [int(r["trial"]) for r in rows] == list(range(spec.trials))
    base = rows[0]
    for key, value in base_values(spec).items():
        assert float(base[key]) == pytest.approx(value)
    direct = _fitness("paper_vasarhelyi", spec.overrides, spec.seeds)
    assert float(base["fitness"]) == pytest.approx(direct, rel=1e-12)
    summary = json.loads((study_dir / "study.json").read_text())
    assert summary["base"]["trial"] == 0
    assert summary["trials_done"] == spec.trials


def test_the_same_sampler_seed_gives_the_same_trials(study_dir, tmp_path):
    run_tune(_spec(), tmp_path / "again", InlineExecutor())
    first, again = _rows(study_dir), _rows(tmp_path / "again")
    keys = ["trial", "fitness", *_spec().params]
    assert [[r[k] for k in keys] for r in first] == [[r[k] for k in keys] for r in again]
    run_tune(_spec(sampler_seed=4), tmp_path / "other", InlineExecutor())
    other = _rows(tmp_path / "other")
    assert other[0]["vasarhelyi.p_rep"] == first[0]["vasarhelyi.p_rep"]  # the base, both
    assert [r["vasarhelyi.p_rep"] for r in other[1:]] != [r["vasarhelyi.p_rep"] for r in first[1:]]


def test_best_toml_reproduces_the_best_fitness(study_dir):
    rows = _rows(study_dir)
    best = max(rows, key=lambda r: float(r["fitness"]))
    text = (study_dir / "best.toml").read_text()
    assert f"trial {best['trial']}" in text
    reproduced = _fitness(study_dir / "best.toml", {}, _spec().seeds)
    assert reproduced == pytest.approx(float(best["fitness"]), rel=1e-12)
    config = load_config(study_dir / "best.toml")
    assert config.vasarhelyi.p_rep == pytest.approx(float(best["vasarhelyi.p_rep"]), rel=1e-15)
    assert config.sim.end_time == _spec().overrides["sim.end_time"]


def test_an_interrupted_study_resumes_without_repeating_finished_trials(study_dir, tmp_path):
    spec = _spec()
    out = tmp_path / "interrupted"
    seeds = len(spec.seeds)
    broken = InlineExecutor(fail_after=spec.batch * seeds + seeds)  # batch 0, then 1 trial
    with pytest.raises(KeyboardInterrupt):
        run_tune(spec, out, broken)
    finished = [r for r in _rows(out)]
    assert len(finished) == spec.batch  # batch 1 left RUNNING, not written as finished
    resumed = InlineExecutor()
    study = run_tune(spec, out, resumed)
    assert resumed.runs == (spec.trials - spec.batch) * seeds  # nothing finished runs again
    assert [t.number for t in study.trials] == list(range(spec.trials))
    keys = ["trial", "fitness", *spec.params]
    assert [[r[k] for k in keys] for r in _rows(out)] == [
        [r[k] for k in keys] for r in _rows(study_dir)
    ]
    again = InlineExecutor()
    run_tune(spec, out, again)  # a finished study: nothing to do
    assert again.runs == 0


def test_another_spec_in_the_same_folder_is_refused_saying_what_differs(study_dir):
    with pytest.raises(SpecError, match=r"another spec \(base, sampler differ\)"):
        run_tune(_spec(base="paper_olfati_saber", sampler="tpe"), study_dir, InlineExecutor())
    with pytest.raises(SpecError, match=r"seeds: the study .* was tuned on seeds"):
        run_tune(_spec(seeds=[1, 2, 3]), study_dir, InlineExecutor())
    with pytest.raises(SpecError, match=r"trials: the study .* has 6 finished trials"):
        run_tune(_spec(trials=5), study_dir, InlineExecutor())


def test_more_trials_grow_a_study_into_the_longer_one(tmp_path):
    longer = _issue_spec(trials=8)
    run_tune(longer, tmp_path / "clean", InlineExecutor())
    run_tune(_issue_spec(trials=5), tmp_path / "grown", InlineExecutor())  # half a batch
    grown = InlineExecutor()
    study = run_tune(longer, tmp_path / "grown", grown)
    assert grown.runs == 8 - 5
    assert len(study.trials) == 8
    assert _trial_table(tmp_path / "grown", longer) == _trial_table(tmp_path / "clean", longer)


def test_several_objectives_give_a_pareto_front(tmp_path):
    spec = _spec(
        objective=["order.mean", {"name": "fast", "weights": {"speed_mean.mean": 1.0}}],
        sampler="nsga2",
        trials=5,
    )
    study = run_tune(spec, tmp_path, InlineExecutor())
    front = best_trials(spec, study)
    assert front
    rows = _rows(tmp_path)
    assert {"order.mean", "fast"} <= set(rows[0])
    for trial in study.trials:  # no trial of the front is dominated by another trial
        for member in front:
            assert not all(a > b for a, b in zip(trial.values, member.values, strict=True))
    summary = json.loads((tmp_path / "study.json").read_text())
    assert len(summary["pareto"]) == len(front)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"trials": 0}, "trials"),
        ({"sampler": "annealing"}, "sampler"),
        ({"seeds": []}, "seeds"),
        ({"trial": 5}, "trial: unknown field"),
        ({"params": {"swarm.d_ref": [40.0, 8.0]}}, 'params."swarm.d_ref"'),
        ({"params": {"swarm.d_ref": {"low": -1, "high": 8, "log": True}}}, 'params."swarm.d_ref"'),
        ({"params": {"swarm.nb_agent": [1, 5]}}, 'params."swarm.nb_agent"'),
        ({"params": {"vasarhelyi.p_rep": [0.1, 20.0]}}, 'params."vasarhelyi.p_rep"'),
        ({"objective": "order.avg"}, "objective"),
        ({"objective": {"name": "vasarhelyi2018", "v_tl": 2}}, "v_tl"),
        ({"objective": ["order.mean", "union.min"], "sampler": "cmaes"}, "sampler"),
        ({"overrides": {"sim.end_tim": 2}}, 'overrides."sim.end_tim"'),
        ({"base": "no_such_preset"}, "base"),
    ],
)
def test_a_bad_spec_names_the_field(changes, field):
    with pytest.raises(SpecError) as err:
        parse_spec(tune_data(**changes), kind="tune")
    assert field in str(err.value)


def test_order_parameters_count_collisions_and_clusters():
    """Two agents 0.5 m apart (colliding) beside one far away (disconnected, its own
    cluster), over one frame and 10 steps with 4 colliding pair-steps."""
    pos = np.array([[[0.0, 0, 0], [0.5, 0, 0], [500.0, 0, 0]]])
    phi = order_parameters(
        time_mean={"speed_mean": 3.0, "order": 0.5},
        totals={"agent_collision_steps": 4, "obstacle_collision_steps": 3},
        pos=pos,
        steps=10,
        n_agents=3,
        r=150.0,
        max_neig=10,
    )
    assert phi["phi_coll"] == pytest.approx(4 / (10 * 3))
    assert phi["phi_wall"] == pytest.approx(3 / (10 * 3))
    assert phi["phi_disc"] == 1.0
    assert phi["phi_cluster"] == 2.0
    fitness = Vasarhelyi2018(v_flock=6.0, v_tol=6.0)
    terms = fitness.terms({"phi": phi, "n_agents": 3, "status": "done"})
    assert terms["F_speed"] == pytest.approx(0.5)  # halfway up the smooth step
    assert terms["F_disc"] == pytest.approx(0.25)  # F3 at its tolerance
    assert terms["F"] == pytest.approx(np.prod([v for k, v in terms.items() if k != "F"]))


def _issue_spec(**changes) -> TuneSpec:
    """The 4-trial study of one seed, batches of 2, over the reference distance."""
    issue = {"seeds": [1], "trials": 4, "batch": 2, "sampler_seed": 0}
    return _spec(**{**issue, "params": {"swarm.d_ref": [8.0, 40.0]}, **changes})


def _trial_table(out: Path, spec: TuneSpec) -> list[list[str]]:
    rows = _rows(out)
    names = [k for k in rows[0] if k not in ("trial", "state")][: len(spec.objectives())]
    keys = ["trial", "state", *names, *spec.params]
    return [[r[k] for k in keys] for r in rows]


def _fail_once(monkeypatch, cls, name: str, when) -> list[int]:
    """Make ``cls.name`` raise once, at the first call for which ``when(*args)`` holds."""
    original = getattr(cls, name)
    raised: list[int] = []

    def failing(self, *args, **kwargs):
        if not raised and when(*args):
            raised.append(1)
            raise RuntimeError("interrupted here")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, failing)
    return raised


def test_a_study_interrupted_while_asking_resumes_as_an_uninterrupted_one(tmp_path, monkeypatch):
    import optuna

    spec = _issue_spec()
    run_tune(spec, tmp_path / "clean", InlineExecutor())
    with monkeypatch.context() as patch:
        sampler = optuna.samplers.CmaEsSampler
        raised = _fail_once(
            patch, sampler, "sample_relative", lambda _, trial, __: trial.number == 2
        )
        with pytest.raises(RuntimeError, match="interrupted here"):
            run_tune(spec, tmp_path / "resumed", InlineExecutor())
        assert raised
    run_tune(spec, tmp_path / "resumed", InlineExecutor())
    resumed = _trial_table(tmp_path / "resumed", spec)
    assert all(row[3] for row in resumed)  # every trial has its parameter
    assert resumed == _trial_table(tmp_path / "clean", spec)


SAMPLERS = {
    "cmaes": {},
    "tpe": {"sampler": "tpe"},
    "nsga2": {"sampler": "nsga2", "objective": ["order.mean", "speed_mean.mean"], "trials": 8},
}


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_a_batch_stored_in_part_is_completed_on_resume(tmp_path, monkeypatch, sampler):
    """Interrupted between storing two trials of a batch: the missing one is asked again."""
    import optuna

    spec = _issue_spec(**SAMPLERS[sampler])
    run_tune(spec, tmp_path / "clean", InlineExecutor())
    storage = optuna.storages.RDBStorage
    with monkeypatch.context() as patch:
        created: list[int] = []

        def count(*args):
            created.append(1)
            return len(created) == 4  # trials 0, 1, 2 stored; trial 3 not

        _fail_once(patch, storage, "_create_new_trial", count)
        with pytest.raises(RuntimeError, match="interrupted here"):
            run_tune(spec, tmp_path / "resumed", InlineExecutor())
    resumed = InlineExecutor()
    run_tune(spec, tmp_path / "resumed", resumed)
    assert resumed.runs == spec.trials - 2  # from trial 2 on (one seed each)
    assert _trial_table(tmp_path / "resumed", spec) == _trial_table(tmp_path / "clean", spec)


def _children(pid: int) -> dict[int, str]:
    """The live child processes of ``pid``: pid -> command line."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
            cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            children[int(stat.parent.name)] = cmdline
    return children


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return False
    return state != "Z"  # a zombie has ended; only its parent's reaping is left


def _wait_until(condition, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < end, f"{what} after {timeout} s"
        time.sleep(0.1)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc (Linux)")
def test_the_workers_end_when_swarmlab_tune_is_killed(tmp_path):
    spec_file = tmp_path / "tune.toml"
    spec_file.write_text(
        'base = "paper_vasarhelyi"\n'
        'overrides = { "sim.end_time" = 2, "swarm.nb_agents" = 5 }\n'
        "trials = 10000\nbatch = 2\n"
        '[params]\n"swarm.d_ref" = [8.0, 40.0]\n'
    )
    root = Path(__file__).resolve().parents[1]
    command = [sys.executable, "-m", "server.cli", "tune", str(spec_file)]
    command += ["--out", str(tmp_path / "out"), "--workers", "2", "--quiet"]
    env = {**os.environ, "PYTHONPATH": str(root)}
    tune = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        workers: list[int] = []

        def started() -> bool:
            assert tune.poll() is None, tune.stderr.read().decode() if tune.stderr else ""
            workers[:] = [p for p, cmd in _children(tune.pid).items() if "spawn_main" in cmd]
            return len(workers) == 2

        _wait_until(started, 60, "no two workers")
    finally:
        tune.kill()
        tune.wait(timeout=30)
    _wait_until(lambda: not any(_alive(p) for p in workers), 30, "workers still running")


def test_an_integer_key_given_a_float_range_is_refused_at_once():
    with pytest.raises(SpecError) as err:
        _spec(params={"swarm.nb_agents": [10, 40]})
    message = str(err.value)
    assert message.startswith('params."swarm.nb_agents": takes whole numbers')
    assert '"swarm.nb_agents" = { low = 10, high = 40, int = true }' in message
    _spec(params={"swarm.nb_agents": {"low": 10, "high": 40, "int": True}})  # accepted


def test_a_study_folder_without_a_finished_trial_takes_a_corrected_spec(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        run_tune(_issue_spec(), tmp_path, InlineExecutor(fail_after=0))
    corrected = _issue_spec(params={"swarm.d_ref": [10.0, 30.0]})
    run_tune(corrected, tmp_path, InlineExecutor())
    run_tune(corrected, tmp_path / "clean", InlineExecutor())
    assert _trial_table(tmp_path, corrected) == _trial_table(tmp_path / "clean", corrected)
    with pytest.raises(SpecError, match=r"another spec \(params differs\)"):
        run_tune(_issue_spec(), tmp_path, InlineExecutor())


def test_trials_by_seed_has_a_row_per_trial_and_seed(study_dir):
    spec = _spec()
    with (study_dir / "trials_by_seed.csv").open(encoding="utf-8") as handle:
        by_seed = list(csv.DictReader(handle))
    assert [(int(r["trial"]), int(r["seed"])) for r in by_seed] == [
        (t, s) for t in range(spec.trials) for s in spec.seeds
    ]
    assert {"F_speed", "phi_corr", "order_mean", "agent_collision_steps", "where"} <= set(
        by_seed[0]
    )
    for row in _rows(study_dir):  # trials.csv's fitness is the mean of the seeds' rows
        seeds = [float(r["fitness"]) for r in by_seed if r["trial"] == row["trial"]]
        assert float(row["fitness"]) == pytest.approx(np.mean(seeds), rel=1e-12)
    last = by_seed[-1]
    params = {k: float(last[k]) for k in spec.params}
    direct = _fitness("paper_vasarhelyi", {**spec.overrides, **params}, [int(last["seed"])])
    assert float(last["fitness"]) == pytest.approx(direct, rel=1e-12)


def test_a_study_folder_says_where_its_results_came_from(study_dir):
    record = json.loads((study_dir / "provenance.json").read_text())
    assert record["swarmlab"] == sim_version
    assert record["packages"]["optuna"] and record["workers"] == 1
    assert record["started"].endswith("Z")
