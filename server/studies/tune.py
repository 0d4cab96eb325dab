"""``swarmlab tune``: automatic tuning with Optuna, deterministic for a sampler seed, resumable.

The study lives in ``DIR/study.db`` (Optuna's SQLite storage). Trial 0 is the base
configuration (its values of the tuned keys, enqueued), evaluated like every candidate: one run
per seed, the objective averaged over the seeds. Trials are asked ``batch`` at a time, all runs
of a batch execute at once on the executor, and the batch is told in trial order, so the
trials depend on the sampler seed and the batch size only, never on which worker finished
first. The sampler is rebuilt for each batch with a seed drawn from (sampler_seed, batch
index), and a batch is asked in a scratch copy of the study (in memory, holding the trials
before the batch) before its trials are stored: the parameters of a batch depend only on the
trials before it and its seed. On resume, the first batch with a trial left to run is asked
again the same way: the trials of it already stored keep their parameters (they are the ones
asked again), the missing ones are stored, and only the unfinished trials run. Whatever
interrupted a study (the sampler, a run, a kill between storing two trials), the resumed study
equals an uninterrupted one; finished trials are never repeated. An objective that keeps keys
at the base's level (``keep``) takes that level from trial 0's runs, stored in the study for
the later batches and a resume.

Samplers: ``cmaes`` (CMA-ES from the middle of the ranges), ``tpe``, ``random``, and ``nsga2``
for several objectives (a Pareto front). After every batch the outputs are rewritten:
``trials.csv`` (a row per trial, means over the seeds), ``trials_by_seed.csv`` (a row per
trial and seed), ``best.toml`` (a preset ``swarmlab run`` accepts: the base's data, the
overrides and the best trial's values) and ``study.json``; ``provenance.json`` says where the
results came from (:mod:`server.provenance`).
"""

from __future__ import annotations

import functools
import json
import logging
import math
import sqlite3
import threading
from collections.abc import Callable
from dataclasses import dataclass
from functools import reduce
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, IntDistribution
from optuna.trial import FrozenTrial, TrialState

import sim
from server.studies import toml_out
from server.studies.executors import Executor
from server.studies.objective import Objective, Vasarhelyi2018, Weighted, for_base, with_reference
from server.studies.spec import SpecError, TuneSpec, spec_difference
from server.studies.sweep import run_summary, write_csv, write_provenance
from sim.config import apply_overrides, read_preset

STUDY_NAME = "swarmlab"
DB_FILE = "study.db"

optuna.logging.set_verbosity(logging.WARNING)


@dataclass
class Progress:
    """Where a study stands: ``done`` of ``total`` trials, the best fitness so far."""

    done: int
    total: int
    best: float | None


ProgressFn = Callable[[Progress], None]


def storage_url(out: Path) -> str:
    """Optuna's storage of the study in ``out``."""
    return f"sqlite:///{(out / DB_FILE).resolve()}"


def _connect(path: str) -> sqlite3.Connection:
    """A connection to the study's SQLite file in write-ahead-log mode, synced at checkpoints
    only: a commit then costs a tenth of a millisecond instead of a disk sync (Optuna commits
    about 30 times per trial). A crash of the machine may lose the last commits; resuming then
    runs their batch again."""
    connection = sqlite3.connect(path, check_same_thread=False)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA synchronous=NORMAL")
    return connection


def open_storage(out: Path) -> optuna.storages.RDBStorage:
    """Optuna's storage of the study in ``out`` (see :func:`_connect`)."""
    path = str((out / DB_FILE).resolve())
    return optuna.storages.RDBStorage(
        storage_url(out), engine_kwargs={"creator": functools.partial(_connect, path)}
    )


def distributions(spec: TuneSpec) -> dict[str, BaseDistribution]:
    """Optuna's distribution of each tuned key."""
    out: dict[str, BaseDistribution] = {}
    for key, rng in spec.params.items():
        if rng.int:
            out[key] = IntDistribution(round(rng.low), round(rng.high), log=rng.log)
        else:
            out[key] = FloatDistribution(rng.low, rng.high, log=rng.log)
    return out


def base_values(spec: TuneSpec) -> dict[str, Any]:
    """The base configuration's value of each tuned key (trial 0); a plug-in's parameter
    that the base leaves out has its default."""
    base = spec.config_for({})
    config = base.model_dump(mode="json")
    for name in {key.split(".")[1] for key in spec.params if key.startswith("plugins.")}:
        params = base.algorithm_params(name)
        if params is not None:
            config["plugins"][name] = params.model_dump(mode="json")
    values = {}
    for key in spec.params:
        value = reduce(lambda node, part: node.get(part, {}), key.split("."), config)
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise SpecError(
                f'params."{key}": the base has no number here ({value!r}); set one in overrides'
            )
        values[key] = value
    return values


def batch_seed(sampler_seed: int, batch_index: int) -> int:
    """The sampler's seed for one batch, drawn from (sampler_seed, batch index)."""
    return int(np.random.SeedSequence([sampler_seed, batch_index]).generate_state(1)[0])


def make_sampler(spec: TuneSpec, seed: int) -> optuna.samplers.BaseSampler:
    """The spec's sampler seeded with ``seed``."""
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if spec.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if spec.sampler == "nsga2":
        population = max(2, min(50, spec.trials // 4))
        return optuna.samplers.NSGAIISampler(population_size=population, seed=seed)
    return optuna.samplers.RandomSampler(seed=seed)


def open_study(spec: TuneSpec, out: Path) -> optuna.Study:
    """The study in ``out``: a new one, or the one there if ``spec`` is its spec or grows it
    (:func:`check_growth`; a SpecError otherwise). A study there without a finished trial
    gives way to a new one."""
    out.mkdir(parents=True, exist_ok=True)
    storage = open_storage(out)
    study = _create(spec, storage)
    spec_json = spec.model_dump(mode="json")
    stored = study.user_attrs.get("spec")
    if stored is not None and stored != spec_json and not _finished(study):
        optuna.delete_study(study_name=STUDY_NAME, storage=storage)
        study, stored = _create(spec, storage), None
    if stored is not None and stored != spec_json:
        check_growth(stored, spec_json, len(_finished(study)), out)
    if stored != spec_json:
        study.set_user_attr("spec", spec_json)
        study.set_user_attr("version", sim.__version__)
    return study


GROWABLE = ("trials", "title")
"""Fields of a spec that may change in a study's folder: more trials continue the study."""


def check_growth(stored: dict[str, Any], given: dict[str, Any], finished: int, out: Path) -> None:
    """SpecError unless ``given`` grows the study of ``stored`` (as JSON data) that has
    ``finished`` trials: only :data:`GROWABLE` fields differ, and ``trials`` is at least
    ``finished``. Seeds cannot change: a trial's fitness is its mean over the seeds, and the
    sampler chose every later trial from those means."""
    if stored.get("seeds") != given.get("seeds"):
        raise SpecError(
            f"seeds: the study in {out} was tuned on seeds {stored.get('seeds')}; its seeds "
            "cannot change (each fitness is a mean over them, and every trial was chosen from "
            "those means): tune on other seeds with another --out"
        )
    fixed = {k: v for k, v in stored.items() if k not in GROWABLE}
    differs = spec_difference(fixed, {k: v for k, v in given.items() if k not in GROWABLE})
    if differs:
        raise SpecError(f"{out}: holds a study of another spec ({differs}); choose another --out")
    if given["trials"] < finished:
        raise SpecError(f"trials: the study in {out} has {finished} finished trials already")


def _create(spec: TuneSpec, storage: optuna.storages.BaseStorage) -> optuna.Study:
    """The study of ``storage``, made if it has none."""
    return optuna.create_study(
        storage=storage,
        study_name=STUDY_NAME,
        directions=["maximize"] * len(spec.objectives()),
        load_if_exists=True,
        sampler=make_sampler(spec, batch_seed(spec.sampler_seed, 0)),
    )


def run_tune(
    spec: TuneSpec,
    out: Path,
    executor: Executor,
    *,
    progress: ProgressFn | None = None,
    stop: threading.Event | None = None,
) -> optuna.Study:
    """Run (or resume) the study of ``spec`` in ``out`` to ``spec.trials`` trials.

    ``stop`` ends the study after the current batch (resume it later with the same call).
    """
    study = open_study(spec, out)
    write_provenance(out, executor)
    v_ref = spec.config_for({}).swarm.v_ref
    objectives = for_base(spec.objectives(), v_ref)
    dists = distributions(spec)

    def report() -> None:
        if progress is not None:
            finished = _finished(study)
            progress(Progress(len(finished), spec.trials, _best_value(study, finished)))

    report()
    while not (stop is not None and stop.is_set()):
        numbers = pending_batch(spec, study)
        if numbers is None:
            break
        study.sampler = make_sampler(spec, batch_seed(spec.sampler_seed, numbers[0] // spec.batch))
        ask_batch(spec, study, numbers, dists)
        finished = {t.number for t in _finished(study)}
        todo = [n for n in numbers if n not in finished]
        _evaluate(spec, study, todo, objectives, executor)
        write_outputs(spec, study, out)
        report()
    write_outputs(spec, study, out)
    return study


def pending_batch(spec: TuneSpec, study: optuna.Study) -> list[int] | None:
    """The trial numbers of the first batch with a trial left to run (batch ``k`` holds the
    trials ``k * batch`` up to the next batch or ``spec.trials``), None when all have run."""
    finished = {t.number for t in _finished(study)}
    first = next((n for n in range(spec.trials) if n not in finished), None)
    if first is None:
        return None
    start = first - first % spec.batch
    return list(range(start, min(start + spec.batch, spec.trials)))


def ask_batch(
    spec: TuneSpec, study: optuna.Study, numbers: list[int], dists: dict[str, BaseDistribution]
) -> None:
    """Make the trials ``numbers`` (one batch, in order) exist in the storage with every
    parameter: asked of ``study.sampler`` in a scratch study holding the trials before the
    batch (trial 0, the base, enqueued there), then stored; trials of the batch stored
    already keep what they have and get what they lack."""
    stored = {t.number: t for t in study.get_trials(deepcopy=False)}
    if all(n in stored and _asked(stored[n], dists) for n in numbers):
        return
    scratch = optuna.create_study(directions=study.directions, sampler=study.sampler)
    scratch.add_trials([t for t in stored.values() if t.number < numbers[0]])
    _copy_parent_cache(study, scratch)
    if numbers[0] == 0:
        scratch.enqueue_trial(base_values(spec))
    for _ in numbers:
        scratch.ask(dists)
    for asked in scratch.get_trials(deepcopy=False)[numbers[0] :]:
        if asked.number in stored:
            _complete(study, stored[asked.number], asked)
        else:
            trial_id = study._storage.create_new_trial(study._study_id, template_trial=asked)
            assert study._storage.get_trial_number_from_id(trial_id) == asked.number
    _copy_parent_cache(scratch, study)


def _copy_parent_cache(source: optuna.Study, target: optuna.Study) -> None:
    """Copy the parent populations that a genetic sampler (NSGA-II) caches in its study's
    attributes (as trial ids) from ``source`` to ``target`` where it has none, ids translated
    through the trial numbers: the scratch study of a batch sees, and leaves, what the stored
    study would have."""
    prefix_of = getattr(target.sampler, "_get_parent_cache_key_prefix", None)
    if prefix_of is None:
        return
    prefix = prefix_of()
    number_of = {t._trial_id: t.number for t in source.get_trials(deepcopy=False)}
    id_of = {t.number: t._trial_id for t in target.get_trials(deepcopy=False)}
    present = target._storage.get_study_system_attrs(target._study_id)
    for key, ids in source._storage.get_study_system_attrs(source._study_id).items():
        if key.startswith(prefix) and key not in present:
            translated = [id_of[number_of[i]] for i in ids]
            target._storage.set_study_system_attr(target._study_id, key, translated)


def _asked(trial: FrozenTrial, dists: dict[str, BaseDistribution]) -> bool:
    """Whether a stored trial was asked to the end: it has every parameter and runs (or ran)."""
    return trial.state != TrialState.WAITING and set(trial.params) >= set(dists)


def _complete(study: optuna.Study, trial: FrozenTrial, asked: FrozenTrial) -> None:
    """Give a stored trial what the scratch study asked for it and it lacks (parameters, the
    sampler's attributes), and make it run."""
    storage, trial_id = study._storage, trial._trial_id
    for name, value in asked.params.items():
        if name not in trial.params:
            dist = asked.distributions[name]
            storage.set_trial_param(trial_id, name, dist.to_internal_repr(value), dist)
    for key, value in asked.system_attrs.items():
        if key not in trial.system_attrs:
            storage.set_trial_system_attr(trial_id, key, value)
    if trial.state == TrialState.WAITING:
        storage.set_trial_state_values(trial_id, TrialState.RUNNING)


def _evaluate(
    spec: TuneSpec,
    study: optuna.Study,
    numbers: list[int],
    objectives: list[Objective],
    executor: Executor,
) -> None:
    """Run every seed of the trials ``numbers`` and tell them, in trial order."""
    trials = {t.number: t for t in study.get_trials(deepcopy=False) if t.number in numbers}
    jobs = [
        (number, spec.config_for(trials[number].params, seed).model_dump(mode="json"))
        for number in numbers
        for seed in spec.seeds
    ]
    results: dict[int, list[dict[str, Any]]] = {n: [] for n in numbers}
    collected: list[tuple[int, int, dict[str, Any]]] = []
    for index, result in executor.run([config for _, config in jobs]):
        collected.append((index, jobs[index][0], result))
    for _, number, result in sorted(collected, key=lambda item: item[0]):
        results[number].append(result)
    objectives = _kept(study, objectives, results.get(0))
    for number in numbers:
        runs = results[number]
        values = [float(np.mean([o.value(r) for r in runs])) for o in objectives]
        attrs = _trial_attrs(runs, spec.seeds, objectives, objective_names(spec))
        trial_id = trials[number]._trial_id
        for key, value in attrs.items():
            study._storage.set_trial_user_attr(trial_id, key, value)
        if all(math.isfinite(v) for v in values):
            study.tell(number, values)
        else:
            study.tell(number, state=TrialState.FAIL)


BASE_RUNS = "base_runs"
"""The study attribute holding trial 0's runs (status, summary, totals) for ``keep``."""


def _kept(
    study: optuna.Study, objectives: list[Objective], base_runs: list[dict[str, Any]] | None
) -> list[Objective]:
    """The objectives keeping their ``keep`` keys at the base's level: from ``base_runs``
    (trial 0's, flown in this batch: stored in the study for the later batches and a
    resume), else from the stored ones."""
    if not any(isinstance(o, Weighted) and o.keep for o in objectives):
        return objectives
    if base_runs is not None:
        kept = [{k: run.get(k, {}) for k in ("status", "summary", "totals")} for run in base_runs]
        study.set_user_attr(BASE_RUNS, kept)
    return with_reference(objectives, study.user_attrs.get(BASE_RUNS, []))


def _trial_attrs(
    runs: list[dict[str, Any]], seeds: list[int], objectives: list[Objective], names: list[str]
) -> dict[str, Any]:
    """What trials.csv shows beside the fitness (wall time, where, the fitness terms), and
    ``by_seed``: the rows of trials_by_seed.csv (:func:`seed_record`) of the ``runs`` on
    ``seeds``."""
    attrs: dict[str, Any] = {
        "wall_seconds": float(sum(r["wall_seconds"] for r in runs)),
        "where": " ".join(sorted({r["where"] for r in runs})),
        "seed_values": [[o.value(r) for o in objectives] for r in runs],
        "by_seed": [
            seed_record(seed, r, objectives, names) for seed, r in zip(seeds, runs, strict=True)
        ],
    }
    vasarhelyi = next((o for o in objectives if isinstance(o, Vasarhelyi2018)), None)
    done = [r for r in runs if r["status"] == "done"]
    if vasarhelyi is not None and done:
        terms = [vasarhelyi.terms(r) for r in done]
        for key in terms[0]:
            if key != "F":
                attrs[key] = float(np.mean([t[key] for t in terms]))
        for key in done[0]["phi"]:
            attrs[key] = float(np.mean([r["phi"][key] for r in done]))
    return attrs


def seed_record(
    seed: int, result: dict[str, Any], objectives: list[Objective], names: list[str]
) -> dict[str, Any]:
    """The run of a trial on ``seed`` as trials_by_seed.csv shows it: the seed, each
    objective's value, the fitness terms and order parameters (vasarhelyi2018), the run's
    summary and totals (as results.csv of a sweep), its wall time and where it ran."""
    record: dict[str, Any] = {"seed": seed}
    record.update({name: o.value(result) for name, o in zip(names, objectives, strict=True)})
    vasarhelyi = next((o for o in objectives if isinstance(o, Vasarhelyi2018)), None)
    if vasarhelyi is not None and result["status"] == "done":
        record.update({k: v for k, v in vasarhelyi.terms(result).items() if k != "F"})
        record.update(result["phi"])
    record.update(run_summary(result))
    record.update(wall_seconds=result["wall_seconds"], where=result["where"])
    return record


def _finished(study: optuna.Study) -> list[FrozenTrial]:
    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL))


def _best_value(study: optuna.Study, finished: list[FrozenTrial]) -> float | None:
    complete = [t for t in finished if t.state == TrialState.COMPLETE]
    if not complete:
        return None
    return max(t.values[0] for t in complete)


def objective_names(spec: TuneSpec) -> list[str]:
    """Column names of the objective values: ``fitness`` for one, else the objectives' names."""
    objectives = spec.objectives()
    return ["fitness"] if len(objectives) == 1 else [o.name for o in objectives]


def trial_rows(spec: TuneSpec, study: optuna.Study) -> tuple[list[str], list[dict[str, Any]]]:
    """The header and rows of trials.csv (finished trials, by number)."""
    names = objective_names(spec)
    extra: list[str] = []
    for trial in study.get_trials(deepcopy=False):
        extra += [
            k
            for k in trial.user_attrs
            if k not in ("wall_seconds", "where", *PER_SEED) and k not in extra
        ]
    header = ["trial", "state", *names, *spec.params, *extra, "wall_seconds", "where"]
    rows = []
    for trial in study.get_trials(deepcopy=False):
        if not trial.state.is_finished():
            continue
        row: dict[str, Any] = {"trial": trial.number, "state": trial.state.name.lower()}
        values = trial.values or [math.nan] * len(names)
        row.update(zip(names, values, strict=True))
        row.update(trial.params)
        row.update({k: v for k, v in trial.user_attrs.items() if k not in PER_SEED})
        rows.append(row)
    return header, rows


PER_SEED = ("seed_values", "by_seed")
"""Trial attributes of each seed's run, not columns of trials.csv."""


def seed_rows(spec: TuneSpec, study: optuna.Study) -> tuple[list[str], list[dict[str, Any]]]:
    """The header and rows of trials_by_seed.csv: a row per finished trial and seed (in the
    spec's order of the seeds), its parameters and :func:`seed_record`."""
    rows = []
    for trial in study.get_trials(deepcopy=False):
        if trial.state.is_finished():
            base = {"trial": trial.number, "state": trial.state.name.lower(), **trial.params}
            rows += [{**base, **record} for record in trial.user_attrs.get("by_seed", [])]
    header = ["trial", "seed", "state", *objective_names(spec), *spec.params]
    for row in rows:
        header += [k for k in row if k not in header]
    return header, rows


def best_trials(spec: TuneSpec, study: optuna.Study) -> list[FrozenTrial]:
    """The best trial (one objective) or the Pareto front (several), best first objective
    first."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not complete:
        return []
    if len(spec.objectives()) == 1:
        return [max(complete, key=lambda t: (t.values[0], -t.number))]
    return sorted(study.best_trials, key=lambda t: (-t.values[0], t.number))


def best_preset(spec: TuneSpec, trial: FrozenTrial) -> dict[str, Any]:
    """A preset of the base with the overrides and ``trial``'s values (nested tables)."""
    data = apply_overrides(read_preset(spec.base), {**spec.overrides, **trial.params})
    title = data.get("title") or spec.base
    data["title"] = f"{title} (tuned: trial {trial.number})"
    return data


def write_outputs(spec: TuneSpec, study: optuna.Study, out: Path) -> None:
    """trials.csv, trials_by_seed.csv, best.toml and study.json of the study as it stands."""
    header, rows = trial_rows(spec, study)
    write_csv(out / "trials.csv", header, rows)
    write_csv(out / "trials_by_seed.csv", *seed_rows(spec, study))
    best = best_trials(spec, study)
    if best:
        text = toml_out.dumps(best_preset(spec, best[0]))
        (out / "best.toml").write_text(
            f"# swarmlab tune: trial {best[0].number} of {out.name}\n{text}", encoding="utf-8"
        )
    summary = study_summary(spec, study)
    (out / "study.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")


def _trial_json(trial: FrozenTrial, names: list[str]) -> dict[str, Any]:
    return {
        "trial": trial.number,
        "values": dict(zip(names, trial.values, strict=True)),
        "params": trial.params,
    }


def study_summary(spec: TuneSpec, study: optuna.Study) -> dict[str, Any]:
    """The content of study.json: spec, sampler seed, version, progress, base, best trial(s)."""
    names = objective_names(spec)
    finished = _finished(study)
    base = next((t for t in finished if t.number == 0 and t.state == TrialState.COMPLETE), None)
    best = best_trials(spec, study)
    return {
        "spec": spec.model_dump(mode="json"),
        "sampler": spec.sampler,
        "sampler_seed": spec.sampler_seed,
        "batch": spec.batch,
        "version": sim.__version__,
        "trials_done": len(finished),
        "trials_total": spec.trials,
        "objectives": names,
        "base": _trial_json(base, names) if base else None,
        "best": _trial_json(best[0], names) if best else None,
        "pareto": [_trial_json(t, names) for t in best] if len(names) > 1 else [],
    }
