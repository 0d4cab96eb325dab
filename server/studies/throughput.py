"""Throughput of a tuning study: trials per minute and the share of the wall time that the
simulations take (a benchmark that prints a table; it asserts nothing).

    python -m server.studies.throughput docs/examples/tune_quick.toml --trials 16
    python -m server.studies.throughput SPEC --trials 16 --workers 1,2  # local, 1 and 2 workers
    python -m server.studies.throughput SPEC --ray 127.0.0.2:6379       # on a Ray cluster

Each row runs a fresh study of the spec (``--trials`` of them) in a temporary folder. The
simulation share is the sum over runs of the simulation loop's wall time divided by (the
study's wall time x the workers): 1 would be every worker simulating all the time; the rest
is the study's overhead (starting the workers, building the configurations, the sampler,
the storage, the order parameters, idle workers at the end of a batch). The start-up is the
time from the executor's creation until every local worker has imported the engine and
warmed its kernels up (it overlaps with the study opening its storage); the share after
start-up leaves it out of the wall time. The load is the machine's 1-minute load average at
the row's end (other work on the cores slows the simulations and the rest alike).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from server.studies.executors import LocalExecutor, make_executor
from server.studies.spec import TuneSpec, load_spec
from server.studies.tune import run_tune


def measure(
    spec: TuneSpec, *, ray: str | None, workers: int | None
) -> dict[str, float | str | None]:
    """One fresh study of ``spec``: its wall time, trials per minute, the workers' start-up
    (None on Ray) and the simulation share with and without it."""
    start = time.perf_counter()
    executor = make_executor(ray=ray, workers=workers)
    try:
        with tempfile.TemporaryDirectory(prefix="swarmlab-throughput-") as folder:
            study = run_tune(spec, Path(folder), executor)
        startup = executor.wait_ready() if isinstance(executor, LocalExecutor) else None
    finally:
        executor.close()
    wall = time.perf_counter() - start
    simulated = sum(t.user_attrs.get("wall_seconds", 0.0) for t in study.trials)
    after = wall - startup if startup is not None else None
    return {
        "executor": f"ray {ray}" if ray else "local",
        "workers": executor.workers,
        "trials": len(study.trials),
        "wall_s": wall,
        "trials_per_min": 60 * len(study.trials) / wall,
        "startup_s": startup,
        "simulation_share": simulated / (wall * executor.workers),
        "share_after_startup": simulated / (after * executor.workers) if after else None,
        "load": load_average(),
    }


def load_average() -> float | None:
    """The machine's 1-minute load average (None where the system has none)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def _cell(value: float | str | None, spec: str, width: int) -> str:
    return f"{'–':>{width}}" if value is None else f"{value:>{width}{spec}}"


def main(argv: list[str] | None = None) -> int:
    """Print the table of one or more measurements."""
    parser = argparse.ArgumentParser(prog="python -m server.studies.throughput")
    parser.add_argument("spec", type=Path)
    parser.add_argument("--trials", type=int, default=None, help="default: the spec's")
    parser.add_argument(
        "--workers", default="", help="local worker counts to measure, e.g. 1,2 (default: per core)"
    )
    parser.add_argument(
        "--ray", default=None, help="measure on this Ray cluster (only, unless --workers)"
    )
    args = parser.parse_args(argv)
    spec = load_spec(args.spec, kind="tune")
    assert isinstance(spec, TuneSpec)
    if args.trials is not None:
        spec = spec.model_copy(update={"trials": args.trials})
    counts = [int(w) for w in args.workers.split(",") if w]
    if not counts and not args.ray:
        counts = [0]  # one local row: a worker per core
    rows = [measure(spec, ray=None, workers=w or None) for w in counts]
    if args.ray:
        rows.append(measure(spec, ray=args.ray, workers=None))
    print(
        f"{'executor':<26}{'workers':>8}{'trials':>8}{'wall [s]':>10}{'trials/min':>12}"
        f"{'start-up [s]':>14}{'simulation share':>18}{'after start-up':>16}{'load':>7}"
    )
    for row in rows:
        print(
            f"{row['executor']:<26}{row['workers']:>8}{row['trials']:>8}{row['wall_s']:>10.1f}"
            f"{row['trials_per_min']:>12.1f}{_cell(row['startup_s'], '.1f', 14)}"
            f"{row['simulation_share']:>18.0%}{_cell(row['share_after_startup'], '.0%', 16)}"
            f"{_cell(row['load'], '.2f', 7)}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
