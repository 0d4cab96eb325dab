"""Pins of the engine's results: a hash of every preset's run and of variants the presets miss.

The engine is deterministic for a seed on one machine, bit for bit; these pins hold it so
while its inside changes (the batched engine must give every world the bits of today's
single runs). A pin is the SHA-256 of each recorded array (time, positions, velocities, every
metric series, NaNs as their bytes) and the exact totals and step count of a short run.

The bits depend on the platform (numpy's and numba's versions, the CPU's vector units), so the
file records the platform it was made on and the test skips on another one. Regenerate (only
for a change of results that was meant, said in the commit) with::

    python -m tests.trajectory_pins --write
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np

from sim.config import load_config, preset_names
from sim.simulation import Simulation

PINS = Path(__file__).resolve().parent / "data" / "trajectory_pins.json"
LONGEST = 10.0
"""Longest simulated time of a pinned run [s]."""
REALISM = {
    "realism.delay": 0.2,
    "realism.gps_sigma": 1.0,
    "realism.refresh_period": 0.1,
    "realism.packet_loss": 0.1,
    "realism.comm_range": 100.0,
    "realism.inertia_tau": 0.3,
}
"""Every realism model, each pinned alone and all together."""


def variants() -> Iterator[tuple[str, str, dict[str, Any]]]:
    """(name, preset, overrides) of every pinned run."""
    for preset in preset_names():
        yield preset, preset, {}
    yield "olfati_saber in the classroom forest", "classroom", {"swarm.algorithm": "olfati_saber"}
    yield "quadcopters on the course", "classroom", {"swarm.dynamics": "quadcopter"}
    for key, value in REALISM.items():
        yield f"realism {key}", "paper_vasarhelyi", {key: value}
    yield "realism all", "paper_vasarhelyi", dict(REALISM)
    yield "velocity noise", "paper_vasarhelyi", {"swarm.c_r": 0.1}
    yield "SwarmLab's metric neighbourhood", "paper_olfati_saber", {
        "quirks.metric_neighbourhood": "swarmlab"
    }
    yield "300 agents", "paper_vasarhelyi", {"swarm.nb_agents": 300}
    walls = {"map.arena_enabled": True, "map.spheres_enabled": True}
    yield "arena and spheres", "paper_olfati_saber", walls
    yield "numpy start positions", "paper_vasarhelyi", {"swarm.init_rng": "numpy"}


def fly(preset: str, overrides: dict[str, Any]) -> Simulation:
    """The pinned run: at most :data:`LONGEST` s, with its trajectory recorded."""
    end_time = min(load_config(preset, overrides).sim.end_time, LONGEST)
    config = load_config(
        preset, {**overrides, "sim.end_time": end_time, "sim.record_trajectory": True}
    )
    simulation = Simulation(config)
    simulation.run()
    return simulation


def digest(array: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes."""
    array = np.ascontiguousarray(array)
    head = f"{array.dtype.str}{array.shape}".encode()
    return hashlib.sha256(head + array.tobytes()).hexdigest()


def pin_of(simulation: Simulation) -> dict[str, Any]:
    """What is pinned of a finished run."""
    record = simulation.record()
    arrays = {"time": record.time, "pos": record.pos, "vel": record.vel}
    arrays.update({f"series.{name}": values for name, values in record.series.items()})
    state = simulation.state
    arrays.update({"final.pos": state.pos, "final.vel": state.vel})
    arrays.update({f"final.{name}": value for name, value in state.extra.items()})
    return {
        "steps": record.steps,
        "totals": {name: float(value).hex() for name, value in sorted(record.totals.items())},
        "arrays": {name: digest(values) for name, values in sorted(arrays.items())},
    }


def this_platform() -> dict[str, str]:
    """What the bits depend on besides the code."""
    flags = ""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        line = next((x for x in cpuinfo.read_text().splitlines() if x.startswith("flags")), "")
        vector = sorted(f for f in line.split() if f.startswith(("avx", "fma", "sse")))
        flags = " ".join(vector)
    return {
        "machine": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "cpu_flags": flags,
    }


def write() -> None:
    pins = {}
    for name, preset, overrides in variants():
        print(f"pinning {name}", flush=True)
        pins[name] = pin_of(fly(preset, overrides))
    PINS.parent.mkdir(exist_ok=True)
    document = {"platform": this_platform(), "pins": pins}
    PINS.write_text(json.dumps(document, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(pins)} pins to {PINS}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="pin the runs as they are now")
    if not parser.parse_args(argv).write:
        parser.print_help()
        return 2
    write()
    return 0


if __name__ == "__main__":
    sys.exit(main())
