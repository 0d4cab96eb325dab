"""``swarmlab bench``: the paper's scaling study (Fig. 8) as a table.

Both algorithms, point mass, no obstacles, no graphics, ``--duration`` seconds simulated
(20 s as in the paper). SwarmLab's timing excludes its offline metrics; ours includes the
metrics, sampled at 1 Hz, and no trajectory recording. The real-time factor is wall time /
simulated time (lower is faster), SwarmLab's convention. Compilation of the kernels happens in
a warm-up run before timing.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numba
import numpy as np

import sim
from sim.algorithms import known_algorithms
from sim.config import ConfigError, load_config
from sim.dynamics import known_dynamics
from sim.parallel import set_threads, threads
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
        help="kernel threads (default: NUMBA_NUM_THREADS, every core)",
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
) -> dict[str, Any]:
    """Time one configuration ``repeat`` times; returns the JSON row of the fastest run (with
    ``parts``, also ``"parts"``: wall seconds per part of its steps, see
    :meth:`Simulation.step_part_seconds`)."""
    if repeat < 1:
        raise ConfigError(f"--repeat: must be >= 1, got {repeat}")
    config = load_config(None, bench_config_overrides(algorithm, dynamics, agents, duration))
    Simulation(config).step(2)  # warm-up: kernels compiled or loaded from cache
    wall = np.inf
    for _ in range(repeat):
        run = Simulation(config, time_parts=parts)
        start = time.perf_counter()
        run.run()
        seconds = time.perf_counter() - start
        if seconds < wall:
            wall, simulation = seconds, run
    steps = simulation.state.step
    sim_seconds = steps * config.sim.dt
    row = {
        "algorithm": algorithm,
        "dynamics": dynamics,
        "agents": agents,
        "steps": steps,
        "sim_seconds": sim_seconds,
        "wall_seconds": wall,
        "steps_per_second": steps / wall,
        "rtf": wall / sim_seconds,
        "threads": threads(),
    }
    if parts:
        row["parts"] = simulation.step_part_seconds()
    return row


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
    before = threads()
    if args.threads is not None:
        set_threads(args.threads)
    try:
        rows = _bench_rows(args, algorithms, dynamics, agents)
    finally:
        set_threads(before)  # numba's setting belongs to the calling thread; give it back
    if args.json:
        print(json.dumps(rows, indent=1))
    elif args.parts:
        print_part_shares(rows)
    if args.plot is not None:
        from server.plots import plot_bench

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
        print(f"kernel threads: {threads()}")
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
