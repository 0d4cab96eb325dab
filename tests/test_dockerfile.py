"""The image compiles the kernels at build time, into a cache its user can read and extend."""

from __future__ import annotations

import re
from pathlib import Path

DOCKERFILE = Path(__file__).resolve().parents[1] / "Dockerfile"


def instructions() -> list[tuple[str, str]]:
    """(instruction, arguments) of the Dockerfile, continuation lines joined."""
    text = re.sub(r"\\\n", " ", DOCKERFILE.read_text())
    rows = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            rows.append((word.upper(), " ".join(rest.split())))
    return rows


def numba_cache_dir() -> str:
    for word, rest in instructions():
        if word == "ENV" and (match := re.search(r"NUMBA_CACHE_DIR=(\S+)", rest)):
            return match.group(1)
    raise AssertionError("the Dockerfile sets no NUMBA_CACHE_DIR")


def test_the_numba_cache_is_a_folder_of_the_image() -> None:
    cache = numba_cache_dir()
    assert not cache.startswith("/tmp"), "a cache in /tmp is compiled anew in every container"
    assert not cache.startswith("/data"), "the data volume would hide the image's cache"


def test_the_kernels_are_compiled_at_build_time_before_the_server_user_takes_over() -> None:
    rows = instructions()
    runs = [rest for word, rest in rows if word == "RUN"]
    build = next(rest for rest in runs if "pip install ." in rest)
    steps = [step.strip() for step in build.split("&&")]
    assert "swarmlab warm" in steps
    assert steps.index("swarmlab warm") > steps.index("pip install .")
    assert 'chown -R swarmlab "$NUMBA_CACHE_DIR"' in steps  # a new CPU model compiles into it
    user_at = next(i for i, (word, _) in enumerate(rows) if word == "USER")
    build_at = next(i for i, (word, rest) in enumerate(rows) if rest == build)
    assert build_at < user_at
