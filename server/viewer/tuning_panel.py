"""The presenter's "Tune the swarm" folder: a short tuning of the live scenario, started from the
viewer, whose best configuration replaces the live swarm when it ends.

The presenter picks a goal in plain words (:data:`GOALS`: "Faster without collisions", "Tighter
and orderly", "Safer around obstacles") and a length (:data:`LENGTHS`), and presses Start. The
goal is a weighted objective over the run summaries (``server.studies.objective``) with two to
four parameters of the live algorithm (Vasarhelyi or Olfati-Saber), their ranges taken around
the live values (:func:`param_ranges`). The study is an ordinary tuning (``TuneSpec``, run by a
:class:`~server.studies.manager.StudyManager` on worker processes, in the background): its base
is the live configuration as it is now, written as a preset (:func:`write_base`), flown for a
short while (``Length.flight``) on the live seed; trial 0 is the current swarm. Every goal
keeps the order and the union at the current swarm's level (:data:`KEEP`). Before Start, a line
under the length says how long the tuning will take at the speed this machine computes the
live swarm now (:func:`plan_tuning`); while it runs, a line tells how far it is (trials flown,
the time left at its own pace, the best score so far against the current swarm's), and a
failure is said in words there and in a notification (:func:`failure_text`). When it ends,
the best trial, if it beat the current swarm, restarts the live session from t = 0 with its
parameters (and the live duration, not the short one), and a message says what changed in the
fields' titles ("Reference speed 4 → 5.6 m/s").

Under ``swarmlab serve`` the panel shares the API's study manager (:meth:`TuningPanel.share`),
so the tuning is also on the dashboard's Studies page; without it, it runs on a manager of its
own, in a folder beside the run store (or a temporary one). One tuning at a time: Start while
one runs (here or from the dashboard) is refused with a message; Stop ends it after the flights
in progress and leaves the live swarm as it is.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import statistics
import tempfile
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import viser

from server.live import LiveSession
from server.studies import toml_out
from server.studies.spec import ParamRange, TuneSpec, parse_spec
from server.viewer.controls import config_value, field_bounds, option_word, plain_message
from server.viewer.controls import pretty_unit as _pretty_unit
from sim._params import gui_range_of, title_of, toggle_of, unit_of
from sim.config import Config, ConfigError, read_preset, validate_config

if TYPE_CHECKING:
    from server.studies.manager import Entry, StudyManager

log = logging.getLogger(__name__)

FOLDER = "Tune the swarm"
BASES = "viewer-scenarios"
"""The folder, inside the studies' folder, of the live configurations the tunings start from."""

POLL = 0.5
"""How often the panel reads a running tuning's progress [s of wall time]."""

STARTUP = 8.0
"""Wall time a tuning spends before its first flight (worker processes, storage) [s]."""

OVERHEAD = 1.25
"""A flight's wall time over its simulation's (recording, order parameters, the sampler)."""

DEFAULT_RTF = 0.1
"""Computing time per simulated second assumed before the live swarm has measured its own."""

ESTIMATE_EVERY = 2.0
"""How often the panel refreshes, while no tuning runs, how long one would take [s]."""


class Notify(Protocol):
    """``Viewer.notify``: a message to one browser (None: every browser)."""

    def __call__(
        self,
        client: viser.ClientHandle | None,
        message: str,
        *,
        title: str = ...,
        colour: str = ...,
    ) -> None: ...


# --------------------------------------------------------------------------------------------
# Goals


@dataclass(frozen=True)
class Knob:
    """A tuned parameter: dotted ``key``, its range from ``low`` to ``high`` times the live
    value (on a log scale with ``log``), kept below the live value of ``cap`` if set; an
    ``obstacles`` knob is turned only when the world has obstacles."""

    key: str
    low: float
    high: float
    log: bool = True
    cap: str | None = None
    obstacles: bool = False


KEEP: Mapping[str, Any] = {"order.mean": {"weight": 50.0, "margin": 0.03}, "union.min": 50.0}
"""What every goal keeps at the current swarm's level (the objective's ``keep``): each 0.01
that the mean order falls more than 0.03 below the current swarm's, or the smallest union
below it, costs 0.5 (in "Faster without collisions", as much as 0.5 m/s of speed): a flock
does not turn into a crowd, nor split, for a goal."""

KEEP_WORDS = (
    "minus 0.5 for every hundredth that the order falls more than 0.03 below the current "
    "swarm's, or the union (the swarm in one piece) below it"
)


@dataclass(frozen=True)
class Aim:
    """What a goal is after, as one summary ``key`` that should get ``better`` ("higher" or
    "lower"), named ``words`` with its ``unit``."""

    key: str
    better: str
    words: str
    unit: str = ""

    def improved(self, before: float, after: float) -> bool:
        """Whether ``after`` is better than ``before``."""
        return after > before if self.better == "higher" else after < before


@dataclass(frozen=True)
class Goal:
    """A plain-language goal: a weighted objective and the knobs it turns.

    ``weights`` maps summary keys (``series.stat``, ``totals.name``) to weights; the collision
    totals count steps, so their weights are per simulated second and scaled by ``sim.dt``.
    ``keep`` (:data:`KEEP`) holds those keys at the current swarm's level; ``aim`` is what
    the goal is after, in one number. ``knobs`` are the knobs of every algorithm, then
    ``by_algorithm``'s of the live one.
    """

    title: str
    description: str
    score: str
    weights: Mapping[str, float]
    aim: Aim
    knobs: tuple[Knob, ...] = ()
    by_algorithm: Mapping[str, tuple[Knob, ...]] | None = None
    needs_obstacles: bool = False
    keep: Mapping[str, Any] = field(default_factory=lambda: dict(KEEP))

    def knobs_for(self, algorithm: str) -> tuple[Knob, ...]:
        """The knobs this goal turns for ``algorithm``."""
        return self.knobs + tuple((self.by_algorithm or {}).get(algorithm, ()))

    def objective(self, config: Config) -> dict[str, Any]:
        """The weighted objective of ``config`` (collision steps weighted per second),
        keeping order and union at the current swarm's level."""
        dt = config.sim.dt
        weights = {
            key: weight * dt if key.endswith("_collision_steps") else weight
            for key, weight in self.weights.items()
        }
        return {"name": "viewer goal", "weights": weights, "keep": dict(self.keep)}


THIRD = 1 / 3

GOALS: tuple[Goal, ...] = (
    Goal(
        "Faster without collisions",
        "Fly faster, with no drone touching another or an obstacle and the swarm in one piece.",
        "mean speed in m/s, plus 2 when the swarm stays in one piece, minus 1 for every "
        f"second two drones touch (or a drone touches an obstacle), {KEEP_WORDS}",
        {
            "speed_mean.mean": 1.0,
            "union.min": 2.0,
            "totals.agent_collision_steps": -1.0,
            "totals.obstacle_collision_steps": -1.0,
        },
        Aim("speed_mean.mean", "higher", "mean speed", "m/s"),
        knobs=(Knob("swarm.v_ref", 0.8, 1.8, log=False, cap="swarm.max_v"),),
        by_algorithm={
            "vasarhelyi": (
                Knob("vasarhelyi.p_rep", THIRD, 3.0),
                Knob("vasarhelyi.c_fric", THIRD, 3.0),
                Knob("vasarhelyi.v_shill", 0.5, 2.0, obstacles=True),
            ),
            "olfati_saber": (
                Knob("olfati_saber.c_vm", THIRD, 3.0),
                Knob("olfati_saber.a", 0.5, 2.0),
                Knob("olfati_saber.c_pm_obs", THIRD, 3.0, obstacles=True),
            ),
        },
    ),
    Goal(
        "Tighter and orderly",
        "Fly closer together, all in the same direction, without touching.",
        "10 times the order (1: every drone flies the same way), minus 0.2 per metre between "
        f"nearest neighbours, minus 1 for every second two drones touch, {KEEP_WORDS}",
        {
            "order.mean": 10.0,
            "dist_nn_mean.mean": -0.2,
            "totals.agent_collision_steps": -1.0,
        },
        Aim("dist_nn_mean.mean", "lower", "distance to the nearest neighbour", "m"),
        knobs=(Knob("swarm.d_ref", 0.5, 1.2, log=False),),
        by_algorithm={
            "vasarhelyi": (
                Knob("vasarhelyi.p_rep", THIRD, 3.0),
                Knob("vasarhelyi.c_fric", THIRD, 3.0),
                Knob("vasarhelyi.v_fric", 0.5, 2.0),
            ),
            "olfati_saber": (
                Knob("olfati_saber.c_vm", THIRD, 3.0),
                Knob("olfati_saber.a", 0.5, 2.0),
                Knob("olfati_saber.b", 0.5, 2.0),
            ),
        },
    ),
    Goal(
        "Safer around obstacles",
        "Keep well clear of the obstacles while still moving on.",
        "0.5 per metre of the closest approach to an obstacle, plus 0.5 per m/s of mean "
        "speed, minus 5 for every second a drone touches an obstacle, minus 5 per m/s that "
        f"the mean speed falls more than 0.2 m/s below the current swarm's, {KEEP_WORDS}",
        {
            "dist_obs_min.min": 0.5,
            "speed_mean.mean": 0.5,
            "totals.obstacle_collision_steps": -5.0,
        },
        Aim("dist_obs_min.min", "higher", "closest approach to an obstacle", "m"),
        by_algorithm={  # the margin, and the push away, never below the live ones
            "vasarhelyi": (
                Knob("vasarhelyi.r0_shill", 1.0, 3.0),
                Knob("vasarhelyi.v_shill", 1.0, 2.0),
                Knob("vasarhelyi.p_shill", 0.5, 2.0),
                Knob("vasarhelyi.a_shill", 0.5, 2.0),
            ),
            "olfati_saber": (
                Knob("olfati_saber.r0", 1.0, 2.0),
                Knob("olfati_saber.c_pm_obs", 1.0, 3.0),
                Knob("olfati_saber.lambda_", 0.5, 2.0),
            ),
        },
        needs_obstacles=True,
        keep={**KEEP, "speed_mean.mean": {"weight": 5.0, "margin": 0.2}},  # no halt in a clearing
    ),
)
"""The goals of the dropdown, in order."""


@dataclass(frozen=True)
class Length:
    """How long a tuning should take: about ``seconds`` of wall time, of flights of
    ``flight`` simulated seconds, between ``min_trials`` and ``max_trials`` trials."""

    seconds: float
    flight: float
    min_trials: int
    max_trials: int


LENGTHS: dict[str, Length] = {
    "About 1 minute": Length(60.0, 20.0, 6, 40),
    "About 3 minutes": Length(180.0, 30.0, 12, 120),
}
"""The length dropdown's choices."""


def plan_trials(length: Length, flight: float, rtf: float, workers: int) -> int:
    """How many trials fit in ``length``: flights of ``flight`` simulated seconds computed at
    ``rtf`` wall seconds per simulated second (the live swarm's, :data:`DEFAULT_RTF` while it
    has none) on ``workers`` processes, after :data:`STARTUP`."""
    return plan_tuning(length, flight, rtf, workers).trials


@dataclass(frozen=True)
class Plan:
    """A tuning's size and how long it will take: ``trials`` flights of ``flight`` simulated
    seconds, about ``seconds`` of wall time; ``measured``: from this machine's measured
    speed (False: :data:`DEFAULT_RTF`, a guess)."""

    trials: int
    flight: float
    seconds: float
    measured: bool
    per_trial: float = 0.0
    """Wall time of one flight on one worker [s]."""


def plan_tuning(length: Length, flight: float, rtf: float, workers: int) -> Plan:
    """The trials of ``flight`` simulated seconds that fit in ``length`` when a flight's
    simulation takes ``rtf`` wall seconds per simulated second (measured; NaN: not yet) on
    each of ``workers`` processes, and the wall time they take: :data:`STARTUP`, then one
    batch of ``workers`` flights after another, each :data:`OVERHEAD` times its simulation."""
    measured = math.isfinite(rtf) and rtf > 0
    per_trial = max((rtf if measured else DEFAULT_RTF) * flight * OVERHEAD, 1e-3)
    workers = max(1, workers)
    fits = (length.seconds - STARTUP) * workers / per_trial
    trials = int(min(max(fits, length.min_trials), length.max_trials))
    seconds = STARTUP + math.ceil(trials / workers) * per_trial
    return Plan(trials, flight, seconds, measured, per_trial)


class SpeedMeter:
    """This machine's computing time per simulated second [s/s], from the live swarm's
    measurements (``read``, one batch of steps each, noisy: a factor 4 between batches on a
    loaded machine): the median of the last ``window`` samples, times what the last tuning
    measured of its own flights against its plan (:meth:`learn`)."""

    def __init__(self, read: Callable[[], float], window: int = 15) -> None:
        self._read = read
        self._samples: deque[float] = deque(maxlen=window)
        self.factor = 1.0

    def sample(self) -> None:
        """Take one measurement of the live swarm (none while it has none)."""
        value = self._read()
        if math.isfinite(value) and value > 0:
            self._samples.append(value)

    def rtf(self) -> float:
        """The speed as measured now (NaN: never measured)."""
        self.sample()
        if not self._samples:
            return math.nan
        return statistics.median(self._samples) * self.factor

    def learn(self, plan: Plan, elapsed: float, done: int, workers: int) -> None:
        """Correct the speed by a tuning of ``plan`` that flew ``done`` trials in
        ``elapsed`` wall seconds on ``workers`` processes (its flights against the plan's)."""
        if done < 2 or not plan.measured or plan.per_trial <= 0:
            return
        flown = (elapsed - STARTUP) * max(1, workers) / done
        if flown > 0:
            self.factor *= min(max(flown / plan.per_trial, 0.25), 4.0)


def time_left(
    plan: Plan, elapsed: float, done: int, first: tuple[float, int] | None = None
) -> float:
    """Wall seconds a tuning of ``plan`` still needs, ``elapsed`` s after it started with
    ``done`` trials finished: what the plan has left before the first trial lands, then the
    tuning's own pace: since ``first`` (elapsed seconds, trials done when trials were first
    seen done: the start-up left out) once more have landed, else since the start."""
    if done <= 0:
        return max(0.0, plan.seconds - elapsed)
    if first is not None and done > first[1]:
        pace = (elapsed - first[0]) / (done - first[1])
    else:
        pace = elapsed / done
    return pace * max(0, plan.trials - done)


def duration_words(seconds: float) -> str:
    """``seconds`` of wall time in words: "about 45 s", "about 1 min 10 s", "about 12 min"."""
    fives = 5 * round(seconds / 5)
    if fives < 60:
        return f"about {max(5, fives)} s"
    tens = 10 * round(seconds / 10)
    if tens < 600:
        minutes, rest = divmod(tens, 60)
        return f"about {minutes} min" + (f" {rest} s" if rest else "")
    return f"about {round(seconds / 60)} min"


def _model_of(key: str) -> tuple[type[Any], str]:
    section, name = key.split(".", 1)
    return Config.model_fields[section].annotation, name  # type: ignore[return-value]


def title_unit(key: str) -> tuple[str, str]:
    """The title and unit of dotted ``key`` ("Reference speed", "m/s")."""
    model, name = _model_of(key)
    return title_of(model, name), _pretty_unit(unit_of(model, name))


def knob_range(config: Config, knob: Knob) -> ParamRange | None:
    """The range of ``knob`` around its value in ``config``, inside the field's bounds (and
    its viewer range), holding the value; None when the value is unset or 0 (nothing to
    scale) or the range is empty."""
    value = config_value(config, knob.key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        return None
    model, name = _model_of(knob.key)
    low, high, low_open, high_open = field_bounds(model.model_fields[name])
    declared = gui_range_of(model, name)
    if declared is not None:
        low, high = max(low, declared[0]), min(high, declared[1])
    lo, hi = value * knob.low, value * knob.high
    if knob.cap is not None:
        cap = config_value(config, knob.cap)
        if isinstance(cap, int | float) and cap > 0:
            hi = min(hi, cap)
    lo = max(lo, low * (1 + 1e-6) if low_open else low, 1e-9 if knob.log else -math.inf)
    hi = min(hi, high * (1 - 1e-6) if high_open else high)
    lo, hi = _rounded(min(lo, value), "down"), _rounded(max(hi, value), "up")
    lo, hi = min(lo, value), max(hi, value)
    if not lo < hi:
        return None
    return ParamRange(low=lo, high=hi, log=knob.log)


def _rounded(x: float, way: str) -> float:
    """``x`` to three significant digits, rounded ``way`` ("down" or "up")."""
    if x == 0 or not math.isfinite(x):
        return x
    digits = 2 - math.floor(math.log10(abs(x)))
    scaled = (math.floor if way == "down" else math.ceil)(round(x * 10**digits, 6))
    return round(scaled / 10**digits, max(digits, 0))


def param_ranges(goal: Goal, config: Config) -> dict[str, ParamRange]:
    """The tuned keys of ``goal`` for ``config``'s algorithm with their ranges."""
    out = {}
    for knob in goal.knobs_for(config.swarm.algorithm):
        if knob.obstacles and not has_obstacles(config):
            continue
        rng = knob_range(config, knob)
        if rng is not None:
            out[knob.key] = rng
    return out


def has_obstacles(config: Config) -> bool:
    """Whether ``config``'s world has anything to be safe around."""
    m = config.map
    return bool(m.enabled or m.spheres_enabled or m.arena_enabled)


def has_measured_obstacles(config: Config) -> bool:
    """Whether ``config``'s world has obstacles whose distance the runs measure (trunks or
    spheres; the walls of an arena are not in ``dist_obs_min``)."""
    return bool(config.map.enabled or config.map.spheres_enabled)


class Refused(ValueError):
    """A tuning that cannot start; the message is plain words for the presenter."""


# --------------------------------------------------------------------------------------------
# The base: the live configuration as a preset


def base_data(config: Config) -> dict[str, Any]:
    """``config`` as a preset's tables: its JSON form without the unset values that are
    unset by default (TOML has no 'none'). :class:`Refused` names a setting switched off
    whose default is on (a preset cannot say 'off' for it)."""
    data = config.model_dump(mode="json")
    defaults = Config().model_dump(mode="json")

    def strip(node: dict[str, Any], default: Any, path: tuple[str, ...]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in node.items():
            sub = default.get(key) if isinstance(default, dict) else None
            if isinstance(value, dict):
                out[key] = strip(value, sub, (*path, key))
            elif value is not None:
                out[key] = value
            elif sub is not None:
                raise Refused(_switched_off(path, key))
        return out

    return strip(data, defaults, ())


def _switched_off(path: tuple[str, ...], name: str) -> str:
    model: Any = Config
    for part in path:
        model = model.model_fields[part].annotation
    title = title_of(model, name)
    return (
        f"{title} is switched off in this swarm; a tuning needs a value: tick "
        f"“{toggle_of(model, name)}” in the Swarm tab first."
    )


def write_base(config: Config, folder: Path) -> Path:
    """Write ``config`` as a preset file in ``folder``; its path. :class:`Refused` when the
    file would not give ``config`` back."""
    folder.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = folder / f"{stamp}-{uuid.uuid4().hex[:6]}.toml"
    path.write_text(
        "# The live swarm when a tuning started from the viewer\n"
        + toml_out.dumps(base_data(config)),
        encoding="utf-8",
    )
    if validate_config(read_preset(path)) != config:
        path.unlink(missing_ok=True)
        raise Refused("This swarm's settings cannot be written down for a tuning.")
    return path


def goal_spec(
    goal: Goal, config: Config, folder: Path, trials: int, flight: float, batch: int
) -> TuneSpec:
    """The panel's study of ``goal`` on ``config``, its base written in ``folder``:
    :class:`Refused` when the goal does not fit the swarm (nothing to tune, no obstacles to
    keep clear of) or the swarm cannot be written down (no base is left behind then)."""
    if goal.needs_obstacles and not has_measured_obstacles(config):
        where = "between walls" if config.map.arena_enabled else "in open sky"
        raise Refused(
            f"{goal.title}: this swarm flies {where}, with no trunk or sphere to keep clear "
            "of. Pick another goal, or switch the obstacles on."
        )
    base = write_base(config, folder)
    try:
        return tune_spec(goal, config, base, trials, flight, batch)
    except (ConfigError, Refused):
        base.unlink(missing_ok=True)
        raise


def tune_spec(
    goal: Goal, config: Config, base: Path, trials: int, flight: float, batch: int
) -> TuneSpec:
    """The study of ``goal`` on the live ``config`` written at ``base``: ``trials`` flights
    of ``flight`` s on the live seed, ``batch`` at a time (CMA-ES from the live values)."""
    params = param_ranges(goal, config)
    if not params:
        algorithm = option_word(config.swarm.algorithm)
        raise Refused(f"{goal.title}: nothing to tune for the {algorithm} algorithm.")
    data = {
        "base": str(base),
        "title": f"Viewer: {goal.title} ({config.title or 'live swarm'})"[:200],
        "overrides": {"sim.end_time": min(flight, config.sim.end_time)},
        "seeds": [config.sim.seed],
        "objective": goal.objective(config),
        "params": {k: r.model_dump() for k, r in params.items()},
        "trials": trials,
        "sampler": "cmaes",
        "sampler_seed": 0,
        "batch": batch,
    }
    spec = parse_spec(data, kind="tune")
    assert isinstance(spec, TuneSpec)
    return spec


def changes_text(before: Config, after: Config, keys: list[str]) -> str:
    """What differs between ``before`` and ``after`` on ``keys``, in the fields' titles:
    ``Reference speed 4 → 5.6 m/s · Repulsion gain 0.05 → 0.031 1/s``."""
    parts = []
    for key in keys:
        old, new = config_value(before, key), config_value(after, key)
        title, unit = title_unit(key)
        parts.append(f"{title} {_number(old)} → {_number(new)}{' ' + unit if unit else ''}")
    return " · ".join(parts)


def _number(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


# --------------------------------------------------------------------------------------------
# Failures in words


PACKAGES: Mapping[str, str] = {
    "cmaes": "the CMA-ES sampler",
    "optuna": "tuning",
    "ray": "a Ray cluster",
    "scipy": "the order parameters",
    "numba": "the simulation engine",
}
"""What needs each package a tuning imports (a module's top-level name) [words]."""

_MISSING_MODULE = re.compile(r"No module named '([\w.]+)'")


@dataclass(frozen=True)
class Failure:
    """An exception as the panel reads it: the type's ``kind`` (``"ModuleNotFoundError"``)
    and its ``message``, from the exception or from ``"Kind: message"`` (a study's error)."""

    kind: str
    message: str

    @classmethod
    def of(cls, error: BaseException | str) -> Failure:
        """The failure of an exception, or of its ``"Kind: message"`` text."""
        if isinstance(error, BaseException):
            return cls(type(error).__name__, str(error))
        kind, sep, message = error.partition(": ")
        if sep and kind.isidentifier():
            return cls(kind, message)
        return cls("", error)

    def missing_module(self) -> str | None:
        """The top-level name of the module that could not be imported, or None."""
        match = _MISSING_MODULE.search(self.message)
        if self.kind not in ("ModuleNotFoundError", "ImportError") or match is None:
            return None
        return match.group(1).split(".")[0]


def what_went_wrong(failure: Failure) -> str:
    """The cause of ``failure`` in plain words, with what to do where there is something."""
    module = failure.missing_module()
    if module is not None:
        needs = PACKAGES.get(module, "the tuning")
        return f"{needs} needs the '{module}' package (pip install {module})"
    if failure.kind == "MemoryError":
        return "the computer ran out of memory (try the shorter length, or fewer drones)"
    if failure.kind == "BrokenProcessPool":
        return "a worker process stopped unexpectedly (the computer may be short of memory)"
    if "No space left on device" in failure.message:
        return "the disk is full"
    if failure.kind == "PermissionError":
        return "the folder of the tunings cannot be written"
    if not failure.message:
        return f"an unexpected error ({failure.kind or 'no message'})"
    return plain_message(failure.message)


def failure_text(error: BaseException | str, done: int = 0, total: int = 0) -> str:
    """A failed tuning in one sentence: "Tuning could not start: ..." before any trial
    finished, else "The tuning stopped after ``done`` of ``total`` trials: ..."."""
    head = (
        "Tuning could not start"
        if done == 0
        else f"The tuning stopped after {done} of {total} trials"
    )
    return f"{head}: {what_went_wrong(Failure.of(error))}."


# --------------------------------------------------------------------------------------------
# The panel


@dataclass
class Job:
    """The tuning the panel follows."""

    study_id: str
    spec: TuneSpec
    goal: Goal
    base: Config
    manager: StudyManager
    plan: Plan
    started: float
    """When it started, on the panel's clock [s]."""
    first: tuple[float, int] | None = None
    """Seconds after the start and trials done when trials were first seen done."""
    stopping: bool = False


class TuningPanel:
    """The "Tune the swarm" folder's widgets (built in the folder open when it is made).

    Args:
        gui: the presenter's GUI.
        session: the live session to tune and restart.
        notify: ``Viewer.notify`` (refusals, the end of a tuning).
        store: the run store (its folder holds the panel's own studies); optional.
        workers: worker processes of the panel's own manager (default: all cores but one).
        lengths: the length dropdown's choices (default :data:`LENGTHS`).
        clock: wall time [s] (default ``time.monotonic``).
        speed: this machine's measured computing time per simulated second [s/s] (default:
            the live swarm's own, NaN until it has flown).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        session: LiveSession,
        notify: Notify,
        *,
        store: Any = None,
        workers: int | None = None,
        lengths: Mapping[str, Length] | None = None,
        clock: Callable[[], float] = time.monotonic,
        speed: Callable[[], float] | None = None,
    ) -> None:
        self._session = session
        self._clock = clock
        self.speed = SpeedMeter(speed or (lambda: float(session.status()["rtf"])))
        self._closed = threading.Event()
        self._notify = notify
        self._store = store
        self._workers = workers or max(1, (os.cpu_count() or 1) - 1)
        self._manager: StudyManager | None = None
        self._own: StudyManager | None = None
        self._lock = threading.Lock()
        self._job: Job | None = None
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self.goals = {goal.title: goal for goal in GOALS}
        self.lengths = dict(lengths or LENGTHS)
        gui.add_markdown(
            "Let the computer try settings for a goal: the current swarm flies first, then "
            "candidates; the best one replaces the live swarm at the end."
        )
        self.goal = gui.add_dropdown(
            "Goal", list(self.goals), hint="What the tuning looks for in short test flights"
        )
        self.description = gui.add_markdown("")
        self.length = gui.add_dropdown(
            "Length", list(self.lengths), hint="Roughly how long the tuning takes"
        )
        self.estimate = gui.add_markdown("")
        self.start_button = gui.add_button("Start tuning", icon=viser.Icon.PLAYER_PLAY)
        self.stop_button = gui.add_button("Stop tuning", icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
        self.status = gui.add_markdown("No tuning yet.")
        self.goal.on_update(lambda _: self._describe())
        self.length.on_update(lambda _: self.show_estimate())
        self.start_button.on_click(lambda event: self.start(event.client))
        self.stop_button.on_click(lambda event: self.stop(event.client))
        self._describe()
        self.show_estimate()
        threading.Thread(target=self._keep_estimating, name="tuning-estimate", daemon=True).start()

    # ------------------------------------------------------------------ where studies run

    def share(self, manager: StudyManager, *, workers: int | None = None) -> None:
        """Run the tunings on ``manager`` (the API's: they show on the dashboard's Studies
        page), whose executors have ``workers`` processes."""
        self._manager = manager
        if workers is not None:
            self._workers = workers

    def manager(self) -> StudyManager:
        """The manager the next tuning runs on: the shared one, else the panel's own."""
        if self._manager is not None:
            return self._manager
        if self._own is None:
            from server.studies.executors import LocalExecutor
            from server.studies.manager import StudyManager

            workers = self._workers
            self._own = StudyManager(self._own_root(), lambda: LocalExecutor(workers))
        return self._own

    def _own_root(self) -> Path:
        path = getattr(self._store, "path", None)
        if isinstance(path, Path):
            return path.parent / f"{path.stem}-viewer-studies"
        return Path(tempfile.mkdtemp(prefix="swarmlab-tuning-"))

    def close(self) -> None:
        """Stop a running tuning and the panel's own manager (not a shared one)."""
        job = self._job
        if job is not None:
            self.stop()
        self._closed.set()
        self._wake.set()
        if self._own is not None:
            self._own.close()
        if self._thread is not None:
            self._thread.join(10.0)

    # ------------------------------------------------------------------ actions

    @property
    def running(self) -> bool:
        """Whether a tuning started here is under way."""
        return self._job is not None

    def start(self, client: viser.ClientHandle | None = None) -> str | None:
        """Start a tuning of the chosen goal and length; its study id (None: refused, the
        reason shown to ``client``, or failed, said in the status and to every browser)."""
        with self._lock:
            if self._job is not None:
                self._refuse(client, "A tuning is already running: wait for it, or press Stop.")
                return None
            try:
                return self._start(client)
            except Exception as err:  # a missing package, the folder...: said where one looks
                self._fail(err)
                return None

    def _start(self, client: viser.ClientHandle | None) -> str | None:
        """:meth:`start` under the lock; refusals are shown here, failures raised."""
        manager = self.manager()
        from server.studies.manager import StudyQueueFull  # optuna, once a tuning starts

        if any(s["state"] in ("queued", "running") for s in manager.list()):
            self._refuse(
                client,
                "A tuning started from the dashboard is running: wait for it, or stop it "
                "on the Studies page.",
            )
            return None
        goal = self.goals[self.goal.value]
        config = self._session.config
        self._describe()  # the live algorithm may have changed since
        plan = self.plan(config)
        try:
            spec = goal_spec(
                goal, config, manager.root / BASES, plan.trials, plan.flight, self._workers
            )
            study_id = manager.submit(spec)
        except (Refused, ConfigError, StudyQueueFull) as err:
            self._refuse(client, plain_message(str(err)))
            return None
        self._job = Job(study_id, spec, goal, config, manager, plan, self._clock())
        self._wake.clear()
        self.start_button.disabled = True
        self.stop_button.disabled = False
        self.progress.value = 0.0
        self.progress.visible = True
        self._show(self._starting_text(self._job, plan.seconds))
        self._thread = threading.Thread(
            target=self._follow, args=(self._job,), name="viewer-tuning", daemon=True
        )
        self._thread.start()
        return study_id

    def plan(self, config: Config | None = None) -> Plan:
        """The tuning Start would run on ``config`` (default: the live one) at the chosen
        length, with this machine's speed as measured now."""
        config = config or self._session.config
        length = self.lengths[self.length.value]
        flight = min(length.flight, config.sim.end_time)
        return plan_tuning(length, flight, self.speed.rtf(), self._workers)

    def stop(self, client: viser.ClientHandle | None = None) -> bool:
        """Stop the running tuning after the flights in progress (the live swarm is kept);
        False when none runs."""
        with self._lock:
            job = self._job
            if job is None:
                self._refuse(client, "No tuning is running.")
                return False
            job.stopping = True
            entry = job.manager.entry(job.study_id)
            if entry is not None:
                entry.stop.set()
            self.stop_button.disabled = True
            self._show("**Stopping** after the flights in progress…")
        self._wake.set()
        return True

    # ------------------------------------------------------------------ following a tuning

    def _follow(self, job: Job) -> None:
        """Show the tuning's progress until it ends, then apply its best (the panel's thread)."""
        try:
            while True:
                entry = job.manager.entry(job.study_id)
                if entry is None:
                    self._end(job, "The tuning was deleted on the dashboard.", colour="red")
                    return
                state = entry.state  # first: a final state's outputs are all written
                summary = _read_summary(entry)
                if state in ("done", "failed", "cancelled", "interrupted"):
                    self._finish(job, entry, summary)
                    return
                if not job.stopping:
                    self._show_progress(job, summary)
                if self._wake.wait(POLL):  # Stop was pressed: show it ending, at the same pace
                    self._wake.clear()
        except Exception as err:  # the panel must say so, never hang on "running"
            log.exception("viewer tuning failed")
            self._end(job, failure_text(err), colour="red", title="Tuning failed")

    def _show_progress(self, job: Job, summary: dict[str, Any] | None) -> None:
        total = job.spec.trials
        done = summary["trials_done"] if summary else 0
        self.progress.value = round(100.0 * done / total, 1)
        elapsed = self._clock() - job.started
        if done and job.first is None:
            job.first = (elapsed, done)
        left = time_left(job.plan, elapsed, done, job.first)
        if not done:
            self._show(self._starting_text(job, left))
            return
        text = f"**Trial {done} of {total}** flown · {duration_words(left)} left"
        scores = _scores(summary)
        if scores is not None:
            best, best_trial, base = scores
            text += f" · best so far: score {best:.3g}"
            text += " (the current swarm)" if best_trial == 0 else f" (trial {best_trial})"
            if base is not None and best_trial != 0:
                text += f" against {base:.3g} for the current swarm"
        self._show(text + ".")

    @staticmethod
    def _starting_text(job: Job, left: float) -> str:
        return (
            f"**{job.goal.title}:** the current swarm flies first, then {job.spec.trials - 1} "
            f"candidates ({_number(job.plan.flight)} s flights) · {duration_words(left)} left."
        )

    def _finish(self, job: Job, entry: Entry, summary: dict[str, Any] | None) -> None:
        done = summary["trials_done"] if summary else 0
        self.speed.learn(job.plan, self._clock() - job.started, done, self._workers)
        if entry.state == "failed":
            text = failure_text(entry.error or "", done, job.spec.trials)
            self._end(job, text, colour="red", title="Tuning failed")
            return
        if entry.state != "done" or job.stopping:  # Stop during the last flights, too
            self._end(
                job,
                f"Stopped after {done} of {job.spec.trials} trials; the live swarm is unchanged.",
            )
            return
        scores = _scores(summary)
        best = summary["best"] if summary else None
        if scores is None or best is None:
            self._end(job, "No trial finished: the live swarm is unchanged.", colour="red")
            return
        score, trial, base = scores
        if trial == 0 or (base is not None and score <= base):
            self._end(
                job,
                f"No candidate of {job.spec.trials - 1} beat the current swarm (score "
                f"{score:.3g}): it keeps its settings.",
                colour="blue",
                title="Tuning done",
            )
            return
        try:
            config = job.spec.config_for({**best["params"], "sim.end_time": job.base.sim.end_time})
            self._session.reset(config)
        except (ConfigError, TimeoutError) as err:
            self._end(
                job, f"The best settings could not start: {plain_message(str(err))}", colour="red"
            )
            return
        changed = changes_text(job.base, config, list(job.spec.params))
        against = f" against {base:.3g}" if base is not None else ""
        self._end(
            job,
            f"**The tuned swarm flies:** {changed}. Score {score:.3g}{against} for the "
            f"current swarm (trial {trial} of {job.spec.trials}).",
            colour="green",
            title="Tuned",
        )

    def _end(self, job: Job, message: str, *, colour: str = "blue", title: str = "Tuning") -> None:
        """Say how the tuning ended, then take new ones (in this order: once ``running`` is
        False, the message is shown)."""
        with self._lock:
            self.start_button.disabled = False
            self.stop_button.disabled = True
            self.progress.visible = False
            self._show(message)
        self._notify(None, message.replace("**", ""), title=title, colour=colour)
        with self._lock:
            if self._job is job:
                self._job = None

    # ------------------------------------------------------------------ text

    def _fail(self, error: Exception) -> None:
        """A tuning that failed as it started: in words in the status and to every browser."""
        log.error("viewer tuning could not start", exc_info=error)
        message = failure_text(error)
        self._show(message)
        self._notify(None, message, title="Tuning failed", colour="red")

    def _refuse(self, client: viser.ClientHandle | None, message: str) -> None:
        self._notify(client, message, title="Refused", colour="red")

    def _show(self, text: str) -> None:
        self.status.content = text

    def show_estimate(self) -> None:
        """Say, under the length, how long a tuning started now would take."""
        self.estimate.content = self.estimate_text(self.plan())

    @staticmethod
    def estimate_text(plan: Plan) -> str:
        """How long ``plan`` takes, in words, and what the estimate rests on."""
        text = (
            f"{plan.trials} test flights of {_number(plan.flight)} s: "
            f"{duration_words(plan.seconds)}"
        )
        if plan.measured:
            return text + " on this computer, at the speed the live swarm computes now."
        return text + " (a guess: the live swarm has not flown yet to measure this computer)."

    def _keep_estimating(self) -> None:
        """Refresh the estimate every :data:`ESTIMATE_EVERY` s while no tuning runs (the
        machine's speed changes with its load), until :meth:`close`."""
        while not self._closed.wait(ESTIMATE_EVERY):
            if self._job is None:
                try:
                    self.show_estimate()
                except Exception:  # the viewer is going away
                    log.debug("tuning estimate not refreshed", exc_info=True)
                    return

    def _describe(self) -> None:
        self.description.content = self.describe(self.goals[self.goal.value])

    def describe(self, goal: Goal) -> str:
        """The goal in words: what it wants, the score, the settings it tries for the live
        algorithm."""
        config = self._session.config
        titles = [title_unit(key)[0] for key in param_ranges(goal, config)]
        tries = ", ".join(titles) if titles else "nothing for this algorithm"
        return (
            f"*{goal.description}*\n\n"
            f"Score: {goal.score}.\n\n"
            f"Tries ({option_word(config.swarm.algorithm)}): {tries}."
        )


def _read_summary(entry: Entry) -> dict[str, Any] | None:
    """The study's study.json, or None (not written yet, or being rewritten)."""
    try:
        return json.loads((entry.folder / "study.json").read_text("utf-8"))
    except (OSError, ValueError):
        return None


def _scores(summary: dict[str, Any] | None) -> tuple[float, int, float | None] | None:
    """(best score, its trial, the current swarm's score) of a study.json, or None."""
    if not summary or not summary.get("best"):
        return None
    name = summary["objectives"][0]
    best = summary["best"]
    base = summary.get("base")
    return best["values"][name], best["trial"], base["values"][name] if base else None
