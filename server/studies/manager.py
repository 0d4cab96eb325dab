"""Tuning studies started over REST: a queue, one study at a time, each in its own folder.

Every study has an id and a folder ``root/ID`` holding ``spec.json``, ``state.json`` (state,
error, creation time) and the outputs of :func:`server.studies.tune.run_tune` (``study.db``,
``trials.csv``, ``best.toml``, ``study.json``). States: queued, running, done, failed,
cancelled, and interrupted (a study that was queued or running when the server stopped). One
thread runs the queued studies in turn, each on a fresh executor (worker processes); a study
that is deleted while it runs stops after its current batch.
"""

from __future__ import annotations

import json
import logging
import shutil
import threading
import time
import uuid
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import optuna
from optuna.trial import TrialState

from server.studies.executors import Executor
from server.studies.spec import TuneSpec
from server.studies.tune import (
    STUDY_NAME,
    Progress,
    best_preset,
    best_trials,
    objective_names,
    open_storage,
    run_tune,
)

log = logging.getLogger(__name__)

State = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
FINAL: tuple[State, ...] = ("done", "failed", "cancelled", "interrupted")


class StudyQueueFull(RuntimeError):
    """Too many studies wait already."""


@dataclass
class Entry:
    """What the manager knows of one study."""

    id: str
    spec: TuneSpec
    folder: Path
    state: State = "queued"
    created: float = field(default_factory=time.time)
    error: str | None = None
    done: int = 0
    best: float | None = None
    stop: threading.Event = field(default_factory=threading.Event)
    deleted: bool = False
    study: optuna.Study | None = None

    def save_state(self) -> None:
        """Write state.json (the state that survives a restart)."""
        data = {"state": self.state, "error": self.error, "created": self.created}
        (self.folder / "state.json").write_text(json.dumps(data), encoding="utf-8")


class StudyManager:
    """Queue and run tuning studies; read their progress and trials while they run."""

    def __init__(
        self, root: Path, executor_factory: Callable[[], Executor], *, max_queued: int = 2
    ) -> None:
        self.root = root
        self._executor_factory = executor_factory
        self._max_queued = max_queued
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._entries: dict[str, Entry] = {}
        self._queue: deque[str] = deque()
        self._closed = False
        self._thread: threading.Thread | None = None
        self._load()

    def _load(self) -> None:
        """The studies of earlier server runs; a queued or running one is now interrupted."""
        if not self.root.is_dir():
            return
        for folder in sorted(self.root.iterdir()):
            try:
                spec = TuneSpec.model_validate_json((folder / "spec.json").read_text("utf-8"))
                state = json.loads((folder / "state.json").read_text("utf-8"))
            except (OSError, ValueError):
                continue
            entry = Entry(folder.name, spec, folder, state["state"], state["created"])
            entry.error = state.get("error")
            if entry.state not in FINAL:
                entry.state = "interrupted"
                entry.save_state()
            self._entries[entry.id] = entry

    def submit(self, spec: TuneSpec) -> str:
        """Queue a study; its id. :class:`StudyQueueFull` past ``max_queued`` waiting."""
        with self._lock:
            if len(self._queue) >= self._max_queued:
                raise StudyQueueFull(f"{len(self._queue)} studies wait already; try later")
            study_id = uuid.uuid4().hex[:12]
            folder = self.root / study_id
            folder.mkdir(parents=True)
            (folder / "spec.json").write_text(spec.model_dump_json(), encoding="utf-8")
            entry = Entry(study_id, spec, folder)
            entry.save_state()
            self._entries[study_id] = entry
            self._queue.append(study_id)
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="studies", daemon=True)
                self._thread.start()
            self._wake.notify()
        return study_id

    def _loop(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                entry = self._entries[self._queue.popleft()]
                entry.state = "running"
                entry.save_state()
            self._run(entry)

    def _run(self, entry: Entry) -> None:
        def progress(state: Progress) -> None:
            entry.done, entry.best = state.done, state.best

        executor = self._executor_factory()
        try:
            run_tune(entry.spec, entry.folder, executor, progress=progress, stop=entry.stop)
        except Exception as err:  # a study's failure must not stop the queue
            log.exception("study failed", extra={"study": entry.id})
            with self._lock:
                entry.state, entry.error = "failed", f"{type(err).__name__}: {err}"
        else:
            with self._lock:
                entry.state = "cancelled" if entry.stop.is_set() else "done"
        finally:
            executor.close()
        with self._lock:
            if entry.deleted:  # deleted while it ran: remove it now that it stopped
                self._entries.pop(entry.id, None)
                shutil.rmtree(entry.folder, ignore_errors=True)
            else:
                entry.save_state()

    def list(self) -> list[dict[str, Any]]:
        """Every study, newest first, as summaries."""
        with self._lock:
            entries = [e for e in self._entries.values() if not e.deleted]
            entries.sort(key=lambda e: e.created, reverse=True)
        return [self.summary(e) for e in entries]

    def entry(self, study_id: str) -> Entry | None:
        """The study of that id, or None."""
        with self._lock:
            entry = self._entries.get(study_id)
            return None if entry is None or entry.deleted else entry

    def summary(self, entry: Entry) -> dict[str, Any]:
        """id, title, state, sampler, progress and best value of a study."""
        done, best = entry.done, entry.best
        if entry.state != "running":
            done, best = self._stored_progress(entry)
        return {
            "id": entry.id,
            "title": entry.spec.title or entry.spec.base,
            "state": entry.state,
            "sampler": entry.spec.sampler,
            "objectives": objective_names(entry.spec),
            "trials_done": done,
            "trials_total": entry.spec.trials,
            "best_value": best,
            "created": entry.created,
            "error": entry.error,
        }

    def _stored_progress(self, entry: Entry) -> tuple[int, float | None]:
        summary = entry.folder / "study.json"
        if not summary.exists():
            return 0, None
        data = json.loads(summary.read_text("utf-8"))
        best = data["best"]["values"][data["objectives"][0]] if data["best"] else None
        return data["trials_done"], best

    def detail(self, entry: Entry) -> dict[str, Any]:
        """The summary plus the spec, every finished trial, the best trial(s) and its preset
        (best.toml's tables), the Pareto front (several objectives) and the parameters'
        importance (Optuna's PED-ANOVA)."""
        out = self.summary(entry)
        out["spec"] = entry.spec.model_dump(mode="json")
        out.update(trials=[], best=None, pareto=[], importance={}, best_preset=None)
        study = self._study(entry)
        if study is None:
            return out
        names = objective_names(entry.spec)
        trials = study.get_trials(deepcopy=False)
        out["trials"] = [_trial(t, names) for t in trials if t.state.is_finished()]
        best = best_trials(entry.spec, study)
        out["best"] = _trial(best[0], names) if best else None
        out["best_preset"] = best_preset(entry.spec, best[0]) if best else None
        out["pareto"] = [_trial(t, names) for t in best] if len(names) > 1 else []
        out["importance"] = importance(study)
        return out

    def _study(self, entry: Entry) -> optuna.Study | None:
        """The study's storage, read once its first outputs exist (the storage is made then:
        opening it while the study creates it would race the schema's creation)."""
        if entry.study is None and (entry.folder / "study.json").exists():
            entry.study = optuna.load_study(
                study_name=STUDY_NAME, storage=open_storage(entry.folder)
            )
        return entry.study

    def delete(self, study_id: str) -> bool:
        """Remove a study (a running one once its current batch ends); False if none."""
        with self._lock:
            entry = self._entries.get(study_id)
            if entry is None or entry.deleted:
                return False
            entry.stop.set()
            entry.deleted = True
            if study_id in self._queue:
                self._queue.remove(study_id)
            if entry.state != "running":
                self._entries.pop(study_id)
                shutil.rmtree(entry.folder, ignore_errors=True)
            return True

    def close(self) -> None:
        """Stop the running study after its batch and the queue; wait for the thread."""
        with self._lock:
            self._closed = True
            for entry in self._entries.values():
                entry.stop.set()
            self._wake.notify_all()
            thread = self._thread
        if thread is not None:
            thread.join()


def _trial(trial: optuna.trial.FrozenTrial, names: list[str]) -> dict[str, Any]:
    values = trial.values if trial.state == TrialState.COMPLETE else None
    return {
        "trial": trial.number,
        "state": trial.state.name.lower(),
        "values": dict(zip(names, values, strict=True)) if values else None,
        "params": trial.params,
        "wall_seconds": trial.user_attrs.get("wall_seconds"),
        "where": trial.user_attrs.get("where"),
    }


def importance(study: optuna.Study) -> dict[str, float]:
    """Each parameter's importance for the first objective (Optuna's PED-ANOVA: how much
    its distribution among the best trials differs from all trials; fANOVA would need
    scikit-learn); empty until two trials with different values have finished."""
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if len(complete) < 2 or len({t.values[0] for t in complete}) < 2:
        return {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PED-ANOVA's reminder that it ranks low targets
        values = optuna.importance.get_param_importances(
            study,
            evaluator=optuna.importance.PedAnovaImportanceEvaluator(),
            target=lambda t: -t.values[0],  # the best trials have the lowest target
        )
    return {name: float(value) for name, value in values.items()}
