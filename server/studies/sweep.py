"""``swarmlab sweep``: every configuration of a grid (or list) on every seed, as a table and a
figure.

``DIR/results.csv`` has one row per run: ``point`` (the configuration's index), the swept keys,
``seed``, ``status``, then for each series of ``swarmlab run``'s summary its ``_min``, ``_mean``
and ``_final``, the run's totals, the Vásárhelyi fitness ``vasarhelyi2018`` (with the
objective's defaults), ``wall_seconds`` (the simulation loop) and ``where`` (host:pid).
``DIR/provenance.json`` says where the results came from (:mod:`server.provenance`).
``DIR/sweep.png`` shows the chosen ``metric`` (``order.mean``...) against the swept key(s):
the mean over the seeds with each seed's value as a dot; with two keys one line per value of
the second; with more, against the configuration's index.

Each row is appended to results.csv (and flushed) as its run finishes, and the finished file
is rewritten in table order. An interrupted sweep resumes when it runs again on the same
``--out``: the complete rows there are kept (a line cut short is dropped), only the missing
runs execute, and the final results.csv is the one an uninterrupted sweep writes. A folder
holding another spec's sweep (``sweep.json``) is refused unless it has no row yet.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import sim
from server.cli import SUMMARY_SERIES
from server.provenance import provenance
from server.studies.executors import Executor
from server.studies.objective import TOTALS, Vasarhelyi2018
from server.studies.spec import SpecError, SweepSpec, spec_difference

Progress = Callable[[int, int], None]
"""Called as ``progress(runs_done, runs_total)``."""


def sweep_runs(spec: SweepSpec) -> list[tuple[int, dict[str, Any], int, dict[str, Any]]]:
    """(point index, swept values, seed, full configuration) of every run, in table order."""
    runs = []
    for point, values in enumerate(spec.configurations()):
        for seed in spec.seeds:
            config = spec.config_for(values, seed).model_dump(mode="json")
            runs.append((point, values, seed, config))
    return runs


def columns(spec: SweepSpec) -> list[str]:
    """The header of results.csv."""
    return [
        "point",
        *spec.swept_keys(),
        "seed",
        "status",
        *SUMMARY_COLUMNS,
        *TOTALS,
        "vasarhelyi2018",
        "wall_seconds",
        "where",
    ]


SUMMARY_COLUMNS = [f"{name}_{stat}" for name in SUMMARY_SERIES for stat in ("min", "mean", "final")]
"""The columns of a run's summary: ``order_min``, ``order_mean``, ``order_final``, ..."""


def run_summary(result: dict[str, Any]) -> dict[str, Any]:
    """``status``, :data:`SUMMARY_COLUMNS` and the totals of one run's result (NaN where the
    run has no value: a diverged run has none)."""
    summary, totals = result.get("summary", {}), result.get("totals", {})
    row: dict[str, Any] = {"status": result["status"]}
    for name in SUMMARY_SERIES:
        for stat in ("min", "mean", "final"):
            row[f"{name}_{stat}"] = float(summary.get(name, {}).get(stat, math.nan))
    for name in TOTALS:
        row[name] = float(totals.get(name, math.nan))
    return row


def write_provenance(out: Path, executor: Executor) -> None:
    """``out/provenance.json``: where the results came from (:func:`server.provenance.
    provenance`) with the study's ``workers`` (each runs its kernels on one thread); a study
    run again keeps the first record and lists each later one under ``resumed``."""
    path = out / "provenance.json"
    record = {**provenance(), "workers": executor.workers, "threads_per_worker": 1}
    if path.exists():
        first = json.loads(path.read_text("utf-8"))
        first.setdefault("resumed", []).append(record)
        record = first
    path.write_text(json.dumps(record, indent=2), encoding="utf-8")


def result_row(
    spec: SweepSpec,
    point: int,
    values: dict[str, Any],
    seed: int,
    result: dict[str, Any],
    fitness: Vasarhelyi2018,
) -> dict[str, Any]:
    """One row of results.csv for a run's result."""
    row: dict[str, Any] = {"point": point, **{k: values.get(k, "") for k in spec.swept_keys()}}
    row.update(seed=seed, **run_summary(result))
    row["vasarhelyi2018"] = fitness.value(result)
    row["wall_seconds"] = result["wall_seconds"]
    row["where"] = result["where"]
    return row


def run_sweep(
    spec: SweepSpec,
    out: Path,
    executor: Executor,
    *,
    progress: Progress | None = None,
    drawing: Callable[[], None] | None = None,
) -> list[dict[str, Any]]:
    """Run (or resume) the sweep, write ``out/results.csv``, ``out/sweep.json`` and
    ``out/sweep.png``; return the rows in table order (point, then seed). ``drawing`` is
    called when every run has finished, before the figure is drawn."""
    out.mkdir(parents=True, exist_ok=True)
    runs = sweep_runs(spec)
    header = columns(spec)
    kept = read_rows(spec, out)
    _write_spec(spec, out)
    write_provenance(out, executor)
    rows: list[dict[str, Any] | None] = [kept.get((run[0], run[2])) for run in runs]
    write_csv(out / RESULTS, header, [row for row in rows if row is not None])
    todo = [i for i, row in enumerate(rows) if row is None]
    fitness = Vasarhelyi2018().for_base(spec.config_for({}).swarm.v_ref)
    done = len(runs) - len(todo)
    if progress is not None:
        progress(done, len(runs))
    with (out / RESULTS).open("a", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=header, extrasaction="ignore")
        for position, result in executor.run([runs[i][3] for i in todo]):
            index = todo[position]
            point, values, seed, _ = runs[index]
            rows[index] = result_row(spec, point, values, seed, result, fitness)
            writer.writerow({k: _cell(v) for k, v in rows[index].items()})
            handle.flush()
            done += 1
            if progress is not None:
                progress(done, len(runs))
    table = [row for row in rows if row is not None]
    write_csv(out / RESULTS, header, table)
    if drawing is not None:
        drawing()
    plot_sweep(spec, table, out / "sweep.png")
    return table


RESULTS = "results.csv"


def _write_spec(spec: SweepSpec, out: Path) -> None:
    data = {"spec": spec.model_dump(mode="json"), "version": sim.__version__}
    (out / "sweep.json").write_text(json.dumps(data, indent=2), encoding="utf-8")


def read_rows(spec: SweepSpec, out: Path) -> dict[tuple[int, int], dict[str, Any]]:
    """The complete rows of an earlier run of this sweep in ``out``, by (point, seed), as
    :func:`result_row` makes them; SpecError if ``out`` holds rows of another sweep."""
    path = out / RESULTS
    if not path.exists():
        return {}
    text = path.read_text("utf-8")
    lines = text[: text.rfind("\n") + 1]  # a line cut short by the interruption is dropped
    reader = csv.reader(lines.splitlines())
    header, body = next(reader, None), list(reader)
    if not body:
        return {}
    stored = json.loads((out / "sweep.json").read_text("utf-8"))["spec"]
    given = spec.model_dump(mode="json")
    if stored != given or header != columns(spec):
        differs = spec_difference(stored, given) or "the columns of results.csv"
        raise SpecError(f"{out}: holds a sweep of another spec ({differs}); choose another --out")
    configurations = spec.configurations()
    rows = {}
    for cells in body:
        try:
            row = _parsed(dict(zip(header, cells, strict=True)))
        except ValueError:  # not a row this sweep wrote whole
            continue
        if 0 <= row["point"] < len(configurations) and row["seed"] in spec.seeds:
            row.update(configurations[row["point"]])
            rows[(row["point"], row["seed"])] = row
    return rows


def _parsed(cells: dict[str, str]) -> dict[str, Any]:
    """A results.csv row read back: integers, floats (an empty cell is NaN) and text."""
    row: dict[str, Any] = {}
    for key, text in cells.items():
        if key in ("point", "seed"):
            row[key] = int(text)
        elif key in ("status", "where"):
            row[key] = text
        else:
            row[key] = math.nan if text == "" else _number(text)
    return row


def _number(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def write_csv(path: Path, header: list[str], rows: list[dict[str, Any]]) -> None:
    """A CSV with ``header``; NaN as an empty cell, floats at full precision."""
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=header, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(v) for k, v in row.items()})


def _cell(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    if isinstance(value, list | dict):
        return json.dumps(value)
    return value


def metric_column(metric: str) -> str:
    """The results.csv column of a sweep's ``metric`` (``order.mean`` -> ``order_mean``)."""
    head, _, tail = metric.rpartition(".")
    return tail if head in ("totals", "") else f"{head}_{tail}"


def plot_sweep(spec: SweepSpec, rows: list[dict[str, Any]], path: Path) -> Path:
    """The figure of ``spec.metric`` against the swept key(s) (module docstring)."""
    from server.figures import _pyplot

    plt = _pyplot()
    keys, column = spec.swept_keys(), metric_column(spec.metric)
    points = sorted({row["point"] for row in rows})
    by_point = {p: [row for row in rows if row["point"] == p] for p in points}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    numeric = all(_is_number(by_point[p][0][keys[0]]) for p in points) if keys else False
    if len(keys) in (1, 2) and numeric:
        groups: dict[Any, list[int]] = {}
        for p in points:
            label = by_point[p][0][keys[1]] if len(keys) == 2 else None
            groups.setdefault(label, []).append(p)
        for label, members in groups.items():
            x = [float(by_point[p][0][keys[0]]) for p in members]
            order = np.argsort(x)
            means = [_mean([r[column] for r in by_point[members[i]]]) for i in order]
            name = spec.metric if label is None else f"{keys[1]} = {label}"
            line = ax.plot(np.asarray(x)[order], means, marker="o", label=name)[0]
            for p, xv in zip(members, x, strict=True):
                ax.scatter(
                    [xv] * len(by_point[p]),
                    [r[column] for r in by_point[p]],
                    color=line.get_color(),
                    s=10,
                    alpha=0.5,
                )
        ax.set_xlabel(keys[0])
        if len(keys) == 2:
            ax.legend(fontsize=8)
    else:
        means = [_mean([r[column] for r in by_point[p]]) for p in points]
        ax.plot(points, means, marker="o")
        for p in points:
            ax.scatter([p] * len(by_point[p]), [r[column] for r in by_point[p]], s=10, alpha=0.5)
        ax.set_xlabel("configuration (point in results.csv)")
    ax.set_ylabel(spec.metric)
    ax.set_title(f"{spec.title or spec.base}: {spec.metric}, mean over {len(spec.seeds)} seed(s)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _mean(values: list[Any]) -> float:
    finite = [float(v) for v in values if _is_number(v) and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan
