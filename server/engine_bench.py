"""``swarmlab bench``: the paper's scaling study (Fig. 8) as a table.

Both algorithms, point mass, no obstacles, no graphics, ``--duration`` seconds simulated
(20 s as in the paper). SwarmLab's timing excludes its offline metrics; ours includes the
metrics, sampled at 1 Hz, and no trajectory recording. The real-time factor is wall time /
simulated time (lower is faster), SwarmLab's convention. Compilation of the kernels happens in
a warm-up run before timing.

Kernel threads: the policy of ``sim.parallel`` (as ``swarmlab run``, the live session and the
REST workers use it), or a fixed count with ``--threads``. ``--contention`` times each row with
one thread, with every core and with the policy, on a quiet machine and beside a process that
keeps one core busy (:func:`busy_core`), alternating them. ``--realism`` times each row
twice, as it is and with the given ``realism`` settings (sim.realism), alternating the two,
and prints both real-time factors and their ratio.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import numba
import numpy as np

import sim
from sim.algorithms import known_algorithms
from sim.config import ConfigError, load_config, parse_override
from sim.dynamics import known_dynamics
from sim.parallel import auto_threads, max_threads, set_threads, thread_setting
from sim.simulation import Simulation

DEFAULT_AGENTS = (2, 4, 8, 16, 32, 64, 128, 256, 512, 1024)
BUILT_IN_ALGORITHMS = ("vasarhelyi", "olfati_saber")


def add_bench_parser(sub: Any) -> None:
    """Register the ``bench`` sub-command."""
    bench = sub.add_parser("bench", help="time the engine against swarm size (paper Fig. 8)")
    bench.add_argument(
        "--agents",
        default=",".join(map(str, DEFAULT_AGENTS)),
        help="comma-separated swarm sizes (default: 2..1024, powers of two)",
    )
    bench.add_argument(
        "--algorithm", default="all", help="vasarhelyi | olfati_saber | all (default all)"
    )
    bench.add_argument("--dynamics", default="point_mass", help="a dynamics name or all")
    bench.add_argument("--duration", type=float, default=20.0, help="simulated seconds (20)")
    bench.add_argument(
        "--threads",
        type=int,
        default=None,
        help="a fixed number of kernel threads (default: the thread policy, up to "
        "NUMBA_NUM_THREADS, every core); with --contention, the fixed count compared",
    )
    bench.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="time each row this many times and keep the fastest, the run least slowed by "
        "other load on the machine (default 1)",
    )
    bench.add_argument(
        "--parts",
        action="store_true",
        help="also time each part of the step (neighbours, law, metrics...) and print the shares",
    )
    bench.add_argument(
        "--contention",
        action="store_true",
        help="time each row with one thread, every core and the thread policy, quiet and "
        "beside a process that keeps one core busy (started and stopped here)",
    )
    bench.add_argument(
        "--realism",
        metavar="SETTINGS",
        help="also time each row with these realism settings, side by side, e.g. "
        "delay=0.5,gps_sigma=2,packet_loss=0.1,inertia_tau=0.5",
    )
    bench.add_argument("--json", action="store_true", help="print the rows as JSON")
    bench.add_argument(
        "--plot",
        type=Path,
        metavar="PNG",
        help="also draw the paper's Fig. 8 to PNG and write the rows to the same name .csv",
    )
    bench.set_defaults(func=run_bench_command)


def _choices(value: str, known: list[str], field: str, all_means: tuple[str, ...]) -> list[str]:
    names = list(all_means) if value == "all" else [v.strip() for v in value.split(",")]
    for name in names:
        if name not in known:
            raise ConfigError(f"--{field}: unknown {name!r}; known: {', '.join(known)}, all")
    return names


def _agents(value: str) -> list[int]:
    try:
        agents = [int(v) for v in value.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--agents: expected comma-separated integers, got {value!r}") from None
    if not agents or min(agents) < 1:
        raise ConfigError("--agents: give at least one size >= 1")
    return agents


def realism_overrides(text: str) -> dict[str, Any]:
    """``"delay=0.5,gps_sigma=2"`` as config overrides ``{"realism.delay": 0.5, ...}``,
    validated; errors name ``--realism``."""
    overrides = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        try:
            key, value = parse_override(f"realism.{item}")
        except ConfigError as err:
            raise ConfigError(f"--realism: {err}") from None
        overrides[key] = value
    if not overrides:
        raise ConfigError("--realism: give settings such as delay=0.5,gps_sigma=2")
    try:
        load_config(None, overrides)
    except ConfigError as err:
        raise ConfigError(f"--realism: {err}") from None
    return overrides


def bench_config_overrides(algorithm: str, dynamics: str, agents: int, duration: float) -> dict:
    """The overrides of one benchmark row (no obstacles, metrics at 1 Hz, no trajectory)."""
    return {
        "swarm.algorithm": algorithm,
        "swarm.dynamics": dynamics,
        "swarm.nb_agents": agents,
        "sim.end_time": duration,
        "sim.sample_period": 1.0,
        "sim.record_trajectory": False,
        "map.enabled": False,
    }


def bench_row(
    algorithm: str,
    dynamics: str,
    agents: int,
    duration: float,
    *,
    parts: bool = False,
    repeat: int = 1,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Time one configuration (plus the overrides ``extra``) ``repeat`` times on the calling
    thread's kernel threads; returns the JSON row of the fastest run (with ``parts``, also
    ``"parts"``: wall seconds per part of its steps, see :meth:`Simulation.step_part_seconds`)."""
    if repeat < 1:
        raise ConfigError(f"--repeat: must be >= 1, got {repeat}")
    config = _warm_config(algorithm, dynamics, agents, duration, extra)
    wall, simulation = np.inf, None
    for _ in range(repeat):
        seconds, run = _timed_run(config, parts=parts)
        if seconds < wall:
            wall, simulation = seconds, run
    assert simulation is not None
    row = _row(algorithm, dynamics, agents, wall, simulation)
    if parts:
        row["parts"] = simulation.step_part_seconds()
    return row


WARM_UP_SECONDS = 1.0
"""Simulated seconds run before the timed runs: long enough to reach the neighbour finder's
first candidate renewal, whose kernels numba loads on their first call (a tenth of a 1-s run
at 1024 agents)."""


def _warm_config(
    algorithm: str, dynamics: str, agents: int, duration: float, extra: dict | None = None
) -> Any:
    overrides = bench_config_overrides(algorithm, dynamics, agents, duration)
    config = load_config(None, {**overrides, **(extra or {})})
    warm_up = Simulation(config)  # kernels compiled or loaded from numba's cache
    warm_up.step(max(2, round(min(duration, WARM_UP_SECONDS) / config.sim.dt)))
    return config


def _timed_run(config: Any, *, parts: bool = False) -> tuple[float, Simulation]:
    """Wall seconds of one run of ``config`` to its end, and the simulation."""
    run = Simulation(config, time_parts=parts)
    start = time.perf_counter()
    run.run()
    return time.perf_counter() - start, run


def _row(
    algorithm: str, dynamics: str, agents: int, wall: float, simulation: Simulation
) -> dict[str, Any]:
    steps = simulation.state.step
    sim_seconds = steps * simulation.config.sim.dt
    steps_at = simulation.thread_policy.steps_at
    return {
        "algorithm": algorithm,
        "dynamics": dynamics,
        "agents": agents,
        "steps": steps,
        "sim_seconds": sim_seconds,
        "wall_seconds": wall,
        "steps_per_second": steps / wall,
        "rtf": wall / sim_seconds,
        "threads": max(steps_at, key=steps_at.__getitem__) if steps_at else 1,
        "steps_at_threads": {str(n): count for n, count in sorted(steps_at.items())},
    }


BUSY_MAX_SECONDS = 900.0
"""Longest life of the busy process of one contention phase [s of wall time]."""

_SPIN = """
import os, sys, time
end = time.monotonic() + float(sys.argv[1])
parent = os.getppid()
print("spinning", flush=True)
while time.monotonic() < end and os.getppid() == parent:
    for _ in range(100_000):
        pass
"""


@contextmanager
def busy_core(max_seconds: float = BUSY_MAX_SECONDS) -> Iterator[subprocess.Popen[str]]:
    """A block beside a process that keeps one core busy (a Python loop, like ``yes >
    /dev/null``); it stops at the block's end, after ``max_seconds`` or when we die."""
    spinner = subprocess.Popen(
        [sys.executable, "-c", _SPIN, str(max_seconds)],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert spinner.stdout is not None
        spinner.stdout.readline()  # it spins from here on
        yield spinner
    finally:
        spinner.kill()
        spinner.wait()


LOADS = ("quiet", "busy")
"""The two machines of ``--contention``: as it is, and with one core kept busy."""


def contention_row(
    algorithm: str,
    dynamics: str,
    agents: int,
    duration: float,
    *,
    repeat: int = 1,
    fixed: int | None = None,
    busy: Any = busy_core,
) -> dict[str, Any]:
    """Time one configuration with one thread, ``fixed`` threads (default: every core) and
    the thread policy, quiet and beside ``busy()`` (a context: one core kept busy): each of
    the six ``repeat`` times, alternating them, the fastest kept. Returns ``"rtf"`` and
    ``"steps_at_threads"`` by load and setting (``"1"``, ``str(fixed)``, ``"policy"``)."""
    if repeat < 1:
        raise ConfigError(f"--repeat: must be >= 1, got {repeat}")
    fixed = max_threads() if fixed is None else fixed
    settings: list[tuple[str, int | None]] = [("1", 1), (str(fixed), fixed), ("policy", None)]
    if fixed == 1:
        settings = [settings[0], settings[2]]
    config = _warm_config(algorithm, dynamics, agents, duration)
    best: dict[str, dict[str, tuple[float, Simulation]]] = {load: {} for load in LOADS}
    for turn in range(repeat):
        order = settings if turn % 2 == 0 else settings[::-1]  # A B C, then C B A
        for load in LOADS:
            with busy() if load == "busy" else nullcontext():
                for name, count in order:
                    with thread_setting():
                        if count is None:
                            auto_threads()
                        else:
                            set_threads(count)
                        seconds, run = _timed_run(config)
                    if name not in best[load] or seconds < best[load][name][0]:
                        best[load][name] = (seconds, run)
    first = best["quiet"]["1"][1]
    sim_seconds = first.state.step * config.sim.dt
    return {
        "algorithm": algorithm,
        "dynamics": dynamics,
        "agents": agents,
        "steps": first.state.step,
        "sim_seconds": sim_seconds,
        "rtf": {
            load: {name: best[load][name][0] / sim_seconds for name, _ in settings}
            for load in LOADS
        },
        "steps_at_threads": {
            load: {
                name: {str(n): c for n, c in sorted(run.thread_policy.steps_at.items())}
                for name, (_, run) in best[load].items()
            }
            for load in LOADS
        },
    }


def run_bench_command(args: argparse.Namespace) -> int:
    """Run the table and print it (or JSON)."""
    algorithms = _choices(args.algorithm, known_algorithms(), "algorithm", BUILT_IN_ALGORITHMS)
    dynamics = _choices(args.dynamics, known_dynamics(), "dynamics", tuple(known_dynamics()))
    agents = _agents(args.agents)
    if not args.duration > 0:
        raise ConfigError("--duration: must be > 0")
    if args.threads is not None and args.threads < 1:
        raise ConfigError(f"--threads: must be >= 1, got {args.threads}")
    if args.repeat < 1:
        raise ConfigError(f"--repeat: must be >= 1, got {args.repeat}")
    contention = getattr(args, "contention", False)
    if contention and (args.parts or args.plot is not None):
        raise ConfigError("--contention: times whole runs; leave out --parts and --plot")
    realism = getattr(args, "realism", None)
    if realism is not None and (contention or args.parts or args.plot is not None):
        raise ConfigError("--realism: times whole runs side by side; leave out the others")
    with thread_setting():  # numba's setting belongs to the calling thread; give it back
        if contention:
            rows = _contention_rows(args, algorithms, dynamics, agents)
        else:
            if args.threads is not None:
                set_threads(args.threads)
            else:
                auto_threads()
            if realism is not None:
                rows = _realism_rows(args, realism_overrides(realism), algorithms, dynamics, agents)
            else:
                rows = _bench_rows(args, algorithms, dynamics, agents)
    if args.json:
        print(json.dumps(rows, indent=1))
    elif args.parts:
        print_part_shares(rows)
    if args.plot is not None:
        from server.figures import plot_bench

        machine = machine_description()
        plot_bench(rows, args.plot, machine=machine)
        csv_path = args.plot.with_suffix(".csv")
        write_bench_csv(rows, csv_path, machine=machine)
        if not args.json:
            print(f"wrote {args.plot} and {csv_path}")
    return 0


def _bench_rows(
    args: argparse.Namespace, algorithms: list[str], dynamics: list[str], agents: list[int]
) -> list[dict[str, Any]]:
    """Time every row, printing the table as it goes (unless ``--json``)."""
    rows = []
    if not args.json:
        if args.threads is not None:
            print(f"kernel threads: {args.threads} (fixed)")
        else:
            print(f"kernel threads: the thread policy's choice, 1 to {max_threads()}")
        print(
            f"{'algorithm':<14}{'dynamics':<12}{'agents':>8}{'steps':>8}{'steps/s':>10}{'RTF':>10}"
        )
    for algorithm in algorithms:
        for dyn in dynamics:
            for n in agents:
                row = bench_row(
                    algorithm, dyn, n, args.duration, parts=args.parts, repeat=args.repeat
                )
                rows.append(row)
                if not args.json:
                    print(
                        f"{algorithm:<14}{dyn:<12}{n:>8}{row['steps']:>8}"
                        f"{row['steps_per_second']:>10.0f}{row['rtf']:>10.4f}",
                        flush=True,
                    )
    return rows


def _realism_rows(
    args: argparse.Namespace,
    realism: dict[str, Any],
    algorithms: list[str],
    dynamics: list[str],
    agents: list[int],
) -> list[dict[str, Any]]:
    """``--realism``: every row as it is and with ``realism``, the runs alternating, the
    fastest of each kept; the second row of each pair has ``"realism"``: the settings."""
    rows = []
    if not args.json:
        print(f"RTF as it is and with {args.realism} (the fastest of {args.repeat} runs each)")
        head = f"{'algorithm':<14}{'dynamics':<12}{'agents':>8}{'steps':>8}"
        print(f"{head}{'RTF':>10}{'realism':>10}{'ratio':>8}")
    settings = {key.removeprefix("realism."): value for key, value in realism.items()}
    for algorithm in algorithms:
        for dyn in dynamics:
            for n in agents:
                best: list[dict[str, Any]] = []
                for _ in range(args.repeat):
                    for k, extra in enumerate((None, realism)):
                        row = bench_row(algorithm, dyn, n, args.duration, extra=extra)
                        if len(best) <= k:
                            best.append(row)
                        elif row["rtf"] < best[k]["rtf"]:
                            best[k] = row
                plain, real = best[0], {**best[1], "realism": settings}
                rows += [plain, real]
                if not args.json:
                    print(
                        f"{algorithm:<14}{dyn:<12}{n:>8}{plain['steps']:>8}"
                        f"{plain['rtf']:>10.4f}{real['rtf']:>10.4f}"
                        f"{real['rtf'] / plain['rtf']:>8.2f}",
                        flush=True,
                    )
    return rows


def _contention_rows(
    args: argparse.Namespace, algorithms: list[str], dynamics: list[str], agents: list[int]
) -> list[dict[str, Any]]:
    """``--contention``: every row quiet and with one core busy, printed as it goes."""
    fixed = args.threads if args.threads is not None else max_threads()
    names = ("1", str(fixed), "policy")
    rows = []
    if not args.json:
        print(
            f"RTF on 1 kernel thread, on {fixed} and with the thread policy (1 to "
            f"{max_threads()}), quiet and beside a process that keeps one core busy "
            f"(the fastest of {args.repeat} runs each, alternating)"
        )
        titles = ("1 thread", f"{fixed} threads", "policy")
        group = "".join(f"{title:>11}" for title in titles)
        print(
            f"{'':<34}{'quiet':-^33}{'one core busy':-^33}{'policy / 1 thread':>22}\n"
            f"{'algorithm':<14}{'dynamics':<12}{'agents':>8}{group}{group}"
            f"{'quiet':>11}{'busy':>11}"
        )
    for algorithm in algorithms:
        for dyn in dynamics:
            for n in agents:
                row = contention_row(
                    algorithm, dyn, n, args.duration, repeat=args.repeat, fixed=fixed
                )
                rows.append(row)
                if not args.json:
                    rtf = row["rtf"]
                    cells = "".join(
                        f"{rtf[load].get(name, rtf[load]['1']):>11.4f}"
                        for load in LOADS
                        for name in names
                    )
                    ratios = "".join(
                        f"{rtf[load]['policy'] / rtf[load]['1']:>11.2f}" for load in LOADS
                    )
                    print(f"{algorithm:<14}{dyn:<12}{n:>8}{cells}{ratios}", flush=True)
    return rows


PART_LABELS = {
    "neighbours": "sets",
    "candidate renewals": "renewals",
    "collision counters": "collisions",
    "law": "law",
    "dynamics": "dynamics",
    "neighbour bounds": "bounds",
    "metrics": "metrics",
    "lambda2": "λ2",
}
"""Column titles of the parts table (keys: :meth:`Simulation.step_part_seconds`)."""


def print_part_shares(rows: list[dict[str, Any]]) -> None:
    """Where the time goes: each row's parts as percentages of its wall time."""
    names = list(rows[0]["parts"])
    print(
        "\nshare of wall time, %: sets = neighbour sets, renewals = their candidate lists,"
        " bounds = drift bounds, λ2 = connectivity solves, metrics = the other metrics"
    )
    titles = "".join(f"{PART_LABELS.get(name, name):>11}" for name in names)
    print(f"{'algorithm':<14}{'dynamics':<12}{'agents':>8}{titles}{'other':>11}")
    for row in rows:
        wall = row["wall_seconds"]
        shares = [100.0 * row["parts"][name] / wall for name in names]
        print(
            f"{row['algorithm']:<14}{row['dynamics']:<12}{row['agents']:>8}"
            + "".join(f"{share:>11.1f}" for share in shares)
            + f"{100.0 - sum(shares):>11.1f}"
        )


def machine_description() -> str:
    """CPU model, cores, Python, numpy and numba versions, in one line."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            names = [
                line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")
            ]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, numba {numba.__version__}, swarmlab {sim.__version__}"
    )


def write_bench_csv(rows: list[dict[str, Any]], path: Path, *, machine: str) -> None:
    """The benchmark rows as CSV, the machine in a leading comment line; with ``--parts``,
    one column of seconds per part (``part: law`` ...)."""
    flat = [_flat_row(row) for row in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as handle:
        handle.write(f"# {machine}\n")
        writer = csv.DictWriter(handle, fieldnames=list(flat[0]))
        writer.writeheader()
        writer.writerows(flat)


def _flat_row(row: dict[str, Any]) -> dict[str, Any]:
    """A JSON row with its ``parts`` (if any) as columns ``part: <name>``."""
    flat = {key: value for key, value in row.items() if key != "parts"}
    for name, seconds in row.get("parts", {}).items():
        flat[f"part: {name}"] = seconds
    return flat
