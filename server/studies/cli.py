"""``swarmlab sweep SPEC.toml --out DIR`` and ``swarmlab tune SPEC.toml --out DIR``."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from server.studies.spec import StudySpec, SweepSpec, TuneSpec, load_spec


def add_study_parsers(sub: Any) -> None:
    """Register ``sweep`` and ``tune`` on the ``swarmlab`` command's subparsers."""
    sweep = sub.add_parser("sweep", help="run a grid (or list) of configurations x seeds")
    sweep.add_argument("spec", type=Path, help="the sweep's TOML file (see docs/tuning.md)")
    _common(sweep, "results.csv, sweep.png, sweep.json and provenance.json (run again to resume)")
    sweep.set_defaults(func=_cmd_sweep)

    tune = sub.add_parser("tune", help="tune parameters with Optuna (CMA-ES, TPE, NSGA-II)")
    tune.add_argument("spec", type=Path, help="the study's TOML file (see docs/tuning.md)")
    _common(
        tune,
        "trials.csv, trials_by_seed.csv, best.toml, study.json, provenance.json and study.db "
        "(run again to resume)",
    )
    tune.set_defaults(func=_cmd_tune)


def _common(parser: argparse.ArgumentParser, outputs: str) -> None:
    parser.add_argument("--out", type=Path, required=True, help=f"folder for {outputs}")
    parser.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    parser.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run on an existing Ray cluster: 'auto' or HOST:PORT (pip install '.[cluster]')",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="FILE_OR_MODULE",
        help="import an algorithm plug-in first, here and in every worker (a .py file or a "
        "module name; repeatable)",
    )


def _plugins(args: argparse.Namespace) -> list[str]:
    """Import ``--plugin``s here (as ``swarmlab run`` does); the list the workers import:
    files as absolute paths."""
    from server.cli import load_plugins

    load_plugins(args.plugin)
    return [str(Path(name).resolve()) if name.endswith(".py") else name for name in args.plugin]


def _executor(args: argparse.Namespace, spec: StudySpec, at_once: int, plugins: list[str]) -> Any:
    """The executor of ``--workers`` / ``--ray``: local workers no more than the ``at_once``
    runs the study ever has in flight, warmed up on the spec's base, importing ``plugins``."""
    from server.studies.executors import make_executor
    from server.studies.spec import SpecError

    if args.workers is not None and args.workers < 1:
        raise SpecError(f"--workers: must be >= 1, got {args.workers}")
    workers = min(args.workers or os.cpu_count() or 1, max(1, at_once))
    base = spec.config_for({}).model_dump(mode="json")
    return make_executor(ray=args.ray, workers=workers, warm_up=base, plugins=plugins)


CLUSTER_LOST = 4
"""Exit status of a study that lost its Ray cluster (it is saved; run again to resume)."""


def resume_command(args: argparse.Namespace) -> str:
    """The command line that resumes the study of ``args`` (same spec, folder and options)."""
    words = ["swarmlab", args.command, str(args.spec), "--out", str(args.out)]
    if args.ray is not None:
        words += ["--ray", args.ray]
    if args.workers is not None:
        words += ["--workers", str(args.workers)]
    for plugin in args.plugin:
        words += ["--plugin", plugin]
    if args.quiet:
        words.append("--quiet")
    return shlex.join(words)


def _report_lost(args: argparse.Namespace, err: Exception) -> int:
    print(
        f"swarmlab: {err}.\nWhat finished is saved in {args.out}; resume it with:\n"
        f"  {resume_command(args)}",
        file=sys.stderr,
    )
    return CLUSTER_LOST


def _cmd_sweep(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from server.studies.executors import ClusterLost
    from server.studies.sweep import run_sweep, sweep_runs

    plugins = _plugins(args)
    spec = load_spec(args.spec, kind="sweep")
    assert isinstance(spec, SweepSpec)
    total = len(sweep_runs(spec))
    executor = _executor(args, spec, total, plugins)
    with tqdm(total=total, unit="run", disable=args.quiet, file=sys.stderr, desc="sweep") as bar:

        def drawing() -> None:
            bar.close()
            if not args.quiet:
                print(f"sweep: drawing {args.out / 'sweep.png'}", file=sys.stderr)

        try:
            run_sweep(
                spec,
                args.out,
                executor,
                progress=lambda done, _: bar.update(done - bar.n),
                drawing=drawing,
            )
        except ClusterLost as err:
            return _report_lost(args, err)
        finally:
            executor.close()
    for name in ("results.csv", "sweep.png", "sweep.json", "provenance.json"):
        print(f"wrote {args.out / name}")
    return 0


def _cmd_tune(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from server.studies.executors import ClusterLost
    from server.studies.tune import Progress, best_trials, objective_names, run_tune

    plugins = _plugins(args)
    spec = load_spec(args.spec, kind="tune")
    assert isinstance(spec, TuneSpec)
    executor = _executor(args, spec, spec.batch * len(spec.seeds), plugins)
    with tqdm(
        total=spec.trials,
        unit="trial",
        disable=args.quiet,
        file=sys.stderr,
        desc=f"tune ({spec.sampler})",
    ) as bar:

        def progress(state: Progress) -> None:
            bar.update(state.done - bar.n)
            if state.best is not None:
                bar.set_postfix_str(f"best {state.best:.4g}")

        try:
            study = run_tune(spec, args.out, executor, progress=progress)
        except ClusterLost as err:
            return _report_lost(args, err)
        finally:
            executor.close()
    names = objective_names(spec)
    base = study.trials[0]
    if base.values:
        values = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, base.values, strict=True))
        print(f"trial 0 (base): {values}")
    for trial in best_trials(spec, study)[:5]:
        values = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, trial.values, strict=True))
        params = ", ".join(f"{k}={v:.4g}" for k, v in trial.params.items())
        print(f"best: trial {trial.number}: {values}  ({params})")
    for name in ("trials.csv", "trials_by_seed.csv", "best.toml", "study.json", "provenance.json"):
        print(f"wrote {args.out / name}")
    return 0
