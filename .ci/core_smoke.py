"""What the core install (``pip install -e .``, no extra) must run: CI's first check.

Imports every shipped module, flies a short classroom run and a two-trial tuning study with the
default sampler (CMA-ES), each through the ``swarmlab`` command a user types. Usage:
``python .ci/core_smoke.py WORK_FOLDER``.
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("sim", "server", "presets")
STUDY = """\
base = "paper_vasarhelyi"
overrides = { "sim.end_time" = 1, "swarm.nb_agents" = 5 }
seeds = [1]
trials = 2
batch = 2

[params]
"swarm.d_ref" = [8.0, 40.0]
"""


def shipped_modules() -> list[str]:
    """Dotted names of every shipped module."""
    names = []
    for package in SHIPPED:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            names.append(".".join(parts))
    return names


def swarmlab(*arguments: str) -> None:
    """Run ``swarmlab ARGUMENTS`` and fail on a non-zero exit."""
    print("$ swarmlab", " ".join(arguments), flush=True)
    subprocess.run(["swarmlab", *arguments], check=True)


def main(work: Path) -> None:
    modules = shipped_modules()
    for module in modules:
        importlib.import_module(module)
    print(f"imported {len(modules)} shipped modules with the core dependencies only")
    work.mkdir(parents=True, exist_ok=True)
    swarmlab("run", "classroom", "--set", "sim.end_time=1", "--out", str(work / "run"))
    spec = work / "study.toml"
    spec.write_text(STUDY)
    swarmlab("tune", str(spec), "--out", str(work / "study"), "--quiet")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
