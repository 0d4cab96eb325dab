"""Where results came from: the software, the machine and the moment that made them.

:func:`provenance` returns plain data (JSON-ready) that a study, a sweep or a run folder writes
beside its results as ``provenance.json``. It imports only the standard library and ``sim``, so
that anything that writes results may call it.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sim.parallel import max_threads
from sim.version import __version__

PACKAGES = ("numpy", "numba", "llvmlite", "scipy", "pydantic", "optuna", "cmaes", "matplotlib")
"""The packages whose versions can change the engine's numbers (or a study's choices)."""

GIT_TIMEOUT = 5.0
"""Seconds a ``git`` query may take."""

SOURCE = Path(__file__).resolve().parents[1]
"""The folder holding the ``sim`` and ``server`` packages (a git checkout, or not)."""


def provenance(started: datetime | None = None) -> dict[str, Any]:
    """The project's version, its git commit (with whether the checkout has changes; None
    outside a git checkout or without git), the versions of :data:`PACKAGES` (None when not
    installed), Python's version, the platform, the kernel threads the engine may use in this
    process, the command line and ``started`` (default: now) as ISO 8601 UTC."""
    moment = (started or datetime.now(UTC)).astimezone(UTC)
    return {
        "swarmlab": __version__,
        "git": git_state(SOURCE),
        "packages": {name: package_version(name) for name in PACKAGES},
        "python": platform.python_version(),
        "platform": platform.platform(),
        "engine_threads": max_threads(),
        "command": sys.argv,
        "started": moment.isoformat(timespec="seconds").replace("+00:00", "Z"),
    }


def write_provenance_file(folder: Path, started: datetime) -> Path:
    """``folder/provenance.json`` of results whose making began at ``started``; its path."""
    path = folder / "provenance.json"
    path.write_text(json.dumps(provenance(started), indent=2), encoding="utf-8")
    return path


def package_version(name: str) -> str | None:
    """The installed version of package ``name``, None if it is not installed."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_state(folder: Path) -> dict[str, Any] | None:
    """``{"commit": sha, "dirty": bool}`` of the git checkout holding ``folder``; None when
    it is in none or git is missing."""
    commit = _git(folder, "rev-parse", "HEAD")
    if commit is None:
        return None
    changes = _git(folder, "status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": bool(changes)}


def _git(folder: Path, *args: str) -> str | None:
    """The stripped output of ``git -C folder ARGS``, None if git fails or is missing."""
    try:
        done = subprocess.run(
            ["git", "-C", str(folder), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None
