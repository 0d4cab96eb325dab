"""The ``swarmlab`` command: run presets, benchmark the engine, list presets."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import sys
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

from sim.config import ConfigError, load_config, preset_names, read_preset
from sim.mission import load_mission
from sim.parallel import auto_threads, set_threads, thread_setting
from sim.record import RunRecord
from sim.simulation import Simulation, SimulationDiverged

SUMMARY_SERIES = (
    "order",
    "safety_agents",
    "safety_obstacles",
    "union",
    "connectivity",
    "dist_nbr_min",
    "dist_nn_min",
    "dist_obs_min",
    "speed_mean",
    "accel_max",
)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``swarmlab`` console script."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as err:
        print(f"swarmlab: configuration error:\n{err}", file=sys.stderr)
        return 2
    except SimulationDiverged as err:
        print(f"swarmlab: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("swarmlab: interrupted", file=sys.stderr)
        return 130


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarmlab", description="SwarmLab drone swarm simulator, in Python."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a preset or TOML file to its end time")
    run.add_argument("preset", help="preset name (see 'swarmlab presets') or a .toml path")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter, e.g. --set swarm.nb_agents=50 (repeatable)",
    )
    run.add_argument(
        "--out",
        type=Path,
        help="folder for config.json, metrics.csv, trajectory.npz and provenance.json",
    )
    run.add_argument(
        "--parquet",
        action="store_true",
        help="with --out: also metrics.parquet and trajectory.parquet (needs the parquet extra)",
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="FILE_OR_MODULE",
        help="import an algorithm plug-in first (a .py file or a module name; repeatable)",
    )
    run.add_argument(
        "--threads",
        type=int,
        default=None,
        help="a fixed number of kernel threads (default: the thread policy of sim.parallel, "
        "which times the steps on one thread and on every core and keeps the faster)",
    )
    run.set_defaults(func=_cmd_run)

    plot = sub.add_parser("plot", help="SwarmLab's offline analysis plots of a run")
    plot.add_argument(
        "run", help="a run folder (swarmlab run --out), a stored run id, or a preset/TOML to run"
    )
    plot.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="overrides when RUN is a preset",
    )
    plot.add_argument(
        "--out",
        type=Path,
        help="folder for the PNGs (default: RUN/plots for a run folder, else ./plots)",
    )
    plot.add_argument("--json", action="store_true", help="also write analysis.json")
    plot.set_defaults(func=_cmd_plot)

    compare = sub.add_parser("compare", help="the paper's Fig. 7 for two runs")
    compare.add_argument("first", help="run folder, stored run id, or preset/TOML to run")
    compare.add_argument("second", help="run folder, stored run id, or preset/TOML to run")
    compare.add_argument("--out", type=Path, default=Path("comparison.png"), help="PNG file")
    compare.set_defaults(func=_cmd_compare)

    presets = sub.add_parser("presets", help="list the presets, or print one")
    presets.add_argument("name", nargs="?", help="print this preset's TOML-resolved values")
    presets.set_defaults(func=_cmd_presets)

    from server.engine_bench import add_bench_parser
    from server.reproduce import add_reproduce_parser
    from server.serve import add_serve_parser
    from server.studies.cli import add_study_parsers
    from server.warm import add_warm_parser

    add_bench_parser(sub)
    add_reproduce_parser(sub)
    add_serve_parser(sub)
    add_study_parsers(sub)
    add_warm_parser(sub)
    return parser


def load_plugins(names: Sequence[str]) -> None:
    """Import each plug-in (a .py path or a module name) so its algorithms register."""
    for name in names:
        path = Path(name)
        try:
            if path.suffix == ".py":
                spec = importlib.util.spec_from_file_location(path.stem, path)
                if spec is None or spec.loader is None or not path.exists():
                    raise ImportError(f"no such file: {path}")
                module = importlib.util.module_from_spec(spec)
                sys.modules[path.stem] = module
                spec.loader.exec_module(module)
            else:
                importlib.import_module(name)
        except ImportError as err:
            raise ConfigError(f"--plugin {name}: cannot import ({err})") from None


def _cmd_run(args: argparse.Namespace) -> int:
    from sim.mission import is_mission_preset

    if args.parquet and args.out is None:
        raise ConfigError("--parquet writes into the run folder: give --out DIR too")
    if is_mission_preset(args.preset):
        if args.parquet:
            raise ConfigError("--parquet is for swarm runs; a mission writes its CSV files")
        from server.mission_cli import run_mission_command

        return run_mission_command(args.preset, args.overrides, args.out, args.quiet)
    load_plugins(args.plugin)
    config = load_config(args.preset, args.overrides)
    started = datetime.now(UTC)
    with thread_setting():  # numba's setting is the calling thread's: give it back
        _run_threads(getattr(args, "threads", None))
        simulation = Simulation(config)
        record = _run_with_progress(simulation, quiet=args.quiet)
    _print_summary(record)
    if args.out is not None:
        from server.export import write_run_folder
        from server.provenance import write_provenance_file

        paths = [*write_run_folder(record, args.out), write_provenance_file(args.out, started)]
        if args.parquet:
            from server.parquet import write_parquet

            paths += write_parquet(record, args.out)
        for path in paths:
            print(f"wrote {path}")
    return 0


def _run_threads(threads: int | None) -> None:
    """``run --threads``: a fixed count for this thread's kernels; without it the thread
    policy chooses (sim.parallel.ThreadPolicy, per step of the simulation)."""
    if threads is None:
        auto_threads()
    elif threads < 1:
        raise ConfigError(f"--threads: must be >= 1, got {threads}")
    else:
        set_threads(threads)


def _run_with_progress(simulation: Simulation, *, quiet: bool) -> RunRecord:
    from tqdm import tqdm

    total = simulation.config.sim.n_steps
    with tqdm(
        total=total,
        unit="step",
        disable=quiet,
        file=sys.stderr,
        dynamic_ncols=True,
        desc=simulation.config.title or simulation.config.swarm.algorithm,
    ) as bar:

        def progress(fraction: float, sim_: Simulation) -> None:
            bar.update(sim_.state.step - bar.n)
            bar.set_postfix_str(f"t={sim_.state.time:.1f}s", refresh=False)

        return simulation.run(progress=progress)


def resolve_run(source: str, overrides: Sequence[str] = (), *, quiet: bool = False) -> RunRecord:
    """A finished run: a run folder, a run id of the store (``SWARMLAB_DB_PATH``), or a
    preset or TOML file run first (with ``overrides``)."""
    path = Path(source)
    if path.is_dir():
        from server.export import read_run_folder

        return read_run_folder(path)
    if path.suffix != ".toml" and source not in preset_names("all"):
        stored = _stored_record(source)
        if stored is not None:
            return stored
    return _run_with_progress(Simulation(load_config(source, overrides)), quiet=quiet)


def _stored_record(run_id: str) -> RunRecord | None:
    from server.settings import Settings
    from server.store import RunStore

    db_path = Settings().db_path
    if not db_path.exists():
        return None
    store = RunStore(db_path)
    try:
        return store.load_record(run_id)
    except KeyError:
        return None
    finally:
        store.close()


def plots_folder(run: str) -> Path:
    """Where ``swarmlab plot RUN`` writes by default: beside the run's files for a run folder
    (``RUN/plots``), else ``./plots``."""
    folder = Path(run)
    return folder / "plots" if (folder / "config.json").is_file() else Path("plots")


def _cmd_plot(args: argparse.Namespace) -> int:
    from server.figures import analysis_data, plot_analysis

    record = resolve_run(args.run, args.overrides)
    out = args.out or plots_folder(args.run)
    for path in plot_analysis(record, out):
        print(f"wrote {path}")
    if args.json:
        path = out / "analysis.json"
        path.write_text(json.dumps(analysis_data(record)), encoding="utf-8")
        print(f"wrote {path}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from server.figures import plot_comparison

    first, second = resolve_run(args.first), resolve_run(args.second)
    print(f"wrote {plot_comparison(first, second, args.out)}")
    return 0


def _print_summary(record: RunRecord) -> None:
    cfg = record.config
    print(
        f"{cfg['swarm']['algorithm']} / {cfg['swarm']['dynamics']}: "
        f"{cfg['swarm']['nb_agents']} agents, {record.sim_seconds:.1f} s simulated in "
        f"{record.wall_seconds:.2f} s (real-time factor {record.rtf:.4f}), "
        f"seed {cfg['sim']['seed']}"
    )
    summary = record.summary()
    print(f"{'series':<22}{'min':>12}{'mean':>12}{'final':>12}")
    for name in SUMMARY_SERIES:
        row = summary[name]
        print(f"{name:<22}" + "".join(f"{_fmt(row[key]):>12}" for key in ("min", "mean", "final")))
    totals = record.totals
    print(
        f"collisions over all steps: agents {totals['agent_collision_steps']:.0f} pair-steps, "
        f"obstacles {totals['obstacle_collision_steps']:.0f}; nearest pair ever "
        f"{_fmt(totals['min_agent_distance'])} m"
    )


def _fmt(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.4g}"


def _cmd_presets(args: argparse.Namespace) -> int:
    if args.name is None:
        for name in preset_names():
            print(f"{name:<24}{load_config(name).title}")
        for name in preset_names("mission"):
            print(f"{name:<24}{load_mission(name).title}  (single drone)")
        return 0
    if args.name in preset_names("mission"):
        load_mission(args.name)  # validates
    else:
        load_config(args.name)
    print(json.dumps(read_preset(args.name), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
