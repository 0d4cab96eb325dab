"""``swarmlab run`` for mission presets: run a single-drone mission, summarise, write a folder.

A run folder holds:

- ``config.json``: the resolved mission configuration, with ``seed``, ``version``, ``status``,
  ``steps``, ``sim_seconds`` and ``wall_seconds`` beside it;
- ``states.csv``: one row per sample, ``time`` [s] first, then the columns of
  :mod:`sim.mission.record` (SI units, NED, radians; empty cell for NaN);
- ``paths.json``: the plans (waypoints (n, e, d, χ [rad], Va), the polyline through them, RRT
  tree edges), the followed path kind per sample (1 line, 2 orbit) and the buildings.
"""

from __future__ import annotations

import json
import math
import sys
from datetime import UTC, datetime
from pathlib import Path

from server.export import run_metadata
from sim.mission import MissionRecord, load_mission, run_mission

SUMMARY_COLUMNS = ("h", "Va", "chi", "phi", "theta")
"""Columns summarised (min, mean, final) after a run."""


def write_folder(record: MissionRecord, out_dir: Path) -> list[Path]:
    """Write config.json, states.csv and paths.json into ``out_dir`` (created)."""
    out_dir = Path(out_dir).expanduser()
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {**record.plans_data(), "path_kind": record.path[:, 0].astype(int).tolist(),
             "path_radius": record.path[:, 1].tolist()}  # fmt: skip
    files = {
        "config.json": json.dumps(run_metadata(record), indent=2),
        "states.csv": record.states_csv(),
        "paths.json": json.dumps(paths),
    }
    written = []
    for name, text in files.items():
        path = out_dir / name
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


def run_mission_command(preset: str, overrides: list[str], out: Path | None, quiet: bool) -> int:
    """Run a mission preset with overrides, print a summary, optionally write a folder.

    Raises ConfigError (the caller reports it) for a bad preset, override or path.
    """
    from tqdm import tqdm

    config = load_mission(preset, overrides)
    started = datetime.now(UTC)
    with tqdm(
        total=config.sim.n_steps,
        unit="step",
        disable=quiet,
        file=sys.stderr,
        dynamic_ncols=True,
        desc=config.title or config.mission.guidance,
    ) as bar:

        def progress(done: int, total: int) -> None:
            bar.update(done - bar.n)

        record = run_mission(config, progress=progress)
    _print_summary(record)
    if out is not None:
        from server.provenance import write_provenance_file

        for path in [*write_folder(record, out), write_provenance_file(out, started)]:
            print(f"wrote {path}")
    return 0


def _print_summary(record: MissionRecord) -> None:
    m = record.config["mission"]
    print(
        f"{m['drone']} / {m['guidance']}"
        + (f" ({m['path']})" if m["guidance"] in ("path_manager", "path_planner") else "")
        + f": {record.sim_seconds:.1f} s simulated in {record.wall_seconds:.2f} s "
        f"(real-time factor {record.rtf:.3f}), seed {record.config['sim']['seed']}, "
        f"{record.status}"
    )
    print(f"{'state':<10}{'min':>12}{'mean':>12}{'final':>12}")
    for name in SUMMARY_COLUMNS:
        values = record.states[name]
        finite = values[[math.isfinite(v) for v in values]]
        row = [finite.min(), finite.mean(), values[-1]] if finite.size else [math.nan] * 3
        print(f"{name:<10}" + "".join(f"{_fmt(v):>12}" for v in row))
    end = record.states
    print(
        f"final position (n, e, h) = ({_fmt(end['pn'][-1])}, {_fmt(end['pe'][-1])}, "
        f"{_fmt(end['h'][-1])}) m; {len(record.plans)} plan(s)"
    )


def _fmt(value: float) -> str:
    return "-" if not math.isfinite(value) else f"{value:.4g}"
