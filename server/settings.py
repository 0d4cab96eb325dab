"""Server settings, read from ``SWARMLAB_*`` environment variables (pydantic-settings).

Every field has a default that works with no set-up: a SQLite file in the platform's data
folder (:func:`default_db_path`), two worker processes, the API on 127.0.0.1:8000, no token,
CORS off. ``docs/rest-api.md`` lists them all.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

WEB_DIR = Path(__file__).resolve().parent.parent / "web"
"""The dashboard's static files in a source checkout (``web/`` next to ``server/``)."""


DB_FILE = "runs.sqlite3"
"""The run store's file name in the data folder."""


def data_folder(
    environ: Mapping[str, str] | None = None, platform: str | None = None, home: Path | None = None
) -> Path:
    """This platform's folder for an application's data, with ``swarmlab`` in it: Linux and
    others ``$XDG_DATA_HOME`` (default ``~/.local/share``), macOS ``~/Library/Application
    Support``, Windows ``%LOCALAPPDATA%``."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    home = Path.home() if home is None else home
    if platform == "win32":
        base = Path(environ.get("LOCALAPPDATA") or home / "AppData" / "Local")
    elif platform == "darwin":
        base = home / "Library" / "Application Support"
    else:
        xdg = environ.get("XDG_DATA_HOME", "")
        base = Path(xdg) if os.path.isabs(xdg) else home / ".local" / "share"
    return base / "swarmlab"


def default_db_path() -> Path:
    """The run store's file when ``SWARMLAB_DB_PATH`` is unset: ``runs.sqlite3`` in the
    data folder (:func:`data_folder`), created with the store."""
    return data_folder() / DB_FILE


class Settings(BaseSettings):
    """Configuration of ``swarmlab serve`` and of :func:`server.api.create_app`."""

    model_config = SettingsConfigDict(env_prefix="SWARMLAB_", extra="ignore", frozen=True)

    host: str = Field("127.0.0.1", description="Interface the API and the viewer bind to")
    api_port: int = Field(8000, ge=0, le=65535, description="Port of the REST API and dashboard")
    viewer_port: int = Field(8080, ge=0, le=65535, description="Port of the 3D viewer")
    viewer_url: str | None = Field(
        None,
        description="Public URL of the 3D viewer for dashboard links "
        "(default: http://<host>:<viewer_port>/)",
    )
    db_path: Path = Field(
        default_factory=default_db_path,
        description="SQLite file holding the runs (created; default: runs.sqlite3 in the "
        "platform's data folder, e.g. ~/.local/share/swarmlab)",
    )
    web_dir: Path = Field(WEB_DIR, description="Folder of the dashboard's static files")
    workers: int = Field(2, ge=1, le=64, description="Worker processes running simulations")
    max_queued: int = Field(
        100, ge=1, le=100_000, description="Runs waiting for a worker before POST answers 429"
    )
    max_agents: int = Field(1000, ge=1, description="Largest swarm.nb_agents of a REST run")
    max_end_time: float = Field(
        3600.0, gt=0, description="Longest sim.end_time of a REST run [s of simulated time]"
    )
    max_samples: int = Field(
        100_000, ge=1, description="Most samples (end_time / sample_period + 1) per run"
    )
    max_trajectory_points: int = Field(
        5_000_000,
        ge=1,
        description="Most agent-samples (samples x agents) of a recorded trajectory",
    )
    api_token: SecretStr | None = Field(
        None,
        description="The presenter's token (both ports); required, or generated at start, "
        "when the host is not loopback",
    )
    audience: Literal["anyone", "code", "nobody"] | None = Field(
        None,
        description="Who may watch without the token: anyone, holders of the join code, "
        "nobody (default: anyone on loopback, code when exposed)",
    )
    join_code: SecretStr | None = Field(
        None, description="The audience's join code (default: generated when audience is code)"
    )
    allowed_hosts: list[str] = Field(
        [],
        description="Host names the servers answer to besides loopback and the bound host "
        "(400 for any other Host header), e.g. ['teacher-laptop.local']",
    )
    max_steps: int = Field(
        1_000_000, ge=1, description="Most steps (end_time / dt) per run, REST or live"
    )
    max_run_wall_seconds: float = Field(
        3600.0, gt=0, description="Wall time after which a worker stops a run (failed) [s]"
    )
    max_response_bytes: int = Field(
        50_000_000,
        ge=1_000,
        description="Largest JSON answer that grows with a run: metrics, trajectory, analysis "
        "(413 naming the max_points or max_frames that fits) [bytes]",
    )
    heavy_read_bytes: int = Field(
        4_000_000,
        ge=0,
        description="Size from which a read of a run's results is heavy (bounded below) [bytes]",
    )
    max_heavy_reads: int = Field(
        2, ge=1, le=64, description="Heavy reads built at once (429 with Retry-After past it)"
    )
    max_store_bytes: int = Field(
        2_000_000_000,
        ge=1_000_000,
        description="Quota of the run store's results (507 for a run or a save that cannot "
        "fit) [bytes]",
    )
    cors_origins: list[str] = Field(
        [], description="Origins allowed by CORS (empty: CORS off), e.g. ['http://x:3000']"
    )
    max_body_bytes: int = Field(
        1_000_000, ge=1024, description="Largest request body accepted (413 above)"
    )
    max_sandboxes: int = Field(
        30, ge=0, le=1000, description="Students' sandboxes (My own swarm) open at once"
    )
    sandbox_agents: int = Field(40, ge=1, le=1000, description="Most drones per sandbox")
    sandbox_idle_pause: float = Field(
        300.0, gt=0, description="Wall time without use before a sandbox pauses [s]"
    )
    sandbox_idle_close: float = Field(
        900.0, gt=0, description="Wall time without use before a sandbox closes [s]"
    )
    log_format: Literal["json", "keyvalue"] = Field("json", description="Log line format")
    log_level: Literal["debug", "info", "warning", "error"] = Field("info")
    shutdown_grace: float = Field(
        5.0, ge=0, description="Seconds running runs get to stop at shutdown before the kill"
    )

    @field_validator("api_token", "join_code")
    @classmethod
    def _empty_secret_is_none(cls, value: SecretStr | None) -> SecretStr | None:
        return value if value is not None and value.get_secret_value() else None

    @property
    def resolved_viewer_url(self) -> str:
        """The viewer's URL for links (``viewer_url`` or one built from host and port)."""
        if self.viewer_url:
            return self.viewer_url
        host = "127.0.0.1" if self.host in ("0.0.0.0", "::", "") else self.host
        return f"http://{host}:{self.viewer_port}/"
